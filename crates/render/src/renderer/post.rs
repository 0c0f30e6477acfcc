//! Post-processing of the drawn float buffer: blur, gain, noise and clipping.

use super::noise::{fill_uniforms16, uniform16};
use super::{PixelRect, Renderer};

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
    /// Blur, gain, noise and clipping of the whole float buffer: one 16-bit uniform per value
    /// in raster order ([`super::noise`]), the same draws as [`Self::noisy_u8`] makes.
    pub(super) fn post_float(&mut self) {
        let dirty = self
            .last_roi
            .map(|r| r.grow(self.blur_radius(), self.w, self.h));
        self.blur(dirty);
        self.buf_all_dirty = true;
        let gain = self.config.gain as f32;
        match &self.noise {
            Some(t) => {
                fill_uniforms16(&mut self.rng, self.buf.len(), &mut self.uniforms);
                for (i, v) in self.buf.iter_mut().enumerate() {
                    *v = t.noisy(*v, uniform16(&self.uniforms, i));
                }
            }
            None => {
                for v in &mut self.buf {
                    *v = (*v * gain).clamp(0.0, 255.0);
                }
            }
        }
    }

    /// The 8-bit image of the drawn (and blurred) buffer with the noise, into `out` (the
    /// camera's size × 3): inside `dirty` each value is noised from its float, outside it the
    /// background's table gives the value (the buffer there is the background). One 16-bit
    /// uniform per value in raster order.
    pub(super) fn noisy_u8_into(&mut self, dirty: Option<PixelRect>, out: &mut [u8]) {
        let t = self.noise.as_ref().expect("noisy renderer");
        let (w, h) = (self.w, self.h);
        fill_uniforms16(&mut self.rng, w * h * 3, &mut self.uniforms);
        let u = &self.uniforms;
        let background = |o: &mut [u8], u: &[u8]| {
            for (o, u) in o.chunks_exact_mut(3).zip(u.chunks_exact(6)) {
                t.background_px(o, u);
            }
        };
        for v in 0..h {
            let row = v * w * 3;
            let (a, b) = match dirty {
                Some(r) if (r.v0..r.v1).contains(&v) => (r.u0 * 3, r.u1 * 3),
                _ => (0, 0),
            };
            let line = &mut out[row..row + w * 3];
            let ul = &u[2 * row..2 * (row + w * 3)];
            background(&mut line[..a], &ul[..2 * a]);
            for ((o, &x), u) in line[a..b]
                .iter_mut()
                .zip(&self.buf[row + a..row + b])
                .zip(ul[2 * a..2 * b].chunks_exact(2))
            {
                *o = t.noisy_u8(x, u16::from_le_bytes([u[0], u[1]]));
            }
            background(&mut line[b..], &ul[2 * b..]);
        }
    }

    pub(super) fn blur_radius(&self) -> usize {
        if self.config.blur_sigma_px > 0.0 {
            (3.0 * self.config.blur_sigma_px).ceil().max(1.0) as usize
        } else {
            0
        }
    }

    /// Separable Gaussian blur of `region` (already grown by the kernel radius), clamping at
    /// the image border. The horizontal pass covers the region's rows and `radius` rows either
    /// side (the background there, blurred by the same kernel), the vertical pass reads only
    /// that: contiguous rows, no per-tap clamping inside the image.
    pub(super) fn blur(&mut self, region: Option<PixelRect>) {
        let sigma = self.config.blur_sigma_px;
        let Some(r) = region else { return };
        if sigma <= 0.0 {
            return;
        }
        let k = gaussian_kernel(sigma);
        let rad = k.len() / 2;
        let (w, h) = (self.w, self.h);
        let rw3 = (r.u1 - r.u0) * 3;
        let (vr0, vr1) = (r.v0.saturating_sub(rad), (r.v1 + rad).min(h));
        let mut tmp = std::mem::take(&mut self.blur_tmp);
        tmp.clear();
        tmp.resize(rw3 * (vr1 - vr0), 0.0);
        for v in vr0..vr1 {
            let src = &self.buf[v * w * 3..(v + 1) * w * 3];
            let dst = &mut tmp[(v - vr0) * rw3..(v - vr0 + 1) * rw3];
            for (o, u) in dst.chunks_exact_mut(3).zip(r.u0..r.u1) {
                let mut acc = [0.0f32; 3];
                if u >= rad && u + rad < w {
                    let taps = &src[(u - rad) * 3..(u + rad + 1) * 3];
                    for (kv, px) in k.iter().zip(taps.chunks_exact(3)) {
                        acc[0] += kv * px[0];
                        acc[1] += kv * px[1];
                        acc[2] += kv * px[2];
                    }
                } else {
                    for (t, kv) in k.iter().enumerate() {
                        let uu = (u + t).saturating_sub(rad).min(w - 1) * 3;
                        for (a, x) in acc.iter_mut().zip(&src[uu..uu + 3]) {
                            *a += kv * x;
                        }
                    }
                }
                o.copy_from_slice(&acc);
            }
        }
        for v in r.v0..r.v1 {
            let dst = &mut self.buf[(v * w + r.u0) * 3..(v * w + r.u1) * 3];
            dst.fill(0.0);
            for (t, kv) in k.iter().enumerate() {
                let vv = (v + t).saturating_sub(rad).min(h - 1);
                let row = &tmp[(vv - vr0) * rw3..(vv - vr0 + 1) * rw3];
                for (d, x) in dst.iter_mut().zip(row) {
                    *d += kv * x;
                }
            }
        }
        self.blur_tmp = tmp;
    }
}
