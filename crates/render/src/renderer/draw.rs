//! Drawing the frame's geometry into the float buffer, tile by tile: a tile that one surface
//! covers wholly (background, board, a square, the nearest link) is filled without tracing
//! its pixels' neighbourhoods; elsewhere one sample per uniform pixel, exact polygon coverage
//! or n × n samples at edges.

use std::sync::Arc;

use nalgebra::Vector3;

use super::frame::{Capsule, FrameGeometry, Scope};
use super::{
    BACKGROUND, BOARD_BACK, BOARD_FRONT, CAPSULE, FEATURE, PixelRect, RenderStats, Renderer,
    rgb_f32,
};
use crate::SceneState;
use crate::geometry::convex_rect_overlap;

/// Side (px) of the square tiles, aligned to the image, that are classified as a whole.
pub(super) const TILE: usize = 8;

/// Margin (normalised image coordinates: 6·10⁻⁴ px at a focal length of 600 px) by which a
/// tile must clear an outline to be decided without tracing: far above the rounding of the
/// ray-surface tests.
const TILE_CLEARANCE: f64 = 1e-6;

/// Relative margin on the depth order and the inner radius of a capsule, likewise.
const DEPTH_CLEARANCE: f64 = 1e-9;

/// The pixel corners a frame evaluates: the region's corners plus one corner ring, clamped to
/// the image; `cw` corners per row.
struct CornerWindow {
    cu0: usize,
    cu1: usize,
    cv0: usize,
    cv1: usize,
    cw: usize,
}

impl CornerWindow {
    fn around(r: PixelRect, w: usize, h: usize) -> Self {
        let cu0 = r.u0.saturating_sub(1);
        let cu1 = (r.u1 + 1).min(w);
        let cv0 = r.v0.saturating_sub(1);
        let cv1 = (r.v1 + 1).min(h);
        Self {
            cu0,
            cu1,
            cv0,
            cv1,
            cw: cu1 - cu0 + 1,
        }
    }

    /// Columns (relative to the window) of the corners u − 1 ..= u + 2 around pixel column u.
    fn columns_around(&self, u: usize) -> (usize, usize) {
        let i0 = u.saturating_sub(1).max(self.cu0) - self.cu0;
        let i1 = (u + 2).min(self.cu1) - self.cu0;
        (i0, i1)
    }

    /// Rows (relative to the window) of the corners v − 1 ..= v + 2 around pixel row v.
    fn rows_around(&self, v: usize) -> (usize, usize) {
        let j0 = v.saturating_sub(1).max(self.cv0) - self.cv0;
        let j1 = (v + 2).min(self.cv1) - self.cv0;
        (j0, j1)
    }
}

/// The camera's fixed tiling: for each [`TILE`] × [`TILE`] tile, the normalised-coordinate box
/// holding the undistorted rays of all its pixel corners and of the ring of corners around
/// them (what its pixels' neighbourhoods read), or NaN when one of them has none.
#[derive(Clone)]
pub(super) struct TileGrid {
    tiles_u: usize,
    tiles_v: usize,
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
enum TileKind {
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
enum Side {
    Outside,
    Inside,
    Across,
}

/// The side of the box [x0, x1, y0, y1] against the convex quadrilateral `q` (either
/// orientation): outside by separating axes, inside when its four vertices are.
fn box_side(q: &[[f64; 2]; 4], b: &[f64; 4]) -> Side {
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

impl Renderer {
    /// Draws the geometry into the float buffer (no post-processing); returns the region that
    /// differs from the background, grown by the blur radius.
    pub(super) fn draw(&mut self, scene: &SceneState) -> Option<PixelRect> {
        // Back to the background: all of it after the float path's noise, else the last
        // frame's region only (nothing else was written).
        if self.buf_all_dirty {
            self.buf.copy_from_slice(&self.bg_f32);
            self.buf_all_dirty = false;
        } else if let Some(d) = self.buf_dirty.take() {
            let eager = std::mem::take(&mut self.eager);
            for v in d.v0..d.v1 {
                eager.spans(d, v, |a, b| {
                    let span = (v * self.w + a) * 3..(v * self.w + b) * 3;
                    self.buf[span.clone()].copy_from_slice(&self.bg_f32[span]);
                });
            }
            self.eager = eager;
        }
        let dirty = self.draw_region(scene);
        self.buf_dirty = dirty;
        dirty
    }

    /// [`Self::draw`] on a buffer that holds the background.
    fn draw_region(&mut self, scene: &SceneState) -> Option<PixelRect> {
        let g = self.frame_geometry(scene);
        let roi = self.roi(&g);
        self.last_roi = roi;
        let mut stats = RenderStats::default();
        let Some(r) = roi else {
            self.last_stats = stats;
            self.eager = Arc::new(EagerTiles::none(self.w, self.h));
            return None;
        };
        stats.roi_pixels = r.area();
        let cw = CornerWindow::around(r, self.w, self.h);
        let tiles = self.classify_tiles(&g, &cw);
        let mut ids = std::mem::take(&mut self.ids);
        let mut colours = std::mem::take(&mut self.corner_colours);
        self.trace_corners(&g, &cw, &tiles, &mut ids, &mut colours);
        self.corner_colours = colours;
        let mut plain = vec![true; self.tile_grid.tiles_u * self.tile_grid.tiles_v];
        self.shade_region(&g, (r, &cw), &tiles, &ids, &mut stats, &mut plain);
        self.eager = Arc::new(EagerTiles::around(
            &plain,
            self.tile_grid.tiles_u,
            self.blur_radius(),
        ));
        self.ids = ids;
        self.last_stats = stats;
        Some(r.grow(self.blur_radius(), self.w, self.h))
    }

    /// The kind of every tile that holds a corner of the window.
    fn classify_tiles(&self, g: &FrameGeometry, cw: &CornerWindow) -> Tiles {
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

    /// The id (and, on a capsule, the colour) of every corner of the window, row-major:
    /// flat tiles' corners from their kind, a covering capsule's by its ray alone, the rest
    /// traced against every surface.
    fn trace_corners(
        &self,
        g: &FrameGeometry,
        cw: &CornerWindow,
        tiles: &Tiles,
        ids: &mut Vec<u16>,
        colours: &mut Vec<[f32; 3]>,
    ) {
        let n = cw.cw * (cw.cv1 - cw.cv0 + 1);
        ids.clear();
        ids.reserve(n);
        colours.clear();
        colours.reserve(n);
        for j in cw.cv0..=cw.cv1 {
            let mut i = cw.cu0;
            while i <= cw.cu1 {
                // The run of corners owned by one tile (the last column's by the last tile).
                let tu = i.min(self.w - 1) / TILE;
                let end = if (tu + 1) * TILE >= self.w {
                    cw.cu1 + 1
                } else {
                    ((tu + 1) * TILE).min(cw.cu1 + 1)
                };
                match tiles.of(i, j) {
                    TileKind::Flat(id) => {
                        ids.extend(std::iter::repeat_n(id, end - i));
                        colours.extend(std::iter::repeat_n([0.0; 3], end - i));
                    }
                    TileKind::Capsule(k) => {
                        for ii in i..end {
                            let [x, y] = self.corner(ii, j);
                            // The capsule misses only by rounding at a corner it covers:
                            // then the full trace decides it.
                            let (id, colour) = match self.eval_capsule(g, k, x, y) {
                                Some(colour) => (CAPSULE + k as u16, colour),
                                None => self.eval(g, x, y, Scope::ALL),
                            };
                            ids.push(id);
                            colours.push(colour);
                        }
                    }
                    TileKind::Mixed(scope) => {
                        for ii in i..end {
                            let [x, y] = self.corner(ii, j);
                            let (id, colour) = self.eval(g, x, y, scope);
                            ids.push(id);
                            colours.push(colour);
                        }
                    }
                }
                i = end;
            }
        }
    }

    /// The colour of every pixel of region `r` into the float buffer, tile by tile: a tile
    /// whose corner neighbourhood is one surface is filled; otherwise each pixel takes one
    /// sample where its 4 × 4 corner neighbourhood agrees, exact coverage at edges of an exact
    /// frame without capsules nearby, n × n samples otherwise.
    fn shade_region(
        &mut self,
        g: &FrameGeometry,
        (r, cw): (PixelRect, &CornerWindow),
        tiles: &Tiles,
        ids: &[u16],
        stats: &mut RenderStats,
        plain: &mut [bool],
    ) {
        for tv in r.v0 / TILE..=(r.v1 - 1) / TILE {
            for tu in r.u0 / TILE..=(r.u1 - 1) / TILE {
                // Plain background, unless shown to be below.
                plain[tv * self.tile_grid.tiles_u + tu] = false;
                let t = PixelRect {
                    u0: (tu * TILE).max(r.u0),
                    u1: (tu * TILE + TILE).min(r.u1),
                    v0: (tv * TILE).max(r.v0),
                    v1: (tv * TILE + TILE).min(r.v1),
                };
                let kind = tiles.of(t.u0, t.v0);
                let solid = match kind {
                    TileKind::Flat(id) => neighbourhood_is(ids, cw, t, id),
                    TileKind::Capsule(k) => neighbourhood_is(ids, cw, t, CAPSULE + k as u16),
                    TileKind::Mixed(_) => false,
                };
                if !solid {
                    self.shade_pixels(g, cw, t, tiles, ids, stats);
                    continue;
                }
                stats.uniform_pixels += t.area();
                match kind {
                    TileKind::Flat(BACKGROUND) => plain[tv * self.tile_grid.tiles_u + tu] = true,
                    TileKind::Flat(id) => {
                        let colour = self.colour_of(id, 0.0);
                        for v in t.v0..t.v1 {
                            let row =
                                &mut self.buf[(v * self.w + t.u0) * 3..(v * self.w + t.u1) * 3];
                            for px in row.chunks_exact_mut(3) {
                                px.copy_from_slice(&colour);
                            }
                        }
                    }
                    _ => {
                        for v in t.v0..t.v1 {
                            for u in t.u0..t.u1 {
                                let colour = self.link_pixel_colour(cw, u, v);
                                let o = (v * self.w + u) * 3;
                                self.buf[o..o + 3].copy_from_slice(&colour);
                            }
                        }
                    }
                }
            }
        }
    }

    /// A pixel wholly on one link: its shading (smooth over the pixel) is the mean of the
    /// pixel's four corner samples.
    #[inline]
    fn link_pixel_colour(&self, cw: &CornerWindow, u: usize, v: usize) -> [f32; 3] {
        let k = (v - cw.cv0) * cw.cw + (u - cw.cu0);
        let cc = &self.corner_colours;
        let (a, b, c, d) = (cc[k], cc[k + 1], cc[k + cw.cw], cc[k + cw.cw + 1]);
        std::array::from_fn(|ch| 0.25 * (a[ch] + b[ch] + c[ch] + d[ch]))
    }

    /// The pixels of tile `t` one by one (see [`Self::shade_region`]).
    fn shade_pixels(
        &mut self,
        g: &FrameGeometry,
        cw: &CornerWindow,
        t: PixelRect,
        tiles: &Tiles,
        ids: &[u16],
        stats: &mut RenderStats,
    ) {
        let n_feature = self.config.supersample as usize;
        let n_other = (self.config.supersample_other as usize).min(n_feature);
        let exact_frame = g.board_px.is_some();
        let scope = match tiles.of(t.u0, t.v0) {
            TileKind::Mixed(scope) => scope,
            _ => Scope::ALL,
        };
        for v in t.v0..t.v1 {
            let (j0, j1) = cw.rows_around(v);
            for u in t.u0..t.u1 {
                let (i0, i1) = cw.columns_around(u);
                let first = ids[j0 * cw.cw + i0];
                let uniform = (j0..=j1).all(|j| {
                    ids[j * cw.cw + i0..=j * cw.cw + i1]
                        .iter()
                        .all(|&id| id == first)
                });
                if uniform && first == BACKGROUND {
                    // The buffer holds the background already.
                    stats.uniform_pixels += 1;
                    continue;
                }
                let colour = if uniform {
                    stats.uniform_pixels += 1;
                    if first >= CAPSULE {
                        self.link_pixel_colour(cw, u, v)
                    } else {
                        self.colour_of(first, 0.0)
                    }
                } else {
                    // Ids in the neighbourhood of an edge pixel: any link, any square.
                    let (any_capsule, any_feature) = edge_ids(ids, cw, (j0, j1), u);
                    if exact_frame && !any_capsule {
                        stats.exact_pixels += 1;
                        self.exact_coverage_colour(g, u, v)
                    } else {
                        stats.supersampled_pixels += 1;
                        let n = if any_feature { n_feature } else { n_other };
                        self.supersampled_colour(g, u, v, n, scope)
                    }
                };
                let o = (v * self.w + u) * 3;
                self.buf[o..o + 3].copy_from_slice(&colour);
            }
        }
    }

    /// Pixel (u, v) of an exact frame by the areas of the board and of each square that
    /// overlap it.
    fn exact_coverage_colour(&self, g: &FrameGeometry, u: usize, v: usize) -> [f32; 3] {
        let bg = rgb_f32(self.config.background);
        let board_c = rgb_f32(self.config.board_colour);
        let (uf, vf) = (u as f64, v as f64);
        let (x0, x1, y0, y1) = (uf - 0.5, uf + 0.5, vf - 0.5, vf + 0.5);
        let board_px = g.board_px.as_ref().expect("exact frame");
        // Most edge pixels lie wholly on one side of a given outline (the edge passes in their
        // neighbourhood): decided by the separating axes, clipped only when crossed.
        let coverage = |q: &[[f64; 2]; 4]| match box_side(q, &[x0, x1, y0, y1]) {
            Side::Outside => 0.0,
            Side::Inside => 1.0,
            Side::Across => convex_rect_overlap(q, x0, x1, y0, y1) as f32,
        };
        let ab = coverage(board_px);
        let mut c = [0.0f32; 3];
        for ch in 0..3 {
            c[ch] = bg[ch] + ab * (board_c[ch] - bg[ch]);
        }
        for (k, (q, bb)) in g.squares_px.iter().enumerate() {
            if bb[1] < x0 || bb[0] > x1 || bb[3] < y0 || bb[2] > y1 {
                continue;
            }
            let a = coverage(q);
            let f = self.feature_colours[k];
            for ch in 0..3 {
                c[ch] += a * (f[ch] - board_c[ch]);
            }
        }
        c
    }

    /// Pixel (u, v) as the mean of n × n samples of the surfaces in `scope`.
    fn supersampled_colour(
        &self,
        g: &FrameGeometry,
        u: usize,
        v: usize,
        n: usize,
        scope: Scope,
    ) -> [f32; 3] {
        let (c00, c10) = (self.corner(u, v), self.corner(u + 1, v));
        let (c01, c11) = (self.corner(u, v + 1), self.corner(u + 1, v + 1));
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
                let s = self.eval(g, x, y, scope).1;
                for ch in 0..3 {
                    acc[ch] += s[ch];
                }
            }
        }
        acc.map(|a| a * inv_n2)
    }
}

/// The kinds of the tiles holding the window's corners.
struct Tiles {
    tu0: usize,
    tv0: usize,
    nu: usize,
    w: usize,
    h: usize,
    kinds: Vec<TileKind>,
}

impl Tiles {
    /// The kind of the tile holding pixel or corner (u, v) (the last corner row and column
    /// belong to the last tiles).
    #[inline]
    fn of(&self, u: usize, v: usize) -> TileKind {
        let tu = u.min(self.w - 1) / TILE - self.tu0;
        let tv = v.min(self.h - 1) / TILE - self.tv0;
        self.kinds[tv * self.nu + tu]
    }
}

/// Whether every corner that the pixels of `t` read (its corners and one ring, within the
/// window) is `id`: the check that lets a classified tile be filled.
fn neighbourhood_is(ids: &[u16], cw: &CornerWindow, t: PixelRect, id: u16) -> bool {
    let (i0, _) = cw.columns_around(t.u0);
    let (_, i1) = cw.columns_around(t.u1 - 1);
    let (j0, _) = cw.rows_around(t.v0);
    let (_, j1) = cw.rows_around(t.v1 - 1);
    (j0..=j1).all(|j| {
        ids[j * cw.cw + i0..=j * cw.cw + i1]
            .iter()
            .all(|&x| x == id)
    })
}

/// Whether any corner around pixel column `u` in corner rows `j0 ..= j1` is a capsule, and
/// whether any is a square.
fn edge_ids(ids: &[u16], cw: &CornerWindow, (j0, j1): (usize, usize), u: usize) -> (bool, bool) {
    let (i0, i1) = cw.columns_around(u);
    (j0..=j1).fold((false, false), |(c, f), j| {
        ids[j * cw.cw + i0..=j * cw.cw + i1]
            .iter()
            .fold((c, f), |(c, f), &id| {
                (c || id >= CAPSULE, f || (FEATURE..CAPSULE).contains(&id))
            })
    })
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CapsuleOccluder, RenderConfig};
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use vs_vision::{Board, Camera, Distortion};

    fn asset(rel: &str) -> String {
        format!("{}/../../assets/{rel}", env!("CARGO_MANIFEST_DIR"))
    }

    /// A board 0.4-1.2 m in front, turned at random, and 3-8 capsules of 2-6 cm radius
    /// around it (some in front of it, some behind, some crossing the near plane).
    fn random_scene(rng: &mut ChaCha8Rng) -> SceneState {
        let z = rng.random_range(0.4..1.2);
        let at = Vector3::new(
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.15..0.15),
            z,
        );
        let rot = UnitQuaternion::from_euler_angles(
            rng.random_range(-2.0..-1.1),
            rng.random_range(-0.5..0.5),
            rng.random_range(-3.1..3.1),
        );
        let mut point = |zmin: f64| {
            Point3::new(
                rng.random_range(-0.4..0.4),
                rng.random_range(-0.3..0.3),
                rng.random_range(zmin..1.5),
            )
        };
        let n = 3 + (point(0.0).x.abs() * 12.0) as usize;
        let occluders = (0..n)
            .map(|k| CapsuleOccluder {
                a: point(if k == 0 { -0.2 } else { 0.15 }),
                b: point(0.15),
                radius: 0.02 + 0.04 * (k as f64 / n as f64),
                link: None,
            })
            .collect();
        SceneState {
            base_from_camera: Isometry3::identity(),
            base_from_board: Isometry3::from_parts(Translation3::from(at), rot),
            occluders,
        }
    }

    /// Draws `scene` with the tiles classified and with every corner traced: the same float
    /// buffer bit for bit and the same statistics. Returns the share of tiles decided.
    fn same_as_tracing(r: &mut Renderer, scene: &SceneState) -> f64 {
        r.trace_every_tile = false;
        r.draw(scene);
        let (fast, fast_stats) = (r.buf.clone(), r.last_stats());
        let g = r.frame_geometry(scene);
        let decided = r.roi(&g).map_or(0.0, |roi| {
            let cw = CornerWindow::around(roi, r.w, r.h);
            let t = r.classify_tiles(&g, &cw);
            let n = t
                .kinds
                .iter()
                .filter(|k| !matches!(k, TileKind::Mixed(_)))
                .count();
            n as f64 / t.kinds.len() as f64
        });
        r.trace_every_tile = true;
        r.draw(scene);
        assert_eq!(r.last_stats(), fast_stats);
        let diff = r
            .buf
            .iter()
            .zip(&fast)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(diff, 0, "{diff} values differ from the traced frame");
        decided
    }

    #[test]
    fn classified_tiles_draw_what_tracing_draws() {
        let board = Board::from_toml_file(asset("boards/colour_board.toml")).unwrap();
        let pinhole = Camera::from_toml_file(asset("cameras/c920.toml")).unwrap();
        let mut distorted = Camera::from_toml_file(asset("cameras/c310.toml")).unwrap();
        distorted.distortion = Some(Distortion {
            k1: -0.05,
            k2: 0.01,
            p1: 0.001,
            p2: -0.0005,
            k3: 0.0,
        });
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        for camera in [pinhole, distorted] {
            let mut r = Renderer::new(&camera, &board, RenderConfig::default(), 1).unwrap();
            let mut decided = Vec::new();
            for _ in 0..40 {
                decided.push(same_as_tracing(&mut r, &random_scene(&mut rng)));
            }
            let mean = decided.iter().sum::<f64>() / decided.len() as f64;
            eprintln!(
                "{}: tiles decided without tracing {:.0} %",
                camera.name,
                100.0 * mean
            );
            assert!(mean > 0.5, "only {mean} of the tiles decided");
        }
    }
}
