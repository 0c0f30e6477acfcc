//! The feature tracker: colour segmentation, connected components and the coverage-weighted
//! centroid of each square's blob, followed in a region of interest and searched in the whole
//! image when lost. A blob that cannot be measured cleanly is reported LOST with the reason.

use image::{GrayImage, ImageBuffer, Luma, RgbImage};
use imageproc::region_labelling::{Connectivity, connected_components};
use nalgebra::Point2;

use crate::{RenderError, TrackerConfig};

/// Why a feature is not delivered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LostReason {
    /// No blob of its colour in the image (and it was not last seen at the border).
    NotFound,
    /// The blob touches the image border (part of it is outside), or it vanished after it was
    /// last seen there.
    LeftImage,
    /// Pixels around the blob that neither the board's nor the feature's colour explain: an
    /// occluder touches it.
    OccluderContact {
        /// How many such pixels border the blob.
        foreign_px: u32,
    },
    /// Its area fell below `min_area_fraction` of its last clean area.
    AreaDrop {
        /// Area now / last clean area.
        fraction: f64,
    },
    /// The blob borders the blob of another feature.
    Merged {
        /// The other feature's index.
        with: usize,
    },
    /// Several blobs of its colour where one was expected.
    Ambiguous {
        /// How many.
        blobs: usize,
    },
}

/// A feature's state in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrackStatus {
    /// Measured: the centroid is delivered.
    Tracked,
    /// Not measured, and why.
    Lost(LostReason),
}

/// What the tracker reports for one feature in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackedFeature {
    /// Feature index (board order).
    pub index: usize,
    /// The delivered centroid (px): `Some` only when `status` is [`TrackStatus::Tracked`].
    pub centroid: Option<Point2<f64>>,
    /// The centroid of the blob that was found, delivered or not (diagnostics; `None` when no
    /// single blob was found).
    pub blob_centroid: Option<Point2<f64>>,
    /// Coverage-weighted area of the blob (px²; 0 when none).
    pub area_px: f64,
    /// Pixels in the blob's mask.
    pub pixels: u32,
    /// The blob's box [u0, u1) × [v0, v1) in pixel indices, as `[u0, u1, v0, v1]` (`None` when
    /// no single blob was found), delivered or not: what a viewer draws around it.
    pub bbox: Option<[usize; 4]>,
    /// Tracked or lost, with the reason.
    pub status: TrackStatus,
    /// Whether this frame needed the whole-image search (no blob in the region of interest,
    /// or none before).
    pub whole_image_search: bool,
}

impl TrackedFeature {
    /// Whether the centroid is delivered.
    pub fn is_tracked(&self) -> bool {
        self.status == TrackStatus::Tracked
    }
}

/// The colour model of one feature: the line from the board's colour to the feature's.
#[derive(Clone, Copy, Debug)]
struct ColourLine {
    e: [f64; 3],
    inv_e2: f64,
}

#[derive(Clone, Copy, Debug)]
struct Track {
    /// Blob box [u0, u1) × [v0, v1).
    bbox: [usize; 4],
}

#[derive(Clone, Copy, Debug)]
struct FeatureState {
    last: Option<Track>,
    clean_area: Option<f64>,
    prev: Option<TrackStatus>,
}

/// Result of analysing one blob.
#[derive(Clone, Copy, Debug)]
struct Blob {
    bbox: [usize; 4],
    pixels: u32,
    centroid: Option<Point2<f64>>,
    area: f64,
    border: bool,
    foreign: u32,
    merged_with: Option<usize>,
}

enum Search {
    None,
    /// The blob reaches the edge of the search region: search wider.
    Extend,
    One(Blob),
    Many(Vec<Blob>),
}

/// The tracker of one camera's features, with its memory of the last frame.
#[derive(Clone, Debug)]
pub struct Tracker {
    config: TrackerConfig,
    w: usize,
    h: usize,
    board: [f64; 3],
    lines: Vec<ColourLine>,
    /// Per 8 × 8 × 8 colour cell (5 bits per channel), the features (bit k) a colour in it may
    /// belong to: a pixel whose cell has no bit set is skipped without the exact test. `None`
    /// with more than 32 features.
    lut: Option<Vec<u32>>,
    state: Vec<FeatureState>,
}

impl Tracker {
    /// A tracker of features of `colours` (their appearance in the image, DN) printed on a
    /// board of colour `board` (DN), in `width` × `height` images.
    pub fn new(
        config: TrackerConfig,
        colours: &[[f64; 3]],
        board: [f64; 3],
        width: u32,
        height: u32,
    ) -> Result<Self, RenderError> {
        config.validate("tracker", "")?;
        let mut lines = Vec::with_capacity(colours.len());
        for (k, c) in colours.iter().enumerate() {
            let e = [c[0] - board[0], c[1] - board[1], c[2] - board[2]];
            let e2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
            if e2.sqrt() < 2.0 * config.colour_tolerance {
                return Err(RenderError::invalid(
                    "tracker",
                    format!("features[{k}].colour"),
                    format!(
                        "{c:?} is {:.1} DN from the board's colour {board:?}: less than twice \
                         colour_tolerance ({})",
                        e2.sqrt(),
                        config.colour_tolerance
                    ),
                ));
            }
            lines.push(ColourLine {
                e,
                inv_e2: 1.0 / e2,
            });
        }
        let lut = (lines.len() <= 32).then(|| {
            // A colour within the cell's half-diagonal h of its centre has α within h / |e| and
            // a residual within h of the centre's (the projections are 1-Lipschitz).
            let h = 3.5 * 3f64.sqrt();
            let tol = config.colour_tolerance;
            (0..32 * 32 * 32)
                .map(|i: usize| {
                    let c = [(i >> 10) & 31, (i >> 5) & 31, i & 31].map(|q| (q * 8) as f64 + 3.5);
                    let d = [c[0] - board[0], c[1] - board[1], c[2] - board[2]];
                    let mut bits = 0u32;
                    for (k, l) in lines.iter().enumerate() {
                        let a = (d[0] * l.e[0] + d[1] * l.e[1] + d[2] * l.e[2]) * l.inv_e2;
                        let r = [d[0] - a * l.e[0], d[1] - a * l.e[1], d[2] - a * l.e[2]];
                        let r = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                        if a + h * l.inv_e2.sqrt() >= config.min_coverage && r - h <= tol {
                            bits |= 1 << k;
                        }
                    }
                    bits
                })
                .collect()
        });
        Ok(Self {
            config,
            w: width as usize,
            h: height as usize,
            board,
            lut,
            state: vec![
                FeatureState {
                    last: None,
                    clean_area: None,
                    prev: None,
                };
                lines.len()
            ],
            lines,
        })
    }

    /// The settings.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Forgets every track: the next frame searches the whole image.
    pub fn reset(&mut self) {
        for s in &mut self.state {
            *s = FeatureState {
                last: None,
                clean_area: None,
                prev: None,
            };
        }
    }

    /// Coverage α of feature k and the squared distance from its colour line.
    #[inline]
    fn classify(&self, k: usize, p: &[u8]) -> (f64, f64) {
        let l = &self.lines[k];
        let d = [
            f64::from(p[0]) - self.board[0],
            f64::from(p[1]) - self.board[1],
            f64::from(p[2]) - self.board[2],
        ];
        let a = (d[0] * l.e[0] + d[1] * l.e[1] + d[2] * l.e[2]) * l.inv_e2;
        let r = [d[0] - a * l.e[0], d[1] - a * l.e[1], d[2] - a * l.e[2]];
        (a, r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    }

    #[inline]
    fn member(&self, k: usize, p: &[u8]) -> bool {
        let l = &self.lines[k];
        let d = [
            f64::from(p[0]) - self.board[0],
            f64::from(p[1]) - self.board[1],
            f64::from(p[2]) - self.board[2],
        ];
        let a = (d[0] * l.e[0] + d[1] * l.e[1] + d[2] * l.e[2]) * l.inv_e2;
        if a < self.config.min_coverage {
            return false;
        }
        let r = [d[0] - a * l.e[0], d[1] - a * l.e[1], d[2] - a * l.e[2]];
        r[0] * r[0] + r[1] * r[1] + r[2] * r[2] <= self.config.colour_tolerance.powi(2)
    }

    /// Explained as a mix of the board and feature k (coverage in [−0.5, 1.5]); its weight.
    #[inline]
    fn explained(&self, k: usize, p: &[u8]) -> Option<f64> {
        let (a, r2) = self.classify(k, p);
        ((-0.5..=1.5).contains(&a) && r2 <= self.config.colour_tolerance.powi(2)).then_some(a)
    }

    /// Tracks every feature in `image` (it must have the camera's size): each in the region of
    /// interest around its last blob, then the ones not found there in one whole-image pass.
    pub fn track(&mut self, image: &RgbImage) -> Vec<TrackedFeature> {
        self.track_regions(&mut &*image)
    }

    /// [`Self::track`] on an image that is asked for each region before it is read.
    pub fn track_regions(&mut self, image: &mut dyn ImageRegions) -> Vec<TrackedFeature> {
        let img = image.region([0, 0, 0, 0]);
        assert_eq!(
            (img.width() as usize, img.height() as usize),
            (self.w, self.h),
            "image size differs from the tracker's camera"
        );
        let n = self.lines.len();
        let mut results: Vec<Option<Search>> = (0..n).map(|_| None).collect();
        let mut lost = Vec::new();
        for (k, slot) in results.iter_mut().enumerate() {
            if let Some(roi) = self.roi_of(k) {
                let img = image.region(self.reach(roi));
                let r = self.search(img, &[k], roi).pop().expect("one result");
                if matches!(r, Search::One(_) | Search::Many(_)) {
                    *slot = Some(r);
                    continue;
                }
            }
            lost.push(k);
        }
        if !lost.is_empty() {
            let img = image.region(self.whole());
            for (k, r) in lost.iter().zip(self.search(img, &lost, self.whole())) {
                results[*k] = Some(r);
            }
        }
        results
            .into_iter()
            .enumerate()
            .map(|(k, r)| {
                let whole = lost.contains(&k);
                self.finish(k, r.expect("searched"), whole)
            })
            .collect()
    }

    fn whole(&self) -> [usize; 4] {
        [0, self.w, 0, self.h]
    }

    /// The pixels a search of `rect` reads: the blobs' rings and dilated boxes reach
    /// [`ANALYSE_REACH`] px beyond it.
    fn reach(&self, rect: [usize; 4]) -> [usize; 4] {
        let m = ANALYSE_REACH;
        [
            rect[0].saturating_sub(m),
            (rect[1] + m).min(self.w),
            rect[2].saturating_sub(m),
            (rect[3] + m).min(self.h),
        ]
    }

    /// The region of interest of feature k: its last blob's box grown by the margin (at least
    /// half the box's size).
    fn roi_of(&self, k: usize) -> Option<[usize; 4]> {
        let t = self.state[k].last?;
        let [u0, u1, v0, v1] = t.bbox;
        let m = (self.config.roi_margin_px as usize).max((u1 - u0).max(v1 - v0) / 2);
        Some([
            u0.saturating_sub(m),
            (u1 + m).min(self.w),
            v0.saturating_sub(m),
            (v1 + m).min(self.h),
        ])
    }

    /// Turns a search result into the report, and updates the feature's memory.
    fn finish(&mut self, k: usize, result: Search, whole_search: bool) -> TrackedFeature {
        let st = self.state[k];
        let margin = self.config.roi_margin_px as usize;
        let near_border = |b: [usize; 4]| {
            b[0] <= margin || b[2] <= margin || b[1] + margin >= self.w || b[3] + margin >= self.h
        };
        let mut out = TrackedFeature {
            index: k,
            centroid: None,
            blob_centroid: None,
            area_px: 0.0,
            pixels: 0,
            bbox: None,
            status: TrackStatus::Lost(LostReason::NotFound),
            whole_image_search: whole_search,
        };
        let status = match result {
            Search::None | Search::Extend => {
                let was_at_border = st.prev == Some(TrackStatus::Lost(LostReason::LeftImage))
                    || st.last.is_some_and(|t| near_border(t.bbox));
                if was_at_border {
                    TrackStatus::Lost(LostReason::LeftImage)
                } else {
                    TrackStatus::Lost(LostReason::NotFound)
                }
            }
            Search::Many(blobs) => {
                let foreign: u32 = blobs.iter().map(|b| b.foreign).sum();
                if blobs.iter().any(|b| b.border) {
                    TrackStatus::Lost(LostReason::LeftImage)
                } else if foreign >= self.config.occluder_contact_px {
                    TrackStatus::Lost(LostReason::OccluderContact {
                        foreign_px: foreign,
                    })
                } else {
                    TrackStatus::Lost(LostReason::Ambiguous { blobs: blobs.len() })
                }
            }
            Search::One(b) => {
                out.blob_centroid = b.centroid;
                out.area_px = b.area;
                out.pixels = b.pixels;
                out.bbox = Some(b.bbox);
                let contact = b.foreign >= self.config.occluder_contact_px;
                let fraction = st.clean_area.map(|a| b.area / a);
                let dropped = fraction.is_some_and(|f| f < self.config.min_area_fraction);
                let status = if b.border {
                    TrackStatus::Lost(LostReason::LeftImage)
                } else if let Some(j) = b.merged_with {
                    TrackStatus::Lost(LostReason::Merged { with: j })
                } else if contact && self.config.lose_on_occluder_contact {
                    TrackStatus::Lost(LostReason::OccluderContact {
                        foreign_px: b.foreign,
                    })
                } else if dropped && (contact || st.prev == Some(TrackStatus::Tracked)) {
                    TrackStatus::Lost(LostReason::AreaDrop {
                        fraction: fraction.unwrap_or(0.0),
                    })
                } else if b.centroid.is_none() {
                    TrackStatus::Lost(LostReason::NotFound)
                } else {
                    TrackStatus::Tracked
                };
                let s = &mut self.state[k];
                // The blob's box is the next region of interest, delivered or not.
                s.last = Some(Track { bbox: b.bbox });
                if status == TrackStatus::Tracked && !contact {
                    s.clean_area = Some(b.area);
                }
                status
            }
        };
        if status == TrackStatus::Tracked {
            out.centroid = out.blob_centroid;
        }
        self.state[k].prev = Some(status);
        out.status = status;
        out
    }

    /// Segments the features `ks` in `rect` ([u0, u1, v0, v1]) in one labelling pass and
    /// analyses each one's blobs.
    fn search(&self, img: &RgbImage, ks: &[usize], rect: [usize; 4]) -> Vec<Search> {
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

/// How far (px) beyond a blob's box its analysis reads: the centroid's dilation (the ring
/// reads 1 px).
const ANALYSE_REACH: usize = 2;

/// An image the tracker reads region by region: each region ([u0, u1, v0, v1]) is asked for
/// before it is read, so that a rendered frame can be drawn there on demand
/// ([`crate::Renderer::finish_region`], [`crate::BackgroundFill`]).
pub trait ImageRegions {
    /// The image, at least `rect` of it in place.
    fn region(&mut self, rect: [usize; 4]) -> &RgbImage;
}

impl ImageRegions for &RgbImage {
    fn region(&mut self, _: [usize; 4]) -> &RgbImage {
        self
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
