//! The true camera's image of a simulation's state ([`crate::sim::Simulation`]'s
//! `camera_image`, the Gymnasium environment's pixel observation and `render()`): vs-render's
//! [`Renderer`] of the scenario's TRUE camera and board (the rendered sensor's own settings
//! when the scenario has one, the renderer's defaults otherwise), resized by the `image` crate
//! and marked by imageproc's drawing.
//!
//! An image smaller than the camera's is rendered by a camera of its own size (the same lens,
//! the intrinsics scaled), not at the camera's full resolution and resized: an 84 × 84
//! observation costs a fraction of a 640 × 480 frame, with the same image statistics
//! (`crates/python/bench/pixel_paths.py` measures both). With image noise the noise is the
//! full frame's, so such settings keep the full-resolution path.

use std::sync::Mutex;

use anyhow::{Result, anyhow, bail};
use image::imageops::{self, FilterType};
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_hollow_circle_mut, draw_line_segment_mut};
use testbed::Models;
use testbed::rendered::RENDER_STREAM;
use testbed::rendered::vs_render::{RenderConfig, Renderer, SceneState};
use vs_vision::Board;

/// XORed into the scenario seed (with the step) for the noise of [`FrameRenderer`]'s images:
/// another stream than the rendered sensor's own (`seed ^ RENDER_STREAM`). ASCII "IMG".
const IMAGE_STREAM: u64 = 0x0000_0000_0049_4d47;

/// What [`FrameRenderer::render`] marks: y_d and the measured pixels (camera pixels, `None`:
/// not visible), per feature.
pub type Marks<'a> = (&'a [[f64; 2]], &'a [Option<[f64; 2]>]);

/// The largest side (px) an image is resized to.
pub const MAX_SIDE: u32 = 4096;

/// A small image is rendered at this many times its size (1: the size itself, with the
/// resize's spread added by [`tent_residual`]; `pixel_paths.py` measured 1, 2 and 4).
pub const OVERSAMPLE: u32 = 1;

/// How an image of another size than the camera's is made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resample {
    /// Rendered at [`OVERSAMPLE`] × the size where that is smaller than the camera's and the
    /// settings have no noise; else [`Self::Full`].
    Auto,
    /// Rendered at the camera's resolution, then resized.
    Full,
    /// Rendered at this many times the size (1: the size itself), then resized.
    Times(u32),
}

/// The renderer of a simulation's images, made once per simulation (its undistortion tables
/// are the costly part) and cloned per image.
pub struct FrameRenderer {
    renderer: Renderer,
    /// The feature colours, for the marks.
    colours: Vec<[u8; 3]>,
    /// The true board (the scaled renderers are made of it).
    board: Board,
    /// The renderer of the last smaller size asked for (rendered size, renderer).
    scaled: Mutex<Option<((u32, u32), Renderer)>>,
}

impl FrameRenderer {
    /// The renderer of `models`' true camera and board: the rendered sensor's when the scenario
    /// has one (`sensor.kind = "rendered"`, its `[sensor.render]` settings), else one with the
    /// default settings.
    pub fn new(models: &Models) -> Result<Self> {
        let rig = models.rig();
        let renderer = match &models.rendered {
            Some(cam) => cam.sensor().renderer().clone(),
            None => Renderer::new(rig.camera(), rig.board(), RenderConfig::default(), 0)
                .map_err(|e| anyhow!("the true camera's renderer: {e}"))?,
        };
        let colours = rig.board().features.iter().map(|f| f.colour).collect();
        Ok(Self {
            renderer,
            colours,
            board: rig.board().clone(),
            scaled: Mutex::new(None),
        })
    }

    /// The image at joint positions `q` (the plant's), its noise stream started from
    /// `(seed, step)` (the same state gives the same image), resized to `size` (width, height;
    /// one given: the other keeps the aspect ratio) and, with `marks` (y_d and the measured
    /// pixels, camera pixels), a ring in each feature's colour at its y_d and a white cross at
    /// each measured pixel.
    pub fn render(
        &self,
        models: &Models,
        q: &[f64],
        (seed, step): (u64, u64),
        size: (Option<u32>, Option<u32>),
        marks: Option<Marks<'_>>,
    ) -> Result<RgbImage> {
        self.render_via(models, q, (seed, step), size, marks, Resample::Auto)
    }

    /// [`Self::render`] by the path `via` (the benchmark compares them).
    pub fn render_via(
        &self,
        models: &Models,
        q: &[f64],
        (seed, step): (u64, u64),
        size: (Option<u32>, Option<u32>),
        marks: Option<Marks<'_>>,
        via: Resample,
    ) -> Result<RgbImage> {
        let scene = SceneState::from_rig(models.rig(), q).map_err(|e| anyhow!("{e}"))?;
        let cam = self.renderer.camera();
        let (w0, h0) = (cam.width, cam.height);
        let (w, h) = match size {
            (None, None) => (w0, h0),
            (Some(w), Some(h)) => (w, h),
            (Some(w), None) => (w, scaled(h0, w, w0)),
            (None, Some(h)) => (scaled(w0, h, h0), h),
        };
        if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
            bail!("camera_image: width and height in 1..={MAX_SIDE} px, got {w} × {h}");
        }
        let seed = seed ^ RENDER_STREAM ^ IMAGE_STREAM ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let cfg = self.renderer.config();
        let noiseless = cfg.read_noise_dn == 0.0 && cfg.shot_noise_dn_per_electron == 0.0;
        let k = match via {
            Resample::Auto if noiseless => Some(OVERSAMPLE),
            Resample::Auto | Resample::Full => None,
            Resample::Times(k) => Some(k.max(1)),
        };
        let small = k
            .map(|k| (w.saturating_mul(k), h.saturating_mul(k)))
            .filter(|&(rw, rh)| rw < w0 && rh < h0);
        let full = match small {
            None => {
                let mut r = self.renderer.clone();
                r.reseed(seed);
                r.render(&scene)
            }
            Some(rsize) => {
                let mut cache = self
                    .scaled
                    .lock()
                    .map_err(|_| anyhow!("poisoned renderer"))?;
                if cache.as_ref().is_none_or(|(s, _)| *s != rsize) {
                    *cache = Some((rsize, self.scaled_renderer(rsize)?));
                }
                let r = &mut cache.as_mut().expect("made above").1;
                r.reseed(seed);
                r.render(&scene)
            }
        };
        let mut image = if full.dimensions() == (w0, h0) && (w, h) == (w0, h0) {
            full
        } else if full.dimensions() == (w, h) {
            // Rendered at the size itself: the resize's spread over the rendered pixels is
            // missing, so it is added (see `tent_residual`).
            tent_residual(&full)
        } else {
            imageops::resize(&full, w, h, FilterType::Triangle)
        };
        if let Some((desired, measured)) = marks {
            let (sx, sy) = (f64::from(w) / f64::from(w0), f64::from(h) / f64::from(h0));
            // Pixel centres at integers: u' + ½ = (u + ½) · s.
            let at = |p: [f64; 2]| ((p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5);
            let side = f64::from(w.min(h));
            let radius = (side / 40.0).round().max(2.0);
            let arm = (side / 60.0).round().max(1.5) as f32;
            for (i, y) in desired.iter().enumerate() {
                let (u, v) = at(*y);
                if u.is_finite() && v.is_finite() && u.abs() < 1e6 && v.abs() < 1e6 {
                    let c = self.colours.get(i).copied().unwrap_or([255, 255, 0]);
                    let centre = (u.round() as i32, v.round() as i32);
                    draw_hollow_circle_mut(&mut image, centre, radius as i32, Rgb(c));
                }
            }
            for p in measured.iter().flatten() {
                let (u, v) = at(*p);
                if u.is_finite() && v.is_finite() && u.abs() < 1e6 && v.abs() < 1e6 {
                    let (u, v) = (u as f32, v as f32);
                    let white = Rgb([255, 255, 255]);
                    draw_line_segment_mut(&mut image, (u - arm, v), (u + arm, v), white);
                    draw_line_segment_mut(&mut image, (u, v - arm), (u, v + arm), white);
                }
            }
        }
        Ok(image)
    }
}

impl FrameRenderer {
    /// The renderer of the same camera at `(w, h)` px: the intrinsics scaled so that pixel
    /// centres map as u' + ½ = (u + ½)·w/w₀ (the lens, in normalised coordinates, unchanged),
    /// the same settings and board.
    fn scaled_renderer(&self, (w, h): (u32, u32)) -> Result<Renderer> {
        let mut cam = self.renderer.camera().clone();
        let (sx, sy) = (
            f64::from(w) / f64::from(cam.width),
            f64::from(h) / f64::from(cam.height),
        );
        cam.fx *= sx;
        cam.skew *= sx;
        cam.fy *= sy;
        cam.u0 = (cam.u0 + 0.5) * sx - 0.5;
        cam.v0 = (cam.v0 + 0.5) * sy - 0.5;
        cam.width = w;
        cam.height = h;
        Renderer::new(&cam, &self.board, self.renderer.config().clone(), 0)
            .map_err(|e| anyhow!("the true camera's renderer at {w} × {h}: {e}"))
    }
}

/// A frame rendered at the output size holds each output pixel's area average (variance
/// 1/12 px² per axis), where the triangle-filtered resize of a larger frame spreads it over a
/// tent of one output pixel each side (1/6 px²): the difference, 1/12 px² per axis, as the
/// 3-tap kernel [1/24, 11/12, 1/24] across and down (borders clamped), rounded to 8 bits.
fn tent_residual(img: &RgbImage) -> RgbImage {
    const SIDE: f32 = 1.0 / 24.0;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let src = img.as_raw();
    let tap = |a: f32, b: f32, c: f32| SIDE * a + (1.0 - 2.0 * SIDE) * b + SIDE * c;
    let mut across = vec![0f32; w * h * 3];
    for v in 0..h {
        for u in 0..w {
            let (l, r) = (u.saturating_sub(1), (u + 1).min(w - 1));
            for c in 0..3 {
                let at = |x: usize| f32::from(src[(v * w + x) * 3 + c]);
                across[(v * w + u) * 3 + c] = tap(at(l), at(u), at(r));
            }
        }
    }
    let mut out = RgbImage::new(w as u32, h as u32);
    let dst: &mut [u8] = &mut out;
    for v in 0..h {
        let (up, down) = (v.saturating_sub(1), (v + 1).min(h - 1));
        for i in 0..w * 3 {
            let x = tap(
                across[up * w * 3 + i],
                across[v * w * 3 + i],
                across[down * w * 3 + i],
            );
            dst[v * w * 3 + i] = (x.clamp(0.0, 255.0) + 0.5) as u8;
        }
    }
    out
}

/// `a × num / den`, rounded, at least 1.
fn scaled(a: u32, num: u32, den: u32) -> u32 {
    ((f64::from(a) * f64::from(num) / f64::from(den)).round() as u32).max(1)
}
