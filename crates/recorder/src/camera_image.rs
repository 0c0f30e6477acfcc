//! A rendered camera image and what the tracker found in it (issue 14).

use nalgebra::Point2;

/// One tracked blob as the viewer draws it on the image.
#[derive(Debug, Clone, PartialEq)]
pub struct BlobView {
    /// Feature index (0-based; labelled from 1, as the trace).
    pub feature: usize,
    /// The blob's centroid (px), delivered or not; `None` when no single blob was found.
    pub centroid: Option<Point2<f64>>,
    /// The blob's box in pixel indices, columns `u0..u1`, rows `v0..v1` (`[u0, u1, v0, v1]`),
    /// drawn from u0 − ½ to u1 − ½ (pixel centres are integers).
    pub bbox: Option<[usize; 4]>,
    /// Whether the centroid was delivered to the controller.
    pub tracked: bool,
    /// The tracker's status in words (`tracked`, `lost: occluder contact (12 px)`).
    pub status: String,
}

/// One rendered frame: 8-bit RGB, row-major `RGBRGB…`, with its blobs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraImage<'a> {
    /// Capture time (s), on the `sim_time` timeline.
    pub t: f64,
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// `3 × width × height` bytes.
    pub rgb: &'a [u8],
    /// The tracker's blobs, feature order.
    pub blobs: &'a [BlobView],
}
