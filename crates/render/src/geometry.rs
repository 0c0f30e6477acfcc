//! Exact geometry: polygon area and centroid (shoelace), convex polygon ∩ pixel clipping, the
//! analytic reference of a projected square, and the ray-capsule intersection.

use nalgebra::{Isometry3, Point2, Point3, Vector2, Vector3};
use vs_vision::Camera;

/// Signed area (px², positive counter-clockwise in (u, v)) and area centroid of a simple
/// polygon by the shoelace formula. `None` for fewer than 3 vertices or a zero area.
pub fn polygon_area_centroid(vertices: &[Point2<f64>]) -> Option<(f64, Point2<f64>)> {
    if vertices.len() < 3 {
        return None;
    }
    // Relative to the first vertex: the same result, less cancellation far from the origin.
    let o = vertices[0];
    let (mut a2, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 1..vertices.len() - 1 {
        let p = vertices[i] - o;
        let q = vertices[i + 1] - o;
        let cross = p.x * q.y - q.x * p.y;
        a2 += cross;
        cx += (p.x + q.x) * cross;
        cy += (p.y + q.y) * cross;
    }
    if a2 == 0.0 || !a2.is_finite() {
        return None;
    }
    let area = 0.5 * a2;
    Some((
        area,
        Point2::new(o.x + cx / (3.0 * a2), o.y + cy / (3.0 * a2)),
    ))
}

/// Most vertices a convex quadrilateral clipped by an axis-aligned rectangle can have.
const CLIP_CAP: usize = 12;

/// Area of a convex polygon (any orientation, at most 4 vertices) intersected with the
/// axis-aligned rectangle [x0, x1] × [y0, y1] (Sutherland-Hodgman, then shoelace).
pub fn convex_rect_overlap(poly: &[[f64; 2]], x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    let mut a = [[0.0; 2]; CLIP_CAP];
    let mut b = [[0.0; 2]; CLIP_CAP];
    let mut n = poly.len().min(4);
    a[..n].copy_from_slice(&poly[..n]);
    // Each clip: keep the side where s * (coordinate - bound) >= 0.
    for (axis, bound, s) in [(0, x0, 1.0), (0, x1, -1.0), (1, y0, 1.0), (1, y1, -1.0)] {
        let mut m = 0;
        for i in 0..n {
            let p = a[i];
            let q = a[(i + 1) % n];
            let dp = s * (p[axis] - bound);
            let dq = s * (q[axis] - bound);
            if dp >= 0.0 {
                b[m] = p;
                m += 1;
            }
            if (dp >= 0.0) != (dq >= 0.0) {
                let t = dp / (dp - dq);
                b[m] = [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])];
                m += 1;
            }
        }
        n = m;
        if n < 3 {
            return 0.0;
        }
        a[..n].copy_from_slice(&b[..n]);
    }
    let mut a2 = 0.0;
    for i in 0..n {
        let p = a[i];
        let q = a[(i + 1) % n];
        a2 += p[0] * q[1] - q[0] * p[1];
    }
    0.5 * a2.abs()
}

/// Pixel of a camera-frame point through the ideal pinhole (Ω only: distortion ignored);
/// `None` unless the depth is positive.
pub fn pinhole_pixel(camera: &Camera, p: &Point3<f64>) -> Option<Point2<f64>> {
    if p.z <= 0.0 || !p.z.is_finite() {
        return None;
    }
    let (x, y) = (p.x / p.z, p.y / p.z);
    Some(Point2::new(
        camera.fx * x + camera.skew * y + camera.u0,
        camera.fy * y + camera.v0,
    ))
}

/// Corners of a square feature of side `side` (m) centred at `centre` on the board plane
/// y = 0, edges along the board's x and z axes, in the board frame, in order around it.
pub fn square_corners_in_board(centre: &Point3<f64>, side: f64) -> [Point3<f64>; 4] {
    let h = 0.5 * side;
    [
        Point3::new(centre.x - h, 0.0, centre.z - h),
        Point3::new(centre.x + h, 0.0, centre.z - h),
        Point3::new(centre.x + h, 0.0, centre.z + h),
        Point3::new(centre.x - h, 0.0, centre.z + h),
    ]
}

/// The exact image of one square through the ideal pinhole: its projected corners, the area
/// centroid of that quadrilateral (what a perfect blob detector measures), the projection of
/// the square's centre (the feature point the controllers use), and the perspective bias
/// between the two.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SquareReference {
    /// Projected corners (px), in order around the square.
    pub corners: [Point2<f64>; 4],
    /// Area of the projected quadrilateral (px²).
    pub area_px: f64,
    /// Area centroid of the projected quadrilateral (shoelace) (px).
    pub centroid: Point2<f64>,
    /// Projection of the square's centre (px).
    pub centre_projection: Point2<f64>,
    /// `centroid − centre_projection` (px): the perspective bias of a centroid detector.
    pub bias: Vector2<f64>,
}

/// [`SquareReference`] of a square of side `side` (m) centred at `centre` (board frame, on
/// y = 0), seen through `camera` without its lens distortion, with the board at
/// `camera_from_board`. `None` when a corner is not in front of the camera.
pub fn square_reference(
    camera: &Camera,
    camera_from_board: &Isometry3<f64>,
    centre: &Point3<f64>,
    side: f64,
) -> Option<SquareReference> {
    let c = square_corners_in_board(centre, side);
    let mut corners = [Point2::origin(); 4];
    for (out, p) in corners.iter_mut().zip(&c) {
        *out = pinhole_pixel(camera, &camera_from_board.transform_point(p))?;
    }
    let (area, centroid) = polygon_area_centroid(&corners)?;
    let centre_projection = pinhole_pixel(camera, &camera_from_board.transform_point(centre))?;
    Some(SquareReference {
        corners,
        area_px: area.abs(),
        centroid,
        centre_projection,
        bias: centroid - centre_projection,
    })
}

/// First intersection of the ray `s · dir` (s ≥ 0, `dir` a unit vector, from the origin) with
/// the capsule of axis a-b and radius r: the distance s and the outward normal there.
pub fn ray_capsule(
    dir: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    r: f64,
) -> Option<(f64, Vector3<f64>)> {
    let ba = b - a;
    let oa = -a;
    let baba = ba.dot(&ba);
    let bard = ba.dot(dir);
    let baoa = ba.dot(&oa);
    let rdoa = dir.dot(&oa);
    let oaoa = oa.dot(&oa);
    let qa = baba - bard * bard;
    let qb = baba * rdoa - baoa * bard;
    let qc = baba * oaoa - baoa * baoa - r * r * baba;
    let disc = qb * qb - qa * qc;
    if disc < 0.0 {
        return None;
    }
    if qa > 1e-12 * baba {
        // The infinite cylinder.
        let s = (-qb - disc.sqrt()) / qa;
        let y = baoa + s * bard;
        if y > 0.0 && y < baba && s >= 0.0 {
            let p = dir * s;
            let axis_point = a + ba * (y / baba);
            return Some((s, (p - axis_point) / r));
        }
    }
    // The end spheres: the nearer front hit of the two.
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for c in [a, b] {
        let oc = -c;
        let hb = dir.dot(&oc);
        let hc = oc.dot(&oc) - r * r;
        let h = hb * hb - hc;
        if h < 0.0 {
            continue;
        }
        let s = -hb - h.sqrt();
        if s >= 0.0 && best.is_none_or(|(t, _)| s < t) {
            best = Some((s, (dir * s - c) / r));
        }
    }
    best
}

/// Distance from the origin to the segment a-b.
pub fn origin_segment_distance(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ba = b - a;
    let l2 = ba.dot(&ba);
    let t = if l2 > 0.0 {
        (-a.dot(&ba) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ba * t).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shoelace_of_a_unit_square_and_a_triangle() {
        let sq = [
            Point2::new(1.0, 1.0),
            Point2::new(3.0, 1.0),
            Point2::new(3.0, 3.0),
            Point2::new(1.0, 3.0),
        ];
        let (a, c) = polygon_area_centroid(&sq).unwrap();
        assert!((a - 4.0).abs() < 1e-12);
        assert!((c - Point2::new(2.0, 2.0)).norm() < 1e-12);
        let tri = [
            Point2::new(0.0, 0.0),
            Point2::new(3.0, 0.0),
            Point2::new(0.0, 3.0),
        ];
        let (a, c) = polygon_area_centroid(&tri).unwrap();
        assert!((a - 4.5).abs() < 1e-12);
        assert!((c - Point2::new(1.0, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn clipping_a_square_by_pixels_sums_to_its_area() {
        // A rotated square of side 5: the pixel overlaps over a grid sum to 25.
        let th: f64 = 0.3;
        let (s, c) = th.sin_cos();
        let poly: Vec<[f64; 2]> = [(-2.5, -2.5), (2.5, -2.5), (2.5, 2.5), (-2.5, 2.5)]
            .iter()
            .map(|&(x, y)| [10.3 + c * x - s * y, 7.6 + s * x + c * y])
            .collect();
        let mut sum = 0.0;
        for v in 0..20 {
            for u in 0..20 {
                let (u, v) = (f64::from(u), f64::from(v));
                sum += convex_rect_overlap(&poly, u - 0.5, u + 0.5, v - 0.5, v + 0.5);
            }
        }
        assert!((sum - 25.0).abs() < 1e-9, "sum {sum}");
        // Either orientation.
        let rev: Vec<[f64; 2]> = poly.iter().rev().copied().collect();
        let a = convex_rect_overlap(&rev, 9.5, 10.5, 7.5, 8.5);
        assert!((a - 1.0).abs() < 1e-12, "inside pixel {a}");
    }

    #[test]
    fn ray_capsule_hits_the_side_and_the_caps() {
        let a = Vector3::new(-0.1, 0.0, 1.0);
        let b = Vector3::new(0.1, 0.0, 1.0);
        let (s, n) = ray_capsule(&Vector3::z(), &a, &b, 0.05).unwrap();
        assert!((s - 0.95).abs() < 1e-12);
        assert!((n + Vector3::z()).norm() < 1e-12);
        // Along the axis: the cap of the nearer end.
        let a = Vector3::new(0.0, 0.0, 1.0);
        let b = Vector3::new(0.0, 0.0, 2.0);
        let (s, _) = ray_capsule(&Vector3::z(), &a, &b, 0.05).unwrap();
        assert!((s - 0.95).abs() < 1e-12);
        assert!(ray_capsule(&Vector3::x(), &a, &b, 0.05).is_none());
    }
}
