//! The rendered camera as a sensor: a [`Renderer`] and a [`Tracker`] built from one config,
//! and a timing helper.

use std::time::Instant;

use image::RgbImage;
use vs_vision::{Board, Camera, Rig};

use crate::{
    BackgroundFill, ImageRegions, RenderError, RenderedSensorConfig, Renderer, SceneState,
    TrackedFeature, Tracker,
};

/// What renders a frame of the loop ([`RenderedSensor::measure_into`]) whole again: its scene
/// and the renderer as the frame began (its noise stream there). The image it gives is the
/// one the tracker read, byte for byte, with the rest of the frame that was never drawn.
/// Cheap to keep: the renderer's tables are shared.
#[derive(Clone)]
pub struct FrameReplay {
    renderer: Renderer,
    scene: SceneState,
}

impl FrameReplay {
    /// The whole frame.
    pub fn render(&self) -> RgbImage {
        self.renderer.clone().render(&self.scene)
    }

    /// [`Self::render`] into `image`, reusing its buffer.
    pub fn render_into(&self, image: &mut RgbImage) {
        self.renderer.clone().render_into(&self.scene, image);
    }
}

/// A camera that renders the true scene and tracks the squares in the image: the measured
/// pixels come from the image, not from the projection. Clone: a fork or checkpoint of a run
/// carries the renderer's noise stream and the tracker's memory.
#[derive(Clone)]
pub struct RenderedSensor {
    renderer: Renderer,
    tracker: Tracker,
}

impl RenderedSensor {
    /// The sensor of `camera` looking at `board`; `seed` starts the image noise. The tracker is
    /// told how the board and squares appear (their colours times the gain).
    pub fn new(
        config: &RenderedSensorConfig,
        camera: &Camera,
        board: &Board,
        seed: u64,
    ) -> Result<Self, RenderError> {
        config.validate("sensor")?;
        let renderer = Renderer::new(camera, board, config.render.clone(), seed)?;
        let tracker = Tracker::new(
            config.tracker.clone(),
            &renderer.feature_appearance(),
            renderer.board_appearance(),
            camera.width,
            camera.height,
        )?;
        Ok(Self { renderer, tracker })
    }

    /// [`Self::new`] with the rig's true camera and board.
    pub fn from_rig(
        config: &RenderedSensorConfig,
        rig: &Rig,
        seed: u64,
    ) -> Result<Self, RenderError> {
        Self::new(config, rig.camera(), rig.board(), seed)
    }

    /// Renders one frame (advances the noise stream).
    pub fn render(&mut self, scene: &SceneState) -> RgbImage {
        self.renderer.render(scene)
    }

    /// Tracks the features in a frame (updates the tracks).
    pub fn track(&mut self, image: &RgbImage) -> Vec<TrackedFeature> {
        self.tracker.track(image)
    }

    /// Renders and tracks one frame.
    pub fn measure(&mut self, scene: &SceneState) -> (RgbImage, Vec<TrackedFeature>) {
        let img = self.render(scene);
        let f = self.track(&img);
        (img, f)
    }

    /// [`Self::measure`] into `image` (its buffer reused), drawn only where the tracker reads
    /// it ([`Renderer::begin_frame`], [`Renderer::finish_region`]): the tracker sees what it
    /// would see in the whole image, and the rest of the frame is never drawn. The returned
    /// [`FrameReplay`] renders the frame whole on demand.
    pub fn measure_into(
        &mut self,
        scene: &SceneState,
        image: &mut RgbImage,
    ) -> (Vec<TrackedFeature>, FrameReplay) {
        let replay = FrameReplay {
            renderer: self.renderer.clone(),
            scene: scene.clone(),
        };
        let fill = self.renderer.begin_frame(scene, image);
        let tracked = self.tracker.track_regions(&mut LazyFrame {
            renderer: &mut self.renderer,
            image,
            fill: &fill,
        });
        (tracked, replay)
    }

    /// The renderer.
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// The renderer, mutable (reseed).
    pub fn renderer_mut(&mut self) -> &mut Renderer {
        &mut self.renderer
    }

    /// The tracker.
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// The tracker, mutable (reset).
    pub fn tracker_mut(&mut self) -> &mut Tracker {
        &mut self.tracker
    }
}

/// A frame drawn where the tracker looks.
struct LazyFrame<'a> {
    renderer: &'a mut Renderer,
    image: &'a mut RgbImage,
    fill: &'a BackgroundFill,
}

impl ImageRegions for LazyFrame<'_> {
    fn region(&mut self, rect: [usize; 4]) -> &RgbImage {
        if rect[0] < rect[1] && rect[2] < rect[3] {
            self.renderer.finish_region(rect, self.image);
            self.fill.fill(self.image, rect);
        }
        self.image
    }
}

/// Mean wall time per frame of [`time_frames`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameTiming {
    /// Frames timed.
    pub frames: usize,
    /// µs per rendered frame.
    pub render_us: f64,
    /// µs per tracking step (all features).
    pub track_us: f64,
    /// Fastest rendered frame (µs): the figure least disturbed by other load on the machine.
    pub render_us_min: f64,
    /// Fastest tracking step (µs).
    pub track_us_min: f64,
    /// Mean pixels per frame in the precisely drawn region of interest (of 640 × 480 =
    /// 307 200 for the paper's cameras).
    pub roi_pixels: f64,
    /// µs per frame as the loop takes it ([`RenderedSensor::measure_into`]): the frame drawn
    /// where the tracker reads it, and the tracking step.
    pub measure_us: f64,
}

/// Renders and tracks `frames` frames cycling through `scenes` (one warm-up pass first, not
/// timed) and returns the mean and the fastest µs per frame of each stage (the whole image
/// rendered, then tracked), then the mean of `frames` more as the loop takes them. For
/// `testbed bench`.
pub fn time_frames(
    sensor: &mut RenderedSensor,
    scenes: &[SceneState],
    frames: usize,
) -> FrameTiming {
    if scenes.is_empty() || frames == 0 {
        return FrameTiming {
            frames: 0,
            render_us: 0.0,
            track_us: 0.0,
            render_us_min: 0.0,
            track_us_min: 0.0,
            roi_pixels: 0.0,
            measure_us: 0.0,
        };
    }
    let mut img = RgbImage::new(0, 0);
    for s in scenes.iter().take(frames.min(scenes.len())) {
        std::hint::black_box(sensor.measure_into(s, &mut img));
    }
    let (mut tr, mut tt, mut roi) = (0.0, 0.0, 0.0);
    let (mut mr, mut mt) = (f64::INFINITY, f64::INFINITY);
    for i in 0..frames {
        let s = &scenes[i % scenes.len()];
        let t0 = Instant::now();
        sensor.renderer.render_into(s, &mut img);
        let t1 = Instant::now();
        roi += sensor.renderer().last_stats().roi_pixels as f64;
        std::hint::black_box(sensor.track(&img));
        let t2 = Instant::now();
        tr += (t1 - t0).as_secs_f64();
        tt += (t2 - t1).as_secs_f64();
        mr = mr.min((t1 - t0).as_secs_f64());
        mt = mt.min((t2 - t1).as_secs_f64());
    }
    let t0 = Instant::now();
    for i in 0..frames {
        std::hint::black_box(sensor.measure_into(&scenes[i % scenes.len()], &mut img));
    }
    let measure = t0.elapsed().as_secs_f64();
    FrameTiming {
        measure_us: measure * 1e6 / frames as f64,
        frames,
        render_us: tr * 1e6 / frames as f64,
        track_us: tt * 1e6 / frames as f64,
        render_us_min: mr * 1e6,
        track_us_min: mt * 1e6,
        roi_pixels: roi / frames as f64,
    }
}

/// A fixed benchmark for `testbed bench`: `frames` frames (≥ 1) of `camera` looking at `board`
/// (default settings, no arm), the board 0.6-0.8 m in front, facing the camera, tilting from 0
/// to 30° and sliding sideways by 0.1 m over the sequence: µs per rendered frame and per
/// tracking step (the regions of interest; the first frame's whole-image search is in the
/// untimed warm-up).
pub fn bench_trajectory(
    camera: &Camera,
    board: &Board,
    frames: usize,
) -> Result<FrameTiming, RenderError> {
    use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
    let mut sensor = RenderedSensor::new(&RenderedSensorConfig::default(), camera, board, 1)?;
    let pts = board.feature_points();
    let centre = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len().max(1) as f64;
    // Board x along camera x, board y (its back) along the optical axis, z up the image.
    let facing = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
        Matrix3::from_columns(&[Vector3::x(), Vector3::z(), -Vector3::y()]),
    ));
    let n = frames.max(1);
    let scenes: Vec<SceneState> = (0..n)
        .map(|i| {
            let f = if n > 1 {
                i as f64 / (n - 1) as f64
            } else {
                0.0
            };
            let tilt = UnitQuaternion::from_axis_angle(
                &Unit::new_normalize(Vector3::new(1.0, 0.0, 1.0)),
                f * 30f64.to_radians(),
            );
            let rot = facing * tilt;
            let at = Vector3::new(-0.05 + 0.1 * f, 0.02, 0.6 + 0.2 * f);
            SceneState {
                base_from_camera: Isometry3::identity(),
                base_from_board: Isometry3::from_parts(Translation3::from(at - rot * centre), rot),
                occluders: Vec::new(),
            }
        })
        .collect();
    Ok(time_frames(&mut sensor, &scenes, n))
}
