//! `[plant.as_built]`: the plant's true dynamics differ from the URDF the controller reads (link
//! masses scaled, bodies mounted on the tool), and nothing of them reaches the controller.

mod common;

use nalgebra::{Matrix3, Point3, Vector3};
use testbed::Models;
use vs_scenario::{AsBuiltSpec, MountedMassSpec};

const SCALES: [f64; 6] = [1.1, 0.9, 1.15, 0.85, 1.1, 0.95];

fn as_built() -> AsBuiltSpec {
    AsBuiltSpec {
        link_mass_scale: Some(SCALES.to_vec()),
        mounted: vec![MountedMassSpec {
            name: "board and bracket".into(),
            mass_kg: 0.25,
            com_m: [-0.06, 0.0, 0.03],
            inertia_kgm2: Some([4e-4, 3e-4, 6e-4]),
        }],
    }
}

fn worlds() -> (Models, Models) {
    let root = common::repo();
    let path = vs_scenario::resolve("eth_cam2", &root).unwrap();
    let mut loaded = vs_scenario::load(&path, &root).unwrap();
    loaded.scenario.plant.as_built = None;
    let mut other = loaded.clone();
    other.scenario.plant.as_built = Some(as_built());
    // No dry friction, which would hold a slightly wrong gravity torque still.
    other.scenario.plant.friction = Some(vec![0.0; 6]);
    (
        Models::build(&loaded).unwrap(),
        Models::build(&other).unwrap(),
    )
}

#[test]
fn the_plant_is_the_arm_as_built_and_the_controller_still_reads_the_urdf() {
    let (urdf, built) = worlds();
    let nominal = common::mico();
    let expected = nominal
        .with_link_mass_scales(&SCALES)
        .unwrap()
        .with_tool_payload(
            0.25,
            Point3::new(-0.06, 0.0, 0.03),
            Matrix3::from_diagonal(&Vector3::new(4e-4, 3e-4, 6e-4)),
        );
    assert_eq!(urdf.truth.theta_d, nominal.inertial_parameters());
    assert_eq!(built.truth.theta_d, expected.inertial_parameters());
    let rel = (&built.truth.theta_d - &urdf.truth.theta_d).norm() / urdf.truth.theta_d.norm();
    println!("‖θ_d(as built) − θ_d(URDF)‖ / ‖θ_d(URDF)‖ = {rel:.3}");
    assert!(rel > 0.05, "{rel}");

    // The controller's estimates, θ̂_d(0) included, are identical bit for bit.
    assert_eq!(
        urdf.controller().estimates(),
        built.controller().estimates()
    );

    // The multibody obeys the as-built model: held at q(0) by the as-built gravity torque it
    // stays, held by the URDF's it sags.
    let q0 = built.initial_q.clone();
    let g_built = expected
        .gravity_torques(&q0, &expected.inertial_parameters())
        .unwrap();
    let g_urdf = nominal
        .gravity_torques(&q0, &nominal.inertial_parameters())
        .unwrap();
    let drift = |tau: &[f64]| {
        let mut plant = built.plant.clone();
        for _ in 0..300 {
            plant.apply_torque(tau).unwrap();
            plant.step().unwrap();
        }
        plant
            .q()
            .iter()
            .zip(&q0)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    let (held, sagged) = (drift(g_built.as_slice()), drift(g_urdf.as_slice()));
    // And the check is sharp: the as-built torque 1 % high moves it.
    let off: Vec<f64> = g_built.iter().map(|g| g * 1.01).collect();
    let moved = drift(&off);
    println!(
        "largest |Δq| after 0.3 s: as-built gravity {held:.2e} rad, 1 % more {moved:.2e} rad, \
         URDF gravity {sagged:.2e} rad"
    );
    assert!(held < 1e-6, "{held}");
    assert!(moved > 1e-3, "{moved}");
    assert!(sagged > 20.0 * held.max(1e-6), "{sagged} vs {held}");
}

#[test]
fn bad_as_built_fields_are_named() {
    let root = common::repo();
    let path = vs_scenario::resolve("eth_cam2", &root).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    for (from, to, field) in [
        (
            "link_mass_scale = [1.08, 0.92, 1.10, 0.90, 1.06, 0.94]",
            "link_mass_scale = [1.0, 1.0]",
            "plant.as_built.link_mass_scale",
        ),
        (
            "link_mass_scale = [1.08, 0.92, 1.10, 0.90, 1.06, 0.94]",
            "link_mass_scale = [1.0, 1.0, -1.0, 1.0, 1.0, 1.0]",
            "plant.as_built.link_mass_scale[2]",
        ),
        (
            "mass_kg = 0.15 ",
            "mass_kg = 0.0 ",
            "plant.as_built.mounted[0].mass_kg",
        ),
    ] {
        assert!(text.contains(from), "eth_cam2.toml no longer has `{from}`");
        let extra = text.replace(from, to);
        let err = vs_scenario::parse(&extra, &path, &root)
            .map(|_| ())
            .expect_err(to)
            .to_string();
        assert!(err.contains(field) && err.contains("eth_cam2"), "{err}");
    }
}
