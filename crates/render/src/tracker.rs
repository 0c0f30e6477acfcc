//! The feature tracker: colour segmentation, connected components and the coverage-weighted
//! centroid of each square's blob, followed in a region of interest and searched in the whole
//! image when lost. A blob that cannot be measured cleanly is reported LOST with the reason.

use image::RgbImage;
use nalgebra::Point2;

use crate::{RenderError, TrackerConfig};

mod segment;

use segment::{ANALYSE_REACH, Search};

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
}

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
