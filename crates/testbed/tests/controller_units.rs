//! Issue 11: the controller's image units from its prior (`"prior"`), limits that can be
//! switched off (`"off"`), and the controller options' validation naming the field; all
//! produced by the one parse of the `ibuvs` scheme (`testbed::controllers::IbuvsScheme`).

use std::path::{Path, PathBuf};

use testbed::controllers::{IbuvsScheme, prior_focal_px};
use vs_control::{GainSchedule, IbuvsConfig, UnitSource};
use vs_scenario::LoadedScenario;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The pre-issue-11 eth_cam2 (explicit units, default options), frozen in tests/data so that
/// these tests do not follow the shipped scenario's tuning.
fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/eth_cam2_explicit_units.toml")
}

/// A loaded scenario's `ibuvs` scheme as parsed, or the error (load or parse) as text.
fn parsed(l: Result<LoadedScenario, vs_scenario::ScenarioError>) -> Result<IbuvsScheme, String> {
    let l = l.map_err(|e| e.to_string())?;
    IbuvsScheme::of(&l).map_err(|e| e.to_string())
}

/// The fixture with the line starting with `key` replaced by `line` (appended to the scheme
/// table when no line starts with it), its scheme parsed.
fn eth_cam2_with(key: &str, line: &str) -> Result<IbuvsScheme, String> {
    parsed(load_with(key, line))
}

/// The fixture with the line starting with `key` replaced by `line`, loaded.
fn load_with(key: &str, line: &str) -> Result<LoadedScenario, vs_scenario::ScenarioError> {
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

fn ibuvs(s: &IbuvsScheme) -> &IbuvsConfig {
    &s.config
}

#[test]
fn a_number_parses_as_today_and_is_explicit() {
    let sch = eth_cam2_with("image_scale", "image_scale = 630.0").unwrap();
    let c = ibuvs(&sch);
    assert_eq!(c.image_scale, 630.0);
    assert_eq!(c.units.image_scale, UnitSource::Explicit);
    let prov = &sch.units;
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
    let l = load_with("image_scale", "image_scale = \"prior\"").unwrap();
    let sch = IbuvsScheme::of(&l).unwrap();
    let r = ibuvs(&sch);
    assert_eq!(r.units.image_scale, UnitSource::Prior);
    // eth_cam2's prior is [700, 700, 320, 240]; its true camera, the C920, has f ≈ 630.
    assert_eq!(l.scenario.controller.prior.intrinsics[..2], [700.0, 700.0]);
    assert_eq!(r.image_scale, 700.0);
    assert_eq!(sch.units[0].source, "controller.prior.intrinsics");
    assert_eq!(sch.units[0].value, 700.0);
    // The parse reads the controller's section and prior only: another true camera (the
    // C310, f ≈ 816) changes nothing; another prior does.
    let mut other_camera = l.clone();
    other_camera.scenario.camera.file = "assets/cameras/c310.toml".into();
    assert_eq!(&IbuvsScheme::of(&other_camera).unwrap().config, r);
    let mut other_prior = l.clone();
    other_prior.scenario.controller.prior.intrinsics = [600.0, 650.0, 320.0, 240.0];
    let r2 = IbuvsScheme::of(&other_prior).unwrap().config;
    assert_eq!(r2.image_scale, (600.0_f64 * 650.0).sqrt());
    // A unit set in code with set_image_scale is explicit, and written back as a number.
    let mut edited = l.clone();
    let r3 = testbed::controllers::edit_ibuvs(&mut edited, |c| c.set_image_scale(500.0)).unwrap();
    assert_eq!(r3.image_scale, 500.0);
    let p3 = IbuvsScheme::of(&edited).unwrap().units;
    assert_eq!(p3[0].source, "explicit number in the scenario");
}

#[test]
fn prior_round_trips_through_the_schemes_data() {
    let sch = eth_cam2_with("image_scale", "image_scale = \"prior\"").unwrap();
    let params = sch.params();
    assert_eq!(params["image_scale"].as_str(), Some("prior"), "{params}");
    // Today's configs write back as before: no new keys.
    let today = eth_cam2_with("image_scale", "image_scale = 630.0").unwrap();
    let params = today.params();
    for key in ["law", "robust", "adapt_on", "units"] {
        assert!(!params.contains_key(key), "{key} in {params}");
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
    let sch = IbuvsScheme::of(&l).unwrap();
    let GainSchedule::Adaptive { error_unit_px, .. } = sch.config.gain else {
        panic!()
    };
    let f = prior_focal_px(&l.scenario.controller.prior);
    assert_eq!(error_unit_px, f);
    let e = sch
        .units
        .iter()
        .find(|p| p.parameter.ends_with("error_unit_px"))
        .unwrap();
    assert_eq!(e.source, "controller.prior.intrinsics");
}

#[test]
fn lambda_zero_below_lambda_inf_is_refused_where_every_rule_is() {
    let path = root().join("scenarios/table5_base.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let start = text.find("[controller.scheme.gain]").unwrap();
    let end = start + text[start..].find("\n\n").unwrap_or(text.len() - start);
    let text = format!(
        "{}[controller.scheme.gain]\nkind = \"adaptive\"\nlambda_inf = 1.0\nlambda_zero = 0.6\nslope_zero = 1.0\nerror_unit_px = \"prior\"\n{}",
        &text[..start],
        &text[end..]
    );
    let err = parsed(vs_scenario::parse(&text, &path, &root())).unwrap_err();
    assert!(err.contains("controller.scheme.gain.lambda_zero"), "{err}");
    assert!(
        err.contains("(66)") && err.contains("table5_base.toml"),
        "{err}"
    );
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
        let err = eth_cam2_with(key, line).unwrap_err();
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
    assert_eq!(l.params()["depth_max"].as_str(), Some("off"));
    // depth_min cannot be: ẑ must stay positive.
    let err = eth_cam2_with("depth_min", "depth_min = \"off\"").unwrap_err();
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
        parsed(vs_scenario::parse(&text, &path, &root()))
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
        let err = with_robust(body).unwrap_err();
        println!("{body}: {err}");
        assert!(err.contains(field), "{body}: {err}");
    }
    let err = with_robust("sigma = 1.0").unwrap_err();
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
        let err = eth_cam2_with("law =", line).unwrap_err();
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
        if l.scenario.controller.scheme.kind == "ibuvs" {
            let sch = IbuvsScheme::of(&l).unwrap();
            let (r, prov) = (&sch.config, &sch.units);
            assert_eq!(r.units.image_scale, UnitSource::Prior, "{}", p.display());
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
