//! The camera sensor: noise statistics, determinism, latency, quantisation, drops.

mod common;

use common::*;
use nalgebra::Point2;
use vs_vision::{
    Camera, CameraSensor, Frame, Projection, SensorConfig, Visibility, VisibilityStatus,
};

fn camera() -> Camera {
    Camera::from_toml_file(asset("cameras/c310.toml")).unwrap()
}

fn seen(u: f64, v: f64) -> Visibility {
    Visibility {
        projection: Projection {
            pixel: Point2::new(u, v),
            depth: 0.7,
            in_front: true,
            in_image: true,
        },
        status: VisibilityStatus::Visible,
        visible: true,
    }
}

fn features() -> Vec<Visibility> {
    vec![
        seen(300.3, 200.7),
        seen(420.55, 260.25),
        seen(380.1, 330.9),
        seen(250.45, 240.5),
    ]
}

/// Runs the sensor on its own clock for `n` frames, polling at every frame time.
fn run(
    sensor: &mut CameraSensor,
    cam: &Camera,
    feats: &[Visibility],
    n: u64,
) -> Vec<Option<Frame>> {
    (0..n)
        .map(|k| {
            let t = k as f64 / sensor.config().frame_rate_hz;
            assert!(sensor.due(t));
            sensor.capture(t, cam, feats);
            assert!(!sensor.due(t));
            sensor.poll(t)
        })
        .collect()
}

#[test]
fn default_sensor_is_ideal_at_30_fps() {
    let c = SensorConfig::default();
    assert_eq!(
        c,
        SensorConfig {
            frame_rate_hz: 30.0,
            latency_frames: 0,
            noise_sigma_px: 0.0,
            quantise: false,
            drop_probability: 0.0
        }
    );
    let cam = camera();
    let feats = features();
    let mut s = CameraSensor::new(c, 1).unwrap();
    for (k, f) in run(&mut s, &cam, &feats, 10).into_iter().enumerate() {
        let f = f.unwrap();
        assert_eq!(f.index, k as u64);
        assert!((f.t_capture - k as f64 / 30.0).abs() < 1e-15);
        for (p, v) in f.pixels.iter().zip(&feats) {
            assert_eq!(*p, Some([v.projection.pixel.x, v.projection.pixel.y]));
        }
    }
    assert!(!s.due(9.5 / 30.0) && s.due(10.0 / 30.0));
}

/// n = 40 000 frames × 4 features = 160 000 samples per axis. Bounds at 5 standard errors:
/// |mean| < 5 σ/√n (= 0.0087 px for σ = 0.7) and |s/σ − 1| < 5/√(2n) (= 0.0088), per axis.
/// The seed is fixed, so the test is deterministic; the bounds say how far off a correct sampler
/// could be.
#[test]
fn pixel_noise_has_the_configured_mean_and_standard_deviation() {
    let sigma = 0.7;
    let cam = camera();
    let feats = features();
    let config = SensorConfig {
        noise_sigma_px: sigma,
        ..Default::default()
    };
    let mut s = CameraSensor::new(config, 42).unwrap();
    let frames = run(&mut s, &cam, &feats, 40_000);
    let mut err = [Vec::new(), Vec::new()];
    for f in frames.iter().map(|f| f.as_ref().unwrap()) {
        for (p, v) in f.pixels.iter().zip(&feats) {
            let p = p.unwrap();
            err[0].push(p[0] - v.projection.pixel.x);
            err[1].push(p[1] - v.projection.pixel.y);
        }
    }
    for (axis, e) in ["u", "v"].iter().zip(&err) {
        let n = e.len() as f64;
        let mean = e.iter().sum::<f64>() / n;
        let std = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let mean_bound = 5.0 * sigma / n.sqrt();
        let std_bound = 5.0 / (2.0 * n).sqrt();
        println!(
            "{axis}: n = {n}, mean {mean:+.5} px (bound ±{mean_bound:.5}), std {std:.5} px, std/σ − 1 = {:+.5} (bound ±{std_bound:.5})",
            std / sigma - 1.0
        );
        assert!(mean.abs() < mean_bound);
        assert!((std / sigma - 1.0).abs() < std_bound);
    }
    // u and v noise are independent: correlation within 5/√n.
    let n = err[0].len() as f64;
    let corr = err[0].iter().zip(&err[1]).map(|(a, b)| a * b).sum::<f64>() / n / (sigma * sigma);
    assert!(corr.abs() < 5.0 / n.sqrt(), "u-v correlation {corr}");
}

#[test]
fn a_fixed_seed_gives_identical_frames_and_another_seed_does_not() {
    let cam = camera();
    let feats = features();
    let config = SensorConfig {
        noise_sigma_px: 1.5,
        drop_probability: 0.1,
        quantise: true,
        latency_frames: 2,
        ..Default::default()
    };
    let a = run(
        &mut CameraSensor::new(config, 9).unwrap(),
        &cam,
        &feats,
        500,
    );
    let b = run(
        &mut CameraSensor::new(config, 9).unwrap(),
        &cam,
        &feats,
        500,
    );
    let c = run(
        &mut CameraSensor::new(config, 10).unwrap(),
        &cam,
        &feats,
        500,
    );
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn latency_delays_delivery_by_exactly_n_frames() {
    let cam = camera();
    let feats = features();
    for latency in [0u32, 1, 3, 7] {
        let config = SensorConfig {
            latency_frames: latency,
            ..Default::default()
        };
        let mut s = CameraSensor::new(config, 3).unwrap();
        for (k, f) in run(&mut s, &cam, &feats, 60).into_iter().enumerate() {
            let k = k as u64;
            if k < u64::from(latency) {
                assert!(f.is_none(), "latency {latency}: frame delivered at k = {k}");
            } else {
                let f = f.expect("a frame each period once the pipe is full");
                assert_eq!(
                    f.index,
                    k - u64::from(latency),
                    "latency {latency} at k = {k}"
                );
                assert!((f.t_release - f.t_capture - f64::from(latency) / 30.0).abs() < 1e-12);
            }
        }
    }
    // Polling between frame times gives nothing new; a late poll gets the newest released frame.
    let config = SensorConfig {
        latency_frames: 2,
        ..Default::default()
    };
    let mut s = CameraSensor::new(config, 3).unwrap();
    for k in 0..5 {
        s.capture(k as f64 / 30.0, &cam, &feats);
    }
    assert!(s.poll(1.9 / 30.0).is_none());
    let f = s.poll(4.0 / 30.0).unwrap();
    assert_eq!(f.index, 2);
    assert!(s.poll(4.5 / 30.0).is_none());
}

#[test]
fn quantisation_rounds_to_pixel_centres_within_half_a_pixel() {
    let cam = camera();
    let feats = features();
    let config = SensorConfig {
        quantise: true,
        ..Default::default()
    };
    let mut s = CameraSensor::new(config, 4).unwrap();
    let mut worst = 0.0f64;
    for f in run(&mut s, &cam, &feats, 5) {
        for (p, v) in f.unwrap().pixels.iter().zip(&feats) {
            let p = p.unwrap();
            assert_eq!(p[0], p[0].round());
            assert_eq!(p[1], p[1].round());
            let e = (p[0] - v.projection.pixel.x)
                .abs()
                .max((p[1] - v.projection.pixel.y).abs());
            assert!(e <= 0.5);
            worst = worst.max(e);
        }
    }
    println!("worst quantisation error {worst} px");
    // With noise too, delivered pixels are integers.
    let config = SensorConfig {
        quantise: true,
        noise_sigma_px: 2.0,
        ..Default::default()
    };
    let mut s = CameraSensor::new(config, 4).unwrap();
    for f in run(&mut s, &cam, &feats, 200) {
        for p in f.unwrap().pixels.into_iter().flatten() {
            assert!(p[0].fract() == 0.0 && p[1].fract() == 0.0);
        }
    }
}

/// Drop probability p = 0.2 over n = 20 000 frames: the lost fraction is within 5 standard
/// errors, 5 √(p(1−p)/n) = 0.014; a lost frame delivers nothing.
#[test]
fn dropped_frames_deliver_nothing() {
    let cam = camera();
    let feats = features();
    let p = 0.2;
    let config = SensorConfig {
        drop_probability: p,
        ..Default::default()
    };
    let mut s = CameraSensor::new(config, 77).unwrap();
    let frames = run(&mut s, &cam, &feats, 20_000);
    let lost = frames.iter().filter(|f| f.is_none()).count();
    let frac = lost as f64 / frames.len() as f64;
    let bound = 5.0 * (p * (1.0 - p) / frames.len() as f64).sqrt();
    println!(
        "dropped {lost} of {} frames ({frac:.4}, bound {p} ± {bound:.4})",
        frames.len()
    );
    assert!((frac - p).abs() < bound);
    assert_eq!(s.dropped_frames(), lost as u64);
    for (k, f) in frames.iter().enumerate() {
        if let Some(f) = f {
            assert_eq!(f.index, k as u64, "delivered frames keep their numbers");
        }
    }
}

#[test]
fn a_noisy_pixel_pushed_out_of_the_image_is_not_visible() {
    let cam = camera();
    let feats = vec![seen(639.2, 240.0), seen(-0.3, 240.0), seen(320.0, 479.3)];
    let config = SensorConfig {
        noise_sigma_px: 1.0,
        ..Default::default()
    };
    let mut s = CameraSensor::new(config, 8).unwrap();
    let mut lost = [0usize; 3];
    for f in run(&mut s, &cam, &feats, 2000) {
        for (i, p) in f.unwrap().pixels.iter().enumerate() {
            match p {
                Some(p) => assert!(
                    cam.contains_pixel(&Point2::new(p[0], p[1])),
                    "delivered {p:?} outside the image"
                ),
                None => lost[i] += 1,
            }
        }
    }
    println!("lost at the border (of 2000): {lost:?}");
    // Each sits 0.2-0.3 px inside an edge, so about 40 % of the noisy samples fall outside.
    assert!(lost.iter().all(|&l| l > 500 && l < 1100), "{lost:?}");
}

#[test]
fn invisible_features_never_get_a_pixel() {
    let cam = camera();
    let mut hidden = seen(320.0, 240.0);
    hidden.visible = false;
    hidden.status = VisibilityStatus::BehindCamera;
    let config = SensorConfig {
        noise_sigma_px: 3.0,
        ..Default::default()
    };
    let mut s = CameraSensor::new(config, 8).unwrap();
    for f in run(&mut s, &cam, &[hidden, seen(100.0, 100.0)], 100) {
        let f = f.unwrap();
        assert!(f.pixels[0].is_none() && f.pixels[1].is_some());
    }
}

/// Issue 14: pixels measured elsewhere (a tracker) go through the same clock, drops, noise and
/// random stream as the analytic projection: equal inputs give equal frames, a lost feature
/// (`None`) is not delivered and does not shift the others' noise, a non-finite pixel is lost.
#[test]
fn measured_pixels_share_the_analytic_path() {
    let cam = camera();
    let cfg = SensorConfig {
        latency_frames: 2,
        noise_sigma_px: 0.7,
        drop_probability: 0.2,
        ..SensorConfig::default()
    };
    let feats = features();
    let measured: Vec<Option<[f64; 2]>> = feats
        .iter()
        .map(|v| Some([v.projection.pixel.x, v.projection.pixel.y]))
        .collect();
    let (mut a, mut b) = (
        CameraSensor::new(cfg, 5).unwrap(),
        CameraSensor::new(cfg, 5).unwrap(),
    );
    let (mut lost_a, mut lost_b) = (
        CameraSensor::new(cfg, 5).unwrap(),
        CameraSensor::new(cfg, 5).unwrap(),
    );
    let mut hidden = feats.clone();
    hidden[1].visible = false;
    let mut gone = measured.clone();
    gone[1] = None;
    let mut nan = measured.clone();
    nan[1] = Some([f64::NAN, 3.0]);
    let mut delivered = 0;
    for k in 0..60u64 {
        let t = k as f64 / 30.0;
        assert_eq!(
            a.capture(t, &cam, &feats),
            b.capture_measured(t, &cam, &measured)
        );
        lost_a.capture(t, &cam, &hidden);
        let m = if k % 2 == 0 { &gone } else { &nan };
        lost_b.capture_measured(t, &cam, m);
        let (fa, fb) = (a.poll(t), b.poll(t));
        assert_eq!(fa, fb, "frame {k}");
        let (la, lb) = (lost_a.poll(t), lost_b.poll(t));
        assert_eq!(la, lb, "frame {k}");
        if let Some(f) = lb {
            assert!(f.pixels[1].is_none());
            assert_eq!(f.pixels[0], fa.as_ref().unwrap().pixels[0]);
            delivered += 1;
        }
    }
    assert_eq!(a.dropped_frames(), b.dropped_frames());
    assert!(a.dropped_frames() > 0 && delivered > 30);
}
