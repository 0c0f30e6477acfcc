//! The image noise from 16-bit uniforms: read noise and shot noise as one Gaussian of variance
//! σ² = read² + k·signal per value, its standard normal drawn by inverse-CDF lookup.
//!
//! A ChaCha8 word gives four 16-bit uniforms u; the normal is n = Φ⁻¹((u + ½)/65536), a
//! standard normal quantised to 65 536 equiprobable levels (|n| ≤ 4.33: the truncated tails
//! hold 1.5·10⁻⁵ of the mass on each side). After rounding to 8 bits the result differs from an
//! exact Gaussian by less than 1/65 536 in the probability of any value, and it costs a quarter
//! of a random word and one table look-up per value instead of a full Gaussian draw: the whole
//! 640 × 480 × 3 image is noised in about a millisecond. The uniform background outside the
//! drawn region takes the same values from a per-channel table of its 65 536 outcomes.

use std::sync::Arc;

use image::RgbImage;
use rand::RngCore;

use super::PixelRect;
use super::tiles::EagerTiles;

use rand_chacha::ChaCha8Rng;

/// Levels of the quantised normal.
const LEVELS: usize = 1 << 16;

/// Φ⁻¹(p) for p in (0, 1): Acklam's rational approximation (relative error below 1.2·10⁻⁹).
pub(crate) fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.024_25;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p <= 1.0 - P_LOW {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    }
}

/// The noise model of one renderer: the quantised normal and the background's outcomes.
pub(super) struct NoiseTables {
    /// Φ⁻¹((i + ½)/65536), i = 0 … 65535 (a fixed size: a 16-bit index needs no bound check).
    normal: Box<[f32; LEVELS]>,
    /// Per channel, the 8-bit background value for each uniform.
    background: [Box<[u8; LEVELS]>; 3],
    gain: f32,
    read2: f32,
    shot: f32,
}

impl NoiseTables {
    /// The tables of read noise σ_r (DN), shot noise k (DN per photo-electron), exposure gain
    /// and background colour (DN, before the gain).
    pub(super) fn new(read_dn: f64, shot: f64, gain: f64, background: [f32; 3]) -> Self {
        let mut normal = Box::new([0.0f32; LEVELS]);
        for (i, v) in normal.iter_mut().enumerate() {
            *v = inverse_normal_cdf((i as f64 + 0.5) / LEVELS as f64) as f32;
        }
        let mut t = Self {
            normal,
            background: std::array::from_fn(|_| Box::new([0u8; LEVELS])),
            gain: gain as f32,
            read2: (read_dn * read_dn) as f32,
            shot: shot as f32,
        };
        for (ch, c) in background.iter().enumerate() {
            let table: Box<[u8; LEVELS]> =
                Box::new(std::array::from_fn(|u| t.noisy_u8(*c, u as u16)));
            t.background[ch] = table;
        }
        t
    }

    /// Value `x` (DN, before the gain) with the noise of uniform `u`, clipped to [0, 255].
    #[inline]
    pub(super) fn noisy(&self, x: f32, u: u16) -> f32 {
        let x = x * self.gain;
        let var = self.read2 + self.shot * x.max(0.0);
        (x + var.sqrt() * self.normal[usize::from(u)]).clamp(0.0, 255.0)
    }

    /// [`Self::noisy`] rounded to 8 bits.
    #[inline]
    pub(super) fn noisy_u8(&self, x: f32, u: u16) -> u8 {
        super::quantise(self.noisy(x, u))
    }

    /// [`Self::noisy_u8`] of a run of values `xs` with the bytes `u` of their uniforms, into
    /// `out`: the normals are looked up first (`normals`: scratch), so that the arithmetic runs
    /// as one loop the compiler vectorises.
    pub(super) fn noisy_u8_run(
        &self,
        xs: &[f32],
        u: &[u8],
        out: &mut [u8],
        normals: &mut Vec<f32>,
    ) {
        normals.clear();
        normals.extend(
            u.chunks_exact(2)
                .map(|b| self.normal[usize::from(u16::from_le_bytes([b[0], b[1]]))]),
        );
        for ((o, &x), &n) in out.iter_mut().zip(xs).zip(normals.iter()) {
            let x = x * self.gain;
            let var = self.read2 + self.shot * x.max(0.0);
            *o = super::quantise((x + var.sqrt() * n).clamp(0.0, 255.0));
        }
    }

    /// One background pixel from the bytes of its three uniforms.
    #[inline]
    pub(super) fn background_px(&self, o: &mut [u8], u: &[u8]) {
        let at = |i: usize| usize::from(u16::from_le_bytes([u[2 * i], u[2 * i + 1]]));
        o[0] = self.background[0][at(0)];
        o[1] = self.background[1][at(1)];
        o[2] = self.background[2][at(2)];
    }
}

/// The bytes of `n` 16-bit uniforms into `out`: ⌈n / 4⌉ ChaCha8 words, little-endian, so that
/// uniform i is bytes 2i and 2i + 1 (four per word, low bits first). Whole words only: the
/// rest of the last one is unused.
pub(super) fn fill_uniforms16(rng: &mut ChaCha8Rng, n: usize, out: &mut Vec<u8>) {
    // Every byte is overwritten: resized (zeroed) only when the size changes.
    out.resize(n.div_ceil(4) * 8, 0);
    rng.fill_bytes(out);
}

/// The u32 words of the stream a frame of `n` values takes (whole ChaCha8 u64 draws).
pub(super) fn frame_words(n: usize) -> u128 {
    (n.div_ceil(4) * 2) as u128
}

/// The bytes of the uniforms of values `i0 .. i1` of the frame whose first word is `start`
/// (uniform i: bytes 2i, 2i + 1 of the frame's stream, as [`fill_uniforms16`] lays them out),
/// into `bytes`; returns their slice.
pub(super) fn uniform_bytes<'a>(
    rng: &mut ChaCha8Rng,
    start: u128,
    (i0, i1): (usize, usize),
    bytes: &'a mut Vec<u8>,
) -> &'a [u8] {
    let (w0, w1) = (i0 / 2, i1.div_ceil(2));
    rng.set_word_pos(start + w0 as u128);
    bytes.resize((w1 - w0) * 4, 0);
    rng.fill_bytes(bytes);
    let off = (i0 - 2 * w0) * 2;
    &bytes[off..off + (i1 - i0) * 2]
}

/// The background of one frame outside its drawn region, filled on demand: every value's
/// uniform has its own place in the ChaCha8 stream (see [`uniform_bytes`]), so a pixel gets
/// the same value whenever, and in whatever order, it is filled, the value a whole
/// [`super::Renderer::render`] gives it. The tracker reads only its regions of interest, so
/// most of a frame's background is never drawn. Cloning is cheap (the tables are shared).
#[derive(Clone)]
pub struct BackgroundFill {
    /// The noise's tables, or `None`: the plain background colour.
    tables: Option<Arc<NoiseTables>>,
    background: [u8; 3],
    rng: ChaCha8Rng,
    start: u128,
    /// The region the frame drew itself: its eager tiles inside its box.
    dirty: Option<PixelRect>,
    eager: Arc<EagerTiles>,
    w: usize,
    h: usize,
}

impl BackgroundFill {
    pub(super) fn new(
        tables: Option<Arc<NoiseTables>>,
        background: [u8; 3],
        (rng, start): (&ChaCha8Rng, u128),
        (dirty, eager): (Option<PixelRect>, Arc<EagerTiles>),
        (w, h): (usize, usize),
    ) -> Self {
        Self {
            tables,
            background,
            rng: rng.clone(),
            start,
            dirty,
            eager,
            w,
            h,
        }
    }

    /// Fills the background pixels of `image` in `rect` ([u0, u1, v0, v1], clamped to the
    /// image) that lie outside the drawn region.
    pub fn fill(&self, image: &mut RgbImage, rect: [usize; 4]) {
        let (w, h) = (self.w, self.h);
        assert_eq!(
            image.dimensions(),
            (w as u32, h as u32),
            "frame of another camera"
        );
        let [u0, u1, v0, v1] = [
            rect[0].min(w),
            rect[1].min(w),
            rect[2].min(h),
            rect[3].min(h),
        ];
        let out: &mut [u8] = image;
        let mut rng = self.rng.clone();
        let mut bytes = Vec::new();
        let mut span = |v: usize, s0: usize, s1: usize| {
            if s0 >= s1 {
                return;
            }
            let (i0, i1) = ((v * w + s0) * 3, (v * w + s1) * 3);
            let line = &mut out[i0..i1];
            match &self.tables {
                None => {
                    for px in line.chunks_exact_mut(3) {
                        px.copy_from_slice(&self.background);
                    }
                }
                Some(t) => {
                    let u = uniform_bytes(&mut rng, self.start, (i0, i1), &mut bytes);
                    for (o, u) in line.chunks_exact_mut(3).zip(u.chunks_exact(6)) {
                        t.background_px(o, u);
                    }
                }
            }
        };
        for v in v0..v1 {
            // The row's span minus the drawn region's runs.
            let mut at = u0;
            if let Some(d) = self.dirty {
                let r = PixelRect {
                    u0: d.u0.clamp(u0, u1),
                    u1: d.u1.clamp(u0, u1),
                    ..d
                };
                self.eager.spans(r, v, |a, b| {
                    span(v, at, a);
                    at = b;
                });
            }
            span(v, at, u1);
        }
    }
}

/// Uniform i of [`fill_uniforms16`]'s bytes.
#[inline]
pub(super) fn uniform16(bytes: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quantised_normal_has_unit_variance_and_the_right_quantiles() {
        // Φ⁻¹ at known points.
        for (p, z) in [(0.5, 0.0), (0.975, 1.959_963_985), (0.001, -3.090_232_306)] {
            assert!((inverse_normal_cdf(p) - z).abs() < 1e-8, "{p}");
        }
        let t = NoiseTables::new(1.0, 0.0, 1.0, [0.0; 3]);
        let n = t.normal.len() as f64;
        let mean = t.normal.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var = t.normal.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / n;
        assert!(mean.abs() < 1e-6, "{mean}");
        assert!((var - 1.0).abs() < 1e-3, "{var}");
        assert!(t.normal.windows(2).all(|w| w[0] < w[1]));
    }
}
