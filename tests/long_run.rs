//! Issues 7 and 11: 10-minute simulated runs of eth_cam2 (`scenarios/eth_cam2_long.toml`, 30
//! periods of the circle). Ignored by default (a few minutes each in the dev profile); run them
//! with
//!
//! ```sh
//! cargo test --test long_run -- --ignored --nocapture
//! ```
//!
//! - [`ten_minutes_of_eth_cam2_without_drift`]: the scenario as shipped.
//! - [`ten_minutes_at_psi_k_one_without_drift`]: the same at Ψ_k⁻¹ = 1, ten times the shipped
//!   kinematic adaptation gain (issue 11 part 2: a user who raises Ψ_k⁻¹ must not get drift with
//!   the law the scenarios ship).
//! - [`ten_minutes_at_psi_k_one_every_option`]: the figures of every law option at Ψ_k⁻¹ = 1
//!   (the stacked law without robust adaptation, as before issue 11, beside the shipped option
//!   and the alternatives), printed as a table and written per option to
//!   `out/long_run/<option>.csv` (one row a second); with `LONG_RUN_PAGE=FILE` the table is also
//!   written as a results page. It asserts nothing about the options that are not shipped (one
//!   that stops early says so in its row): it is the measurement behind the choice.
//!
//! What "without drift" means here: the run completes with finite numbers (no watchdog trip,
//! no NaN); the RMS average error over the last minute is at most [`CREEP`] times the RMS over
//! the second minute (60-120 s); from t = 60 s on, ‖θ̂_d‖, ‖θ̂_k‖, ‖θ̂_z‖ stay within [`DRIFT`] of
//! their values at t = 60 s (bounded, not wandering off), and ‖θ̂_k − θ_k‖/‖θ_k‖ stays within
//! [`WANDER`] times the prior's (the direction, which the norm does not see).

mod common;

use testbed::sim::{Models, Observer, SimState, StepEvent};
use testbed::{SimOptions, Simulation};
use vs_control::{AdaptOn, IbuvsConfig, LawMode, RobustAdaptation};

/// Largest relative change of ‖θ̂‖ from its value at t = 60 s.
const DRIFT: f64 = 0.2;
/// Largest ratio RMS(last 60 s) / RMS(60-120 s) of the shipped gains (issue 7).
const CREEP: f64 = 1.5;
/// The same at Ψ_k⁻¹ = 1 (issue 11): the last minute no worse than the second, up to 2 % for
/// the ripple of a finite window on a periodic error.
const CREEP_PSI_K_ONE: f64 = 1.02;
/// Largest ‖θ̂_k − θ_k‖/‖θ_k‖ from t = 60 s on, relative to its value at t = 0 (the prior's):
/// the direction of θ̂_k, not only its norm (the stacked law without robust adaptation takes it
/// from 0.11 to 0.52 in eth_cam2 at Ψ_k⁻¹ = 1 while ‖θ̂_k‖ changes by 2.5 %).
const WANDER: f64 = 2.0;
/// Reference time of the drift (s): well after the transient.
const T_REF: f64 = 60.0;

/// One row a second: the estimates, the Jacobian's direction and the least-squares term of V̇.
#[derive(Clone, Debug, Default)]
struct Row {
    t: f64,
    /// ‖θ̂_d‖, ‖θ̂_k‖ (controller units), ‖θ̂_z‖.
    norms: [f64; 3],
    /// ‖θ̂_k − θ_k‖ / ‖θ_k‖ over all features, both in controller units.
    theta_k_error: f64,
    /// Angle between D̂/ẑ and D/z as vectors, and the largest principal angle (rad).
    angle: Option<f64>,
    subspace_angle: Option<f64>,
    /// Means over the second before `t` of sig(Δy)ᵀK_yρ and of λ Σ ẑ Δyᵀ K_y sig(Δy)^α1.
    rho_power: f64,
    dissipation: f64,
    /// Fraction of that second's updates with rho_power > dissipation.
    rho_wins: f64,
}

/// Records the error at every control update and a [`Row`] a second.
#[derive(Default)]
struct Probe {
    image_scale: f64,
    errors: Vec<(f64, f64)>,
    rows: Vec<Row>,
    next: f64,
    acc: (f64, f64, u64, u64),
}

/// θ_k in pixels → controller units (rows 1-2 of M̄ over `image_scale`), as the controller.
fn theta_k_in_units(th: &[f64], scale: f64) -> Vec<f64> {
    th.iter()
        .enumerate()
        .map(|(k, v)| {
            let scaled = k < 6 || (9..27).contains(&k);
            if scaled { v / scale } else { *v }
        })
        .collect()
}

impl Observer for Probe {
    fn observe(
        &mut self,
        models: &Models,
        state: &SimState,
        event: &StepEvent,
    ) -> anyhow::Result<()> {
        if !event.control_updated {
            return Ok(());
        }
        let sig = &state.signals;
        self.errors.push((sig.t, sig.err_avg));
        let tel = state.controller.telemetry();
        self.acc.0 += tel.residual_power;
        self.acc.1 += tel.image_dissipation;
        self.acc.2 += u64::from(tel.residual_power > tel.image_dissipation);
        self.acc.3 += 1;
        if sig.t + 1e-9 < self.next {
            return Ok(());
        }
        self.next += 1.0;
        let (d, k, z) = state.controller.estimates();
        let n = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let truth: Vec<f64> = models
            .truth
            .theta_k
            .iter()
            .flat_map(|t| theta_k_in_units(t.as_slice(), self.image_scale))
            .collect();
        let dk: Vec<f64> = k.iter().zip(&truth).map(|(a, b)| a - b).collect();
        let angles = testbed::observers::jacobian_angles(models, state);
        let m = self.acc.3.max(1) as f64;
        self.rows.push(Row {
            t: sig.t,
            norms: [n(&d), n(&k), n(&z)],
            theta_k_error: n(&dk) / n(&truth),
            angle: angles.as_ref().map(|a| a.matrix_angle),
            subspace_angle: angles.as_ref().map(|a| a.largest_principal_angle),
            rho_power: self.acc.0 / m,
            dissipation: self.acc.1 / m,
            rho_wins: self.acc.2 as f64 / m,
        });
        self.acc = (0.0, 0.0, 0, 0);
        Ok(())
    }
}

/// What a 10-minute run measured.
struct Figures {
    name: String,
    complete: bool,
    stopped: Option<String>,
    rows: Vec<Row>,
    errors: Vec<(f64, f64)>,
    wall_s: f64,
    duration: f64,
}

impl Figures {
    fn rms(&self, a: f64, b: f64) -> f64 {
        let v: Vec<f64> = self
            .errors
            .iter()
            .filter(|(t, _)| *t >= a && *t < b)
            .map(|(_, e)| *e)
            .collect();
        (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
    }
    fn at(&self, t: f64) -> &Row {
        self.rows
            .iter()
            .find(|r| r.t + 1e-9 >= t)
            .unwrap_or_else(|| self.rows.last().unwrap())
    }
    /// Mean of `f` over the rows in [a, b).
    fn mean(&self, a: f64, b: f64, f: impl Fn(&Row) -> Option<f64>) -> f64 {
        let v: Vec<f64> = self
            .rows
            .iter()
            .filter(|r| r.t >= a && r.t < b)
            .filter_map(f)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    }
    /// Largest relative change of ‖θ̂‖ (index k) from its value at [`T_REF`].
    fn drift(&self, k: usize) -> f64 {
        let r = self.at(T_REF).norms[k].max(1e-12);
        self.rows
            .iter()
            .filter(|x| x.t >= T_REF)
            .map(|x| (x.norms[k] - r).abs() / r)
            .fold(0.0, f64::max)
    }
    fn early(&self) -> f64 {
        self.rms(60.0, 120.0)
    }
    fn late(&self) -> f64 {
        self.rms(self.duration - 60.0, self.duration + 1.0)
    }

    fn print(&self) {
        let d = self.duration;
        println!(
            "FIGURES {}: complete {} ({:?}); {:.0} s simulated in {:.1} s wall",
            self.name, self.complete, self.stopped, d, self.wall_s
        );
        let per_minute: Vec<String> = (0..(d / 60.0).round() as usize)
            .map(|m| format!("{:.2}", self.rms(60.0 * m as f64, 60.0 * (m + 1) as f64)))
            .collect();
        println!(
            "FIGURES {}: error RMS 60-120 s {:.3} px, last 60 s {:.3} px (ratio {:.3}); per minute {} px",
            self.name,
            self.early(),
            self.late(),
            self.late() / self.early(),
            per_minute.join(", ")
        );
        let ts = [0.0, 60.0, 120.0, 300.0, d];
        let k_at: Vec<String> = ts
            .iter()
            .map(|&t| format!("{:.4}", self.at(t).norms[1]))
            .collect();
        let e_at: Vec<String> = ts
            .iter()
            .map(|&t| format!("{:.3}", self.at(t).theta_k_error))
            .collect();
        let a_at: Vec<String> = ts
            .iter()
            .map(|&t| {
                let r = self.at(t);
                format!(
                    "{:.3}/{:.3}",
                    r.angle.unwrap_or(f64::NAN),
                    r.subspace_angle.unwrap_or(f64::NAN)
                )
            })
            .collect();
        println!(
            "FIGURES {}: at t = 0, 60, 120, 300, {d} s: ‖θ̂_k‖ {}; ‖θ̂_k − θ_k‖/‖θ_k‖ {}; Jacobian angle/subspace angle (rad) {}",
            self.name,
            k_at.join(", "),
            e_at.join(", "),
            a_at.join(", ")
        );
        println!(
            "FIGURES {}: drift from {T_REF} s of ‖θ̂_d‖ {:.2} %, ‖θ̂_k‖ {:.2} %, ‖θ̂_z‖ {:.2} %",
            self.name,
            100.0 * self.drift(0),
            100.0 * self.drift(1),
            100.0 * self.drift(2)
        );
        for (a, b) in [(60.0, 120.0), (d - 60.0, d + 1.0)] {
            println!(
                "FIGURES {}: {a:.0}-{:.0} s: mean rho_power {:.4e}, mean image_dissipation {:.4e}, rho_power > dissipation in {:.1} % of updates, mean Jacobian angle {:.3} rad, subspace angle {:.3} rad",
                self.name,
                b.min(d),
                self.mean(a, b, |r| Some(r.rho_power)),
                self.mean(a, b, |r| Some(r.dissipation)),
                100.0 * self.mean(a, b, |r| Some(r.rho_wins)),
                self.mean(a, b, |r| r.angle),
                self.mean(a, b, |r| r.subspace_angle),
            );
        }
    }

    /// One row a second to `out/long_run/<name>.csv` (git-ignored).
    fn write_csv(&self) {
        let dir = common::repo().join("out/long_run");
        std::fs::create_dir_all(&dir).unwrap();
        let mut s = String::from(
            "t,theta_d_norm,theta_k_norm,theta_z_norm,theta_k_rel_error,jacobian_angle_rad,jacobian_subspace_angle_rad,rho_power,image_dissipation,rho_wins_fraction,rms_err_px_last_s\n",
        );
        let mut prev = 0.0;
        for r in &self.rows {
            let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6e}"));
            s.push_str(&format!(
                "{:.3},{:.6e},{:.6e},{:.6e},{:.6e},{},{},{:.6e},{:.6e},{:.4},{:.4}\n",
                r.t,
                r.norms[0],
                r.norms[1],
                r.norms[2],
                r.theta_k_error,
                opt(r.angle),
                opt(r.subspace_angle),
                r.rho_power,
                r.dissipation,
                r.rho_wins,
                self.rms(prev, r.t + 1e-9)
            ));
            prev = r.t + 1e-9;
        }
        std::fs::write(dir.join(format!("{}.csv", self.name)), s).unwrap();
    }
}

/// eth_cam2_long with `edit` applied to its IBUVS configuration, run to its end.
fn run_long(name: &str, edit: impl FnOnce(&mut IbuvsConfig)) -> Figures {
    let root = common::repo();
    let mut loaded = vs_scenario::load(&root.join("scenarios/eth_cam2_long.toml"), &root).unwrap();
    let resolved = testbed::controllers::edit_ibuvs(&mut loaded, edit).unwrap();
    let duration = loaded.scenario.duration;
    assert_eq!(duration, 600.0);
    let world = Models::build(&loaded).unwrap();
    let mut sim = Simulation::new(
        world,
        SimOptions {
            lyapunov: false,
            ..SimOptions::default()
        },
    )
    .unwrap();
    sim.observe(Probe {
        image_scale: resolved.image_scale,
        ..Probe::default()
    });
    let wall = std::time::Instant::now();
    sim.run_to_end().unwrap();
    let summary = sim.finish().unwrap();
    let wall_s = wall.elapsed().as_secs_f64();
    let probe = sim.take_observer::<Probe>().unwrap();
    let f = Figures {
        name: name.to_string(),
        complete: summary.complete,
        stopped: summary.stopped_early.clone(),
        rows: probe.rows,
        errors: probe.errors,
        wall_s,
        duration,
    };
    f.print();
    f.write_csv();
    f
}

/// The checks of "without drift" (module doc), with `creep` the largest late/early ratio.
fn assert_no_drift(f: &Figures, creep: f64) {
    assert!(f.complete, "{}: stopped early: {:?}", f.name, f.stopped);
    assert!(
        f.errors.iter().all(|(_, e)| e.is_finite()),
        "{}: NaN in the error",
        f.name
    );
    let names = ["θ̂_d", "θ̂_k", "θ̂_z"];
    for (k, name) in names.iter().enumerate() {
        assert!(
            f.drift(k) < DRIFT,
            "{}: {name} drifted {:.1} % from its value at {T_REF} s",
            f.name,
            100.0 * f.drift(k)
        );
    }
    let k0 = f.rows[0].theta_k_error;
    let worst = f
        .rows
        .iter()
        .filter(|r| r.t >= T_REF)
        .map(|r| r.theta_k_error)
        .fold(0.0, f64::max);
    assert!(
        worst <= WANDER * k0,
        "{}: θ̂_k wandered to ‖θ̂_k − θ_k‖/‖θ_k‖ = {worst} (prior {k0})",
        f.name
    );
    assert!(
        f.late() <= creep * f.early(),
        "{}: the error crept up: RMS {} px in the last minute vs {} px at 60-120 s",
        f.name,
        f.late(),
        f.early()
    );
}

#[test]
#[ignore = "10 simulated minutes: cargo test --test long_run -- --ignored --nocapture"]
fn ten_minutes_of_eth_cam2_without_drift() {
    let f = run_long("shipped_psi_k_0.1", |_| {});
    assert_no_drift(&f, CREEP);
}

#[test]
#[ignore = "10 simulated minutes: cargo test --test long_run -- --ignored --nocapture"]
fn ten_minutes_at_psi_k_one_without_drift() {
    let f = run_long("shipped_psi_k_1", |c| c.psi_k_inv = 1.0);
    assert_no_drift(&f, CREEP_PSI_K_ONE);
}

/// An edit of the shipped IBUVS configuration.
type Edit = Box<dyn Fn(&mut IbuvsConfig) + Send>;

/// The options compared at Ψ_k⁻¹ = 1, each from the shipped configuration: the law before
/// issue 11 (units of the C920's true focal length, laws integrating at every update on
/// extrapolated pixels, no robust adaptation), the stacked and square laws without robust
/// adaptation, the square law with σ-modification, projection alone, σ-modification alone at
/// three gains, and the shipped option (σ-modification and projection).
fn options() -> Vec<(&'static str, Edit)> {
    let with = |law: LawMode, robust: RobustAdaptation| -> Edit {
        Box::new(move |c: &mut IbuvsConfig| {
            c.psi_k_inv = 1.0;
            c.law = law;
            c.robust = robust.clone();
        })
    };
    let sigma = |s: f64| RobustAdaptation {
        sigma_k: s,
        ..RobustAdaptation::default()
    };
    vec![
        (
            "first_law_630px_every_update",
            Box::new(|c: &mut IbuvsConfig| {
                c.psi_k_inv = 1.0;
                c.set_image_scale(630.0);
                c.sigma_threshold = 0.0016;
                c.mu_max = 0.008;
                c.adapt_on = AdaptOn::EveryUpdate;
                c.robust = RobustAdaptation::default();
            }),
        ),
        (
            "stacked_plain",
            with(LawMode::Stacked, RobustAdaptation::default()),
        ),
        ("square", with(LawMode::Square, RobustAdaptation::default())),
        ("square_sigma_0.01", with(LawMode::Square, sigma(0.01))),
        (
            "stacked_projection_0.3",
            with(
                LawMode::Stacked,
                RobustAdaptation {
                    projection_k: Some(0.3),
                    ..RobustAdaptation::default()
                },
            ),
        ),
        ("stacked_sigma_0.001", with(LawMode::Stacked, sigma(0.001))),
        ("stacked_sigma_0.01", with(LawMode::Stacked, sigma(0.01))),
        ("stacked_sigma_0.1", with(LawMode::Stacked, sigma(0.1))),
        (
            "shipped_option",
            Box::new(|c: &mut IbuvsConfig| c.psi_k_inv = 1.0),
        ),
    ]
}

#[test]
#[ignore = "9 × 10 simulated minutes: cargo test --test long_run -- --ignored --nocapture"]
fn ten_minutes_at_psi_k_one_every_option() {
    let figures: Vec<Figures> = std::thread::scope(|s| {
        let handles: Vec<_> = options()
            .into_iter()
            .map(|(name, edit)| s.spawn(move || run_long(name, edit)))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut table = String::from(
        "| option | ran 600 s | RMS 60-120 s (px) | RMS 540-600 s (px) | ratio | ‖θ̂_k‖ 0 / 60 / 600 s | drift ‖θ̂_k‖ from 60 s | ‖θ̂_k − θ_k‖/‖θ_k‖ 60 / 600 s | angle 60 / 600 s (rad) | subspace angle 60 / 600 s (rad) |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for f in &figures {
        let (a, b, e) = (f.at(60.0), f.at(f.duration), f.at(0.0));
        table += &format!(
            "| {} | {} | {:.3} | {:.3} | {:.3} | {:.4} / {:.4} / {:.4} | {:.2} % | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} / {:.3} |\n",
            f.name,
            match (&f.stopped, f.complete) {
                (_, true) => "yes".to_string(),
                (Some(why), false) => format!("no: {why}"),
                (None, false) => "no".to_string(),
            },
            f.early(),
            f.late(),
            f.late() / f.early(),
            e.norms[1],
            a.norms[1],
            b.norms[1],
            100.0 * f.drift(1),
            a.theta_k_error,
            b.theta_k_error,
            a.angle.unwrap_or(f64::NAN),
            b.angle.unwrap_or(f64::NAN),
            a.subspace_angle.unwrap_or(f64::NAN),
            b.subspace_angle.unwrap_or(f64::NAN),
        );
    }
    print!("{table}");
    // The results page is this test's output, never a copy of it.
    if let Ok(page) = std::env::var("LONG_RUN_PAGE") {
        let wall: f64 = figures.iter().map(|f| f.wall_s).fold(0.0, f64::max);
        let text = format!(
            "{}\n\n{table}",
            testbed::study::provenance_line(
                "LONG_RUN_PAGE=PAGE cargo test --test long_run ten_minutes_at_psi_k_one_every_option -- --ignored --nocapture",
                wall,
                figures.len()
            )
        );
        std::fs::write(common::repo().join(&page), text).unwrap();
        println!("wrote {page}");
    }
    for f in figures.iter().filter(|f| f.name == "shipped_option") {
        assert!(f.complete, "{}: stopped early: {:?}", f.name, f.stopped);
    }
}
