//! Drawing the frame's geometry into the float buffer, tile by tile and on demand: a tile that
//! one surface covers wholly (background, board, a square, the nearest link: classified in
//! [`super::tiles`]) is filled without tracing its pixels' neighbourhoods; elsewhere one sample
//! per uniform pixel, exact polygon coverage or n × n samples at edges. The pixel corners are
//! traced, and the pixels shaded, only as the regions asked for need them; every value is the
//! same whatever is asked first.

use std::sync::Arc;

use super::frame::{FrameGeometry, Scope};
use super::tiles::{EagerTiles, Side, TILE, TileKind, Tiles, box_side, tile_mask};
use super::{BACKGROUND, CAPSULE, FEATURE, PixelRect, RenderStats, Renderer, rgb_f32};
use crate::SceneState;
use crate::geometry::convex_rect_overlap;

/// The pixel corners a frame evaluates: the region's corners plus one corner ring, clamped to
/// the image; `cw` corners per row.
pub(super) struct CornerWindow {
    pub(super) cu0: usize,
    pub(super) cu1: usize,
    pub(super) cv0: usize,
    pub(super) cv1: usize,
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

/// A frame being drawn: its geometry and tiles, set at its start, and what of it has been
/// traced, shaded and finished, filled in as regions are asked for (the buffers are reused
/// from frame to frame).
#[derive(Default)]
pub(super) struct Frame {
    /// The geometry and tiles; `None`: nothing in view but the background.
    view: Option<View>,
    corners: Corners,
    /// Per tile of the image, one bit per pixel (8 · (v mod 8) + u mod 8): shaded into the
    /// float buffer, and finished (blurred and noised) into the 8-bit image.
    shaded: Vec<u64>,
    pub(super) finished: Vec<u64>,
    /// The tiles with shaded pixels (back to the background before the next frame).
    touched: Vec<usize>,
    /// The tiles the frame draws itself (the rest: plain background).
    pub(super) eager: Arc<EagerTiles>,
    /// The noise stream at the frame's start (its uniforms are read from there).
    pub(super) rng: Option<rand_chacha::ChaCha8Rng>,
    pub(super) start: u128,
    /// Begun by [`Renderer::begin_frame`] (the float path's frames are not finished by region).
    pub(super) begun: bool,
}

impl Frame {
    /// The region that may differ from plain background (`None`: nothing drawn).
    pub(super) fn dirty(&self) -> Option<PixelRect> {
        self.view.as_ref().map(|v| v.dirty)
    }

    /// The region the surfaces can cover.
    pub(super) fn region(&self) -> Option<PixelRect> {
        self.view.as_ref().map(|v| v.r)
    }
}

/// The fixed part of a frame.
struct View {
    g: FrameGeometry,
    /// The region the surfaces can cover, and it grown by the blur's reach.
    r: PixelRect,
    dirty: PixelRect,
    cw: CornerWindow,
    tiles: Tiles,
}

/// The corners of the window traced so far: what each sees (its surface id and, on a link,
/// its colour), row-major over the window.
#[derive(Default)]
struct Corners {
    traced: Vec<bool>,
    ids: Vec<u16>,
    colours: Vec<[f32; 3]>,
}

impl Renderer {
    /// Starts the frame of `scene`: the float buffer back to the background, the frame's
    /// geometry, its region and its tiles' kinds; nothing traced or shaded yet. The tiles that
    /// are plain background (classified so from the outlines, see [`Self::classify`]) and
    /// whose neighbours within the blur's reach are too are left to the background.
    pub(super) fn start_frame(&mut self, scene: &SceneState) {
        let (w, h) = (self.w, self.h);
        let mut f = std::mem::take(&mut self.frame);
        if self.buf.len() != w * h * 3 || self.buf_all_dirty {
            self.buf.clear();
            self.buf.extend_from_slice(&self.bg_f32);
            self.buf_all_dirty = false;
        } else {
            for &t in &f.touched {
                let r = self.tile_rect(t);
                for v in r.v0..r.v1 {
                    let span = (v * w + r.u0) * 3..(v * w + r.u1) * 3;
                    self.buf[span.clone()].copy_from_slice(&self.bg_f32[span]);
                }
            }
        }
        f.touched.clear();
        (f.begun, f.rng) = (false, None);
        let g = self.frame_geometry(scene);
        let roi = self.roi(&g);
        self.last_roi = roi;
        self.last_stats = RenderStats::default();
        let n_tiles = self.tile_grid.tiles_u * self.tile_grid.tiles_v;
        for m in [&mut f.shaded, &mut f.finished] {
            m.clear();
            m.resize(n_tiles, 0);
        }
        let Some(r) = roi else {
            f.view = None;
            f.eager = Arc::new(EagerTiles::none(w, h));
            self.frame = f;
            return;
        };
        self.last_stats.roi_pixels = r.area();
        let cw = CornerWindow::around(r, w, h);
        let tiles = self.classify_tiles(&g, &cw);
        let n = cw.cw * (cw.cv1 - cw.cv0 + 1);
        let c = &mut f.corners;
        c.traced.clear();
        c.traced.resize(n, false);
        c.ids.resize(n, BACKGROUND);
        c.colours.resize(n, [0.0; 3]);
        let mut plain = vec![true; n_tiles];
        self.for_tiles(r, |t, _, _, part| {
            plain[t] = tiles.of(part.u0, part.v0) == TileKind::Flat(BACKGROUND);
        });
        let rad = self.blur_radius();
        f.eager = Arc::new(EagerTiles::around(&plain, self.tile_grid.tiles_u, rad));
        f.view = Some(View {
            g,
            r,
            dirty: r.grow(rad, w, h),
            cw,
            tiles,
        });
        self.frame = f;
    }

    /// Draws the whole frame into the float buffer (no post-processing).
    pub(super) fn draw(&mut self, scene: &SceneState) {
        self.start_frame(scene);
        let mut f = std::mem::take(&mut self.frame);
        if let Some(r) = f.region() {
            self.shade_rect(&mut f, r);
        }
        self.frame = f;
    }

    /// Shades the pixels of `s` (inside the frame's region) that are not shaded yet into the
    /// float buffer, tile by tile, row run by row run: a tile of one flat surface is filled,
    /// one on a link takes its corners' shading, a mixed one is resolved pixel by pixel (one
    /// sample where its 4 × 4 corner neighbourhood agrees, exact coverage at edges of an exact
    /// frame without links nearby, n × n samples otherwise). The corners are traced as the
    /// pixels need them.
    pub(super) fn shade_rect(&mut self, f: &mut Frame, s: PixelRect) {
        let Frame {
            view: Some(view),
            corners,
            shaded,
            touched,
            ..
        } = f
        else {
            return;
        };
        let mut buf = std::mem::take(&mut self.buf);
        let mut stats = self.last_stats;
        self.for_tiles(s, |t, tu, tv, part| {
            let bits = tile_mask(part, tu, tv) & !shaded[t];
            if bits == 0 {
                return;
            }
            if shaded[t] == 0 {
                touched.push(t);
            }
            shaded[t] |= bits;
            let kind = view.tiles.of(part.u0, part.v0);
            for v in part.v0..part.v1 {
                let mut m = ((bits >> (TILE * (v - tv * TILE))) & 0xff) as u32;
                while m != 0 {
                    let a = m.trailing_zeros();
                    let len = (!(m >> a)).trailing_zeros();
                    m &= !(((1u32 << len) - 1) << a);
                    let u0 = tu * TILE + a as usize;
                    let seg = (v, u0, u0 + len as usize);
                    self.shade_segment(view, corners, kind, seg, &mut buf, &mut stats);
                }
            }
        });
        self.buf = buf;
        self.last_stats = stats;
    }

    /// Pixels a .. b of row v, all in one tile of kind `kind`.
    fn shade_segment(
        &self,
        view: &View,
        c: &mut Corners,
        kind: TileKind,
        (v, a, b): (usize, usize, usize),
        buf: &mut [f32],
        stats: &mut RenderStats,
    ) {
        let w = self.w;
        let cw = &view.cw;
        match kind {
            // The buffer holds the background already.
            TileKind::Flat(BACKGROUND) => stats.uniform_pixels += b - a,
            TileKind::Flat(id) => {
                stats.uniform_pixels += b - a;
                let colour = self.colour_of(id, 0.0);
                for px in buf[(v * w + a) * 3..(v * w + b) * 3].chunks_exact_mut(3) {
                    px.copy_from_slice(&colour);
                }
            }
            TileKind::Capsule(_) => {
                stats.uniform_pixels += b - a;
                self.trace(view, c, (a, b), (v, v + 1));
                for u in a..b {
                    let colour = link_pixel_colour(cw, &c.colours, u, v);
                    buf[(v * w + u) * 3..(v * w + u) * 3 + 3].copy_from_slice(&colour);
                }
            }
            TileKind::Mixed(scope) => {
                let (i0, _) = cw.columns_around(a);
                let (_, i1) = cw.columns_around(b - 1);
                let (j0, j1) = cw.rows_around(v);
                let i = (cw.cu0 + i0, cw.cu0 + i1);
                self.trace(view, c, i, (cw.cv0 + j0, cw.cv0 + j1));
                self.shade_pixels(view, c, (v, a, b), scope, buf, stats);
            }
        }
    }

    /// Traces the corners (i, j), i0 ≤ i ≤ i1, j0 ≤ j ≤ j1 (inside the window) not traced yet:
    /// a flat tile's corners take its surface, a covering link's its ray alone, the rest are
    /// traced against the surfaces in their tile's scope.
    fn trace(
        &self,
        view: &View,
        c: &mut Corners,
        (i0, i1): (usize, usize),
        (j0, j1): (usize, usize),
    ) {
        let (g, cw) = (&view.g, &view.cw);
        for j in j0..=j1 {
            let mut i = i0;
            while i <= i1 {
                // The run of corners owned by one tile (the last column's by the last tile).
                let tu = i.min(self.w - 1) / TILE;
                let end = if (tu + 1) * TILE >= self.w {
                    i1 + 1
                } else {
                    ((tu + 1) * TILE).min(i1 + 1)
                };
                let kind = view.tiles.of(i, j);
                for ii in i..end {
                    let k = (j - cw.cv0) * cw.cw + (ii - cw.cu0);
                    if c.traced[k] {
                        continue;
                    }
                    c.traced[k] = true;
                    let (id, colour) = match kind {
                        TileKind::Flat(id) => (id, [0.0; 3]),
                        TileKind::Capsule(kk) => {
                            let [x, y] = self.corner(ii, j);
                            // The capsule misses only by rounding at a corner it covers:
                            // then the full trace decides it.
                            match self.eval_capsule(g, kk, x, y) {
                                Some(colour) => (CAPSULE + kk as u16, colour),
                                None => self.eval(g, x, y, Scope::ALL),
                            }
                        }
                        TileKind::Mixed(scope) => {
                            let [x, y] = self.corner(ii, j);
                            self.eval(g, x, y, scope)
                        }
                    };
                    c.ids[k] = id;
                    c.colours[k] = colour;
                }
                i = end;
            }
        }
    }

    /// Pixels a .. b of row v of a mixed tile one by one (see [`Self::shade_rect`]), the
    /// samples limited to the tile's `scope`.
    fn shade_pixels(
        &self,
        view: &View,
        c: &Corners,
        (v, a, b): (usize, usize, usize),
        scope: Scope,
        buf: &mut [f32],
        stats: &mut RenderStats,
    ) {
        let (g, cw, ids) = (&view.g, &view.cw, &c.ids);
        let n_feature = self.config.supersample as usize;
        let n_other = (self.config.supersample_other as usize).min(n_feature);
        let exact_frame = g.board_px.is_some();
        let (j0, j1) = cw.rows_around(v);
        for u in a..b {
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
                    link_pixel_colour(cw, &c.colours, u, v)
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
            buf[o..o + 3].copy_from_slice(&colour);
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

/// A pixel wholly on one link: its shading (smooth over the pixel) is the mean of the
/// pixel's four corner samples.
#[inline]
fn link_pixel_colour(cw: &CornerWindow, colours: &[[f32; 3]], u: usize, v: usize) -> [f32; 3] {
    let k = (v - cw.cv0) * cw.cw + (u - cw.cu0);
    let (a, b, c, d) = (
        colours[k],
        colours[k + 1],
        colours[k + cw.cw],
        colours[k + cw.cw + 1],
    );
    std::array::from_fn(|ch| 0.25 * (a[ch] + b[ch] + c[ch] + d[ch]))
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
