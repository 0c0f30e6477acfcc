//! Rendered camera images and a feature tracker on them (project issue 14).
//!
//! - [`Renderer`]: what each pixel of the *true* camera ([`vs_vision::Camera`]: resolution,
//!   intrinsics, skew, lens distortion) sees of the colour board, its square features and the
//!   arm's link capsules ([`SceneState`]): the ray of every pixel corner is found by undistorting
//!   its coordinates iteratively (Newton), each sample's ray is intersected exactly with the
//!   board plane (the squares are tested in board coordinates) and the capsules (analytic), the
//!   nearest wins. Edge pixels are anti-aliased by exact polygon coverage (no distortion, no
//!   capsule near: clipping the projected quadrilaterals by the pixel) or n × n supersampling;
//!   pixels away from every edge take one sample, 8 × 8 tiles that one surface covers are
//!   filled from the outlines without tracing, and only the region around the projected board
//!   and capsules is evaluated (the rest is background). A frame can be drawn region by region
//!   on demand ([`Renderer::begin_frame`], [`Renderer::finish_region`]: the loop draws only
//!   what the tracker reads), each pixel the value of the whole render. Then an optional
//!   Gaussian blur, exposure gain, read and shot noise from a seeded ChaCha8 stream (one
//!   Gaussian of variance read² + k·signal per value, its normal drawn by a 16-bit inverse-CDF
//!   look-up), and 8-bit rounding ([`Renderer::render`]; [`Renderer::render_linear`] keeps
//!   floats).
//! - [`Tracker`]: colour segmentation (the line between the board's colour and each feature's,
//!   with a tolerance), connected components (imageproc), the coverage-weighted centroid of the
//!   blob, tracked in a region of interest around its last box and searched in the whole image
//!   when not found there. A blob touching the image border, an occluder or another feature, or
//!   whose area drops, is LOST with the reason ([`LostReason`]), never guessed.
//! - [`square_reference`]: the exact centroid of a projected square (shoelace on its four
//!   projected corners) and its perspective bias against the projection of the centre.
//! - [`RenderedSensor`]: the two from one [`RenderedSensorConfig`] (serde, validated), and
//!   [`time_frames`] for `testbed bench`.
//!
//! Pixel convention (vs-vision's): integer coordinates are pixel centres; pixel (u, v) covers
//! [u − ½, u + ½] × [v − ½, v + ½]. Colours are 0-255 values used linearly (no gamma).
#![warn(missing_docs)]

mod config;
mod geometry;
mod renderer;
mod scene;
mod sensor;
mod tracker;

pub use config::{RenderConfig, RenderError, RenderedSensorConfig, TrackerConfig};
pub use geometry::{
    SquareReference, convex_rect_overlap, pinhole_pixel, polygon_area_centroid, ray_capsule,
    square_corners_in_board, square_reference,
};
pub use renderer::{BackgroundFill, PixelRect, RenderStats, Renderer, undistort_pixel};
pub use scene::{CapsuleOccluder, SceneState, link_capsules};
pub use sensor::{FrameReplay, FrameTiming, RenderedSensor, bench_trajectory, time_frames};
pub use tracker::{ImageRegions, LostReason, TrackStatus, TrackedFeature, Tracker};
