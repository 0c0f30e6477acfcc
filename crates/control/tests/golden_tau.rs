//! Issue 11: every option added to IBUVS defaults to the behaviour before it, bit for bit.
//!
//! A fixed open-loop input sequence (encoders from a smooth joint motion, pixels from a true
//! camera that the prior only approximates, 30 Hz frames held between 1 kHz updates, a feature
//! lost for a while, a camera drop long enough to make the pixels stale) is fed to three IBUVS
//! configurations that between them take every branch of the update: IBUVS-F with pixel
//! extrapolation, IBUVS-AAG (α1 = 1, the adaptive gain (66)), and a heavily damped one whose
//! depth bounds bind. The torques and the final estimates, as the bits of each f64, must equal
//! `data/ibuvs_golden.txt`, recorded from the code before the options of issue 11 existed
//! (re-record only on purpose: `IBUVS_GOLDEN_RECORD=1 cargo test -p vs-control --test golden_tau`).

mod common;

use common::{configs, mico, run, sequence};

#[test]
fn default_options_reproduce_the_recorded_torques_bit_for_bit() {
    let model = mico();
    let steps = sequence(&model);
    let mut lines = Vec::new();
    let mut kinds = std::collections::BTreeSet::new();
    for cfg in configs() {
        let (l, k) = run(&model, &steps, cfg);
        lines.extend(l);
        kinds.extend(k);
    }
    // The sequence takes every branch of the update.
    for kind in [
        "FeatureLost",
        "StalePixels",
        "DepthAtBound",
        "NearSingularJacobian",
    ] {
        assert!(kinds.contains(kind), "{kind} never raised: {kinds:?}");
    }
    let text = lines.join("\n") + "\n";
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/ibuvs_golden.txt");
    if std::env::var_os("IBUVS_GOLDEN_RECORD").is_some() {
        std::fs::create_dir_all(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data")).unwrap();
        std::fs::write(path, &text).unwrap();
        return;
    }
    let want = std::fs::read_to_string(path).expect("the recorded fixture");
    for (i, (a, b)) in text.lines().zip(want.lines()).enumerate() {
        assert_eq!(a, b, "line {i} differs from the recorded fixture");
    }
    assert_eq!(text.lines().count(), want.lines().count());
}
