//! The camera as a sampled, delayed, noisy sensor: frame clock, latency, pixel noise,
//! quantisation and dropped frames. Ideal by default except for the 30 FPS frame rate.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::{Camera, Visibility, VisionError};

/// Sensor realism settings (TOML: all fields optional, defaults below).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Frames per second; frame k is captured at t = k / frame_rate_hz (the paper's cameras and
    /// control period: 30 FPS, Section V).
    pub frame_rate_hz: f64,
    /// Whole frames between capture and delivery (0: delivered at its capture time).
    pub latency_frames: u32,
    /// Standard deviation of the Gaussian pixel noise, per axis (px).
    pub noise_sigma_px: f64,
    /// Round delivered pixels to the nearest pixel centre (integer coordinates).
    pub quantise: bool,
    /// Probability that a frame is lost (nothing delivered; the consumer keeps its last frame).
    pub drop_probability: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            frame_rate_hz: 30.0,
            latency_frames: 0,
            noise_sigma_px: 0.0,
            quantise: false,
            drop_probability: 0.0,
        }
    }
}

impl SensorConfig {
    /// Parses and validates a sensor TOML table; `source_name` labels errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, VisionError> {
        let c: SensorConfig = crate::error::parse_toml(text, source_name)?;
        c.validate(source_name)?;
        Ok(c)
    }

    /// Checks: positive finite frame rate, finite σ ≥ 0, drop probability in [0, 1).
    pub fn validate(&self, source_name: &str) -> Result<(), VisionError> {
        crate::error::positive(source_name, "frame_rate_hz", self.frame_rate_hz)?;
        if !(self.noise_sigma_px.is_finite() && self.noise_sigma_px >= 0.0) {
            return Err(VisionError::invalid(
                source_name,
                "noise_sigma_px",
                format!("must be a finite number ≥ 0, got {}", self.noise_sigma_px),
            ));
        }
        if !(0.0..1.0).contains(&self.drop_probability) {
            return Err(VisionError::invalid(
                source_name,
                "drop_probability",
                format!("must be in [0, 1), got {}", self.drop_probability),
            ));
        }
        Ok(())
    }

    /// Frame period (s).
    pub fn period(&self) -> f64 {
        1.0 / self.frame_rate_hz
    }
}

/// One delivered camera frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Frame number k (0, 1, 2, …: dropped frames keep their number).
    pub index: u64,
    /// When the image was taken (s).
    pub t_capture: f64,
    /// When it is delivered: t_capture + latency_frames / frame_rate_hz (s).
    pub t_release: f64,
    /// Measured pixel (u, v) per feature; `None` when the feature was not visible, or its noisy
    /// pixel fell outside the image.
    pub pixels: Vec<Option<[f64; 2]>>,
}

/// The camera sensor: samples on its frame clock, adds noise, quantises, drops and delays.
///
/// Use: when [`Self::due`] says a frame is due at the current time, compute the scene's
/// [`Visibility`] and call [`Self::capture`]; call [`Self::poll`] every control step to receive
/// the newest frame released by then. Deterministic for a seed: the random stream is ChaCha8,
/// and each frame draws one uniform (drop) and then two normals per feature (u, v), whether
/// the feature is visible or not, so visibility changes do not shift later noise.
#[derive(Clone, Debug)]
pub struct CameraSensor {
    config: SensorConfig,
    rng: ChaCha8Rng,
    next_index: u64,
    queue: VecDeque<Frame>,
    dropped: u64,
}

/// Slack (s) when comparing times with the frame clock, so that k / f computed by a caller
/// with accumulated rounding still counts as on time.
const TIME_SLACK: f64 = 1e-9;

impl CameraSensor {
    /// A sensor with a validated configuration and a seed for its ChaCha8 stream.
    pub fn new(config: SensorConfig, seed: u64) -> Result<Self, VisionError> {
        config.validate("sensor config")?;
        Ok(Self {
            config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            next_index: 0,
            queue: VecDeque::new(),
            dropped: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SensorConfig {
        &self.config
    }

    /// Time of the next frame on the clock, next_index / frame_rate_hz (s).
    pub fn next_capture_time(&self) -> f64 {
        self.next_index as f64 / self.config.frame_rate_hz
    }

    /// Whether a frame is due at t (t ≥ next capture time).
    pub fn due(&self, t: f64) -> bool {
        t + TIME_SLACK >= self.next_capture_time()
    }

    /// Frames dropped so far.
    pub fn dropped_frames(&self) -> u64 {
        self.dropped
    }

    /// Takes frame number `next_index` at time t from the scene's visibility (in feature order):
    /// noise N(0, σ²) per axis, then rounding to the pixel centre if `quantise`; a pixel that
    /// ends outside the image is `None`. The frame is queued for release at
    /// t + latency_frames / frame_rate_hz, or lost with probability `drop_probability`.
    /// Returns the frame number.
    pub fn capture(&mut self, t: f64, camera: &Camera, features: &[Visibility]) -> u64 {
        self.capture_with(t, camera, features.len(), |k| {
            let v = &features[k];
            v.visible
                .then_some([v.projection.pixel.x, v.projection.pixel.y])
        })
    }

    /// [`Self::capture`] of pixels measured elsewhere (a tracker on a rendered image; `None`:
    /// lost), in feature order: the same frame clock, latency, drops, noise, quantisation and
    /// random stream (one uniform, then two normals per feature, measured or not), so that a
    /// measured camera shares the analytic one's timing model exactly. A pixel that is not
    /// finite is `None`.
    pub fn capture_measured(
        &mut self,
        t: f64,
        camera: &Camera,
        pixels: &[Option<[f64; 2]>],
    ) -> u64 {
        self.capture_with(t, camera, pixels.len(), |k| {
            pixels[k].filter(|p| p[0].is_finite() && p[1].is_finite())
        })
    }

    fn capture_with(
        &mut self,
        t: f64,
        camera: &Camera,
        n: usize,
        measured: impl Fn(usize) -> Option<[f64; 2]>,
    ) -> u64 {
        let index = self.next_index;
        self.next_index += 1;
        let drop = self.rng.random::<f64>() < self.config.drop_probability;
        let sigma = self.config.noise_sigma_px;
        let pixels = (0..n)
            .map(|k| {
                let nu: f64 = StandardNormal.sample(&mut self.rng);
                let nv: f64 = StandardNormal.sample(&mut self.rng);
                let [u, v] = measured(k)?;
                let mut p = nalgebra::Point2::new(u, v);
                p.x += sigma * nu;
                p.y += sigma * nv;
                if self.config.quantise {
                    p.x = p.x.round();
                    p.y = p.y.round();
                }
                camera.contains_pixel(&p).then_some([p.x, p.y])
            })
            .collect();
        if drop {
            self.dropped += 1;
        } else {
            self.queue.push_back(Frame {
                index,
                t_capture: t,
                t_release: t + f64::from(self.config.latency_frames) * self.config.period(),
                pixels,
            });
        }
        index
    }

    /// The newest frame released by time t and not yet delivered; older released frames are
    /// discarded. `None` when nothing new is released (the consumer keeps its last frame).
    pub fn poll(&mut self, t: f64) -> Option<Frame> {
        let mut out = None;
        while self
            .queue
            .front()
            .is_some_and(|f| f.t_release <= t + TIME_SLACK)
        {
            out = self.queue.pop_front();
        }
        out
    }
}
