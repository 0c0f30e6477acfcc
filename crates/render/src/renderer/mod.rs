//! The renderer: what each pixel of the true camera sees of the board, its squares and the
//! arm's capsules, with the lens distortion, anti-aliasing, blur, exposure and noise.

use std::sync::Arc;

use image::{Rgb32FImage, RgbImage};
use nalgebra::{Point2, Point3, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vs_vision::{Board, Camera, FrontNormal};

use crate::{RenderConfig, RenderError, SceneState};

/// Surface ids of a sample: 0 background, 1 board front, 2 board back, `FEATURE + k` square k,
/// `CAPSULE + j` occluder j.
const BACKGROUND: u16 = 0;
const BOARD_FRONT: u16 = 1;
const BOARD_BACK: u16 = 2;
const FEATURE: u16 = 3;
const CAPSULE: u16 = 64;

/// Largest reprojection residual (px) accepted from the iterative undistortion of a pixel.
const UNDISTORT_TOLERANCE_PX: f64 = 1e-6;

/// Pixel region [u0, u1) × [v0, v1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelRect {
    /// First column.
    pub u0: usize,
    /// One past the last column.
    pub u1: usize,
    /// First row.
    pub v0: usize,
    /// One past the last row.
    pub v1: usize,
}

impl PixelRect {
    /// Number of pixels.
    pub fn area(&self) -> usize {
        (self.u1 - self.u0) * (self.v1 - self.v0)
    }

    fn grow(self, m: usize, w: usize, h: usize) -> Self {
        Self {
            u0: self.u0.saturating_sub(m),
            u1: (self.u1 + m).min(w),
            v0: self.v0.saturating_sub(m),
            v1: (self.v1 + m).min(h),
        }
    }

    /// The common part, `None` when empty.
    fn intersect(self, o: Self) -> Option<Self> {
        let r = Self {
            u0: self.u0.max(o.u0),
            u1: self.u1.min(o.u1),
            v0: self.v0.max(o.v0),
            v1: self.v1.min(o.v1),
        };
        (r.u0 < r.u1 && r.v0 < r.v1).then_some(r)
    }

    /// The smallest rectangle holding both.
    fn union(self, o: Self) -> Self {
        Self {
            u0: self.u0.min(o.u0),
            u1: self.u1.max(o.u1),
            v0: self.v0.min(o.v0),
            v1: self.v1.max(o.v1),
        }
    }
}

/// What the last frame cost: the region drawn precisely and how its pixels were resolved.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RenderStats {
    /// Pixels in the region of interest (the rest is background).
    pub roi_pixels: usize,
    /// Pixels resolved by one sample (no edge nearby).
    pub uniform_pixels: usize,
    /// Edge pixels resolved by exact polygon coverage.
    pub exact_pixels: usize,
    /// Edge pixels resolved by n × n samples.
    pub supersampled_pixels: usize,
}

mod draw;
mod frame;
mod noise;
mod post;
mod tiles;

pub use noise::BackgroundFill;

/// The renderer of one camera and board. Holds the undistorted ray of every pixel corner,
/// the settings and the random stream of the noise. Cloning copies the stream (a fork renders
/// the same noise as the original from there on) and shares the fixed tables; the scratch
/// buffers start afresh, so a clone is cheap.
pub struct Renderer {
    camera: Camera,
    w: usize,
    h: usize,
    /// Normalised undistorted coordinates of pixel corner (i, j) at pixel (i − ½, j − ½),
    /// row-major, (w + 1) × (h + 1); NaN where the undistortion did not converge.
    grid: Arc<[[f64; 2]]>,
    grid_extent: [f64; 4],
    undistort_residual_px: f64,
    feature_centres: Vec<[f64; 2]>,
    feature_points: Vec<Point3<f64>>,
    feature_colours: Vec<[f32; 3]>,
    body_x: [f64; 2],
    body_z: [f64; 2],
    front_sign: f64,
    config: RenderConfig,
    rng: ChaCha8Rng,
    /// The background alone, float (copied, not refilled, per frame), and its 8-bit pixel
    /// after the gain.
    bg_f32: Arc<[f32]>,
    bg_u8: [u8; 3],
    /// The camera's tiles and the rays they hold (fixed).
    tile_grid: Arc<tiles::TileGrid>,
    /// The read and shot noise's tables (`None` without noise), shared with the frames'
    /// [`BackgroundFill`]s.
    noise: Option<Arc<noise::NoiseTables>>,
    /// Tests: trace every tile's corners (the reference the tile classification must match).
    #[cfg(test)]
    trace_every_tile: bool,
    last_stats: RenderStats,
    last_roi: Option<PixelRect>,
    /// The frame being drawn and what of it is drawn so far.
    frame: draw::Frame,
    /// The float image of the frame (0-255 scale, before blur, gain and noise): the
    /// background, with the frame's shaded pixels over it (empty until the first frame).
    buf: Vec<f32>,
    /// `buf` differs from the background everywhere (after the float path's blur and noise),
    /// not only in the frame's shaded tiles.
    buf_all_dirty: bool,
    /// Scratch of the blur and the noise (kept between frames).
    post: post::Scratch,
    /// The blur's Gaussian kernel (empty without blur), made once.
    blur_kernel: Arc<[f32]>,
}

impl Clone for Renderer {
    fn clone(&self) -> Self {
        Self {
            camera: self.camera.clone(),
            w: self.w,
            h: self.h,
            grid: self.grid.clone(),
            grid_extent: self.grid_extent,
            undistort_residual_px: self.undistort_residual_px,
            feature_centres: self.feature_centres.clone(),
            feature_points: self.feature_points.clone(),
            feature_colours: self.feature_colours.clone(),
            body_x: self.body_x,
            body_z: self.body_z,
            front_sign: self.front_sign,
            config: self.config.clone(),
            rng: self.rng.clone(),
            bg_f32: self.bg_f32.clone(),
            bg_u8: self.bg_u8,
            tile_grid: self.tile_grid.clone(),
            noise: self.noise.clone(),
            #[cfg(test)]
            trace_every_tile: self.trace_every_tile,
            last_stats: self.last_stats,
            last_roi: self.last_roi,
            frame: draw::Frame::default(),
            buf: Vec::new(),
            buf_all_dirty: false,
            post: post::Scratch::default(),
            blur_kernel: self.blur_kernel.clone(),
        }
    }
}

fn rgb_f32(c: [u8; 3]) -> [f32; 3] {
    [f32::from(c[0]), f32::from(c[1]), f32::from(c[2])]
}

impl Renderer {
    /// A renderer of `board` through `camera` (its resolution, intrinsics, skew, distortion).
    /// `seed` starts the noise stream. Fails on invalid settings.
    pub fn new(
        camera: &Camera,
        board: &Board,
        config: RenderConfig,
        seed: u64,
    ) -> Result<Self, RenderError> {
        config.validate("renderer", "")?;
        camera.validate(&camera.name)?;
        let w = camera.width as usize;
        let h = camera.height as usize;
        let mut grid = Vec::with_capacity((w + 1) * (h + 1));
        let mut residual: f64 = 0.0;
        let mut ext = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for j in 0..=h {
            for i in 0..=w {
                let p = Point2::new(i as f64 - 0.5, j as f64 - 0.5);
                let (n, r) = undistort_pixel(camera, p);
                residual = residual.max(r);
                let n = if r <= UNDISTORT_TOLERANCE_PX {
                    ext = [
                        ext[0].min(n.x),
                        ext[1].max(n.x),
                        ext[2].min(n.y),
                        ext[3].max(n.y),
                    ];
                    [n.x, n.y]
                } else {
                    [f64::NAN; 2]
                };
                grid.push(n);
            }
        }
        let front_sign = match board.body.front {
            FrontNormal::PlusY => 1.0,
            FrontNormal::MinusY => -1.0,
        };
        let bg = rgb_f32(config.background);
        let bg_f32: Arc<[f32]> = (0..w * h).flat_map(|_| bg).collect();
        let bg_q = bg.map(|v| quantise((v * config.gain as f32).min(255.0)));
        let noise =
            (config.read_noise_dn > 0.0 || config.shot_noise_dn_per_electron > 0.0).then(|| {
                Arc::new(noise::NoiseTables::new(
                    config.read_noise_dn,
                    config.shot_noise_dn_per_electron,
                    config.gain,
                    bg,
                ))
            });
        let tile_grid = Arc::new(tiles::TileGrid::new(&grid, w, h));
        let blur_kernel = post::gaussian_kernel(config.blur_sigma_px).into();
        Ok(Self {
            camera: camera.clone(),
            w,
            h,
            grid: grid.into(),
            grid_extent: ext,
            undistort_residual_px: residual,
            feature_centres: board
                .features
                .iter()
                .map(|f| [f.position.x, f.position.z])
                .collect(),
            feature_points: board.feature_points(),
            feature_colours: board.features.iter().map(|f| rgb_f32(f.colour)).collect(),
            body_x: board.body.x,
            body_z: board.body.z,
            front_sign,
            config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            bg_f32,
            bg_u8: bg_q,
            tile_grid,
            noise,
            #[cfg(test)]
            trace_every_tile: false,
            last_stats: RenderStats::default(),
            last_roi: None,
            frame: draw::Frame::default(),
            buf: Vec::new(),
            buf_all_dirty: false,
            post: post::Scratch::default(),
            blur_kernel,
        })
    }

    /// The settings.
    pub fn config(&self) -> &RenderConfig {
        &self.config
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Restarts the noise stream.
    pub fn reseed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Largest reprojection residual (px) of the iterative undistortion over the pixel corners
    /// (0 without distortion). Corners above 1e-6 px are drawn as background.
    pub fn undistortion_residual_px(&self) -> f64 {
        self.undistort_residual_px
    }

    /// How the last frame's pixels were resolved (those drawn so far: of a frame drawn only
    /// where the tracker reads, [`Self::begin_frame`], those pixels alone).
    pub fn last_stats(&self) -> RenderStats {
        self.last_stats
    }

    /// The region drawn precisely in the last frame (`None`: nothing but background).
    pub fn last_roi(&self) -> Option<PixelRect> {
        self.last_roi
    }

    /// The colour the squares appear in (after the gain, clipped), feature order.
    pub fn feature_appearance(&self) -> Vec<[f64; 3]> {
        self.feature_colours
            .iter()
            .map(|c| c.map(|v| (f64::from(v) * self.config.gain).min(255.0)))
            .collect()
    }

    /// The colour the board appears in (after the gain, clipped).
    pub fn board_appearance(&self) -> [f64; 3] {
        rgb_f32(self.config.board_colour).map(|v| (f64::from(v) * self.config.gain).min(255.0))
    }

    /// Feature points (board frame).
    pub fn feature_points(&self) -> &[Point3<f64>] {
        &self.feature_points
    }

    #[inline]
    fn colour_of(&self, id: u16, shade: f64) -> [f32; 3] {
        match id {
            BACKGROUND => rgb_f32(self.config.background),
            BOARD_FRONT | BOARD_BACK => rgb_f32(self.config.board_colour),
            CAPSULE.. => rgb_f32(self.config.link_colour).map(|v| v * shade as f32),
            k => self.feature_colours[usize::from(k - FEATURE)],
        }
    }

    #[inline]
    fn corner(&self, i: usize, j: usize) -> [f64; 2] {
        self.grid[j * (self.w + 1) + i]
    }

    /// Renders the scene into a float buffer (0-255 scale, linear in the coverage): after blur,
    /// gain and noise, clipped to [0, 255], not rounded.
    pub fn render_linear(&mut self, scene: &SceneState) -> Rgb32FImage {
        self.draw(scene);
        self.post_float();
        Rgb32FImage::from_raw(self.w as u32, self.h as u32, self.buf.clone())
            .expect("buffer of the camera's size")
    }

    /// Renders the scene as the camera's 8-bit RGB image (rounded to the nearest value).
    pub fn render(&mut self, scene: &SceneState) -> RgbImage {
        let mut image = RgbImage::new(self.w as u32, self.h as u32);
        self.render_into(scene, &mut image);
        image
    }

    /// [`Self::render`] into `image`, reusing its buffer (replaced when it is not of the
    /// camera's size): a camera in a loop allocates no frame.
    pub fn render_into(&mut self, scene: &SceneState, image: &mut RgbImage) {
        let whole = [0, self.w, 0, self.h];
        let fill = self.begin_frame(scene, image);
        self.finish_region(whole, image);
        fill.fill(image, whole);
    }

    /// Starts the frame of `scene` and draws nothing yet: [`Self::finish_region`] draws the
    /// pixels the frame draws itself (the board, the squares, the links and the blur's reach
    /// around them) where it is asked, and the returned [`BackgroundFill`] the rest, with the
    /// values a whole [`Self::render_into`] gives them, in any order and any number of calls.
    /// The noise stream advances by the whole frame. `image` is resized to the camera's size
    /// if it is not; its pixels are the frame's only where the two have filled them.
    pub fn begin_frame(&mut self, scene: &SceneState, image: &mut RgbImage) -> BackgroundFill {
        let (w, h) = (self.w, self.h);
        if image.dimensions() != (w as u32, h as u32) {
            *image = RgbImage::new(w as u32, h as u32);
        }
        self.start_frame(scene);
        let start = self.rng.get_word_pos();
        self.frame.start = start;
        self.frame.rng = self.noise.is_some().then(|| self.rng.clone());
        self.frame.begun = true;
        let fill = BackgroundFill::new(
            self.noise.clone(),
            self.bg_u8,
            (&self.rng, start),
            (self.frame.dirty(), self.frame.eager.clone()),
            (w, h),
        );
        // Without noise the stream stays put, as before.
        if self.noise.is_some() {
            self.rng.set_word_pos(start + noise::frame_words(w * h * 3));
        }
        fill
    }

    /// Draws, blurs and noises the pixels of the frame begun by [`Self::begin_frame`] that lie
    /// in `rect` ([u0, u1, v0, v1], clamped to the image) and that the frame draws itself,
    /// into `image` (the one given to `begin_frame`); those already drawn are left alone.
    /// Each pixel takes the value a whole render gives it: the surfaces, edges and blur are
    /// traced as far around it as they reach, no further. Panics without a frame begun (after
    /// a clone, or after [`Self::render_linear`]) or on an image of another size.
    pub fn finish_region(&mut self, rect: [usize; 4], image: &mut RgbImage) {
        assert!(
            self.frame.begun,
            "finish_region of a frame not begun by begin_frame"
        );
        assert_eq!(
            image.dimensions(),
            (self.w as u32, self.h as u32),
            "frame of another camera"
        );
        let q = PixelRect {
            u0: rect[0].min(self.w),
            u1: rect[1].min(self.w),
            v0: rect[2].min(self.h),
            v1: rect[3].min(self.h),
        };
        if q.u0 < q.u1 && q.v0 < q.v1 {
            self.finish(q, image);
        }
    }
}

#[inline]
fn quantise(v: f32) -> u8 {
    // Round half up (v ≥ 0 after the clamp); `as` truncates and saturates, NaN gives 0.
    (v.clamp(0.0, 255.0) + 0.5) as u8
}

/// Normalised undistorted coordinates of a pixel (iterative inversion of the lens model by
/// Newton's method) and the reprojection residual (px) of the answer.
pub fn undistort_pixel(camera: &Camera, p: Point2<f64>) -> (Vector2<f64>, f64) {
    let target = camera.normalised_from_pixel(p);
    let Some(d) = camera.distortion else {
        return (target, 0.0);
    };
    let mut m = target;
    for _ in 0..50 {
        let f = d.apply(m) - target;
        if f.norm() < 1e-15 {
            break;
        }
        let hstep = 1e-7;
        let jx = (d.apply(m + Vector2::new(hstep, 0.0)) - d.apply(m - Vector2::new(hstep, 0.0)))
            / (2.0 * hstep);
        let jy = (d.apply(m + Vector2::new(0.0, hstep)) - d.apply(m - Vector2::new(0.0, hstep)))
            / (2.0 * hstep);
        let det = jx.x * jy.y - jy.x * jx.y;
        if !det.is_finite() || det.abs() < 1e-12 {
            break;
        }
        let step = Vector2::new(
            (jy.y * f.x - jy.x * f.y) / det,
            (-jx.y * f.x + jx.x * f.y) / det,
        );
        m -= step;
        if !m.x.is_finite() || !m.y.is_finite() {
            return (Vector2::new(f64::NAN, f64::NAN), f64::INFINITY);
        }
    }
    let back = camera.pixel_from_normalised(m);
    let r = (back - p).norm();
    (m, if r.is_finite() { r } else { f64::INFINITY })
}
