//! Issue 21: the pixel filter of IBUVS-F feeds the law (Δy, Q̂ (32), ẏ_r (31)) and nothing else:
//! on the same inputs (frames with noise, a feature lost and back, a camera drop long enough to
//! make the pixels stale) the image adaptation (45)-(46) is bit for bit that of the unfiltered
//! controller, while the torque differs.

mod common;

use common::{UPDATES, base_config, controller, mico, sequence};
use vs_control::{AdaptOn, Controller, IbuvsConfig, PixelFilter};

#[test]
fn the_filter_changes_the_law_and_leaves_the_image_adaptation_on_the_measured_pixels() {
    let model = mico();
    let steps = sequence(&model);
    let plain_cfg = IbuvsConfig {
        adapt_on: AdaptOn::Frames,
        ..base_config()
    };
    let filtered_cfg = IbuvsConfig {
        pixel_filter: Some(PixelFilter::Kalman {
            measurement_sigma_px: 1.0,
            process_sigma_px_per_sqrt_s: 3.0,
            gate_sigma: 5.0,
        }),
        ..plain_cfg.clone()
    };
    let mut plain = controller(&model, plain_cfg);
    let mut filtered = controller(&model, filtered_cfg);
    let (mut tau_differs, mut error_differs) = (0, 0);
    for s in &steps {
        let a = plain.update(&s.input()).unwrap();
        let b = filtered.update(&s.input()).unwrap();
        assert!(b.tau.iter().all(|v| v.is_finite()), "t = {}", s.t);
        tau_differs += usize::from(a.tau != b.tau);
        let (ea, eb) = (
            plain.telemetry().image_error,
            filtered.telemetry().image_error,
        );
        error_differs += usize::from(ea != eb);
        let (_, ka, za) = plain.estimates();
        let (_, kb, zb) = filtered.estimates();
        assert_eq!(ka, kb, "θ̂_k (45) at t = {}", s.t);
        assert_eq!(za, zb, "θ̂_z (46) at t = {}", s.t);
    }
    println!("{tau_differs} of {UPDATES} torques and {error_differs} law errors differ");
    // Stale pixels leave no feature in either law; every other update sees the filtered pixel.
    assert!(tau_differs > UPDATES / 2, "{tau_differs}");
    assert!(error_differs > UPDATES / 2, "{error_differs}");
}
