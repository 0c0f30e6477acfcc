//! The rendered camera in the loop (issue 14, `sensor.kind = "rendered"`): at each frame the
//! true camera renders the true scene (board pose, link capsules at the plant's q) with
//! vs-render, the colour-blob tracker measures each square's centroid in that image, and the
//! centroids (lost → `None`) enter the same frame clock, latency, drops, noise and faults as
//! the analytic projection ([`vs_vision::CameraSensor::capture_measured`]). The controller
//! sees only those pixels.

use std::sync::OnceLock;

use anyhow::{Result, anyhow};
use image::RgbImage;
/// The renderer and tracker crate, for callers of the testbed (tests, tools).
pub use vs_render;
use vs_render::{FrameReplay, RenderedSensor, SceneState, TrackedFeature, square_reference};
use vs_vision::Rig;

/// XORed into the scenario seed for the renderer's noise stream, so that the image noise is
/// not the same ChaCha8 stream as the sensor's drops and pixel noise (seeded with the scenario
/// seed itself). ASCII "RENDER" in the high bytes.
pub const RENDER_STREAM: u64 = 0x5245_4e44_4552_0000;

/// One rendered and tracked frame.
#[derive(Clone)]
pub struct RenderedFrame {
    /// Capture time (s).
    pub t: f64,
    /// The 8-bit image as the tracker left it: drawn where it read, stale elsewhere (the buffer
    /// the next frame reuses); [`Self::image`] gives the whole frame.
    drawn: RgbImage,
    /// Renders the frame whole.
    replay: FrameReplay,
    /// The completed image, made on the first call of [`Self::image`].
    whole: OnceLock<RgbImage>,
    /// What the tracker reported, per feature.
    pub tracked: Vec<TrackedFeature>,
    /// The exact centroid of each projected square (shoelace on its four pinhole-projected
    /// corners, [`square_reference`]): what a perfect centroid detector reports on an
    /// undistorted camera; `None` when a corner is behind the camera.
    pub reference: Vec<Option<[f64; 2]>>,
    /// Frames rendered before this one (0 for the first).
    pub index: u64,
}

impl std::fmt::Debug for RenderedFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RenderedFrame")
            .field("t", &self.t)
            .field("tracked", &self.tracked)
            .field("reference", &self.reference)
            .field("index", &self.index)
            .finish_non_exhaustive()
    }
}

impl RenderedFrame {
    /// The 8-bit image the tracker saw, whole: drawn only where the tracker read it, the frame
    /// is rendered whole on the first call (the same bytes where the tracker read).
    pub fn image(&self) -> &RgbImage {
        self.whole.get_or_init(|| self.replay.render())
    }

    /// The tracked centroids, `None` where lost.
    pub fn pixels(&self) -> Vec<Option<[f64; 2]>> {
        self.tracked
            .iter()
            .map(|f| f.centroid.map(|c| [c.x, c.y]))
            .collect()
    }
}

/// The rendered camera's state in a run: renderer (with its noise stream), tracker (with its
/// tracks) and the last frame. Part of [`crate::SimState`]: a fork continues both streams.
#[derive(Clone)]
pub struct RenderedCamera {
    sensor: RenderedSensor,
    /// Its settings, as parsed from the scenario.
    config: vs_render::RenderedSensorConfig,
    square_side: f64,
    last: Option<RenderedFrame>,
    frames: u64,
}

impl RenderedCamera {
    /// The rendered camera of the true rig; `seed` is the scenario seed (the stream is
    /// `seed ^ RENDER_STREAM`).
    pub fn new(config: &vs_render::RenderedSensorConfig, rig: &Rig, seed: u64) -> Result<Self> {
        let sensor = RenderedSensor::from_rig(config, rig, seed ^ RENDER_STREAM)
            .map_err(|e| anyhow!("{e}"))?;
        Ok(Self {
            sensor,
            config: config.clone(),
            square_side: config.render.square_side_m,
            last: None,
            frames: 0,
        })
    }

    /// Renders the true scene at joint positions `q` (the plant's), tracks the squares and
    /// keeps the frame; returns the tracked centroids (`None`: lost).
    pub fn capture(&mut self, rig: &Rig, q: &[f64], t: f64) -> Result<Vec<Option<[f64; 2]>>> {
        let scene = SceneState::from_rig(rig, q).map_err(|e| anyhow!("{e}"))?;
        // The last frame's buffer is reused: a camera in the loop allocates no image.
        let mut image = self
            .last
            .take()
            .map_or_else(|| RgbImage::new(0, 0), |f| f.drawn);
        let (tracked, replay) = self.sensor.measure_into(&scene, &mut image);
        let cfb = scene.camera_from_board();
        let reference = rig
            .board()
            .features
            .iter()
            .map(|f| {
                square_reference(rig.camera(), &cfb, &f.position, self.square_side)
                    .map(|r| [r.centroid.x, r.centroid.y])
            })
            .collect();
        let frame = RenderedFrame {
            t,
            drawn: image,
            replay,
            whole: OnceLock::new(),
            tracked,
            reference,
            index: self.frames,
        };
        self.frames += 1;
        let pixels = frame.pixels();
        self.last = Some(frame);
        Ok(pixels)
    }

    /// The last rendered frame.
    pub fn last(&self) -> Option<&RenderedFrame> {
        self.last.as_ref()
    }

    /// Frames rendered so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Its settings (`[sensor.render]`, `[sensor.tracker]` with their defaults).
    pub fn config(&self) -> &vs_render::RenderedSensorConfig {
        &self.config
    }

    /// The renderer and tracker.
    pub fn sensor(&self) -> &RenderedSensor {
        &self.sensor
    }
}
