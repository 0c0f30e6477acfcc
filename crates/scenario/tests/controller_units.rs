//! Issue 11: the controller's image units from its prior (`"prior"`), limits that can be
//! switched off (`"off"`), and the controller options' validation naming the field.

use std::path::{Path, PathBuf};

use vs_control::{GainSchedule, UnitSource};
use vs_scenario::{
    LoadedScenario, ScenarioError, SchemeSpec, resolve_controller_units, resolve_ibuvs_units,
};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The pre-issue-11 eth_cam2 (explicit units, default options), frozen in tests/data so that
/// these tests do not follow the shipped scenario's tuning.
fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/eth_cam2_explicit_units.toml")
}

/// The fixture with the line starting with `key` replaced by `line` (appended to the scheme
/// table when no line starts with it).
fn eth_cam2_with(key: &str, line: &str) -> Result<LoadedScenario, ScenarioError> {
    let path = fixture();
    let text = std::fs::read_to_string(&path).unwrap();
    let text = match text.lines().find(|l| l.starts_with(key)) {
        Some(old) => text.replacen(old, line, 1),
        None => text.replacen(
            "[controller.scheme]\n",
            &format!("[controller.scheme]\n{line}\n"),
            1,
        ),
    };
    vs_scenario::parse(&text, &path, &root())
}

fn ibuvs(l: &LoadedScenario) -> &vs_control::IbuvsConfig {
    match &l.scenario.controller.scheme {
        SchemeSpec::Ibuvs(c) => c,
        _ => panic!("eth_cam2 runs IBUVS"),
    }
}

#[test]
fn a_number_parses_as_today_and_is_explicit() {
    let l = eth_cam2_with("image_scale", "image_scale = 630.0").unwrap();
    let c = ibuvs(&l);
    assert_eq!(c.image_scale, 630.0);
    assert_eq!(c.units.image_scale, UnitSource::Explicit);
    let (sch, prov) = resolve_controller_units(&l.scenario.controller).unwrap();
    assert_eq!(
        sch, l.scenario.controller.scheme,
        "explicit numbers are left as they are"
    );
    assert_eq!(prov.len(), 1);
    assert_eq!(prov[0].parameter, "controller.scheme.image_scale");
    assert_eq!(prov[0].value, 630.0);
    assert_eq!(prov[0].source, "explicit number in the scenario");
    // An integer is a number too.
    assert_eq!(
        ibuvs(&eth_cam2_with("image_scale", "image_scale = 630").unwrap()).image_scale,
        630.0
    );
}

#[test]
fn prior_resolves_to_the_priors_focal_length_and_never_to_the_true_camera() {
    let l = eth_cam2_with("image_scale", "image_scale = \"prior\"").unwrap();
    let c = ibuvs(&l);
    assert_eq!(c.units.image_scale, UnitSource::Prior);
    let (sch, prov) = resolve_controller_units(&l.scenario.controller).unwrap();
    let SchemeSpec::Ibuvs(r) = sch else { panic!() };
    // eth_cam2's prior is [700, 700, 320, 240]; its true camera, the C920, has f ≈ 630.
    assert_eq!(l.scenario.controller.prior.intrinsics[..2], [700.0, 700.0]);
    assert_eq!(r.image_scale, 700.0);
    assert_eq!(prov[0].source, "controller.prior.intrinsics");
    assert_eq!(prov[0].value, 700.0);
    // The resolver takes the controller's config and prior only: another true camera (the
    // C310, f ≈ 816) changes nothing; another prior does.
    let mut other_camera = l.scenario.clone();
    other_camera.camera.file = "assets/cameras/c310.toml".into();
    assert_eq!(
        resolve_controller_units(&other_camera.controller)
            .unwrap()
            .0,
        SchemeSpec::Ibuvs(r.clone())
    );
    let mut prior = l.scenario.controller.prior.clone();
    prior.intrinsics = [600.0, 650.0, 320.0, 240.0];
    let (r2, _) = resolve_ibuvs_units(c, &prior).unwrap();
    assert_eq!(r2.image_scale, (600.0_f64 * 650.0).sqrt());
    // Unresolved, the number is the placeholder 0, which the controller refuses.
    assert_eq!(c.image_scale, 0.0);
    // Assigned in code without set_image_scale, the resolver refuses rather than overwrites.
    let mut assigned = c.clone();
    assigned.image_scale = 500.0;
    let err = resolve_ibuvs_units(&assigned, &l.scenario.controller.prior).unwrap_err();
    assert_eq!(err.field, "controller.scheme.image_scale");
    assigned.set_image_scale(500.0);
    let (r3, p3) = resolve_ibuvs_units(&assigned, &l.scenario.controller.prior).unwrap();
    assert_eq!(r3.image_scale, 500.0);
    assert_eq!(p3[0].source, "explicit number in the scenario");
}

#[test]
fn prior_round_trips_through_serialisation() {
    let l = eth_cam2_with("image_scale", "image_scale = \"prior\"").unwrap();
    let c = ibuvs(&l).clone();
    let text = toml::to_string(&c).unwrap();
    assert!(text.contains("image_scale = \"prior\""), "{text}");
    let back: vs_control::IbuvsConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, c);
    // Today's configs serialise as before: no new keys.
    let today = ibuvs(&eth_cam2_with("image_scale", "image_scale = 630.0").unwrap()).clone();
    let text = toml::to_string(&today).unwrap();
    for key in ["law", "robust", "adapt_on", "units"] {
        assert!(!text.lines().any(|l| l.starts_with(key)), "{key} in {text}");
    }
}

#[test]
fn error_unit_px_takes_prior_too() {
    let path = root().join("scenarios/table5_base.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let start = text.find("[controller.scheme.gain]").unwrap();
    let end = start + text[start..].find("\n\n").unwrap_or(text.len() - start);
    let text = format!(
        "{}[controller.scheme.gain]\nkind = \"adaptive\"\nlambda_inf = 0.6\nlambda_zero = 1.0\nslope_zero = 1.0\nerror_unit_px = \"prior\"\n{}",
        &text[..start],
        &text[end..]
    );
    let l = vs_scenario::parse(&text, &path, &root()).unwrap();
    let (sch, prov) = resolve_controller_units(&l.scenario.controller).unwrap();
    let SchemeSpec::Ibuvs(r) = sch else { panic!() };
    let GainSchedule::Adaptive { error_unit_px, .. } = r.gain else {
        panic!()
    };
    let f = vs_scenario::prior_focal_px(&l.scenario.controller.prior);
    assert_eq!(error_unit_px, f);
    let e = prov
        .iter()
        .find(|p| p.parameter.ends_with("error_unit_px"))
        .unwrap();
    assert_eq!(e.source, "controller.prior.intrinsics");
}

#[test]
fn an_unknown_word_is_refused_naming_the_field() {
    for (key, line, field) in [
        (
            "image_scale",
            "image_scale = \"pior\"",
            "controller.scheme.image_scale",
        ),
        (
            "max_pixel_age",
            "max_pixel_age = \"of\"",
            "controller.scheme.max_pixel_age",
        ),
        (
            "depth_max",
            "depth_max = \"none\"",
            "controller.scheme.depth_max",
        ),
    ] {
        let err = eth_cam2_with(key, line).unwrap_err().to_string();
        println!("{line}: {err}");
        assert!(err.contains(field), "{line}: {err}");
        assert!(
            err.contains("\"prior\"") || err.contains("\"off\""),
            "{line}: {err}"
        );
    }
}

#[test]
fn limits_can_be_switched_off() {
    let l = eth_cam2_with("max_pixel_age", "max_pixel_age = \"off\"").unwrap();
    assert_eq!(ibuvs(&l).max_pixel_age, f64::INFINITY);
    let l = eth_cam2_with("depth_max", "depth_max = \"off\"").unwrap();
    assert_eq!(ibuvs(&l).depth_max, f64::INFINITY);
    let text = toml::to_string(ibuvs(&l)).unwrap();
    assert!(text.contains("depth_max = \"off\""), "{text}");
    // depth_min cannot be: ẑ must stay positive.
    let err = eth_cam2_with("depth_min", "depth_min = \"off\"")
        .unwrap_err()
        .to_string();
    assert!(err.contains("depth_min"), "{err}");
}

#[test]
fn controller_options_parse_with_defaults_and_errors_name_the_field() {
    let l = eth_cam2_with(
        "law =",
        "law = \"square\"\nlaw_features = [1, 2, 4]\nadapt_on = \"frames\"",
    )
    .unwrap();
    let c = ibuvs(&l);
    assert_eq!(c.law, vs_control::LawMode::Square);
    assert_eq!(c.law_features, [1, 2, 4]);
    assert_eq!(c.adapt_on, vs_control::AdaptOn::Frames);
    let today = ibuvs(&eth_cam2_with("law =", "").unwrap()).clone();
    assert_eq!(today.law, vs_control::LawMode::Stacked);
    assert_eq!(today.adapt_on, vs_control::AdaptOn::EveryUpdate);
    assert_eq!(today.robust, vs_control::RobustAdaptation::default());
    let path = fixture();
    let base = std::fs::read_to_string(&path).unwrap();
    let with_robust = |body: &str| {
        let text = base.replacen(
            "[controller.scheme.gain]",
            &format!("[controller.scheme.robust]\n{body}\n\n[controller.scheme.gain]"),
            1,
        );
        vs_scenario::parse(&text, &path, &root())
    };
    let r = with_robust("projection_k = 0.5\nsigma_k = 0.1").unwrap();
    assert_eq!(ibuvs(&r).robust.projection_k, Some(0.5));
    for (body, field) in [
        (
            "projection_k = -1.0",
            "controller.scheme.robust.projection_k",
        ),
        ("sigma_z = -0.1", "controller.scheme.robust.sigma_z"),
    ] {
        let err = with_robust(body).unwrap_err().to_string();
        println!("{body}: {err}");
        assert!(err.contains(field), "{body}: {err}");
    }
    let err = with_robust("sigma = 1.0").unwrap_err().to_string();
    assert!(err.contains("sigma"), "{err}");
    for (line, field) in [
        (
            "law = \"square\"\nlaw_features = [1, 2]",
            "controller.scheme.law_features",
        ),
        (
            "law = \"square\"\nlaw_features = [1, 2, 2]",
            "controller.scheme.law_features[2]",
        ),
        (
            "law = \"square\"\nlaw_features = [0, 1, 2]",
            "controller.scheme.law_features[0]",
        ),
        ("law_features = [1, 2, 3]", "controller.scheme.law_features"),
        ("law = \"triangle\"", "controller.scheme.law"),
        ("adapt_on = \"sometimes\"", "controller.scheme.adapt_on"),
    ] {
        let err = eth_cam2_with("law =", line).unwrap_err().to_string();
        println!("{line}: {err}");
        assert!(err.contains(field), "{line}: {err}");
    }
}

#[test]
fn every_shipped_scenario_takes_its_image_unit_from_the_prior() {
    for e in std::fs::read_dir(root().join("scenarios")).unwrap() {
        let p = e.unwrap().path();
        if !p.is_file() {
            continue; // scenarios/rendered/ extends these files
        }
        let text = std::fs::read_to_string(&p).unwrap();
        if text.contains("\nstudy = ") {
            continue;
        }
        let l = vs_scenario::load(&p, &root()).unwrap();
        if let SchemeSpec::Ibuvs(c) = &l.scenario.controller.scheme {
            assert_eq!(c.units.image_scale, UnitSource::Prior, "{}", p.display());
            let (r, prov) = resolve_controller_units(&l.scenario.controller).unwrap();
            let SchemeSpec::Ibuvs(r) = r else {
                panic!("{}: the scheme changed kind", p.display())
            };
            let prior = &l.scenario.controller.prior.intrinsics;
            assert_eq!(
                r.image_scale,
                (prior[0] * prior[1]).sqrt(),
                "{}",
                p.display()
            );
            assert_eq!(
                prov[0].source,
                "controller.prior.intrinsics",
                "{}",
                p.display()
            );
        }
    }
}
