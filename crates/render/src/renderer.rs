//! The renderer: what each pixel of the true camera sees of the board, its squares and the
//! arm's capsules, with the lens distortion, anti-aliasing, blur, exposure and noise.

use image::{Rgb32FImage, RgbImage};
use nalgebra::{Point2, Point3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use vs_vision::{Board, Camera, FrontNormal, NEAR_PLANE};

use crate::geometry::{
    convex_rect_overlap, origin_segment_distance, pinhole_pixel, square_corners_in_board,
};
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

/// Board plane in the camera frame, as maps of a ray direction d = (x, y, 1).
struct Plane {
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

struct Capsule {
    a: Vector3<f64>,
    b: Vector3<f64>,
    r: f64,
    /// Ray-independent terms of the intersection (the rays all start at the camera centre).
    k: CapsuleTerms,
    /// Bounding box in normalised image coordinates [x0, x1, y0, y1] (infinite when the
    /// capsule reaches behind the camera).
    bbox: [f64; 4],
    /// A stadium holding the capsule's image (normalised coordinates): the projected axis
    /// p0-p1 and a radius; `None` when the capsule reaches behind the camera.
    stadium: Option<([f64; 2], [f64; 2], f64)>,
}

/// The terms of [`ray_capsule`] that do not depend on the ray direction.
#[derive(Clone, Copy)]
struct CapsuleTerms {
    ba: [f64; 3],
    a: [f64; 3],
    b: [f64; 3],
    baba: f64,
    baoa: f64,
    oaoa: f64,
    r2: f64,
    bb_r2: f64,
}

impl CapsuleTerms {
    fn new(a: &Vector3<f64>, b: &Vector3<f64>, r: f64) -> Self {
        let ba = b - a;
        Self {
            ba: [ba.x, ba.y, ba.z],
            a: [a.x, a.y, a.z],
            b: [b.x, b.y, b.z],
            baba: ba.dot(&ba),
            baoa: -ba.dot(a),
            oaoa: a.dot(a),
            r2: r * r,
            bb_r2: b.dot(b) - r * r,
        }
    }

    /// Distance along the unit ray `u` to the first hit ([`ray_capsule`] without the normal).
    #[inline]
    fn hit(&self, u: [f64; 3]) -> Option<f64> {
        let dot = |p: &[f64; 3]| p[0] * u[0] + p[1] * u[1] + p[2] * u[2];
        let bard = dot(&self.ba);
        let rdoa = -dot(&self.a);
        let qa = self.baba - bard * bard;
        let qb = self.baba * rdoa - self.baoa * bard;
        let qc = self.baba * self.oaoa - self.baoa * self.baoa - self.r2 * self.baba;
        let disc = qb * qb - qa * qc;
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

/// Per-frame geometry in the camera frame.
struct FrameGeometry {
    plane: Option<Plane>,
    capsules: Vec<Capsule>,
    /// Board and square outlines in pixels, when they are exact polygons (no distortion, the
    /// whole board in front of the camera).
    board_px: Option<[[f64; 2]; 4]>,
    squares_px: Vec<([[f64; 2]; 4], [f64; 4])>,
}

/// The renderer of one camera and board. Holds the undistorted ray of every pixel corner,
/// the settings and the random stream of the noise.
pub struct Renderer {
    camera: Camera,
    w: usize,
    h: usize,
    /// Normalised undistorted coordinates of pixel corner (i, j) at pixel (i − ½, j − ½),
    /// row-major, (w + 1) × (h + 1); NaN where the undistortion did not converge.
    grid: Vec<[f64; 2]>,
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
    buf: Vec<f32>,
    /// The background alone, float and 8-bit after the gain (copied, not refilled, per frame).
    bg_f32: Vec<f32>,
    bg_u8: Vec<u8>,
    ids: Vec<u16>,
    rowu: Vec<u16>,
    last_stats: RenderStats,
    last_roi: Option<PixelRect>,
}

fn rgb_f32(c: [u8; 3]) -> [f32; 3] {
    [f32::from(c[0]), f32::from(c[1]), f32::from(c[2])]
}

/// Gaussian kernel of standard deviation `sigma`, radius ⌈3σ⌉, normalised.
fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter().map(|v| (v / s) as f32).collect()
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
        let bg_f32: Vec<f32> = (0..w * h).flat_map(|_| bg).collect();
        let bg_q = bg.map(|v| quantise((v * config.gain as f32).min(255.0)));
        let bg_u8: Vec<u8> = (0..w * h).flat_map(|_| bg_q).collect();
        Ok(Self {
            camera: camera.clone(),
            w,
            h,
            grid,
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
            buf: bg_f32.clone(),
            bg_f32,
            bg_u8,
            ids: Vec::new(),
            rowu: Vec::new(),
            last_stats: RenderStats::default(),
            last_roi: None,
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

    /// How the last frame's pixels were resolved.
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

    fn frame_geometry(&self, scene: &SceneState) -> FrameGeometry {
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
        let mut board_px = None;
        let mut squares_px = Vec::new();
        if exact {
            let px = |p: &Point3<f64>| {
                pinhole_pixel(&self.camera, p).map_or([f64::NAN; 2], |q| [q.x, q.y])
            };
            board_px = Some(corners_cam.map(|p| px(&p)));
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
        }
        let cam_from_base = scene.base_from_camera.inverse();
        let mut capsules = Vec::new();
        for o in &scene.occluders {
            let a = cam_from_base.transform_point(&o.a).coords;
            let b = cam_from_base.transform_point(&o.b).coords;
            let rad = o.radius;
            if rad.is_nan() || rad <= 0.0 || origin_segment_distance(&a, &b) <= rad {
                // The camera inside a capsule: a modelling artefact (vs-vision skips it too).
                continue;
            }
            let zmin = a.z.min(b.z) - rad;
            let zmax = a.z.max(b.z) + rad;
            if zmax <= NEAR_PLANE || self.outside_frustum(&a, &b, rad) {
                continue;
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
            // Each sphere of the capsule (centre c on the axis) projects into a disc of radius
            // at most r |c| / (c_z² − r²) around c_xy / c_z; along the axis |c| ≤ max of the
            // ends and c_z ≥ min of the ends, so one radius bounds them all.
            let stadium = (zmin > NEAR_PLANE).then(|| {
                let zlo = a.z.min(b.z);
                let rho = rad * a.norm().max(b.norm()) / (zlo * zlo - rad * rad);
                ([a.x / a.z, a.y / a.z], [b.x / b.z, b.y / b.z], rho)
            });
            capsules.push(Capsule {
                a,
                b,
                r: rad,
                k: CapsuleTerms::new(&a, &b, rad),
                bbox,
                stadium,
            });
        }
        FrameGeometry {
            plane,
            capsules,
            board_px,
            squares_px,
        }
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

    fn roi(&self, g: &FrameGeometry) -> Option<PixelRect> {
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

    /// What the ray through normalised coordinates (x, y) sees: its surface id and colour.
    #[inline]
    fn eval(&self, g: &FrameGeometry, x: f64, y: f64, capsules: u64) -> (u16, [f32; 3]) {
        if x.is_nan() {
            return (BACKGROUND, rgb_f32(self.config.background));
        }
        let mut depth = f64::INFINITY;
        let mut id = BACKGROUND;
        if let Some(pl) = &g.plane {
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
        let mut shade = 0.0;
        if !g.capsules.is_empty() {
            let mut dn: Option<[f64; 3]> = None;
            let mut hit: Option<(usize, f64, [f64; 3])> = None;
            for (j, c) in g.capsules.iter().enumerate() {
                if j < 64 && capsules & (1 << j) == 0 {
                    continue;
                }
                if x < c.bbox[0] || x > c.bbox[1] || y < c.bbox[2] || y > c.bbox[3] {
                    continue;
                }
                if let Some((p0, p1, rho)) = c.stadium {
                    let (dx, dy) = (p1[0] - p0[0], p1[1] - p0[1]);
                    let (qx, qy) = (x - p0[0], y - p0[1]);
                    let l2 = dx * dx + dy * dy;
                    let t = if l2 > 0.0 {
                        ((qx * dx + qy * dy) / l2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    let (ex, ey) = (qx - t * dx, qy - t * dy);
                    if ex * ex + ey * ey > rho * rho {
                        continue;
                    }
                }
                let u = *dn.get_or_insert_with(|| {
                    let l = (x * x + y * y + 1.0).sqrt();
                    [x / l, y / l, 1.0 / l]
                });
                if let Some(s) = c.k.hit(u) {
                    let z = s * u[2];
                    if z > NEAR_PLANE && z < depth {
                        depth = z;
                        id = CAPSULE + j as u16;
                        hit = Some((j, s, u));
                    }
                }
            }
            if let Some((j, s, u)) = hit.filter(|_| id >= CAPSULE) {
                // Shade by the normal at the nearest hit: the closest axis point's offset.
                let c = &g.capsules[j];
                let u = Vector3::from(u);
                let p = u * s;
                let ba = c.b - c.a;
                let l2 = ba.norm_squared();
                let t = if l2 > 0.0 {
                    ((p - c.a).dot(&ba) / l2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let normal = (p - (c.a + ba * t)) / c.r;
                shade = 0.4 + 0.6 * normal.dot(&u).abs().min(1.0);
            }
        }
        (id, self.colour_of(id, shade))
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
        let dirty = self.draw(scene);
        let (w, h) = (self.w, self.h);
        let noisy = self.config.read_noise_dn > 0.0 || self.config.shot_noise_dn_per_electron > 0.0;
        if noisy {
            self.post_float();
            let out: Vec<u8> = self.buf.iter().map(|&v| quantise(v)).collect();
            return RgbImage::from_raw(w as u32, h as u32, out).expect("camera size");
        }
        self.blur(dirty);
        let gain = self.config.gain as f32;
        let mut out = self.bg_u8.clone();
        if let Some(r) = dirty {
            for v in r.v0..r.v1 {
                let span = (v * w + r.u0) * 3..(v * w + r.u1) * 3;
                for (o, &x) in out[span.clone()].iter_mut().zip(&self.buf[span]) {
                    *o = quantise((x * gain).min(255.0));
                }
            }
        }
        RgbImage::from_raw(w as u32, h as u32, out).expect("camera size")
    }

    /// Blur, gain, noise and clipping of the whole float buffer.
    fn post_float(&mut self) {
        let dirty = self
            .last_roi
            .map(|r| r.grow(self.blur_radius(), self.w, self.h));
        self.blur(dirty);
        let gain = self.config.gain as f32;
        let read2 = (self.config.read_noise_dn * self.config.read_noise_dn) as f32;
        let shot = self.config.shot_noise_dn_per_electron as f32;
        let noisy = read2 > 0.0 || shot > 0.0;
        for v in &mut self.buf {
            let mut x = *v * gain;
            if noisy {
                let var = read2 + shot * x.max(0.0);
                let n: f32 = StandardNormal.sample(&mut self.rng);
                x += var.sqrt() * n;
            }
            *v = x.clamp(0.0, 255.0);
        }
    }

    fn blur_radius(&self) -> usize {
        if self.config.blur_sigma_px > 0.0 {
            (3.0 * self.config.blur_sigma_px).ceil().max(1.0) as usize
        } else {
            0
        }
    }

    /// Separable Gaussian blur of `region` (already grown by the kernel radius), clamping at
    /// the image border.
    fn blur(&mut self, region: Option<PixelRect>) {
        let sigma = self.config.blur_sigma_px;
        let Some(r) = region else { return };
        if sigma <= 0.0 {
            return;
        }
        let k = gaussian_kernel(sigma);
        let rad = (k.len() / 2) as i64;
        let (w, h) = (self.w as i64, self.h as i64);
        let rw = r.u1 - r.u0;
        let rh = r.v1 - r.v0;
        // Horizontal pass into tmp (region rows, region columns), then vertical back.
        let mut tmp = vec![0.0f32; rw * rh * 3];
        for v in r.v0..r.v1 {
            for u in r.u0..r.u1 {
                let mut acc = [0.0f32; 3];
                for (t, kv) in k.iter().enumerate() {
                    let uu = (u as i64 + t as i64 - rad).clamp(0, w - 1) as usize;
                    let i = (v * self.w + uu) * 3;
                    for (a, x) in acc.iter_mut().zip(&self.buf[i..i + 3]) {
                        *a += kv * x;
                    }
                }
                let o = ((v - r.v0) * rw + (u - r.u0)) * 3;
                tmp[o..o + 3].copy_from_slice(&acc);
            }
        }
        // Rows outside the region are unchanged by the horizontal pass only if they are
        // uniform; the region was grown by the radius around everything non-uniform, so
        // reading the unblurred buffer outside it is exact.
        let mut out = vec![0.0f32; rw * rh * 3];
        for v in r.v0..r.v1 {
            for u in r.u0..r.u1 {
                let mut acc = [0.0f32; 3];
                for (t, kv) in k.iter().enumerate() {
                    let vv = (v as i64 + t as i64 - rad).clamp(0, h - 1) as usize;
                    let px = if vv >= r.v0 && vv < r.v1 {
                        let o = ((vv - r.v0) * rw + (u - r.u0)) * 3;
                        [tmp[o], tmp[o + 1], tmp[o + 2]]
                    } else {
                        let i = (vv * self.w + u) * 3;
                        [self.buf[i], self.buf[i + 1], self.buf[i + 2]]
                    };
                    for c in 0..3 {
                        acc[c] += kv * px[c];
                    }
                }
                let o = ((v - r.v0) * rw + (u - r.u0)) * 3;
                out[o..o + 3].copy_from_slice(&acc);
            }
        }
        for v in r.v0..r.v1 {
            let o = (v - r.v0) * rw * 3;
            let i = (v * self.w + r.u0) * 3;
            self.buf[i..i + rw * 3].copy_from_slice(&out[o..o + rw * 3]);
        }
    }

    /// Draws the geometry into the float buffer (no post-processing); returns the region that
    /// differs from the background, grown by the blur radius.
    fn draw(&mut self, scene: &SceneState) -> Option<PixelRect> {
        let bg = rgb_f32(self.config.background);
        self.buf.copy_from_slice(&self.bg_f32);
        let g = self.frame_geometry(scene);
        let roi = self.roi(&g);
        self.last_roi = roi;
        let mut stats = RenderStats::default();
        let Some(r) = roi else {
            self.last_stats = stats;
            return None;
        };
        stats.roi_pixels = r.area();
        // Corner ids over the region's corners plus one corner ring (clamped to the image).
        let cu0 = r.u0.saturating_sub(1);
        let cu1 = (r.u1 + 1).min(self.w);
        let cv0 = r.v0.saturating_sub(1);
        let cv1 = (r.v1 + 1).min(self.h);
        let cw = cu1 - cu0 + 1;
        let mut ids = std::mem::take(&mut self.ids);
        ids.clear();
        ids.reserve(cw * (cv1 - cv0 + 1));
        // Which capsules may show in each 16 × 16 tile of pixels: those whose stadium comes
        // within reach of the circle around the tile's corners (normalised coordinates).
        const TILE: usize = 16;
        let tiles_u = (r.u1 - r.u0).div_ceil(TILE);
        let tiles_v = (r.v1 - r.v0).div_ceil(TILE);
        let mut tile_mask = vec![u64::MAX; tiles_u * tiles_v];
        if !g.capsules.is_empty() {
            for tv in 0..tiles_v {
                for tu in 0..tiles_u {
                    let (pu0, pv0) = (r.u0 + tu * TILE, r.v0 + tv * TILE);
                    let (pu1, pv1) = ((pu0 + TILE).min(r.u1), (pv0 + TILE).min(r.v1));
                    let mut bb = [
                        f64::INFINITY,
                        f64::NEG_INFINITY,
                        f64::INFINITY,
                        f64::NEG_INFINITY,
                    ];
                    for j in pv0.saturating_sub(1).max(cv0)..=(pv1 + 1).min(cv1) {
                        for i in pu0.saturating_sub(1).max(cu0)..=(pu1 + 1).min(cu1) {
                            let [x, y] = self.corner(i, j);
                            if x.is_nan() {
                                continue;
                            }
                            bb = [bb[0].min(x), bb[1].max(x), bb[2].min(y), bb[3].max(y)];
                        }
                    }
                    if bb[0] > bb[1] {
                        continue;
                    }
                    let c = [0.5 * (bb[0] + bb[1]), 0.5 * (bb[2] + bb[3])];
                    let half = 0.5 * (bb[1] - bb[0]).hypot(bb[3] - bb[2]);
                    let mut m = 0u64;
                    for (k, cap) in g.capsules.iter().enumerate().take(64) {
                        let near = match cap.stadium {
                            None => true,
                            Some((p0, p1, rho)) => segment_point_distance(p0, p1, c) <= rho + half,
                        };
                        if near {
                            m |= 1 << k;
                        }
                    }
                    tile_mask[tv * tiles_u + tu] = m;
                }
            }
        }
        let tile_of = |u: usize, v: usize| {
            let tu = (u.clamp(r.u0, r.u1 - 1) - r.u0) / TILE;
            let tv = (v.clamp(r.v0, r.v1 - 1) - r.v0) / TILE;
            tile_mask[tv * tiles_u + tu]
        };
        for j in cv0..=cv1 {
            for i in cu0..=cu1 {
                let [x, y] = self.corner(i, j);
                ids.push(self.eval(&g, x, y, tile_of(i, j)).0);
            }
        }
        let n_feature = self.config.supersample as usize;
        let n_other = (self.config.supersample_other as usize).min(n_feature);
        let exact_frame = g.board_px.is_some();
        let board_c = rgb_f32(self.config.board_colour);
        // Separable uniformity test over each pixel's 4 × 4 corner neighbourhood (its own
        // corners and one ring): per corner row, whether corners u − 1 ..= u + 2 agree, then
        // whether four consecutive rows agree.
        const MIXED: u16 = u16::MAX;
        let pw = r.u1 - r.u0;
        let mut rowu = std::mem::take(&mut self.rowu);
        rowu.clear();
        rowu.resize(pw * (cv1 - cv0 + 1), MIXED);
        for j in cv0..=cv1 {
            let row = &ids[(j - cv0) * cw..(j - cv0 + 1) * cw];
            let out = &mut rowu[(j - cv0) * pw..(j - cv0 + 1) * pw];
            for (o, u) in out.iter_mut().zip(r.u0..r.u1) {
                let i0 = u.saturating_sub(1).max(cu0) - cu0;
                let i1 = (u + 2).min(cu1) - cu0;
                let first = row[i0];
                if row[i0..=i1].iter().all(|&id| id == first) {
                    *o = first;
                }
            }
        }
        for v in r.v0..r.v1 {
            let j0 = v.saturating_sub(1).max(cv0) - cv0;
            let j1 = (v + 2).min(cv1) - cv0;
            for u in r.u0..r.u1 {
                let pu = u - r.u0;
                let first = rowu[j0 * pw + pu];
                let uniform = first != MIXED && (j0 + 1..=j1).all(|j| rowu[j * pw + pu] == first);
                // Ids in the neighbourhood of an edge pixel: any link, any square.
                let (any_capsule, any_feature) = if uniform {
                    (false, false)
                } else {
                    let i0 = u.saturating_sub(1).max(cu0) - cu0;
                    let i1 = (u + 2).min(cu1) - cu0;
                    (j0..=j1).fold((false, false), |(c, f), j| {
                        ids[j * cw + i0..=j * cw + i1]
                            .iter()
                            .fold((c, f), |(c, f), &id| {
                                (c || id >= CAPSULE, f || (FEATURE..CAPSULE).contains(&id))
                            })
                    })
                };
                let colour = if uniform {
                    stats.uniform_pixels += 1;
                    if first >= CAPSULE {
                        let (c00, c10) = (self.corner(u, v), self.corner(u + 1, v));
                        let (c01, c11) = (self.corner(u, v + 1), self.corner(u + 1, v + 1));
                        let x = 0.25 * (c00[0] + c10[0] + c01[0] + c11[0]);
                        let y = 0.25 * (c00[1] + c10[1] + c01[1] + c11[1]);
                        self.eval(&g, x, y, tile_of(u, v)).1
                    } else {
                        self.colour_of(first, 0.0)
                    }
                } else if exact_frame && !any_capsule {
                    stats.exact_pixels += 1;
                    let (uf, vf) = (u as f64, v as f64);
                    let (x0, x1, y0, y1) = (uf - 0.5, uf + 0.5, vf - 0.5, vf + 0.5);
                    let board_px = g.board_px.as_ref().expect("exact frame");
                    let ab = convex_rect_overlap(board_px, x0, x1, y0, y1) as f32;
                    let mut c = [0.0f32; 3];
                    for ch in 0..3 {
                        c[ch] = bg[ch] + ab * (board_c[ch] - bg[ch]);
                    }
                    for (k, (q, bb)) in g.squares_px.iter().enumerate() {
                        if bb[1] < x0 || bb[0] > x1 || bb[3] < y0 || bb[2] > y1 {
                            continue;
                        }
                        let a = convex_rect_overlap(q, x0, x1, y0, y1) as f32;
                        let f = self.feature_colours[k];
                        for ch in 0..3 {
                            c[ch] += a * (f[ch] - board_c[ch]);
                        }
                    }
                    c
                } else {
                    stats.supersampled_pixels += 1;
                    let mask = tile_of(u, v);
                    let (c00, c10) = (self.corner(u, v), self.corner(u + 1, v));
                    let (c01, c11) = (self.corner(u, v + 1), self.corner(u + 1, v + 1));
                    let n = if any_feature { n_feature } else { n_other };
                    let inv_n2 = 1.0 / (n * n) as f32;
                    let mut acc = [0.0f32; 3];
                    // A sheared n × n grid: every sample has its own column and row of
                    // an n² × n² lattice (n-rooks), so that an edge near the pixel axes is
                    // resolved in 1/n² steps, not 1/n.
                    let n2 = (n * n) as f64;
                    for sj in 0..n {
                        for si in 0..n {
                            let fx = ((si * n + sj) as f64 + 0.5) / n2;
                            let fy = ((sj * n + si) as f64 + 0.5) / n2;
                            let x = (1.0 - fy) * ((1.0 - fx) * c00[0] + fx * c10[0])
                                + fy * ((1.0 - fx) * c01[0] + fx * c11[0]);
                            let y = (1.0 - fy) * ((1.0 - fx) * c00[1] + fx * c10[1])
                                + fy * ((1.0 - fx) * c01[1] + fx * c11[1]);
                            let s = self.eval(&g, x, y, mask).1;
                            for ch in 0..3 {
                                acc[ch] += s[ch];
                            }
                        }
                    }
                    acc.map(|a| a * inv_n2)
                };
                let o = (v * self.w + u) * 3;
                self.buf[o..o + 3].copy_from_slice(&colour);
            }
        }
        self.ids = ids;
        self.rowu = rowu;
        self.last_stats = stats;
        Some(r.grow(self.blur_radius(), self.w, self.h))
    }
}

/// Distance from point c to the segment p0-p1 (2-D).
fn segment_point_distance(p0: [f64; 2], p1: [f64; 2], c: [f64; 2]) -> f64 {
    let (dx, dy) = (p1[0] - p0[0], p1[1] - p0[1]);
    let (qx, qy) = (c[0] - p0[0], c[1] - p0[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        ((qx * dx + qy * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (qx - t * dx).hypot(qy - t * dy)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::ray_capsule;
    use rand::Rng;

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
