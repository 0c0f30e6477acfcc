//! The pinhole camera: intrinsics Ω of (6), image size, optional radial-tangential distortion.

use std::path::Path;

use nalgebra::{Matrix3, Point2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::VisionError;
use crate::error::{finite, parse_toml, positive, read_file};

/// Radial-tangential (Brown-Conrady, OpenCV order) distortion of normalised image coordinates:
/// with r² = x² + y²,
/// x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²),
/// y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y²) + 2 p2 x y.
///
/// The paper's model (5)-(7) is distortion-free; this is off by default and exists to test the
/// controllers against an unmodelled lens.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Distortion {
    /// Radial coefficient of r².
    #[serde(default)]
    pub k1: f64,
    /// Radial coefficient of r⁴.
    #[serde(default)]
    pub k2: f64,
    /// Tangential coefficient p1.
    #[serde(default)]
    pub p1: f64,
    /// Tangential coefficient p2.
    #[serde(default)]
    pub p2: f64,
    /// Radial coefficient of r⁶.
    #[serde(default)]
    pub k3: f64,
}

impl Distortion {
    /// Distorts normalised coordinates (x, y) = (X/Z, Y/Z).
    pub fn apply(&self, n: Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Vector2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }
}

/// A pinhole camera: Ω of (6) and the image size.
///
/// Ω = [fx s u0; 0 fy v0; 0 0 1] with fx = f k_u, s = f k_u cot ϑ, fy = f k_v / sin ϑ (6).
/// Pixel convention: integer coordinates are pixel *centres* (OpenCV); the image covers
/// u ∈ [−0.5, width − 0.5), v ∈ [−0.5, height − 0.5), u to the right, v down.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// Label (the file's `name`).
    pub name: String,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length along u, f k_u (px).
    pub fx: f64,
    /// Focal length along v, f k_v / sin ϑ (px).
    pub fy: f64,
    /// Principal point u0 (px).
    pub u0: f64,
    /// Principal point v0 (px).
    pub v0: f64,
    /// Skew f k_u cot ϑ (px); 0 for the paper's cameras.
    pub skew: f64,
    /// Lens distortion; `None` (the default) is the ideal pinhole of (5).
    pub distortion: Option<Distortion>,
}

/// The camera file as written (`assets/cameras/*.toml`), before validation.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    name: String,
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    u0: f64,
    v0: f64,
    #[serde(default)]
    skew: f64,
    #[serde(default)]
    distortion: Option<Distortion>,
}

impl Camera {
    /// Loads and validates a camera file (see `assets/cameras/c310.toml`).
    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Self, VisionError> {
        let path = path.as_ref();
        Self::from_toml_str(&read_file(path)?, &path.display().to_string())
    }

    /// Parses and validates camera TOML; `source_name` labels errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, VisionError> {
        let raw: RawCamera = parse_toml(text, source_name)?;
        let cam = Camera {
            name: raw.name,
            width: raw.width,
            height: raw.height,
            fx: raw.fx,
            fy: raw.fy,
            u0: raw.u0,
            v0: raw.v0,
            skew: raw.skew,
            distortion: raw.distortion,
        };
        cam.validate(source_name)?;
        Ok(cam)
    }

    /// Checks the ranges: positive sizes and focal lengths, finite numbers, principal point
    /// inside the image.
    pub fn validate(&self, source_name: &str) -> Result<(), VisionError> {
        if self.width == 0 {
            return Err(VisionError::invalid(
                source_name,
                "width",
                "must be positive, got 0",
            ));
        }
        if self.height == 0 {
            return Err(VisionError::invalid(
                source_name,
                "height",
                "must be positive, got 0",
            ));
        }
        positive(source_name, "fx", self.fx)?;
        positive(source_name, "fy", self.fy)?;
        finite(source_name, "skew", self.skew)?;
        for (field, v, size) in [("u0", self.u0, self.width), ("v0", self.v0, self.height)] {
            finite(source_name, field, v)?;
            if !(0.0..=f64::from(size)).contains(&v) {
                return Err(VisionError::invalid(
                    source_name,
                    field,
                    format!("principal point {v} is outside the image [0, {size}]"),
                ));
            }
        }
        if let Some(d) = &self.distortion {
            for (field, v) in [
                ("distortion.k1", d.k1),
                ("distortion.k2", d.k2),
                ("distortion.p1", d.p1),
                ("distortion.p2", d.p2),
                ("distortion.k3", d.k3),
            ] {
                finite(source_name, field, v)?;
            }
        }
        Ok(())
    }

    /// Ω of (6).
    pub fn intrinsics(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx, self.skew, self.u0, 0.0, self.fy, self.v0, 0.0, 0.0, 1.0,
        )
    }

    /// Pixel of a point given by its normalised coordinates (X/Z, Y/Z), with the lens
    /// distortion if any: y = (Ω [x_d; 1])₁,₂.
    pub fn pixel_from_normalised(&self, n: Vector2<f64>) -> Point2<f64> {
        let n = match &self.distortion {
            Some(d) => d.apply(n),
            None => n,
        };
        Point2::new(
            self.fx * n.x + self.skew * n.y + self.u0,
            self.fy * n.y + self.v0,
        )
    }

    /// Normalised coordinates of a pixel, ignoring distortion: Ω⁻¹ [y; 1].
    pub fn normalised_from_pixel(&self, p: Point2<f64>) -> Vector2<f64> {
        let y = (p.y - self.v0) / self.fy;
        Vector2::new((p.x - self.u0 - self.skew * y) / self.fx, y)
    }

    /// Pinhole projection of a point in the camera frame (z along the optical axis): the pixel
    /// and the depth z. The pixel is meaningless when z ≤ 0.
    pub fn project_camera_point(&self, p_in_camera: &Vector3<f64>) -> (Point2<f64>, f64) {
        let z = p_in_camera.z;
        (
            self.pixel_from_normalised(Vector2::new(p_in_camera.x / z, p_in_camera.y / z)),
            z,
        )
    }

    /// Whether a pixel lies inside the image, u ∈ [−0.5, width − 0.5), v ∈ [−0.5, height − 0.5).
    pub fn contains_pixel(&self, p: &Point2<f64>) -> bool {
        p.x >= -0.5
            && p.x < f64::from(self.width) - 0.5
            && p.y >= -0.5
            && p.y < f64::from(self.height) - 0.5
    }

    /// Smallest distance (px) from a pixel to the image border; negative outside.
    pub fn border_margin(&self, p: &Point2<f64>) -> f64 {
        let w = f64::from(self.width) - 0.5;
        let h = f64::from(self.height) - 0.5;
        (p.x + 0.5).min(w - p.x).min(p.y + 0.5).min(h - p.y)
    }
}
