//! Issue 7: a 10-minute simulated run of eth_cam2 (`scenarios/eth_cam2_long.toml`, 30 periods of
//! the circle). Ignored by default (a few minutes in the dev profile); run it with
//!
//! ```sh
//! cargo test --release --test long_run -- --ignored --nocapture
//! ```
//!
//! It asserts: the run completes with finite numbers (no watchdog trip, no NaN in the samples);
//! from t = 60 s on, the norms of the estimates θ̂_d, θ̂_k, θ̂_z stay within [`DRIFT`] of their
//! values at t = 60 s; and the RMS average error over the last 60 s is at most [`CREEP`] times the
//! RMS over 60-120 s (the error does not creep up).

mod common;

use std::sync::{Arc, Mutex};

use testbed::{RunOptions, run};
use vs_control::{ControlError, ControlInput, ControlOutput, Controller, Telemetry};

/// Largest relative change of ‖θ̂‖ from its value at t = 60 s.
const DRIFT: f64 = 0.2;
/// Largest ratio RMS(last 60 s) / RMS(60-120 s).
const CREEP: f64 = 1.5;
/// Reference time of the drift (s): well after the transient.
const T_REF: f64 = 60.0;

/// (t, [‖θ̂_d‖, ‖θ̂_k‖, ‖θ̂_z‖]) once per simulated second.
type Norms = Arc<Mutex<Vec<(f64, [f64; 3])>>>;

/// Records the estimates' norms.
#[derive(Clone)]
struct NormLog {
    inner: Box<dyn Controller>,
    log: Norms,
    next: f64,
}

impl Controller for NormLog {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        let out = self.inner.update(input)?;
        if input.t + 1e-9 >= self.next {
            self.next += 1.0;
            let (d, k, z) = self.inner.estimates();
            let n = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            self.log
                .lock()
                .unwrap()
                .push((input.t, [n(&d), n(&k), n(&z)]));
        }
        Ok(out)
    }
    fn telemetry(&self) -> Telemetry {
        self.inner.telemetry()
    }
    fn estimates(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        self.inner.estimates()
    }
    fn lyapunov(&self, truth: &vs_control::LyapunovTruth<'_>) -> Option<f64> {
        self.inner.lyapunov(truth)
    }
}

#[derive(Clone)]
struct Idle;
impl Controller for Idle {
    fn name(&self) -> &str {
        "idle"
    }
    fn update(&mut self, _: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        unreachable!()
    }
    fn telemetry(&self) -> Telemetry {
        Telemetry::default()
    }
}

fn rms(samples: &[testbed::Sample], a: f64, b: f64) -> f64 {
    let v: Vec<f64> = samples
        .iter()
        .filter(|x| x.t >= a && x.t < b)
        .map(|x| x.err_avg_px)
        .collect();
    (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
#[ignore = "10 simulated minutes: cargo test --release --test long_run -- --ignored --nocapture"]
fn ten_minutes_of_eth_cam2_without_drift() {
    let root = common::repo();
    let mut world = testbed::load_world("eth_cam2_long", &root).unwrap();
    let duration = world.loaded.scenario.duration;
    assert_eq!(duration, 600.0);
    let log: Norms = Arc::new(Mutex::new(Vec::new()));
    let inner = std::mem::replace(&mut world.controller, Box::new(Idle));
    world.controller = Box::new(NormLog {
        inner,
        log: log.clone(),
        next: 0.0,
    });
    let wall = std::time::Instant::now();
    let r = run(
        world,
        &RunOptions {
            // The Lyapunov check at the series rate, as the CLI runs it.
            lyapunov_every: 0,
            ..RunOptions::default()
        },
    )
    .unwrap();
    let wall = wall.elapsed().as_secs_f64();
    let s = &r.summary;
    print!("{}", s.render());
    assert!(s.complete, "stopped early: {:?}", s.stopped_early);
    assert!(
        r.samples
            .iter()
            .all(|x| x.err_avg_px.is_finite() && x.q.iter().all(|v| v.is_finite())),
        "NaN in the samples"
    );

    let log = log.lock().unwrap();
    let at = |t: f64| {
        log.iter()
            .find(|(tl, _)| *tl + 1e-9 >= t)
            .map(|(_, n)| *n)
            .unwrap()
    };
    let reference = at(T_REF);
    let names = ["θ̂_d", "θ̂_k", "θ̂_z"];
    let mut worst = [0.0_f64; 3];
    for (_, n) in log.iter().filter(|(t, _)| *t >= T_REF) {
        for k in 0..3 {
            let d = (n[k] - reference[k]).abs() / reference[k].max(1e-12);
            worst[k] = worst[k].max(d);
        }
    }
    let end = log.last().unwrap().1;
    for k in 0..3 {
        println!(
            "FIGURES {}: ‖·‖ at 0 s {:.6e}, at {T_REF} s {:.6e}, at the end {:.6e}; largest drift from {T_REF} s {:.3} %",
            names[k],
            log[0].1[k],
            reference[k],
            end[k],
            100.0 * worst[k]
        );
    }
    let early = rms(&r.samples, 60.0, 120.0);
    let late = rms(&r.samples, duration - 60.0, duration + 1.0);
    let per_minute: Vec<String> = (0..10)
        .map(|m| {
            format!(
                "{:.2}",
                rms(&r.samples, 60.0 * m as f64, 60.0 * (m + 1) as f64)
            )
        })
        .collect();
    println!(
        "FIGURES error: RMS 60-120 s {early:.3} px, last 60 s {late:.3} px (ratio {:.3}); RMS per minute {} px; final {:.3} px",
        late / early,
        per_minute.join(", "),
        s.final_error_px
    );
    println!(
        "FIGURES run: {:.0} s simulated in {wall:.1} s wall (real-time factor {:.1})",
        s.simulated_s, s.real_time_factor
    );
    for k in 0..3 {
        assert!(
            worst[k] < DRIFT,
            "{} drifted {:.1} % from its value at {T_REF} s",
            names[k],
            100.0 * worst[k]
        );
    }
    assert!(
        late <= CREEP * early,
        "the error crept up: RMS {late} px in the last minute vs {early} px at 60-120 s"
    );
}
