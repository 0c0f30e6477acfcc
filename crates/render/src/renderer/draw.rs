//! Drawing the frame's geometry into the float buffer: one sample per uniform pixel, exact
//! polygon coverage or n × n samples at edges.

use super::frame::FrameGeometry;
use super::{
    BACKGROUND, BOARD_BACK, BOARD_FRONT, CAPSULE, FEATURE, PixelRect, RenderStats, Renderer,
    rgb_f32,
};
use crate::SceneState;
use crate::geometry::convex_rect_overlap;

/// Side of the square tiles of pixels that share one mask of the capsules that may show.
const TILE: usize = 16;
/// A corner-row entry whose corners do not all agree.
const MIXED: u16 = u16::MAX;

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

/// Which capsules may show in each [`TILE`] × [`TILE`] tile of the region (bit k: capsule k;
/// all bits set for a tile whose corners are all undefined, or when there are no capsules).
struct TileMasks {
    r: PixelRect,
    tiles_u: usize,
    mask: Vec<u64>,
}

impl TileMasks {
    /// The index of the tile holding pixel or corner (u, v), clamped to the region.
    #[inline]
    fn index(&self, u: usize, v: usize) -> usize {
        let r = self.r;
        let tu = (u.clamp(r.u0, r.u1 - 1) - r.u0) / TILE;
        let tv = (v.clamp(r.v0, r.v1 - 1) - r.v0) / TILE;
        tv * self.tiles_u + tu
    }

    /// The mask of the tile holding pixel or corner (u, v), clamped to the region.
    fn of(&self, u: usize, v: usize) -> u64 {
        self.mask[self.index(u, v)]
    }

    /// The pixel-coordinate box holding every corner whose tile is `k` (the ring corners of
    /// the region's edge tiles included): [x0, x1, y0, y1].
    fn corner_box(&self, k: usize) -> [f64; 4] {
        let (tu, tv) = (k % self.tiles_u, k / self.tiles_u);
        let r = self.r;
        let (pu0, pv0) = (r.u0 + tu * TILE, r.v0 + tv * TILE);
        let (pu1, pv1) = ((pu0 + TILE).min(r.u1), (pv0 + TILE).min(r.v1));
        // Corner (i, j) sits at (i − ½, j − ½); edge tiles also hold the ring i = u0 − 1 and
        // i = u1 + 1: one pixel either side covers both.
        [
            pu0 as f64 - 1.5,
            pu1 as f64 + 1.5,
            pv0 as f64 - 1.5,
            pv1 as f64 + 1.5,
        ]
    }
}

/// Distance (px) by which a tile's corner box must clear an outline for the tile to be
/// decided without tracing its corners: far above the rounding of the polygon clipping.
const TILE_CLEARANCE_PX: f64 = 0.01;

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
            for v in d.v0..d.v1 {
                let span = (v * self.w + d.u0) * 3..(v * self.w + d.u1) * 3;
                self.buf[span.clone()].copy_from_slice(&self.bg_f32[span]);
            }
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
            return None;
        };
        stats.roi_pixels = r.area();
        let cw = CornerWindow::around(r, self.w, self.h);
        let mut ids = std::mem::take(&mut self.ids);
        ids.clear();
        ids.reserve(cw.cw * (cw.cv1 - cw.cv0 + 1));
        let tiles = self.capsule_tiles(&g, r, &cw);
        let known = self.known_tiles(&g, &tiles);
        let mut shades = std::mem::take(&mut self.corner_colours);
        shades.clear();
        shades.reserve(ids.capacity());
        for j in cw.cv0..=cw.cv1 {
            for i in cw.cu0..=cw.cu1 {
                let (id, colour) = match known[tiles.index(i, j)] {
                    Some(id) => (id, [0.0; 3]),
                    None => {
                        let [x, y] = self.corner(i, j);
                        self.eval(&g, x, y, tiles.of(i, j))
                    }
                };
                ids.push(id);
                shades.push(colour);
            }
        }
        self.corner_colours = shades;
        let mut rowu = std::mem::take(&mut self.rowu);
        uniform_corner_rows(&ids, r, &cw, &mut rowu);
        self.shade_region(&g, (r, &cw), &tiles, (&ids, &rowu), &mut stats);
        self.ids = ids;
        self.rowu = rowu;
        self.last_stats = stats;
        Some(r.grow(self.blur_radius(), self.w, self.h))
    }

    /// The surface every corner of a tile sees when that follows from the exact outlines
    /// alone (`None`: trace its corners): a tile no capsule can reach whose corners all lie
    /// off the board polygon sees the background; one whose corners all lie on the board and
    /// off every square sees the board. Only for exact frames (no distortion, the board in
    /// front), where the outlines are the projected polygons the rays would find.
    fn known_tiles(&self, g: &FrameGeometry, tiles: &TileMasks) -> Vec<Option<u16>> {
        let mut known = vec![None; tiles.mask.len()];
        let (Some(board), Some(front)) = (g.board_px.as_ref(), g.front()) else {
            return known;
        };
        let board_id = if front { BOARD_FRONT } else { BOARD_BACK };
        for (k, out) in known.iter_mut().enumerate() {
            if !g.capsules.is_empty() && tiles.mask[k] != 0 {
                continue;
            }
            let e = TILE_CLEARANCE_PX;
            let [x0, x1, y0, y1] = tiles.corner_box(k);
            let (x0, x1, y0, y1) = (x0 - e, x1 + e, y0 - e, y1 + e);
            let overlap = convex_rect_overlap(board, x0, x1, y0, y1);
            if overlap == 0.0 {
                *out = Some(BACKGROUND);
                continue;
            }
            let area = (x1 - x0) * (y1 - y0);
            let clear_of_squares = g
                .squares_px
                .iter()
                .all(|(_, bb)| bb[1] < x0 || bb[0] > x1 || bb[3] < y0 || bb[2] > y1);
            if overlap >= area * (1.0 - 1e-9) && clear_of_squares {
                *out = Some(board_id);
            }
        }
        known
    }

    /// Which capsules may show in each 16 × 16 tile of pixels: those whose stadium comes
    /// within reach of the circle around the tile's corners (normalised coordinates).
    fn capsule_tiles(&self, g: &FrameGeometry, r: PixelRect, cw: &CornerWindow) -> TileMasks {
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
                    for j in pv0.saturating_sub(1).max(cw.cv0)..=(pv1 + 1).min(cw.cv1) {
                        for i in pu0.saturating_sub(1).max(cw.cu0)..=(pu1 + 1).min(cw.cu1) {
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
        TileMasks {
            r,
            tiles_u,
            mask: tile_mask,
        }
    }

    /// The colour of every pixel of region `r` into the float buffer: one sample where the
    /// pixel's 4 × 4 corner neighbourhood agrees, exact coverage at edges of an exact frame
    /// without capsules nearby, n × n samples otherwise.
    fn shade_region(
        &mut self,
        g: &FrameGeometry,
        (r, cw): (PixelRect, &CornerWindow),
        tiles: &TileMasks,
        (ids, rowu): (&[u16], &[u16]),
        stats: &mut RenderStats,
    ) {
        let n_feature = self.config.supersample as usize;
        let n_other = (self.config.supersample_other as usize).min(n_feature);
        let exact_frame = g.board_px.is_some();
        let pw = r.u1 - r.u0;
        for v in r.v0..r.v1 {
            let (j0, j1) = cw.rows_around(v);
            for u in r.u0..r.u1 {
                let pu = u - r.u0;
                let first = rowu[j0 * pw + pu];
                let uniform = first != MIXED && (j0 + 1..=j1).all(|j| rowu[j * pw + pu] == first);
                if uniform && first == BACKGROUND {
                    // The buffer holds the background already.
                    stats.uniform_pixels += 1;
                    continue;
                }
                let colour = if uniform {
                    stats.uniform_pixels += 1;
                    if first >= CAPSULE {
                        // Wholly on one link: its shading (smooth over the pixel) is the mean
                        // of the pixel's four corner samples.
                        let k = (v - cw.cv0) * cw.cw + (u - cw.cu0);
                        let cc = &self.corner_colours;
                        let (a, b, c, d) = (cc[k], cc[k + 1], cc[k + cw.cw], cc[k + cw.cw + 1]);
                        std::array::from_fn(|ch| 0.25 * (a[ch] + b[ch] + c[ch] + d[ch]))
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
                        self.supersampled_colour(g, u, v, n, tiles.of(u, v))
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
    }

    /// Pixel (u, v) as the mean of n × n samples, the capsules limited to `mask`.
    fn supersampled_colour(
        &self,
        g: &FrameGeometry,
        u: usize,
        v: usize,
        n: usize,
        mask: u64,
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
                let s = self.eval(g, x, y, mask).1;
                for ch in 0..3 {
                    acc[ch] += s[ch];
                }
            }
        }
        acc.map(|a| a * inv_n2)
    }
}

/// First half of the separable uniformity test over each pixel's 4 × 4 corner neighbourhood
/// (its own corners and one ring): per corner row, whether corners u − 1 ..= u + 2 agree (their
/// id) or not ([`MIXED`]); the second half asks whether four consecutive rows agree.
fn uniform_corner_rows(ids: &[u16], r: PixelRect, cw: &CornerWindow, rowu: &mut Vec<u16>) {
    let pw = r.u1 - r.u0;
    rowu.clear();
    rowu.resize(pw * (cw.cv1 - cw.cv0 + 1), MIXED);
    for j in cw.cv0..=cw.cv1 {
        let row = &ids[(j - cw.cv0) * cw.cw..(j - cw.cv0 + 1) * cw.cw];
        let out = &mut rowu[(j - cw.cv0) * pw..(j - cw.cv0 + 1) * pw];
        for (o, u) in out.iter_mut().zip(r.u0..r.u1) {
            let (i0, i1) = cw.columns_around(u);
            let first = row[i0];
            if row[i0..=i1].iter().all(|&id| id == first) {
                *o = first;
            }
        }
    }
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
    (qx - t * dx).hypot(qy - t * dy)
}
