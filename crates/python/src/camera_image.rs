//! The true camera's image of a simulation's state ([`crate::sim::Simulation`]'s
//! `camera_image`, the Gymnasium environment's pixel observation and `render()`): vs-render's
//! [`Renderer`] of the scenario's TRUE camera and board (the rendered sensor's own settings
//! when the scenario has one, the renderer's defaults otherwise), resized by the `image` crate
//! and marked by imageproc's drawing.

use anyhow::{Result, anyhow, bail};
use image::imageops::{self, FilterType};
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_hollow_circle_mut, draw_line_segment_mut};
use testbed::Models;
use testbed::rendered::RENDER_STREAM;
use testbed::rendered::vs_render::{RenderConfig, Renderer, SceneState};

/// XORed into the scenario seed (with the step) for the noise of [`FrameRenderer`]'s images:
/// another stream than the rendered sensor's own (`seed ^ RENDER_STREAM`). ASCII "IMG".
const IMAGE_STREAM: u64 = 0x0000_0000_0049_4d47;

/// What [`FrameRenderer::render`] marks: y_d and the measured pixels (camera pixels, `None`:
/// not visible), per feature.
pub type Marks<'a> = (&'a [[f64; 2]], &'a [Option<[f64; 2]>]);

/// The largest side (px) an image is resized to.
pub const MAX_SIDE: u32 = 4096;

/// The renderer of a simulation's images, made once per simulation (its undistortion tables
/// are the costly part) and cloned per image.
pub struct FrameRenderer {
    renderer: Renderer,
    /// The feature colours, for the marks.
    colours: Vec<[u8; 3]>,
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
        Ok(Self { renderer, colours })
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
        let scene = SceneState::from_rig(models.rig(), q).map_err(|e| anyhow!("{e}"))?;
        let mut r = self.renderer.clone();
        r.reseed(seed ^ RENDER_STREAM ^ IMAGE_STREAM ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let full = r.render(&scene);
        let (w0, h0) = full.dimensions();
        let (w, h) = match size {
            (None, None) => (w0, h0),
            (Some(w), Some(h)) => (w, h),
            (Some(w), None) => (w, scaled(h0, w, w0)),
            (None, Some(h)) => (scaled(w0, h, h0), h),
        };
        if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
            bail!("camera_image: width and height in 1..={MAX_SIDE} px, got {w} × {h}");
        }
        let mut image = if (w, h) == (w0, h0) {
            full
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

/// `a × num / den`, rounded, at least 1.
fn scaled(a: u32, num: u32, den: u32) -> u32 {
    ((f64::from(a) * f64::from(num) / f64::from(den)).round() as u32).max(1)
}
