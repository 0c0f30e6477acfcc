//! Post-processing of the drawn float buffer: blur, gain, noise and clipping.

use rand_distr::{Distribution, StandardNormal};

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
    /// Blur, gain, noise and clipping of the whole float buffer.
    pub(super) fn post_float(&mut self) {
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

    pub(super) fn blur_radius(&self) -> usize {
        if self.config.blur_sigma_px > 0.0 {
            (3.0 * self.config.blur_sigma_px).ceil().max(1.0) as usize
        } else {
            0
        }
    }

    /// Separable Gaussian blur of `region` (already grown by the kernel radius), clamping at
    /// the image border.
    pub(super) fn blur(&mut self, region: Option<PixelRect>) {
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
}
