//! Pinhole intrinsics of the simulated camera.

/// Pinhole camera intrinsics in pixels.
///
/// The camera frame is the computer-vision convention: x right, y down,
/// z along the optical axis (Rerun's `RDF`). Pixel `(u, v)` of a point
/// `(x, y, z)` in that frame is `(fx x/z + u0, fy y/z + v0)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraGeometry {
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub u0: f64,
    /// Principal point v, pixels.
    pub v0: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Default for CameraGeometry {
    fn default() -> Self {
        Self {
            fx: 800.0,
            fy: 800.0,
            u0: 320.0,
            v0: 240.0,
            width: 640,
            height: 480,
        }
    }
}
