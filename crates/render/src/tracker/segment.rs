//! Segmentation for the [`Tracker`]: the colour mask of the features searched for, its
//! connected components, and each blob's analysis (ring, border, coverage-weighted centroid).

use image::{GrayImage, ImageBuffer, Luma, RgbImage};
use imageproc::region_labelling::{Connectivity, connected_components};
use nalgebra::Point2;

use super::Tracker;

/// How far (px) beyond a blob's box its analysis reads: the centroid's dilation (the ring
/// reads 1 px).
pub(super) const ANALYSE_REACH: usize = 2;

/// Result of analysing one blob.
#[derive(Clone, Copy, Debug)]
pub(super) struct Blob {
    pub(super) bbox: [usize; 4],
    pub(super) pixels: u32,
    pub(super) centroid: Option<Point2<f64>>,
    pub(super) area: f64,
    pub(super) border: bool,
    pub(super) foreign: u32,
    pub(super) merged_with: Option<usize>,
}

pub(super) enum Search {
    None,
    /// The blob reaches the edge of the search region: search wider.
    Extend,
    One(Blob),
    Many(Vec<Blob>),
}

impl Tracker {
    /// Segments the features `ks` in `rect` ([u0, u1, v0, v1]) in one labelling pass and
    /// analyses each one's blobs.
    pub(super) fn search(&self, img: &RgbImage, ks: &[usize], rect: [usize; 4]) -> Vec<Search> {
        let [u0, u1, v0, v1] = rect;
        let (rw, rh) = (u1 - u0, v1 - v0);
        if rw == 0 || rh == 0 {
            return ks.iter().map(|_| Search::None).collect();
        }
        let (mask, mb) = self.colour_mask(img, ks, rect);
        if mb[0] == usize::MAX {
            return ks.iter().map(|_| Search::None).collect();
        }
        let (crop, sub, labels) = label_marked_box(&mask, rect, mb);
        let lab = labels.as_raw();
        let stats = label_stats(lab, &sub, crop);
        let mut out = Vec::with_capacity(ks.len());
        'features: for (slot, &k) in ks.iter().enumerate() {
            let mut blobs = Vec::new();
            for (c, &(value, count, b)) in stats.iter().enumerate() {
                if usize::from(value) != slot + 1 || count < self.config.min_blob_px {
                    continue;
                }
                // A blob at an edge of a partial region that is not the image border may
                // continue outside it: search wider.
                let interior_edge = (b[0] == u0 && u0 > 0)
                    || (b[2] == v0 && v0 > 0)
                    || (b[1] == u1 && u1 < self.w)
                    || (b[3] == v1 && v1 < self.h);
                if interior_edge {
                    out.push(Search::Extend);
                    continue 'features;
                }
                blobs.push(self.analyse(img, k, b, count, (c + 1) as u32, lab, crop));
            }
            out.push(match blobs.len() {
                0 => Search::None,
                1 => Search::One(blobs[0]),
                _ => Search::Many(blobs),
            });
        }
        out
    }

    /// Mask value per pixel of `rect`: 1 + the position in `ks` of the feature the pixel
    /// belongs to (0: none); and the box of the marked pixels, to label only that
    /// ([`usize::MAX`] first entry when nothing is marked).
    fn colour_mask(&self, img: &RgbImage, ks: &[usize], rect: [usize; 4]) -> (Vec<u8>, [usize; 4]) {
        let [u0, u1, v0, v1] = rect;
        let (rw, rh) = (u1 - u0, v1 - v0);
        let raw = img.as_raw();
        // The colour lines in f32, and the smallest |d| a member can have: α ≤ |d| / |e|, so
        // a pixel with |d| < min_coverage · min |e| belongs to none (the board's own pixels).
        let lines: Vec<([f32; 3], f32)> = ks
            .iter()
            .map(|&k| {
                (
                    self.lines[k].e.map(|x| x as f32),
                    self.lines[k].inv_e2 as f32,
                )
            })
            .collect();
        let min_cov = self.config.min_coverage as f32;
        let tol2 = self.config.colour_tolerance.powi(2) as f32;
        let skip2 = lines
            .iter()
            .map(|(_, inv)| min_cov * min_cov / inv)
            .fold(f32::INFINITY, f32::min);
        let b = self.board.map(|x| x as f32);
        let ks_bits = ks
            .iter()
            .fold(0u32, |m, &k| if k < 32 { m | 1 << k } else { m });
        let mut mask = vec![0u8; rw * rh];
        let mut mb = [usize::MAX, 0, usize::MAX, 0];
        for v in v0..v1 {
            let row = &raw[(v * self.w + u0) * 3..(v * self.w + u1) * 3];
            let mrow = &mut mask[(v - v0) * rw..(v - v0 + 1) * rw];
            for (x, (p, m)) in row.chunks_exact(3).zip(mrow.iter_mut()).enumerate() {
                let d = [
                    f32::from(p[0]) - b[0],
                    f32::from(p[1]) - b[1],
                    f32::from(p[2]) - b[2],
                ];
                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < skip2 {
                    continue;
                }
                if let Some(lut) = &self.lut {
                    let cell = (usize::from(p[0] >> 3) << 10)
                        | (usize::from(p[1] >> 3) << 5)
                        | usize::from(p[2] >> 3);
                    if lut[cell] & ks_bits == 0 {
                        continue;
                    }
                }
                for (i, (e, inv)) in lines.iter().enumerate() {
                    let a = (d[0] * e[0] + d[1] * e[1] + d[2] * e[2]) * inv;
                    if a < min_cov {
                        continue;
                    }
                    let r = [d[0] - a * e[0], d[1] - a * e[1], d[2] - a * e[2]];
                    if r[0] * r[0] + r[1] * r[1] + r[2] * r[2] <= tol2 {
                        *m = (i + 1) as u8;
                        let u = u0 + x;
                        mb = [
                            mb[0].min(u),
                            mb[1].max(u + 1),
                            mb[2].min(v),
                            mb[3].max(v + 1),
                        ];
                        break;
                    }
                }
            }
        }
        (mask, mb)
    }

    /// Ring, border and weighted centroid of one blob (label `label` of `lab` over `rect`).
    #[allow(clippy::too_many_arguments)]
    fn analyse(
        &self,
        img: &RgbImage,
        k: usize,
        bbox: [usize; 4],
        pixels: u32,
        label: u32,
        lab: &[u32],
        rect: [usize; 4],
    ) -> Blob {
        let raw = img.as_raw();
        let [u0, u1, v0, v1] = bbox;
        let bm = self.config.border_margin_px as usize;
        let border = bm > 0 && (u0 < bm || v0 < bm || u1 + bm > self.w || v1 + bm > self.h);
        let rw = rect[1] - rect[0];
        let in_blob = |u: usize, v: usize| {
            u >= rect[0]
                && u < rect[1]
                && v >= rect[2]
                && v < rect[3]
                && lab[(v - rect[2]) * rw + (u - rect[0])] == label
        };
        // The ring: pixels 8-adjacent to the blob, not in it.
        let (ru0, ru1) = (u0.saturating_sub(1), (u1 + 1).min(self.w));
        let (rv0, rv1) = (v0.saturating_sub(1), (v1 + 1).min(self.h));
        let mut foreign = 0;
        let mut merged_with = None;
        for v in rv0..rv1 {
            for u in ru0..ru1 {
                if in_blob(u, v) {
                    continue;
                }
                let mut adjacent = false;
                'n: for dv in -1i64..=1 {
                    for du in -1i64..=1 {
                        let (uu, vv) = (u as i64 + du, v as i64 + dv);
                        if uu >= 0 && vv >= 0 && in_blob(uu as usize, vv as usize) {
                            adjacent = true;
                            break 'n;
                        }
                    }
                }
                if !adjacent {
                    continue;
                }
                let o = (v * self.w + u) * 3;
                let p = &raw[o..o + 3];
                if self.explained(k, p).is_some() {
                    continue;
                }
                if let Some(j) = (0..self.lines.len()).find(|&j| j != k && self.member(j, p)) {
                    merged_with.get_or_insert(j);
                } else {
                    foreign += 1;
                }
            }
        }
        // Coverage-weighted centroid over the blob dilated by 2 px (Chebyshev): every pixel
        // there explained as a board-feature mix weighs its coverage α (unclamped, so that
        // zero-mean noise averages out), every other pixel nothing. Pixels farther away (the
        // rest of a thin, slanted blob's box: the board's edge may pass there) are left out.
        const GROW: usize = ANALYSE_REACH;
        let (cu0, cu1) = (u0.saturating_sub(GROW), (u1 + GROW).min(self.w));
        let (cv0, cv1) = (v0.saturating_sub(GROW), (v1 + GROW).min(self.h));
        let (dw, dh) = (cu1 - cu0, cv1 - cv0);
        // Horizontal then vertical dilation of the blob's mask.
        let mut near = vec![false; dw * dh];
        for v in v0..v1 {
            for u in u0..u1 {
                if in_blob(u, v) {
                    let (a, b) = (u.saturating_sub(GROW).max(cu0), (u + GROW + 1).min(cu1));
                    near[(v - cv0) * dw + a - cu0..(v - cv0) * dw + b - cu0].fill(true);
                }
            }
        }
        let mut dilated = vec![false; dw * dh];
        for y in 0..dh {
            for x in 0..dw {
                let (a, b) = (y.saturating_sub(GROW), (y + GROW + 1).min(dh));
                dilated[y * dw + x] = (a..b).any(|yy| near[yy * dw + x]);
            }
        }
        let (mut sw, mut su, mut sv) = (0.0, 0.0, 0.0);
        for v in cv0..cv1 {
            for u in cu0..cu1 {
                if !dilated[(v - cv0) * dw + (u - cu0)] {
                    continue;
                }
                let o = (v * self.w + u) * 3;
                if let Some(a) = self.explained(k, &raw[o..o + 3]) {
                    sw += a;
                    su += a * u as f64;
                    sv += a * v as f64;
                }
            }
        }
        let centroid = (sw > 0.0).then(|| Point2::new(su / sw, sv / sw));
        Blob {
            bbox,
            pixels,
            centroid,
            area: sw,
            border,
            foreign,
            merged_with,
        }
    }
}

/// The connected components (8-connectivity) of the marked box `mb` grown by 1 px inside the
/// search region `rect`: the crop ([u0, u1, v0, v1]), its mask and its labels.
fn label_marked_box(
    mask: &[u8],
    rect: [usize; 4],
    mb: [usize; 4],
) -> ([usize; 4], GrayImage, ImageBuffer<Luma<u32>, Vec<u32>>) {
    let [u0, u1, v0, v1] = rect;
    let rw = u1 - u0;
    // The labelled crop: the marked box grown by 1 px inside the search region.
    let crop = [
        mb[0].saturating_sub(1).max(u0),
        (mb[1] + 1).min(u1),
        mb[2].saturating_sub(1).max(v0),
        (mb[3] + 1).min(v1),
    ];
    let (cw, ch) = (crop[1] - crop[0], crop[3] - crop[2]);
    let mut sub = GrayImage::new(cw as u32, ch as u32);
    {
        let m: &mut [u8] = &mut sub;
        for y in 0..ch {
            let src = (crop[2] + y - v0) * rw + (crop[0] - u0);
            m[y * cw..(y + 1) * cw].copy_from_slice(&mask[src..src + cw]);
        }
    }
    let labels = connected_components(&sub, Connectivity::Eight, Luma([0u8]));
    (crop, sub, labels)
}

/// Per label of `lab` over `crop`: feature slot (the mask value), pixel count and box (image
/// coordinates).
fn label_stats(lab: &[u32], sub: &GrayImage, crop: [usize; 4]) -> Vec<(u8, u32, [usize; 4])> {
    let cw = crop[1] - crop[0];
    let mut stats: Vec<(u8, u32, [usize; 4])> = Vec::new();
    for (i, &l) in lab.iter().enumerate() {
        if l == 0 {
            continue;
        }
        let l = l as usize;
        if stats.len() < l {
            stats.resize(l, (0, 0, [usize::MAX, 0, usize::MAX, 0]));
        }
        let (x, y) = (i % cw + crop[0], i / cw + crop[2]);
        let s = &mut stats[l - 1];
        s.0 = sub.as_raw()[i];
        s.1 += 1;
        s.2 = [
            s.2[0].min(x),
            s.2[1].max(x + 1),
            s.2[2].min(y),
            s.2[3].max(y + 1),
        ];
    }
    stats
}
