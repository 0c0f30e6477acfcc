//! The per-frame geometry in the camera frame (the board plane, the squares' outlines, the
//! arm's capsules), the region of the image it can cover, and what one ray sees of it.

use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use vs_vision::NEAR_PLANE;

use super::{BACKGROUND, BOARD_BACK, BOARD_FRONT, CAPSULE, FEATURE, PixelRect, Renderer, rgb_f32};
use crate::geometry::{origin_segment_distance, pinhole_pixel, square_corners_in_board};
use crate::{CapsuleOccluder, SceneState};

/// Board plane in the camera frame, as maps of a ray direction d = (x, y, 1).
pub(super) struct Plane {
    /// Board normal (its y axis) in the camera frame.
    n: [f64; 3],
    /// n · t: the plane is n · p = no.
    no: f64,
    /// Board x axis in the camera frame, and its dot product with t.
    r1: [f64; 3],
    r1t: f64,
    /// Board z axis in the camera frame, and its dot product with t.
    r3: [f64; 3],
    r3t: f64,
    /// The camera is on the printed side.
    front: bool,
}

pub(super) struct Capsule {
    pub(super) a: Vector3<f64>,
    pub(super) b: Vector3<f64>,
    pub(super) r: f64,
    /// Ray-independent terms of the intersection (the rays all start at the camera centre).
    pub(super) k: CapsuleTerms,
    /// Bounding box in normalised image coordinates [x0, x1, y0, y1] (infinite when the
    /// capsule reaches behind the camera).
    bbox: [f64; 4],
    /// A stadium holding the capsule's image (normalised coordinates): the projected axis
    /// p0-p1 and a radius; `None` when the capsule reaches behind the camera or too far to
    /// the side for the bound.
    pub(super) stadium: Option<([f64; 2], [f64; 2], f64)>,
    /// No ray meets the capsule nearer than this depth (least z of its points).
    pub(super) z_near: f64,
    /// Nor deeper than this (greatest z of its points): a ray that passes within r of the
    /// axis meets the surface before its closest approach.
    pub(super) z_far: f64,
}

/// The terms of [`ray_capsule`] that do not depend on the ray direction.
#[derive(Clone, Copy)]
pub(super) struct CapsuleTerms {
    ba: [f64; 3],
    a: [f64; 3],
    b: [f64; 3],
    baba: f64,
    baoa: f64,
    oaoa: f64,
    r2: f64,
    bb_r2: f64,
    /// The quadratic's constant term (ray-independent).
    qc: f64,
    /// 1 / |b − a|² (0 for a ball) and 1 / r, for the shading.
    inv_baba: f64,
    inv_r: f64,
}

impl CapsuleTerms {
    fn new(a: &Vector3<f64>, b: &Vector3<f64>, r: f64) -> Self {
        let ba = b - a;
        let (baba, baoa, oaoa, r2) = (ba.dot(&ba), -ba.dot(a), a.dot(a), r * r);
        Self {
            ba: [ba.x, ba.y, ba.z],
            a: [a.x, a.y, a.z],
            b: [b.x, b.y, b.z],
            baba,
            baoa,
            oaoa,
            r2,
            bb_r2: b.dot(b) - r2,
            qc: baba * oaoa - baoa * baoa - r2 * baba,
            inv_baba: if baba > 0.0 { 1.0 / baba } else { 0.0 },
            inv_r: 1.0 / r,
        }
    }

    /// Distance along the unit ray `u` to the first hit ([`ray_capsule`] without the normal).
    #[inline]
    pub(super) fn hit(&self, u: [f64; 3]) -> Option<f64> {
        let dot = |p: &[f64; 3]| p[0] * u[0] + p[1] * u[1] + p[2] * u[2];
        let bard = dot(&self.ba);
        let rdoa = -dot(&self.a);
        let qa = self.baba - bard * bard;
        let qb = self.baba * rdoa - self.baoa * bard;
        let disc = qb * qb - qa * self.qc;
        if disc < 0.0 {
            return None;
        }
        if qa > 1e-12 * self.baba {
            let s = (-qb - disc.sqrt()) / qa;
            let y = self.baoa + s * bard;
            if y > 0.0 && y < self.baba && s >= 0.0 {
                return Some(s);
            }
        }
        let mut best: Option<f64> = None;
        for (c, cc_r2) in [(&self.a, self.oaoa - self.r2), (&self.b, self.bb_r2)] {
            let hb = -dot(c);
            let h = hb * hb - cc_r2;
            if h < 0.0 {
                continue;
            }
            let s = -hb - h.sqrt();
            if s >= 0.0 && best.is_none_or(|t| s < t) {
                best = Some(s);
            }
        }
        best
    }
}

/// A stadium (normalised image coordinates: the projected axis p0-p1 and a radius) that holds
/// the image of the capsule a-b of radius r (camera frame, wholly in front of the camera).
///
/// The sphere of radius r about axis point c (at angle θ from the optical axis, seen under
/// half-angle α = asin(r/|c|)) reaches tan(θ + α) − tan θ = r |c|² / (c_z (c_z √(|c|² − r²)
/// − |c_xy| r)) from c's projection (its image's outer radial vertex, the farthest point).
/// Along the axis |c|² and |c_xy| are largest at an end, c_z least at an end and |c| no less
/// than the axis's distance from the camera: one radius bounds every sphere. `None` (no
/// bound) when a sphere may reach 90° off the optical axis.
fn capsule_stadium(
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    r: f64,
) -> Option<([f64; 2], [f64; 2], f64)> {
    let zlo = a.z.min(b.z);
    let c2 = a.norm_squared().max(b.norm_squared());
    let cxy = a.xy().norm().max(b.xy().norm());
    let dmin = origin_segment_distance(a, b);
    let den = zlo * (zlo * (dmin * dmin - r * r).sqrt() - cxy * r);
    (den > 0.0).then(|| ([a.x / a.z, a.y / a.z], [b.x / b.z, b.y / b.z], r * c2 / den))
}

/// The surfaces a ray can meet where it lies: the capsules of the mask (bit j: capsule j;
/// those beyond the 64th always) and the board (its plane and squares) or not.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Scope {
    pub(super) capsules: u64,
    pub(super) board: bool,
}

impl Scope {
    /// Every surface.
    pub(super) const ALL: Self = Self {
        capsules: u64::MAX,
        board: true,
    };
}

/// Board outline and square outlines with their bounding boxes, in pixels.
type SquareOutlines = (Option<[[f64; 2]; 4]>, Vec<([[f64; 2]; 4], [f64; 4])>);

/// Per-frame geometry in the camera frame.
pub(super) struct FrameGeometry {
    pub(super) plane: Option<Plane>,
    pub(super) capsules: Vec<Capsule>,
    /// Board and square outlines in pixels, when they are exact polygons (no distortion, the
    /// whole board in front of the camera).
    pub(super) board_px: Option<[[f64; 2]; 4]>,
    pub(super) squares_px: Vec<([[f64; 2]; 4], [f64; 4])>,
    /// The board's and (seen from the printed side) the squares' outlines in normalised
    /// coordinates, where the rays find them exactly: the projected corners, when the whole
    /// board is in front of the camera (distortion or not).
    pub(super) board_norm: Option<[[f64; 2]; 4]>,
    pub(super) squares_norm: Vec<[[f64; 2]; 4]>,
    /// No ray meets the board nearer than this depth (its corners' least z).
    pub(super) board_z_near: f64,
}

impl FrameGeometry {
    /// Whether the camera sees the board's printed side (`None`: no board plane).
    pub(super) fn front(&self) -> Option<bool> {
        self.plane.as_ref().map(|p| p.front)
    }
}

impl Renderer {
    /// The frame's geometry in the camera frame: the board plane (when a corner of the board
    /// is in front of the camera), the exact outlines when they are polygons, and the
    /// capsules that can show.
    pub(super) fn frame_geometry(&self, scene: &SceneState) -> FrameGeometry {
        let cam_from_board = scene.camera_from_board();
        let rot = cam_from_board.rotation.to_rotation_matrix();
        let r = rot.matrix();
        let t = cam_from_board.translation.vector;
        let n: Vector3<f64> = r.column(1).into();
        let r1: Vector3<f64> = r.column(0).into();
        let r3: Vector3<f64> = r.column(2).into();
        let corners_board = [
            Point3::new(self.body_x[0], 0.0, self.body_z[0]),
            Point3::new(self.body_x[1], 0.0, self.body_z[0]),
            Point3::new(self.body_x[1], 0.0, self.body_z[1]),
            Point3::new(self.body_x[0], 0.0, self.body_z[1]),
        ];
        let corners_cam = corners_board.map(|p| cam_from_board.transform_point(&p));
        let any_in_front = corners_cam.iter().any(|p| p.z > NEAR_PLANE);
        let all_in_front = corners_cam.iter().all(|p| p.z > NEAR_PLANE);
        let front = -n.dot(&t) * self.front_sign > 0.0;
        let plane = any_in_front.then(|| Plane {
            n: [n.x, n.y, n.z],
            no: n.dot(&t),
            r1: [r1.x, r1.y, r1.z],
            r1t: r1.dot(&t),
            r3: [r3.x, r3.y, r3.z],
            r3t: r3.dot(&t),
            front,
        });
        let exact = self.config.exact_coverage && self.camera.distortion.is_none() && all_in_front;
        let (board_px, squares_px) = if exact {
            self.exact_outlines(&cam_from_board, &corners_cam, front)
        } else {
            (None, Vec::new())
        };
        let norm = |p: &Point3<f64>| [p.x / p.z, p.y / p.z];
        let board_norm = all_in_front.then(|| corners_cam.map(|p| norm(&p)));
        let squares_norm = if all_in_front && front {
            self.feature_points
                .iter()
                .map(|c| {
                    square_corners_in_board(c, self.config.square_side_m)
                        .map(|p| norm(&cam_from_board.transform_point(&p)))
                })
                .collect()
        } else {
            Vec::new()
        };
        let board_z_near = corners_cam
            .iter()
            .map(|p| p.z)
            .fold(f64::INFINITY, f64::min);
        let cam_from_base = scene.base_from_camera.inverse();
        let capsules = scene
            .occluders
            .iter()
            .filter_map(|o| self.capsule_in_camera(&cam_from_base, o))
            .collect();
        FrameGeometry {
            plane,
            capsules,
            board_px,
            squares_px,
            board_norm,
            squares_norm,
            board_z_near,
        }
    }

    /// Board and square outlines in pixels (pinhole projection of their corners) and each
    /// square's pixel bounding box; no squares when the camera sees the board's back.
    fn exact_outlines(
        &self,
        cam_from_board: &Isometry3<f64>,
        corners_cam: &[Point3<f64>; 4],
        front: bool,
    ) -> SquareOutlines {
        let mut squares_px = Vec::new();
        let px =
            |p: &Point3<f64>| pinhole_pixel(&self.camera, p).map_or([f64::NAN; 2], |q| [q.x, q.y]);
        let board_px = Some(corners_cam.map(|p| px(&p)));
        if front {
            for c in &self.feature_points {
                let q = square_corners_in_board(c, self.config.square_side_m)
                    .map(|p| px(&cam_from_board.transform_point(&p)));
                let bb = q.iter().fold(
                    [
                        f64::INFINITY,
                        f64::NEG_INFINITY,
                        f64::INFINITY,
                        f64::NEG_INFINITY,
                    ],
                    |b, p| {
                        [
                            b[0].min(p[0]),
                            b[1].max(p[0]),
                            b[2].min(p[1]),
                            b[3].max(p[1]),
                        ]
                    },
                );
                squares_px.push((q, bb));
            }
        }
        (board_px, squares_px)
    }

    /// Occluder `o` in the camera frame with its image bounds, or `None` when it cannot show
    /// (the camera inside it, wholly behind the near plane or outside the field of view).
    fn capsule_in_camera(
        &self,
        cam_from_base: &Isometry3<f64>,
        o: &CapsuleOccluder,
    ) -> Option<Capsule> {
        let a = cam_from_base.transform_point(&o.a).coords;
        let b = cam_from_base.transform_point(&o.b).coords;
        let rad = o.radius;
        if rad.is_nan() || rad <= 0.0 || origin_segment_distance(&a, &b) <= rad {
            // The camera inside a capsule: a modelling artefact (vs-vision skips it too).
            return None;
        }
        let zmin = a.z.min(b.z) - rad;
        let zmax = a.z.max(b.z) + rad;
        if zmax <= NEAR_PLANE || self.outside_frustum(&a, &b, rad) {
            return None;
        }
        let bbox = if zmin <= NEAR_PLANE {
            [
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
            ]
        } else {
            let lo = a.inf(&b).add_scalar(-rad);
            let hi = a.sup(&b).add_scalar(rad);
            let mut bb = [
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ];
            for &x in &[lo.x, hi.x] {
                for &y in &[lo.y, hi.y] {
                    for &z in &[lo.z, hi.z] {
                        bb = [
                            bb[0].min(x / z),
                            bb[1].max(x / z),
                            bb[2].min(y / z),
                            bb[3].max(y / z),
                        ];
                    }
                }
            }
            bb
        };
        let stadium = (zmin > NEAR_PLANE)
            .then(|| capsule_stadium(&a, &b, rad))
            .flatten();
        Some(Capsule {
            a,
            b,
            r: rad,
            k: CapsuleTerms::new(&a, &b, rad),
            bbox,
            stadium,
            z_near: zmin,
            z_far: zmax,
        })
    }

    /// Whether the capsule lies wholly outside one of the four side planes of the field of
    /// view (through the camera centre and the image's edges, in normalised coordinates).
    fn outside_frustum(&self, a: &Vector3<f64>, b: &Vector3<f64>, r: f64) -> bool {
        let e = self.grid_extent;
        let planes = [
            Vector3::new(1.0, 0.0, -e[0]),
            Vector3::new(-1.0, 0.0, e[1]),
            Vector3::new(0.0, 1.0, -e[2]),
            Vector3::new(0.0, -1.0, e[3]),
        ];
        planes.iter().any(|n| {
            let l = n.norm();
            n.dot(a) / l < -r && n.dot(b) / l < -r
        })
    }

    /// Normalised-coordinate box → pixel rectangle (conservative, 2 px margin), or `None`
    /// when it misses the image.
    fn pixel_rect_of(&self, bb: [f64; 4]) -> Option<PixelRect> {
        let e = self.grid_extent;
        let bb = [
            bb[0].max(e[0]),
            bb[1].min(e[1]),
            bb[2].max(e[2]),
            bb[3].min(e[3]),
        ];
        if !(bb[0] <= bb[1] && bb[2] <= bb[3]) {
            return None;
        }
        let mut pb = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut add = |x: f64, y: f64| {
            let p = self.camera.pixel_from_normalised(Vector2::new(x, y));
            pb = [
                pb[0].min(p.x),
                pb[1].max(p.x),
                pb[2].min(p.y),
                pb[3].max(p.y),
            ];
        };
        let steps = if self.camera.distortion.is_some() {
            32
        } else {
            1
        };
        for s in 0..=steps {
            let f = s as f64 / steps as f64;
            let x = bb[0] + f * (bb[1] - bb[0]);
            let y = bb[2] + f * (bb[3] - bb[2]);
            add(x, bb[2]);
            add(x, bb[3]);
            add(bb[0], y);
            add(bb[1], y);
        }
        let m = 2.0;
        let (w, h) = (self.w as f64, self.h as f64);
        let u0 = (pb[0] - m).floor().clamp(0.0, w) as usize;
        let u1 = (pb[1] + m).ceil().clamp(0.0, w) as usize;
        let v0 = (pb[2] - m).floor().clamp(0.0, h) as usize;
        let v1 = (pb[3] + m).ceil().clamp(0.0, h) as usize;
        (u0 < u1 && v0 < v1).then_some(PixelRect { u0, u1, v0, v1 })
    }

    pub(super) fn roi(&self, g: &FrameGeometry) -> Option<PixelRect> {
        let mut boxes = Vec::new();
        if g.plane.is_some() {
            boxes.push(self.board_normalised_box(g));
        }
        for c in &g.capsules {
            boxes.push(c.bbox);
        }
        let mut out: Option<PixelRect> = None;
        for b in boxes {
            if let Some(r) = self.pixel_rect_of(b) {
                out = Some(match out {
                    None => r,
                    Some(o) => PixelRect {
                        u0: o.u0.min(r.u0),
                        u1: o.u1.max(r.u1),
                        v0: o.v0.min(r.v0),
                        v1: o.v1.max(r.v1),
                    },
                });
            }
        }
        out
    }

    fn board_normalised_box(&self, g: &FrameGeometry) -> [f64; 4] {
        let Some(pl) = &g.plane else {
            return [
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ];
        };
        // Board corners p = t + x r1 + z r3, with t = r1 (r1·t) + n (n·t) + r3 (r3·t).
        let (n, r1, r3) = (
            Vector3::from(pl.n),
            Vector3::from(pl.r1),
            Vector3::from(pl.r3),
        );
        let t = n * pl.no + r1 * pl.r1t + r3 * pl.r3t;
        let mut bb = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for &x in &self.body_x {
            for &z in &self.body_z {
                let p = t + r1 * x + r3 * z;
                if p.z <= NEAR_PLANE {
                    return [
                        f64::NEG_INFINITY,
                        f64::INFINITY,
                        f64::NEG_INFINITY,
                        f64::INFINITY,
                    ];
                }
                bb = [
                    bb[0].min(p.x / p.z),
                    bb[1].max(p.x / p.z),
                    bb[2].min(p.y / p.z),
                    bb[3].max(p.y / p.z),
                ];
            }
        }
        bb
    }

    /// What the ray through normalised coordinates (x, y) sees: its surface id and colour,
    /// the surfaces limited to `scope` (those that can show where the ray lies).
    #[inline]
    pub(super) fn eval(&self, g: &FrameGeometry, x: f64, y: f64, scope: Scope) -> (u16, [f32; 3]) {
        if x.is_nan() {
            return (BACKGROUND, rgb_f32(self.config.background));
        }
        let mut depth = f64::INFINITY;
        let mut id = BACKGROUND;
        if let Some(pl) = g.plane.as_ref().filter(|_| scope.board) {
            let dot = |a: &[f64; 3]| a[0] * x + a[1] * y + a[2];
            let nd = dot(&pl.n);
            if nd != 0.0 {
                let s = pl.no / nd;
                if s > NEAR_PLANE {
                    let bx = s * dot(&pl.r1) - pl.r1t;
                    let bz = s * dot(&pl.r3) - pl.r3t;
                    if bx >= self.body_x[0]
                        && bx <= self.body_x[1]
                        && bz >= self.body_z[0]
                        && bz <= self.body_z[1]
                    {
                        depth = s;
                        id = if pl.front { BOARD_FRONT } else { BOARD_BACK };
                        if pl.front {
                            let hs = 0.5 * self.config.square_side_m;
                            for (k, c) in self.feature_centres.iter().enumerate() {
                                if (bx - c[0]).abs() <= hs && (bz - c[1]).abs() <= hs {
                                    id = FEATURE + k as u16;
                                    break;
                                }
                            }
                        }
                    }
                }
            }
        }
        if scope.capsules == 0 && g.capsules.len() <= 64 {
            return (id, self.colour_of(id, 0.0));
        }
        let inv_l = 1.0 / (x * x + y * y + 1.0).sqrt();
        let u = [x * inv_l, y * inv_l, inv_l];
        let mut hit: Option<(usize, f64)> = None;
        // The capsules in the scope in index order (the first of equal depths wins), then any
        // beyond the mask's 64.
        let mut m = scope.capsules;
        let beyond = 64..g.capsules.len().max(64);
        let next = std::iter::from_fn(|| {
            (m != 0).then(|| {
                let j = m.trailing_zeros() as usize;
                m &= m - 1;
                j
            })
        });
        for j in next.filter(|&j| j < g.capsules.len()).chain(beyond) {
            // The mask was drawn from each capsule's outline in the tile: no box or stadium
            // test here (hit's own early exit is as cheap).
            if let Some(s) = g.capsules[j].k.hit(u) {
                let z = s * u[2];
                if z > NEAR_PLANE && z < depth {
                    depth = z;
                    id = CAPSULE + j as u16;
                    hit = Some((j, s));
                }
            }
        }
        if let Some((j, s)) = hit.filter(|_| id >= CAPSULE) {
            return (id, self.capsule_colour(&g.capsules[j], j, s, u));
        }
        (id, self.colour_of(id, 0.0))
    }

    /// The colour of capsule `j` met at distance `s` along the unit ray `u`: shaded by the
    /// normal there (the closest axis point's offset).
    #[inline]
    fn capsule_colour(&self, c: &Capsule, j: usize, s: f64, u: [f64; 3]) -> [f32; 3] {
        let k = &c.k;
        let p = u.map(|v| v * s);
        let pa = [p[0] - k.a[0], p[1] - k.a[1], p[2] - k.a[2]];
        let t =
            ((pa[0] * k.ba[0] + pa[1] * k.ba[1] + pa[2] * k.ba[2]) * k.inv_baba).clamp(0.0, 1.0);
        // The normal (the offset from the closest axis point) against the ray.
        let nu: f64 = (0..3).map(|i| (pa[i] - k.ba[i] * t) * u[i]).sum::<f64>() * k.inv_r;
        let shade = 0.4 + 0.6 * nu.abs().min(1.0);
        self.colour_of(CAPSULE + j as u16, shade)
    }

    /// What the ray through (x, y) sees of capsule `j` alone (its colour), `None` when it
    /// misses it: the arithmetic of [`Self::eval`], for a tile where that capsule is known to
    /// be the nearest surface.
    #[inline]
    pub(super) fn eval_capsule(
        &self,
        g: &FrameGeometry,
        j: usize,
        x: f64,
        y: f64,
    ) -> Option<[f32; 3]> {
        let c = &g.capsules[j];
        let inv_l = 1.0 / (x * x + y * y + 1.0).sqrt();
        let u = [x * inv_l, y * inv_l, inv_l];
        let s = c.k.hit(u)?;
        (s * u[2] > NEAR_PLANE).then(|| self.capsule_colour(c, j, s, u))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::ray_capsule;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_stadium_holds_every_ray_that_meets_the_capsule() {
        // Capsules up to 50° off the optical axis, rays aimed near their outline: every hit
        // lies within the stadium, whose radius is near the image's own (the bound is tight).
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut hits, mut tightest) = (0, 0.0f64);
        for _ in 0..400 {
            let a: Vector3<f64> = Vector3::new(
                rng.random_range(-0.8..0.8),
                rng.random_range(-0.6..0.6),
                rng.random_range(0.4..1.5),
            );
            let b = a + Vector3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
            );
            let r: f64 = rng.random_range(0.01..0.08);
            if a.z.min(b.z) - r <= NEAR_PLANE || origin_segment_distance(&a, &b) <= r {
                continue;
            }
            let Some((p0, p1, rho)) = capsule_stadium(&a, &b, r) else {
                continue;
            };
            let k = CapsuleTerms::new(&a, &b, r);
            let (dx, dy) = (p1[0] - p0[0], p1[1] - p0[1]);
            let mut widest = 0.0f64;
            for _ in 0..400 {
                let t = rng.random_range(0.0..1.0);
                let angle = rng.random_range(0.0..std::f64::consts::TAU);
                let off = rng.random_range(0.9..1.2) * rho;
                let (x, y) = (
                    p0[0] + t * dx + off * angle.cos(),
                    p0[1] + t * dy + off * angle.sin(),
                );
                let u = Vector3::new(x, y, 1.0).normalize();
                if k.hit([u.x, u.y, u.z]).is_none() {
                    continue;
                }
                hits += 1;
                let l2 = dx * dx + dy * dy;
                let s = if l2 > 0.0 {
                    (((x - p0[0]) * dx + (y - p0[1]) * dy) / l2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = (x - p0[0] - s * dx).hypot(y - p0[1] - s * dy);
                assert!(
                    d <= rho,
                    "a hit {d} from the axis, outside the stadium's {rho}"
                );
                widest = widest.max(d / rho);
            }
            tightest = tightest.max(widest);
        }
        assert!(hits > 1000, "{hits}");
        assert!(
            tightest > 0.95,
            "the bound is loose: hits reach {tightest} of it"
        );
    }

    #[test]
    fn precomputed_capsule_hits_match_the_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut hits = 0;
        for _ in 0..5000 {
            let a = Vector3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(0.2..1.5),
            );
            let b = a + Vector3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
            );
            let r = rng.random_range(0.01..0.08);
            let d = Vector3::new(
                rng.random_range(-0.4..0.4),
                rng.random_range(-0.4..0.4),
                1.0,
            )
            .normalize();
            let want = ray_capsule(&d, &a, &b, r).map(|h| h.0);
            let got = CapsuleTerms::new(&a, &b, r).hit([d.x, d.y, d.z]);
            match (want, got) {
                (Some(w), Some(g)) => {
                    assert!((w - g).abs() < 1e-9, "{w} vs {g}");
                    hits += 1;
                }
                (None, None) => {}
                other => panic!("{other:?}"),
            }
        }
        assert!(hits > 100);
    }
}
