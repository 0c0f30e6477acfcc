//! Post-processing of the drawn float buffer: blur, gain, noise and clipping.

use image::RgbImage;

use super::draw::Frame;
use super::noise::{fill_uniforms16, uniform_bytes, uniform16};
use super::tiles::{TILE, tile_mask};
use super::{PixelRect, Renderer, quantise};

/// The blur's and the noise's working buffers (kept between frames).
#[derive(Default)]
pub(super) struct Scratch {
    /// The horizontal pass of the blur.
    tmp: Vec<f32>,
    /// One run of blurred values.
    line: Vec<f32>,
    /// The bytes of the noise's uniforms, and the normals they give.
    uniforms: Vec<u8>,
    normals: Vec<f32>,
    /// The runs of one row to finish.
    runs: Vec<(usize, usize)>,
}

/// The horizontal pass of the blur of columns u0 .. u1 of rows vr0 .. vr1 of the float image
/// `buf` (`w` pixels wide), clamping at the image border, into `tmp` (row-major, u1 − u0
/// pixels wide). Inside the image each output value is Σ_t k[t] x[i + 3(t − rad)] over the
/// flat row, summed in tap order (as the clamped border pixels are): one contiguous
/// multiply-add per tap that the compiler vectorises.
fn blur_horizontal(
    buf: &[f32],
    w: usize,
    (u0, u1): (usize, usize),
    (vr0, vr1): (usize, usize),
    k: &[f32],
    tmp: &mut Vec<f32>,
) {
    let rad = k.len() / 2;
    let rw3 = (u1 - u0) * 3;
    tmp.clear();
    tmp.resize(rw3 * (vr1 - vr0), 0.0);
    let (inner0, inner1) = (u0.max(rad), u1.min(w.saturating_sub(rad)));
    for v in vr0..vr1 {
        let src = &buf[v * w * 3..(v + 1) * w * 3];
        let dst = &mut tmp[(v - vr0) * rw3..(v - vr0 + 1) * rw3];
        if inner0 < inner1 {
            let out = &mut dst[(inner0 - u0) * 3..(inner1 - u0) * 3];
            for (t, kv) in k.iter().enumerate() {
                let taps = &src[(inner0 + t - rad) * 3..(inner1 + t - rad) * 3];
                for (o, x) in out.iter_mut().zip(taps) {
                    *o += kv * x;
                }
            }
        }
        for u in (u0..u1).filter(|&u| u < inner0 || u >= inner1) {
            let mut acc = [0.0f32; 3];
            for (t, kv) in k.iter().enumerate() {
                let uu = (u + t).saturating_sub(rad).min(w - 1) * 3;
                for (a, x) in acc.iter_mut().zip(&src[uu..uu + 3]) {
                    *a += kv * x;
                }
            }
            dst[(u - u0) * 3..(u - u0) * 3 + 3].copy_from_slice(&acc);
        }
    }
}

/// Gaussian kernel of standard deviation `sigma`, radius ⌈3σ⌉ (at least 1), normalised; empty
/// (no blur) for σ ≤ 0.
pub(super) fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 {
        return Vec::new();
    }
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter().map(|v| (v / s) as f32).collect()
}

impl Renderer {
    /// Blur, gain, noise and clipping of the whole float buffer: one 16-bit uniform per value
    /// in raster order ([`super::noise`]), the same draws as [`Self::noisy_u8`] makes.
    pub(super) fn post_float(&mut self) {
        self.blur(self.frame.dirty());
        self.buf_all_dirty = true;
        let gain = self.config.gain as f32;
        match &self.noise {
            Some(t) => {
                fill_uniforms16(&mut self.rng, self.buf.len(), &mut self.post.uniforms);
                for (i, v) in self.buf.iter_mut().enumerate() {
                    *v = t.noisy(*v, uniform16(&self.post.uniforms, i));
                }
            }
            None => {
                for v in &mut self.buf {
                    *v = (*v * gain).clamp(0.0, 255.0);
                }
            }
        }
    }

    /// Finishes the pixels of `q` that the frame draws itself and has not finished: shades
    /// what their blur reads, then blurs, noises and rounds them into `image`.
    pub(super) fn finish(&mut self, q: PixelRect, image: &mut RgbImage) {
        let mut f = std::mem::take(&mut self.frame);
        if let (Some(b), Some(r)) = (self.unfinished(&f, q), f.region()) {
            let s = b.grow(self.blur_radius(), self.w, self.h);
            if let Some(s) = s.intersect(r) {
                self.shade_rect(&mut f, s);
            }
            self.output(&mut f, b, image);
        }
        self.frame = f;
    }

    /// The box of the tiles' parts of `q` that the frame draws itself and has not finished.
    fn unfinished(&self, f: &Frame, q: PixelRect) -> Option<PixelRect> {
        let d = f.dirty()?.intersect(q)?;
        let mut out: Option<PixelRect> = None;
        self.for_tiles(d, |t, tu, tv, part| {
            if f.eager.is(t) && tile_mask(part, tu, tv) & !f.finished[t] != 0 {
                out = Some(out.map_or(part, |o| o.union(part)));
            }
        });
        out
    }

    /// Blurs, noises and rounds the unfinished pixels of `b` (inside the drawn region) into
    /// `image`, each value with its own uniform of the frame's stream
    /// ([`super::noise::uniform_bytes`]), and marks them finished.
    fn output(&mut self, f: &mut Frame, b: PixelRect, image: &mut RgbImage) {
        let (w, h) = (self.w, self.h);
        let k = self.blur_kernel.clone();
        let rad = k.len() / 2;
        let (vr0, vr1) = (b.v0.saturating_sub(rad), (b.v1 + rad).min(h));
        let mut s = std::mem::take(&mut self.post);
        if !k.is_empty() {
            blur_horizontal(&self.buf, w, (b.u0, b.u1), (vr0, vr1), &k, &mut s.tmp);
        }
        let rw3 = (b.u1 - b.u0) * 3;
        let gain = self.config.gain as f32;
        let out: &mut [u8] = image;
        for v in b.v0..b.v1 {
            s.runs.clear();
            pending_runs(f, self.tile_grid.tiles_u, b, v, &mut s.runs);
            for &(a, e) in &s.runs {
                let (i0, i1) = ((v * w + a) * 3, (v * w + e) * 3);
                let xs: &[f32] = if k.is_empty() {
                    &self.buf[i0..i1]
                } else {
                    // The vertical pass of the blur.
                    s.line.clear();
                    s.line.resize(i1 - i0, 0.0);
                    for (t, kv) in k.iter().enumerate() {
                        let vv = (v + t).saturating_sub(rad).min(h - 1);
                        let at = (vv - vr0) * rw3 + (a - b.u0) * 3;
                        for (d, x) in s.line.iter_mut().zip(&s.tmp[at..at + (i1 - i0)]) {
                            *d += kv * x;
                        }
                    }
                    &s.line
                };
                match (&self.noise, f.rng.as_mut()) {
                    (Some(t), Some(rng)) => {
                        let u = uniform_bytes(rng, f.start, (i0, i1), &mut s.uniforms);
                        t.noisy_u8_run(xs, u, &mut out[i0..i1], &mut s.normals);
                    }
                    _ => {
                        for (o, &x) in out[i0..i1].iter_mut().zip(xs) {
                            *o = quantise((x * gain).min(255.0));
                        }
                    }
                }
            }
        }
        let finished = &mut f.finished;
        self.for_tiles(b, |t, tu, tv, part| finished[t] |= tile_mask(part, tu, tv));
        self.post = s;
    }

    /// The blur kernel's radius (px; 0 without blur).
    pub(super) fn blur_radius(&self) -> usize {
        self.blur_kernel.len() / 2
    }

    /// Separable Gaussian blur of `region` (already grown by the kernel radius), clamping at
    /// the image border. The horizontal pass covers the region's rows and `radius` rows either
    /// side (the background there, blurred by the same kernel), the vertical pass reads only
    /// that: contiguous rows, no per-tap clamping inside the image.
    pub(super) fn blur(&mut self, region: Option<PixelRect>) {
        let Some(r) = region.filter(|_| !self.blur_kernel.is_empty()) else {
            return;
        };
        let k = self.blur_kernel.clone();
        let rad = k.len() / 2;
        let (w, h) = (self.w, self.h);
        let rw3 = (r.u1 - r.u0) * 3;
        let (vr0, vr1) = (r.v0.saturating_sub(rad), (r.v1 + rad).min(h));
        let mut tmp = std::mem::take(&mut self.post.tmp);
        blur_horizontal(&self.buf, w, (r.u0, r.u1), (vr0, vr1), &k, &mut tmp);
        // Vertical pass, in the eager tiles only: elsewhere the neighbourhood is plain
        // background, whose blur is the background itself (left as it is).
        let eager = self.frame.eager.clone();
        for v in r.v0..r.v1 {
            eager.spans(r, v, |a, b| {
                let dst = &mut self.buf[(v * w + a) * 3..(v * w + b) * 3];
                dst.fill(0.0);
                for (t, kv) in k.iter().enumerate() {
                    let vv = (v + t).saturating_sub(rad).min(h - 1);
                    let row =
                        &tmp[(vv - vr0) * rw3 + (a - r.u0) * 3..(vv - vr0) * rw3 + (b - r.u0) * 3];
                    for (d, x) in dst.iter_mut().zip(row) {
                        *d += kv * x;
                    }
                }
            });
        }
        self.post.tmp = tmp;
    }
}

/// The runs of row `v` inside `b` in tiles the frame draws itself, not finished yet.
fn pending_runs(f: &Frame, tiles_u: usize, b: PixelRect, v: usize, runs: &mut Vec<(usize, usize)>) {
    let tv = v / TILE;
    let shift = TILE * (v - tv * TILE);
    let mut start: Option<usize> = None;
    for tu in b.u0 / TILE..=(b.u1 - 1) / TILE {
        let t = tv * tiles_u + tu;
        let done = if f.eager.is(t) {
            (f.finished[t] >> shift) as u8
        } else {
            u8::MAX
        };
        for u in (tu * TILE).max(b.u0)..(tu * TILE + TILE).min(b.u1) {
            let pending = (done >> (u - tu * TILE)) & 1 == 0;
            match (pending, start) {
                (true, None) => start = Some(u),
                (false, Some(a)) => {
                    runs.push((a, u));
                    start = None;
                }
                _ => {}
            }
        }
    }
    if let Some(a) = start {
        runs.push((a, b.u1));
    }
}
