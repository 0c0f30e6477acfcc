//! The image's tiles: the camera's fixed tiling ([`TileGrid`]), the tiles a frame draws itself
//! ([`EagerTiles`]), and the classification of a tile from the outlines alone ([`TileKind`]:
//! one flat surface, the nearest capsule, or mixed), which lets the drawing fill a whole tile
//! without tracing its pixels' neighbourhoods.

use nalgebra::Vector3;

use super::draw::CornerWindow;
use super::frame::{Capsule, FrameGeometry, Scope};
use super::{BACKGROUND, BOARD_BACK, BOARD_FRONT, FEATURE, PixelRect, Renderer};

/// Side (px) of the square tiles, aligned to the image, that are classified as a whole.
pub(super) const TILE: usize = 8;

/// Margin (normalised image coordinates: 6·10⁻⁴ px at a focal length of 600 px) by which a
/// tile must clear an outline to be decided without tracing: far above the rounding of the
/// ray-surface tests.
const TILE_CLEARANCE: f64 = 1e-6;

/// Relative margin on the depth order and the inner radius of a capsule, likewise.
const DEPTH_CLEARANCE: f64 = 1e-9;

/// The camera's fixed tiling: for each [`TILE`] × [`TILE`] tile, the normalised-coordinate box
/// holding the undistorted rays of all its pixel corners and of the ring of corners around
/// them (what its pixels' neighbourhoods read), or NaN when one of them has none.
#[derive(Clone)]
pub(super) struct TileGrid {
    pub(super) tiles_u: usize,
    pub(super) tiles_v: usize,
    boxes: Vec<[f64; 4]>,
}

impl TileGrid {
    /// The tiling of a `w` × `h` camera from its corner grid ((w + 1) × (h + 1), row-major).
    pub(super) fn new(grid: &[[f64; 2]], w: usize, h: usize) -> Self {
        let (tiles_u, tiles_v) = (w.div_ceil(TILE), h.div_ceil(TILE));
        let mut boxes = Vec::with_capacity(tiles_u * tiles_v);
        for tv in 0..tiles_v {
            for tu in 0..tiles_u {
                let (pu0, pv0) = (tu * TILE, tv * TILE);
                let (pu1, pv1) = ((pu0 + TILE).min(w), (pv0 + TILE).min(h));
                let mut bb = [
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                ];
                'corners: for j in pv0.saturating_sub(1)..=(pv1 + 1).min(h) {
                    for i in pu0.saturating_sub(1)..=(pu1 + 1).min(w) {
                        let [x, y] = grid[j * (w + 1) + i];
                        if x.is_nan() {
                            bb = [f64::NAN; 4];
                            break 'corners;
                        }
                        bb = [bb[0].min(x), bb[1].max(x), bb[2].min(y), bb[3].max(y)];
                    }
                }
                boxes.push(bb);
            }
        }
        Self {
            tiles_u,
            tiles_v,
            boxes,
        }
    }
}

/// The tiles whose pixels a frame draws, blurs and noises itself: those within the blur's
/// reach of a tile that is not plain background. The rest of the image (plain background
/// tiles with plain background around them, whose blur is the background itself) is left to
/// the frame's [`super::BackgroundFill`].
#[derive(Clone, Debug, Default)]
pub(super) struct EagerTiles {
    tiles_u: usize,
    eager: Vec<bool>,
}

impl EagerTiles {
    /// No tile drawn.
    pub(super) fn none(w: usize, h: usize) -> Self {
        let tiles_u = w.div_ceil(TILE);
        Self {
            tiles_u,
            eager: vec![false; tiles_u * h.div_ceil(TILE)],
        }
    }

    /// The tiles within `reach` px (the blur radius) of a tile that is not `plain`.
    pub(super) fn around(plain: &[bool], tiles_u: usize, reach: usize) -> Self {
        let tiles_v = plain.len() / tiles_u.max(1);
        let k = reach.div_ceil(TILE);
        let mut eager = vec![false; plain.len()];
        for tv in 0..tiles_v {
            for tu in 0..tiles_u {
                if plain[tv * tiles_u + tu] {
                    continue;
                }
                for nv in tv.saturating_sub(k)..(tv + k + 1).min(tiles_v) {
                    let row = &mut eager[nv * tiles_u..(nv + 1) * tiles_u];
                    row[tu.saturating_sub(k)..(tu + k + 1).min(tiles_u)].fill(true);
                }
            }
        }
        Self { tiles_u, eager }
    }

    /// Whether tile `t` (row-major) is drawn by the frame itself.
    #[inline]
    pub(super) fn is(&self, t: usize) -> bool {
        self.eager.get(t).copied().unwrap_or(false)
    }

    /// Calls `f(u0, u1)` for each run of pixels of row `v` inside `r` that lies in eager
    /// tiles.
    #[inline]
    pub(super) fn spans(&self, r: PixelRect, v: usize, mut f: impl FnMut(usize, usize)) {
        if !(r.v0..r.v1).contains(&v) || self.eager.is_empty() {
            return;
        }
        let row = &self.eager[(v / TILE) * self.tiles_u..(v / TILE + 1) * self.tiles_u];
        let next = |u: usize| ((u / TILE + 1) * TILE).min(r.u1);
        let mut u = r.u0;
        while u < r.u1 {
            if !row[u / TILE] {
                u = next(u);
                continue;
            }
            let start = u;
            while u < r.u1 && row[u / TILE] {
                u = next(u);
            }
            f(start, u);
        }
    }
}

/// What a tile's corners (its ring included) see, as far as the outlines decide it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum TileKind {
    /// One surface without shading (background, board, a square) at every corner.
    Flat(u16),
    /// Capsule j, nearer than any other surface, at every corner.
    Capsule(usize),
    /// Trace each corner against the surfaces in the scope.
    Mixed(Scope),
}

/// The rays through a normalised box: the unit ray of its centre, the cosine and sine of the
/// widest angle from it to a ray of the box (at a vertex: the rays within an angle of one
/// direction meet the image plane in a convex region), and the vertices' unit rays.
struct RayCone {
    d: Vector3<f64>,
    cos_a: f64,
    sin_a: f64,
    vertices: [[f64; 3]; 4],
}

impl RayCone {
    fn of_box(b: &[f64; 4]) -> Self {
        let unit = |x: f64, y: f64| Vector3::new(x, y, 1.0).normalize();
        let d = unit(0.5 * (b[0] + b[1]), 0.5 * (b[2] + b[3]));
        let v = [
            unit(b[0], b[2]),
            unit(b[1], b[2]),
            unit(b[1], b[3]),
            unit(b[0], b[3]),
        ];
        let cos_a = v.iter().map(|u| u.dot(&d)).fold(1.0f64, f64::min);
        Self {
            d,
            cos_a,
            sin_a: (1.0 - cos_a * cos_a).max(0.0).sqrt(),
            vertices: v.map(|u| [u.x, u.y, u.z]),
        }
    }

    /// Whether no ray of the cone comes within the capsule's radius of its axis. A ray at
    /// angle θ' ≥ θ − α from axis point c passes at |c| sin θ' ≥ |c| sin(θ − α) =
    /// D cos α − P sin α from it (D, P: c's distance from and projection on the centre ray),
    /// convex along the axis: its least value, at an end or where its derivative vanishes
    /// (closed form), must exceed r.
    fn misses(&self, cap: &Capsule) -> bool {
        let ba = cap.b - cap.a;
        let (ad, bd) = (cap.a.cross(&self.d), ba.cross(&self.d));
        let (p0, p1) = (cap.a.dot(&self.d), ba.dot(&self.d));
        let f = |t: f64| (ad + bd * t).norm() * self.cos_a - (p0 + p1 * t) * self.sin_a;
        let mut least = f(0.0).min(f(1.0));
        let bb = bd.norm_squared();
        if bb > 0.0 {
            // |ad + t bd| = |bd| √((t − t0)² + δ²).
            let t0 = -ad.dot(&bd) / bb;
            least = least.min(f(t0.clamp(0.0, 1.0)));
            let delta = ((ad.norm_squared() - ad.dot(&bd).powi(2) / bb).max(0.0) / bb).sqrt();
            let rho = p1 * self.sin_a / (self.cos_a * bb.sqrt());
            if rho.abs() < 1.0 && delta > 0.0 {
                let t = t0 + rho * delta / (1.0 - rho * rho).sqrt();
                least = least.min(f(t.clamp(0.0, 1.0)));
            }
        }
        least > cap.r * (1.0 + DEPTH_CLEARANCE) + TILE_CLEARANCE * 1e-3
    }
}

/// Where a tile's box lies against a convex outline.
#[derive(Clone, Copy, PartialEq)]
pub(super) enum Side {
    Outside,
    Inside,
    Across,
}

/// The side of the box [x0, x1, y0, y1] against the convex quadrilateral `q` (either
/// orientation): outside by separating axes, inside when its four vertices are.
pub(super) fn box_side(q: &[[f64; 2]; 4], b: &[f64; 4]) -> Side {
    let (qx0, qx1) = q
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[0]), hi.max(p[0]))
        });
    let (qy0, qy1) = q
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[1]), hi.max(p[1]))
        });
    if qx1 < b[0] || qx0 > b[1] || qy1 < b[2] || qy0 > b[3] {
        return Side::Outside;
    }
    let area2: f64 = (0..4)
        .map(|i| {
            let (p, r) = (q[i], q[(i + 1) % 4]);
            p[0] * r[1] - r[0] * p[1]
        })
        .sum();
    if !(area2.is_finite() && area2 != 0.0) {
        return Side::Across;
    }
    let s = area2.signum();
    let vertices = [[b[0], b[2]], [b[1], b[2]], [b[1], b[3]], [b[0], b[3]]];
    let mut all_inside = true;
    for i in 0..4 {
        let (p, r) = (q[i], q[(i + 1) % 4]);
        // > 0: on the outer side of edge p → r.
        let out =
            |v: &[f64; 2]| s * ((r[0] - p[0]) * (p[1] - v[1]) - (r[1] - p[1]) * (p[0] - v[0]));
        let o = vertices.map(|v| out(&v));
        if o.iter().all(|&d| d > 0.0) {
            return Side::Outside;
        }
        all_inside &= o.iter().all(|&d| d < 0.0);
    }
    if all_inside {
        Side::Inside
    } else {
        Side::Across
    }
}

// The per-tile pixel masks are 64 bits.
const _: () = assert!(TILE == 8);

/// The bits of the pixels of `part` (inside tile (tu, tv)) in its tile's mask.
#[inline]
pub(super) fn tile_mask(part: PixelRect, tu: usize, tv: usize) -> u64 {
    let (a, b) = (part.u0 - tu * TILE, part.u1 - tu * TILE);
    let row = ((1u64 << (b - a)) - 1) << a;
    (part.v0..part.v1).fold(0, |m, v| m | row << (TILE * (v - tv * TILE)))
}

/// The kinds of the tiles holding the window's corners.
pub(super) struct Tiles {
    tu0: usize,
    tv0: usize,
    nu: usize,
    w: usize,
    h: usize,
    pub(super) kinds: Vec<TileKind>,
}

impl Tiles {
    /// The kind of the tile holding pixel or corner (u, v) (the last corner row and column
    /// belong to the last tiles).
    #[inline]
    pub(super) fn of(&self, u: usize, v: usize) -> TileKind {
        let tu = u.min(self.w - 1) / TILE - self.tu0;
        let tv = v.min(self.h - 1) / TILE - self.tv0;
        self.kinds[tv * self.nu + tu]
    }
}

impl Renderer {
    /// The pixels of tile `t` (row-major index), clipped to the image.
    pub(super) fn tile_rect(&self, t: usize) -> PixelRect {
        let (tu, tv) = (t % self.tile_grid.tiles_u, t / self.tile_grid.tiles_u);
        PixelRect {
            u0: tu * TILE,
            u1: (tu * TILE + TILE).min(self.w),
            v0: tv * TILE,
            v1: (tv * TILE + TILE).min(self.h),
        }
    }

    /// Calls `f(index, tu, tv, part)` for each tile that `r` meets, with the part of `r` in it.
    pub(super) fn for_tiles(
        &self,
        r: PixelRect,
        mut f: impl FnMut(usize, usize, usize, PixelRect),
    ) {
        for tv in r.v0 / TILE..=(r.v1 - 1) / TILE {
            for tu in r.u0 / TILE..=(r.u1 - 1) / TILE {
                let t = tv * self.tile_grid.tiles_u + tu;
                if let Some(part) = self.tile_rect(t).intersect(r) {
                    f(t, tu, tv, part);
                }
            }
        }
    }

    /// The kind of every tile that holds a corner of the window.
    pub(super) fn classify_tiles(&self, g: &FrameGeometry, cw: &CornerWindow) -> Tiles {
        let tu0 = cw.cu0 / TILE;
        let tu1 = cw.cu1.min(self.w - 1) / TILE;
        let tv0 = cw.cv0 / TILE;
        let tv1 = cw.cv1.min(self.h - 1) / TILE;
        let nu = tu1 - tu0 + 1;
        let mut kinds = Vec::with_capacity(nu * (tv1 - tv0 + 1));
        for tv in tv0..=tv1 {
            for tu in tu0..=tu1 {
                #[cfg(test)]
                if self.trace_every_tile {
                    kinds.push(TileKind::Mixed(Scope::ALL));
                    continue;
                }
                let b = self.tile_grid.boxes[tv * self.tile_grid.tiles_u + tu];
                kinds.push(self.classify(g, b));
            }
        }
        Tiles {
            tu0,
            tv0,
            nu,
            w: self.w,
            h: self.h,
            kinds,
        }
    }

    /// What the corners in the normalised box `b` see, from the outlines alone: a capsule
    /// that no ray of the box's cone comes near, one whose image (convex) holds the box's
    /// four vertices, the board's and squares' projected polygons, and the depth bounds.
    fn classify(&self, g: &FrameGeometry, b: [f64; 4]) -> TileKind {
        if b[0].is_nan() {
            return TileKind::Mixed(Scope::ALL);
        }
        let e = TILE_CLEARANCE;
        let b = [b[0] - e, b[1] + e, b[2] - e, b[3] + e];
        let c = [0.5 * (b[0] + b[1]), 0.5 * (b[2] + b[3])];
        let (bw, bh) = (b[1] - b[0], b[3] - b[2]);
        let half = 0.5 * (bw * bw + bh * bh).sqrt();
        let mut cone: Option<RayCone> = None;
        let mut mask = 0u64;
        let mut near = Vec::new();
        let mut covering: Option<usize> = None;
        for (k, cap) in g.capsules.iter().enumerate() {
            let covers = match cap.stadium {
                None => false,
                Some((p0, p1, rho)) => {
                    if segment_point_distance(p0, p1, c) > rho + half {
                        continue;
                    }
                    let cone = cone.get_or_insert_with(|| RayCone::of_box(&b));
                    if cone.misses(cap) {
                        continue;
                    }
                    cone.vertices.iter().all(|u| cap.k.hit(*u).is_some())
                }
            };
            near.push(k);
            if k < 64 {
                mask |= 1 << k;
            }
            if covers && covering.is_none_or(|j| cap.z_far < g.capsules[j].z_far) {
                covering = Some(k);
            }
        }
        let board = match (&g.plane, &g.board_norm) {
            (None, _) => Side::Outside,
            (Some(_), None) => Side::Across,
            (Some(_), Some(q)) => box_side(q, &b),
        };
        if near.is_empty() {
            return match board {
                Side::Outside => TileKind::Flat(BACKGROUND),
                Side::Across => TileKind::Mixed(Scope {
                    capsules: 0,
                    board: true,
                }),
                Side::Inside => self.flat_board(g, &b),
            };
        }
        if let Some(j) = covering {
            let zf = g.capsules[j].z_far * (1.0 + DEPTH_CLEARANCE);
            let nearest = near.iter().all(|&k| k == j || g.capsules[k].z_near > zf);
            if nearest && (board == Side::Outside || g.board_z_near > zf) {
                return TileKind::Capsule(j);
            }
        }
        TileKind::Mixed(Scope {
            capsules: mask,
            board: board != Side::Outside,
        })
    }

    /// A box wholly on the board (no capsule near): the board, one square, or mixed.
    fn flat_board(&self, g: &FrameGeometry, b: &[f64; 4]) -> TileKind {
        let front = g.front().unwrap_or(true);
        let mut kind = TileKind::Flat(if front { BOARD_FRONT } else { BOARD_BACK });
        for (k, q) in g.squares_norm.iter().enumerate() {
            match box_side(q, b) {
                Side::Outside => {}
                Side::Inside if kind == TileKind::Flat(BOARD_FRONT) => {
                    kind = TileKind::Flat(FEATURE + k as u16);
                }
                _ => {
                    return TileKind::Mixed(Scope {
                        capsules: 0,
                        board: true,
                    });
                }
            }
        }
        kind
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
    let (ex, ey) = (qx - t * dx, qy - t * dy);
    (ex * ex + ey * ey).sqrt()
}
