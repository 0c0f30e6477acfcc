//! Post-processing of the drawn float buffer: blur, gain, noise and clipping.

use super::noise::{fill_uniforms16, uniform_bytes, uniform16};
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

    /// The drawn (and blurred) region `dirty` of the 8-bit image with the noise, into `out`
    /// (the camera's size × 3), each value noised from its float with its uniform from the
    /// frame whose stream starts at word `start` ([`super::noise::uniform_bytes`]); the rest
    /// is the background's ([`super::BackgroundFill`]).
    pub(super) fn noisy_region_into(
        &mut self,
        dirty: Option<PixelRect>,
        start: u128,
        out: &mut [u8],
    ) {
        let (Some(t), Some(r)) = (self.noise.as_ref(), dirty) else {
            return;
        };
        let w = self.w;
        let mut normals = Vec::with_capacity((r.u1 - r.u0) * 3);
        let eager = self.eager.clone();
        for v in r.v0..r.v1 {
            eager.spans(r, v, |a, b| {
                let (i0, i1) = ((v * w + a) * 3, (v * w + b) * 3);
                let u = uniform_bytes(&mut self.rng, start, (i0, i1), &mut self.uniforms);
                t.noisy_u8_run(&self.buf[i0..i1], u, &mut out[i0..i1], &mut normals);
            });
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
        // Horizontal pass. Inside the image each output value is Σ_t k[t] x[i + 3(t − rad)]
        // over the flat row, summed in tap order (as the clamped border pixels are): one
        // contiguous multiply-add per tap that the compiler vectorises.
        let (inner0, inner1) = (r.u0.max(rad), r.u1.min(w.saturating_sub(rad)));
        for v in vr0..vr1 {
            let src = &self.buf[v * w * 3..(v + 1) * w * 3];
            let dst = &mut tmp[(v - vr0) * rw3..(v - vr0 + 1) * rw3];
            if inner0 < inner1 {
                let out = &mut dst[(inner0 - r.u0) * 3..(inner1 - r.u0) * 3];
                out.fill(0.0);
                for (t, kv) in k.iter().enumerate() {
                    let taps = &src[(inner0 + t - rad) * 3..(inner1 + t - rad) * 3];
                    for (o, x) in out.iter_mut().zip(taps) {
                        *o += kv * x;
                    }
                }
            }
            for u in (r.u0..r.u1).filter(|&u| u < inner0 || u >= inner1) {
                let mut acc = [0.0f32; 3];
                for (t, kv) in k.iter().enumerate() {
                    let uu = (u + t).saturating_sub(rad).min(w - 1) * 3;
                    for (a, x) in acc.iter_mut().zip(&src[uu..uu + 3]) {
                        *a += kv * x;
                    }
                }
                dst[(u - r.u0) * 3..(u - r.u0) * 3 + 3].copy_from_slice(&acc);
            }
        }
        // Vertical pass, in the eager tiles only: elsewhere the neighbourhood is plain
        // background, whose blur is the background itself (left as it is).
        let eager = self.eager.clone();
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
        self.blur_tmp = tmp;
    }
}
