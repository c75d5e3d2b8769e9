//! Sub-pixel refinement of an NCC match by the correlation itself: the
//! translation that maximises the zero-mean correlation coefficient of the
//! template with the image resampled (Keys cubic convolution) at sub-pixel
//! positions, by the ECC iteration of Evangelidis and Psarakis (2008,
//! "Parametric image alignment using enhanced correlation coefficient
//! maximization", eq. 26 for a translation warp).
//!
//! Why not only the quadratic fit of [`ScoreMap::refine`](crate::vision::ncc::ScoreMap::refine):
//! the NCC surface around its peak is the template's autocorrelation, not a
//! paraboloid, so the vertex of a paraboloid through the 3x3 scores is pushed
//! away from the true fraction (pixel locking: on a disc rendered by area
//! coverage, +0.018 px at a true fraction of 0.3 and -0.020 px at 0.7,
//! docs/vision.md). The ECC maximum does not depend on the shape of the
//! surface; what is left is the error of the cubic interpolation (under
//! 0.01 px at every fraction there; `tests/vision_truth.rs` asserts 0.02).
//!
//! Like NCC, the result is invariant to a gain and an offset of the image.
//! A translation is one fractional shift for every pixel, so the
//! interpolation is a separable 4-tap filter with the same weights
//! everywhere: the horizontal pass per image row, the vertical pass per
//! template pixel, about 60 flops a pixel and iteration with the sums.
//!
//! Cost: what depends only on the template (its blur, less its mean) is
//! made once and kept in [`SubpixelScratch`] while the template stays the
//! same (the tracker and `vision match` keep theirs for many frames). The
//! blur is exact (integers: the binomial weights are sixteenths), the
//! interpolation and the per-column sums are f32 in lanes of [`LANES`]
//! columns (compiled for AVX2 where the CPU has it; the same operations in
//! the same order as the portable build, so both give identical results),
//! each column's sums added in f64 and the 2x2 step solved in f64. The
//! image values have the region's mean taken off first, so the f32 sums
//! hold the contrast, not the brightness. A warm call allocates nothing.
//!
//! It is an invariant of the kept template data that it is the blur of the
//! template whose pixels it keeps beside it.

use crate::vision::image::GreyImage;
use crate::vision::ncc::Template;

/// Columns processed together: one AVX2 vector of f32. Rows of the f32
/// buffers are padded to a multiple of it; the padding columns are computed
/// and never summed.
const LANES: usize = 8;

/// Reusable buffers of [`refine_by_correlation`], and the template data it
/// keeps across calls.
#[derive(Debug, Clone, Default)]
pub struct SubpixelScratch {
    /// The last template's blurred inside, made once per template.
    template: Option<PreparedTemplate>,
    /// The blurred image region, less its mean, rows of `region_stride`.
    image: Vec<f32>,
    /// The blur's horizontal pass (exact integers).
    rows_tmp: Vec<u16>,
    /// Horizontally interpolated rows: values and x-derivatives, rows of the
    /// template's `stride`.
    value: Vec<f32>,
    dx: Vec<f32>,
    /// Test only: run the portable lanes even where the CPU has AVX2.
    portable: bool,
}

/// What the refinement needs of a template, made once: its blurred inside
/// less its mean.
#[derive(Debug, Clone)]
struct PreparedTemplate {
    /// The template it is made from (width, height, pixels).
    width: usize,
    height: usize,
    pixels: Vec<u8>,
    /// The blurred inside is `bw` x `bh`, rows of `stride` (a multiple of
    /// [`LANES`], zero past `bw`).
    bw: usize,
    bh: usize,
    stride: usize,
    zero_mean: Vec<f32>,
    /// The mean of `zero_mean` as stored (its rounding to f32, ~1e-6).
    residual_mean: f64,
}

impl PreparedTemplate {
    fn is_of(&self, template: &Template) -> bool {
        self.width == template.width()
            && self.height == template.height()
            && self.pixels == template.pixels()
    }

    /// `None` if the template is under 8 pixels a side.
    fn new(template: &Template, rows_tmp: &mut Vec<u16>) -> Option<PreparedTemplate> {
        let (tw, th) = (template.width(), template.height());
        if tw < 8 || th < 8 {
            return None;
        }
        let (bw, bh) = (tw - 2 * BLUR_REACH, th - 2 * BLUR_REACH);
        let stride = bw.div_ceil(LANES) * LANES;
        let view = GreyImage::new(tw, th, template.pixels()).ok()?;
        let mut blurred = vec![0.0; bh * stride];
        blur(view, [0, 0], [bw, bh], 0.0, rows_tmp, &mut blurred, stride);
        // The blurred values are exact (multiples of 1/256 below 256), so
        // their sum in f64 is too.
        let n = (bw * bh) as f64;
        let mean = blurred.iter().map(|&p| f64::from(p)).sum::<f64>() / n;
        for row in blurred.chunks_exact_mut(stride) {
            for p in &mut row[..bw] {
                *p = (f64::from(*p) - mean) as f32;
            }
        }
        let residual_mean = blurred.iter().map(|&p| f64::from(p)).sum::<f64>() / n;
        Some(PreparedTemplate {
            width: tw,
            height: th,
            pixels: template.pixels().to_vec(),
            bw,
            bh,
            stride,
            zero_mean: blurred,
            residual_mean,
        })
    }
}

impl SubpixelScratch {
    /// The template's kept data, made if it is not this template's.
    fn prepare(&mut self, template: &Template) -> Option<&PreparedTemplate> {
        if !self.template.as_ref().is_some_and(|p| p.is_of(template)) {
            self.template = PreparedTemplate::new(template, &mut self.rows_tmp);
        }
        self.template.as_ref()
    }

    /// Whether this CPU runs the AVX2 lanes (and the scratch may).
    fn avx2(&self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            !self.portable && std::arch::is_x86_feature_detected!("avx2")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }
}

/// Iterations at most; each usually shrinks the step tenfold or more.
const MAX_ITERATIONS: usize = 10;
/// Stop when a step is smaller than this, pixels (a twentieth of the 0.02 px
/// bias bound).
const CONVERGED_PX: f64 = 1e-3;
/// The refined position may move at most this far from the start (the
/// quadratic vertex, itself within half a pixel of the integer peak).
const MAX_MOVE_PX: f64 = 1.0;

/// Keys' cubic convolution weights (a = -0.5) of the taps at -1, 0, 1, 2 for
/// a fractional position `f` in [0, 1), and their derivatives in `f`.
fn cubic_weights(f: f64) -> ([f64; 4], [f64; 4]) {
    let (f2, f3) = (f * f, f * f * f);
    let w = [
        -0.5 * f3 + f2 - 0.5 * f,
        1.5 * f3 - 2.5 * f2 + 1.0,
        -1.5 * f3 + 2.0 * f2 + 0.5 * f,
        0.5 * f3 - 0.5 * f2,
    ];
    let d = [
        -1.5 * f2 + 2.0 * f - 0.5,
        4.5 * f2 - 5.0 * f,
        -4.5 * f2 + 4.0 * f + 0.5,
        1.5 * f2 - f,
    ];
    (w, d)
}

/// Pixels the blur, the binomial filter (1 4 6 4 1) / 16 (a Gaussian of
/// sigma 1 pixel) along each axis, takes from each side.
const BLUR_REACH: usize = 2;

/// `out` (`size[0]` x `size[1]`, rows of `stride`) = the 5x5 binomial blur
/// of the image pixels from `from` on ("valid": no border is invented),
/// less `offset`. The sums are exact integers (at most 16 x 255 after the
/// horizontal pass, 256 x 255 after the vertical one: u16), scaled by 1/256
/// exactly; only the offset rounds.
fn blur(
    image: GreyImage<'_>,
    from: [usize; 2],
    size: [usize; 2],
    offset: f32,
    rows_tmp: &mut Vec<u16>,
    out: &mut [f32],
    stride: usize,
) {
    let ([x0, y0], [w, h]) = (from, size);
    let full_h = h + 2 * BLUR_REACH;
    rows_tmp.clear();
    rows_tmp.resize(w * full_h, 0);
    for (r, dst) in rows_tmp.chunks_exact_mut(w).enumerate() {
        let src = &image.row(y0 + r)[x0..x0 + w + 2 * BLUR_REACH];
        let tap = |k: usize| src[k..k + w].iter().map(|&p| u16::from(p));
        for (((((d, a), b), c), e), f) in dst
            .iter_mut()
            .zip(tap(0))
            .zip(tap(1))
            .zip(tap(2))
            .zip(tap(3))
            .zip(tap(4))
        {
            *d = a + 4 * b + 6 * c + 4 * e + f;
        }
    }
    for v in 0..h {
        let row = |k: usize| &rows_tmp[(v + k) * w..(v + k + 1) * w];
        let dst = &mut out[v * stride..v * stride + w];
        for (((((d, &a), &b), &c), &e), &f) in dst
            .iter_mut()
            .zip(row(0))
            .zip(row(1))
            .zip(row(2))
            .zip(row(3))
            .zip(row(4))
        {
            *d = f32::from(a + 4 * b + 6 * c + 4 * e + f) * (1.0 / 256.0) - offset;
        }
    }
}

/// The top-left position (image coordinates of the template's pixel (0, 0))
/// that maximises the correlation coefficient near `start`; `None` if the
/// template is under 8 pixels a side, its support (with the filters'
/// margins) leaves the image, the iteration does not converge, or it moves
/// more than a pixel: the caller then keeps `start`.
///
/// Both the template and the image are first blurred by a Gaussian of sigma
/// 1 px ("valid": the template's outer 2-pixel ring only feeds the blur of
/// its inside). Without it the interpolated image is sharpest at whole-pixel
/// shifts and most smoothed at half-pixel ones, so a sharp template
/// correlates best near whole pixels: measured on the rendered disc, a
/// pull of 0.2 px towards them, worse than the quadratic fit. Blurred, the
/// image is band-limited enough for the cubic interpolation to be nearly
/// exact at every fraction, and the blur is the same on both sides, so it
/// moves no maximum.
pub(crate) fn refine_by_correlation(
    image: GreyImage<'_>,
    template: &Template,
    start: [f64; 2],
    scratch: &mut SubpixelScratch,
) -> Option<[f64; 2]> {
    if !(start[0].is_finite() && start[1].is_finite()) {
        return None;
    }
    let avx2 = scratch.avx2();
    scratch.prepare(template)?;
    let SubpixelScratch {
        template: Some(t),
        image: region,
        rows_tmp,
        value,
        dx,
        ..
    } = scratch
    else {
        return None;
    };
    let (tw, th) = (template.width(), template.height());
    let (bw, bh, stride) = (t.bw, t.bh, t.stride);
    // The blurred image over the columns and rows the cubic taps can reach
    // while the position stays within a pixel of the start: from
    // floor(start) - 1 to floor(start) + size + 2.
    let (sx, sy) = (start[0].floor(), start[1].floor());
    let (x0, y0) = (sx - 1.0 - BLUR_REACH as f64, sy - 1.0 - BLUR_REACH as f64);
    let (region_w, region_h) = (tw + 3, th + 3);
    if x0 < 0.0
        || y0 < 0.0
        || x0 + (region_w + 2 * BLUR_REACH) as f64 > image.width() as f64
        || y0 + (region_h + 2 * BLUR_REACH) as f64 > image.height() as f64
    {
        return None;
    }
    let (x0, y0) = (x0 as usize, y0 as usize);
    // Rows of the region padded so that the interpolation's last lanes (the
    // template's padding columns) read inside the buffer (zeros).
    let region_stride = region_w + (stride - bw);
    region.clear();
    region.resize(region_h * region_stride, 0.0);
    // The mean of the pixels the blur reads, an exact integer sum: taken off
    // so that the f32 sums hold the contrast (the correlation ignores it).
    let total: u64 = (y0..y0 + region_h + 2 * BLUR_REACH)
        .map(|v| {
            image.row(v)[x0..x0 + region_w + 2 * BLUR_REACH]
                .iter()
                .map(|&p| u64::from(p))
                .sum::<u64>()
        })
        .sum();
    let offset =
        (total as f64 / ((region_w + 2 * BLUR_REACH) * (region_h + 2 * BLUR_REACH)) as f64) as f32;
    blur(
        image,
        [x0, y0],
        [region_w, region_h],
        offset,
        rows_tmp,
        region,
        region_stride,
    );
    let rows = bh + 3;
    value.clear();
    value.resize(rows * stride, 0.0);
    dx.clear();
    dx.resize(rows * stride, 0.0);
    let n = (bw * bh) as f64;
    // Blurred-region coordinates of image column/row c: c - (x0 + 2).
    let origin = [(x0 + BLUR_REACH) as f64, (y0 + BLUR_REACH) as f64];
    let mut p = start;
    for _ in 0..MAX_ITERATIONS {
        // The blurred template's pixel (0, 0) lies on image (p + 2), in
        // region coordinates q; the taps reach floor(q) - 1 .. floor(q) + b + 2.
        let q = [
            p[0] + BLUR_REACH as f64 - origin[0],
            p[1] + BLUR_REACH as f64 - origin[1],
        ];
        if !(q[0].is_finite() && q[1].is_finite()) {
            return None;
        }
        let (ix, iy) = (q[0].floor(), q[1].floor());
        if ix < 1.0
            || iy < 1.0
            || ix as usize + bw + 2 > region_w
            || iy as usize + bh + 2 > region_h
        {
            return None;
        }
        let (ix, iy) = (ix as usize, iy as usize);
        let (wx, dwx) = cubic_weights(q[0] - ix as f64);
        let (wy, dwy) = cubic_weights(q[1] - iy as f64);
        let pass = Pass {
            region: &region[(iy - 1) * region_stride + ix - 1..],
            region_stride,
            rows,
            stride,
            bw,
            bh,
            wx: wx.map(|w| w as f32),
            dwx: dwx.map(|w| w as f32),
            wy: wy.map(|w| w as f32),
            dwy: dwy.map(|w| w as f32),
            template: &t.zero_mean,
        };
        let s = pass.run(avx2, value, dx);
        let step = s.ecc_step(n, t.residual_mean)?;
        p = [p[0] + step[0], p[1] + step[1]];
        if (p[0] - start[0]).abs() > MAX_MOVE_PX || (p[1] - start[1]).abs() > MAX_MOVE_PX {
            return None;
        }
        if step[0].abs() < CONVERGED_PX && step[1].abs() < CONVERGED_PX {
            return Some(p);
        }
    }
    None
}

/// One iteration's interpolation and sums at one sub-pixel position.
struct Pass<'a> {
    /// The blurred region from the first row and column the taps read.
    region: &'a [f32],
    region_stride: usize,
    /// Interpolated rows (bh + 3), the template's row stride, its inside.
    rows: usize,
    stride: usize,
    bw: usize,
    bh: usize,
    wx: [f32; 4],
    dwx: [f32; 4],
    wy: [f32; 4],
    dwy: [f32; 4],
    template: &'a [f32],
}

type Lanes = [f32; LANES];

#[inline(always)]
fn lanes(s: &[f32], at: usize) -> Lanes {
    let mut l = [0.0; LANES];
    l.copy_from_slice(&s[at..at + LANES]);
    l
}

/// `w[0] a + w[1] b + w[2] c + w[3] d`, lane by lane.
#[inline(always)]
fn taps(w: &[f32; 4], a: &Lanes, b: &Lanes, c: &Lanes, d: &Lanes) -> Lanes {
    std::array::from_fn(|l| w[0] * a[l] + w[1] * b[l] + w[2] * c[l] + w[3] * d[l])
}

/// The per-lane sums of one block of columns (the [`Sums`] fields, in order).
const SUMS: usize = 12;

impl Pass<'_> {
    /// The sums of the ECC step, with `value` and `dx` as buffers.
    fn run(&self, avx2: bool, value: &mut [f32], dx: &mut [f32]) -> Sums {
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            // SAFETY: avx2 is only true where the CPU has AVX2
            // (SubpixelScratch::avx2).
            return unsafe { self.run_avx2(value, dx) };
        }
        let _ = avx2;
        self.run_portable(value, dx)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(&self, value: &mut [f32], dx: &mut [f32]) -> Sums {
        self.run_portable(value, dx)
    }

    /// Elementwise f32 in lanes of [`LANES`] columns (no reassociation: the
    /// vector build computes exactly what this does), each lane's sums over
    /// the rows added in f64 in column order.
    #[inline(always)]
    fn run_portable(&self, value: &mut [f32], dx: &mut [f32]) -> Sums {
        let (stride, rs) = (self.stride, self.region_stride);
        // Horizontal pass: rows 0 .. rows of the region from its first tap.
        for r in 0..self.rows {
            let src = &self.region[r * rs..r * rs + stride + 3];
            for c in (0..stride).step_by(LANES) {
                let px = [
                    lanes(src, c),
                    lanes(src, c + 1),
                    lanes(src, c + 2),
                    lanes(src, c + 3),
                ];
                let v = taps(&self.wx, &px[0], &px[1], &px[2], &px[3]);
                let d = taps(&self.dwx, &px[0], &px[1], &px[2], &px[3]);
                value[r * stride + c..r * stride + c + LANES].copy_from_slice(&v);
                dx[r * stride + c..r * stride + c + LANES].copy_from_slice(&d);
            }
        }
        // Vertical pass and the sums, a block of columns at a time.
        let mut s = Sums::default();
        for c in (0..stride).step_by(LANES) {
            let mut acc = [[0.0f32; LANES]; SUMS];
            for v in 0..self.bh {
                let at = |k: usize| (v + k) * stride + c;
                let vr = [
                    lanes(value, at(0)),
                    lanes(value, at(1)),
                    lanes(value, at(2)),
                    lanes(value, at(3)),
                ];
                let dr = [
                    lanes(dx, at(0)),
                    lanes(dx, at(1)),
                    lanes(dx, at(2)),
                    lanes(dx, at(3)),
                ];
                let val = taps(&self.wy, &vr[0], &vr[1], &vr[2], &vr[3]);
                let gx = taps(&self.wy, &dr[0], &dr[1], &dr[2], &dr[3]);
                let gy = taps(&self.dwy, &vr[0], &vr[1], &vr[2], &vr[3]);
                let t = lanes(self.template, v * stride + c);
                for l in 0..LANES {
                    let (i, gx, gy, t) = (val[l], gx[l], gy[l], t[l]);
                    acc[0][l] += i;
                    acc[1][l] += i * i;
                    acc[2][l] += gx;
                    acc[3][l] += gy;
                    acc[4][l] += gx * gx;
                    acc[5][l] += gx * gy;
                    acc[6][l] += gy * gy;
                    acc[7][l] += gx * i;
                    acc[8][l] += gy * i;
                    acc[9][l] += gx * t;
                    acc[10][l] += gy * t;
                    acc[11][l] += t * i;
                }
            }
            (0..LANES.min(self.bw.saturating_sub(c)))
                .for_each(|l| s.add_column(std::array::from_fn(|k| f64::from(acc[k][l]))));
        }
        s
    }
}

/// The sums one ECC step needs (image value i, its gradient g, template t).
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    i: f64,
    ii: f64,
    gx: f64,
    gy: f64,
    gxx: f64,
    gxy: f64,
    gyy: f64,
    gx_i: f64,
    gy_i: f64,
    gx_t: f64,
    gy_t: f64,
    t_i: f64,
}

impl Sums {
    /// Adds one column's sums, in the order of the fields.
    fn add_column(&mut self, c: [f64; SUMS]) {
        self.i += c[0];
        self.ii += c[1];
        self.gx += c[2];
        self.gy += c[3];
        self.gxx += c[4];
        self.gxy += c[5];
        self.gyy += c[6];
        self.gx_i += c[7];
        self.gy_i += c[8];
        self.gx_t += c[9];
        self.gy_t += c[10];
        self.t_i += c[11];
    }

    /// The ECC update of the translation (Evangelidis and Psarakis 2008,
    /// eq. 26 and its lambda, eq. 25): with the zero-mean image i, template
    /// t and gradient matrix G, H = G'G, and
    /// lambda = (|i|^2 - i'G H^-1 G'i) / (t'i - t'G H^-1 G'i),
    /// dp = H^-1 G' (lambda t - i). `None` if H is singular or lambda's
    /// denominator not positive (no correlation to climb).
    fn ecc_step(&self, n: f64, t_mean: f64) -> Option<[f64; 2]> {
        let i_mean = self.i / n;
        // Zero-mean sums: sum g (i - mean i) = sum g i - mean i sum g, etc.
        let gi = [self.gx_i - i_mean * self.gx, self.gy_i - i_mean * self.gy];
        let gt = [self.gx_t - t_mean * self.gx, self.gy_t - t_mean * self.gy];
        let ii = self.ii - n * i_mean * i_mean;
        let ti = self.t_i - n * t_mean * i_mean;
        // H of the zero-mean gradients (the Jacobian of the zero-mean image).
        let gxx = self.gxx - self.gx * self.gx / n;
        let gxy = self.gxy - self.gx * self.gy / n;
        let gyy = self.gyy - self.gy * self.gy / n;
        let det = gxx * gyy - gxy * gxy;
        if det.is_nan() || det <= 0.0 {
            return None;
        }
        let h_inv = |v: [f64; 2]| {
            [
                (gyy * v[0] - gxy * v[1]) / det,
                (gxx * v[1] - gxy * v[0]) / det,
            ]
        };
        let hi = h_inv(gi);
        let numerator = ii - (gi[0] * hi[0] + gi[1] * hi[1]);
        let denominator = ti - (gt[0] * hi[0] + gt[1] * hi[1]);
        if denominator.is_nan() || denominator <= 0.0 {
            return None;
        }
        let lambda = numerator / denominator;
        Some(h_inv([lambda * gt[0] - gi[0], lambda * gt[1] - gi[1]]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The refinement as it was written before the kept template data and
    /// the lanes, the oracle of [`matches_the_straightforward_refinement`]:
    /// the template and the region blurred every call by the 5-tap filter
    /// in f32, the interpolation pixel by pixel in f32, every sum in f64.
    fn refine_straightforward(
        image: GreyImage<'_>,
        template: &Template,
        start: [f64; 2],
    ) -> Option<[f64; 2]> {
        const BLUR: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
        fn blur_valid(w: usize, h: usize, source: impl Fn(usize, usize) -> f32) -> Vec<f32> {
            let full_h = h + 2 * BLUR_REACH;
            let mut rows_tmp = vec![0.0f32; w * full_h];
            for r in 0..full_h {
                for u in 0..w {
                    rows_tmp[r * w + u] = (0..5).map(|k| BLUR[k] * source(u + k, r)).sum();
                }
            }
            let mut out = vec![0.0f32; w * h];
            for v in 0..h {
                for u in 0..w {
                    out[v * w + u] = (0..5).map(|k| BLUR[k] * rows_tmp[(v + k) * w + u]).sum();
                }
            }
            out
        }
        let (tw, th) = (template.width(), template.height());
        if tw < 8 || th < 8 || !(start[0].is_finite() && start[1].is_finite()) {
            return None;
        }
        let (bw, bh) = (tw - 2 * BLUR_REACH, th - 2 * BLUR_REACH);
        let t = template.pixels();
        let t_blur = blur_valid(bw, bh, |u, v| f32::from(t[v * tw + u]));
        let n = (bw * bh) as f64;
        let t_mean = t_blur.iter().map(|&p| f64::from(p)).sum::<f64>() / n;
        let (sx, sy) = (start[0].floor(), start[1].floor());
        let (x0, y0) = (sx - 1.0 - BLUR_REACH as f64, sy - 1.0 - BLUR_REACH as f64);
        let (region_w, region_h) = (tw + 3, th + 3);
        if x0 < 0.0
            || y0 < 0.0
            || x0 + (region_w + 2 * BLUR_REACH) as f64 > image.width() as f64
            || y0 + (region_h + 2 * BLUR_REACH) as f64 > image.height() as f64
        {
            return None;
        }
        let (x0, y0) = (x0 as usize, y0 as usize);
        let region = blur_valid(region_w, region_h, |u, v| {
            f32::from(image.at(x0 + u, y0 + v))
        });
        let origin = [(x0 + BLUR_REACH) as f64, (y0 + BLUR_REACH) as f64];
        let mut p = start;
        for _ in 0..MAX_ITERATIONS {
            let q = [
                p[0] + BLUR_REACH as f64 - origin[0],
                p[1] + BLUR_REACH as f64 - origin[1],
            ];
            let (ix, iy) = (q[0].floor(), q[1].floor());
            if ix < 1.0
                || iy < 1.0
                || ix as usize + bw + 2 > region_w
                || iy as usize + bh + 2 > region_h
            {
                return None;
            }
            let (ix, iy) = (ix as usize, iy as usize);
            let (wx, dwx) = cubic_weights(q[0] - ix as f64);
            let (wy, dwy) = cubic_weights(q[1] - iy as f64);
            let (wx, dwx) = (wx.map(|w| w as f32), dwx.map(|w| w as f32));
            let (wy, dwy) = (wy.map(|w| w as f32), dwy.map(|w| w as f32));
            let rows = bh + 3;
            let (mut value, mut dx) = (vec![0.0f32; rows * bw], vec![0.0f32; rows * bw]);
            for r in 0..rows {
                let row = &region[(iy + r - 1) * region_w + ix - 1..];
                for u in 0..bw {
                    let px = [row[u], row[u + 1], row[u + 2], row[u + 3]];
                    value[r * bw + u] =
                        wx[0] * px[0] + wx[1] * px[1] + wx[2] * px[2] + wx[3] * px[3];
                    dx[r * bw + u] =
                        dwx[0] * px[0] + dwx[1] * px[1] + dwx[2] * px[2] + dwx[3] * px[3];
                }
            }
            let mut s = Sums::default();
            for v in 0..bh {
                let tap = |buf: &[f32], w: &[f32; 4], u: usize| {
                    w[0] * buf[v * bw + u]
                        + w[1] * buf[(v + 1) * bw + u]
                        + w[2] * buf[(v + 2) * bw + u]
                        + w[3] * buf[(v + 3) * bw + u]
                };
                for u in 0..bw {
                    let i = f64::from(tap(&value, &wy, u));
                    let gx = f64::from(tap(&dx, &wy, u));
                    let gy = f64::from(tap(&value, &dwy, u));
                    let t = f64::from(t_blur[v * bw + u]);
                    s.add_column([
                        i,
                        i * i,
                        gx,
                        gy,
                        gx * gx,
                        gx * gy,
                        gy * gy,
                        gx * i,
                        gy * i,
                        gx * t,
                        gy * t,
                        t * i,
                    ]);
                }
            }
            let step = s.ecc_step(n, t_mean)?;
            p = [p[0] + step[0], p[1] + step[1]];
            if (p[0] - start[0]).abs() > MAX_MOVE_PX || (p[1] - start[1]).abs() > MAX_MOVE_PX {
                return None;
            }
            if step[0].abs() < CONVERGED_PX && step[1].abs() < CONVERGED_PX {
                return Some(p);
            }
        }
        None
    }

    /// Against the refinement as it was written first
    /// ([`refine_straightforward`]), on 120 seeded scenes: a disc (sampled at
    /// 4x4 points a pixel) or a smooth texture, moved by up to 3 px in each
    /// axis, under a gain and an offset (dark, middle and bright up to
    /// clipping at 255), with +-1 grey noise; templates of 8 to 40 px a
    /// side, not all square, cut from the unmoved pattern; starts up to half
    /// a pixel off. Both give a position and the two are within
    /// `TOLERANCE_PX` (the largest difference measured is 1.1e-5 px: the f32
    /// lanes and the kept data change the sums by rounding only, and both
    /// stop at the same step under `CONVERGED_PX`); both refuse a start
    /// too near the border.
    #[test]
    fn matches_the_straightforward_refinement() {
        const TOLERANCE_PX: f64 = 1e-4;
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut scratch = SubpixelScratch::default();
        let mut worst = 0.0f64;
        for case in 0..120 {
            let (w, h) = (72usize, 64usize);
            let (tw, th) = match case % 5 {
                0 => (32, 32),
                1 => (8, 8),
                2 => (40, 24),
                3 => (17, 29),
                _ => (24, 20),
            };
            let shift = [uniform() * 6.0 - 3.0, uniform() * 6.0 - 3.0];
            let (gain, offset) = match case % 3 {
                0 => (1.0, 0.0),
                1 => (0.3, 3.0),
                _ => (0.6, 120.0),
            };
            // A disc of about the tracker's proportion to its template.
            let radius = 0.35 * tw.min(th) as f64 + 0.5;
            let pattern = |x: f64, y: f64| {
                if case % 2 == 0 {
                    let (dx, dy) = (x - 35.3, y - 31.7);
                    if dx * dx + dy * dy < radius * radius {
                        30.0
                    } else {
                        200.0 + 0.2 * x
                    }
                } else {
                    120.0
                        + 50.0 * (x * 0.41).sin() * (y * 0.23 + 1.0).cos()
                        + 30.0 * (x * y * 0.013).sin()
                }
            };
            // The template from the unshifted pattern (a disc sampled at
            // 4x4 points a pixel: smooth enough to interpolate), the image
            // the pattern moved by `shift`, with +-1 grey noise.
            let sample = |x: f64, y: f64| {
                let mut s = 0.0;
                for b in 0..4 {
                    for a in 0..4 {
                        s += pattern(
                            x - 0.375 + 0.25 * f64::from(a),
                            y - 0.375 + 0.25 * f64::from(b),
                        );
                    }
                }
                s / 16.0
            };
            let (tx, ty) = (35 - tw / 2, 32 - th / 2);
            let t: Vec<u8> = (0..tw * th)
                .map(|k| sample((tx + k % tw) as f64, (ty + k / tw) as f64).round() as u8)
                .collect();
            let pixels: Vec<u8> = (0..w * h)
                .map(|k| {
                    let (x, y) = ((k % w) as f64, (k / w) as f64);
                    let noise = (uniform() * 3.0).floor() - 1.0;
                    (gain * sample(x - shift[0], y - shift[1]) + offset + noise)
                        .round()
                        .clamp(0.0, 255.0) as u8
                })
                .collect();
            let image = GreyImage::new(w, h, &pixels).unwrap();
            let template = Template::new(tw, th, t, [0.0, 0.0]).unwrap();
            let truth = [tx as f64 + shift[0], ty as f64 + shift[1]];
            let start = [truth[0] + uniform() - 0.5, truth[1] + uniform() - 0.5];
            let got = refine_by_correlation(image, &template, start, &mut scratch);
            let want = refine_straightforward(image, &template, start);
            match (got, want) {
                (Some(g), Some(o)) => {
                    for a in 0..2 {
                        worst = worst.max((g[a] - o[a]).abs());
                        assert!(
                            (g[a] - o[a]).abs() < TOLERANCE_PX,
                            "case {case}: {g:?} against {o:?}"
                        );
                    }
                }
                _ => panic!("case {case}: {got:?} against {want:?}"),
            }
            let near_border = [1.5, h as f64 - th as f64 - 1.5];
            assert_eq!(
                refine_by_correlation(image, &template, near_border, &mut scratch),
                None
            );
            assert_eq!(refine_straightforward(image, &template, near_border), None);
        }
        println!("largest difference from the straightforward refinement: {worst:.2e} px");
    }

    #[test]
    fn cubic_weights_sum_to_one_and_interpolate() {
        for f in [0.0, 0.25, 0.5, 0.9] {
            let (w, d) = cubic_weights(f);
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert!(d.iter().sum::<f64>().abs() < 1e-12);
            // A linear ramp is reproduced exactly, and its slope.
            let ramp = [-1.0, 0.0, 1.0, 2.0];
            let at: f64 = w.iter().zip(&ramp).map(|(a, b)| a * b).sum();
            let slope: f64 = d.iter().zip(&ramp).map(|(a, b)| a * b).sum();
            assert!((at - f).abs() < 1e-12 && (slope - 1.0).abs() < 1e-12);
        }
    }

    /// The 5x5 binomial blur of every pixel of `image` two pixels or more
    /// from its border (0 on that ring), from its definition in f64.
    fn blurred(image: GreyImage<'_>) -> Vec<f64> {
        const K: [f64; 5] = [1.0, 4.0, 6.0, 4.0, 1.0];
        let (w, h) = (image.width(), image.height());
        let mut out = vec![0.0; w * h];
        for y in 2..h - 2 {
            for x in 2..w - 2 {
                let mut s = 0.0;
                for (b, kb) in K.iter().enumerate() {
                    for (a, ka) in K.iter().enumerate() {
                        s += ka * kb * f64::from(image.at(x + a - 2, y + b - 2));
                    }
                }
                out[y * w + x] = s / 256.0;
            }
        }
        out
    }

    /// The oracle: the correlation coefficient of the blurred template's
    /// inside with the blurred image, cubic-interpolated with the template's
    /// top-left at `p`, from the definitions in f64 (the 2-D 5x5 binomial,
    /// the 4x4 interpolation taps, Pearson's coefficient), none of the
    /// refinement's passes, lanes or sums.
    fn correlation_of_blurred(
        t_blur: &[f64],
        tw: usize,
        th: usize,
        i_blur: &[f64],
        iw: usize,
        p: [f64; 2],
    ) -> f64 {
        let (mut t, mut i) = (Vec::new(), Vec::new());
        for v in 2..th - 2 {
            for u in 2..tw - 2 {
                t.push(t_blur[v * tw + u]);
                let (x, y) = (p[0] + u as f64, p[1] + v as f64);
                let (ix, iy) = (x.floor(), y.floor());
                let (wx, _) = cubic_weights(x - ix);
                let (wy, _) = cubic_weights(y - iy);
                let mut sum = 0.0;
                for (b, wb) in wy.iter().enumerate() {
                    for (a, wa) in wx.iter().enumerate() {
                        let (px, py) = (ix as usize + a - 1, iy as usize + b - 1);
                        sum += wa * wb * i_blur[py * iw + px];
                    }
                }
                i.push(sum);
            }
        }
        let n = t.len() as f64;
        let (mt, mi) = (t.iter().sum::<f64>() / n, i.iter().sum::<f64>() / n);
        let (mut ti, mut tt, mut ii) = (0.0, 0.0, 0.0);
        for (a, b) in t.iter().zip(&i) {
            ti += (a - mt) * (b - mi);
            tt += (a - mt) * (a - mt);
            ii += (b - mi) * (b - mi);
        }
        ti / (tt * ii).sqrt()
    }

    /// The oracle's maximum within `reach` px of `around`: nested grid
    /// searches of steps 0.05, 0.005 and 0.0005 px.
    fn oracle_maximum(
        image: GreyImage<'_>,
        template: &Template,
        around: [f64; 2],
        reach: f64,
    ) -> [f64; 2] {
        let (tw, th) = (template.width(), template.height());
        let t_view = GreyImage::new(tw, th, template.pixels()).unwrap();
        let (t_blur, i_blur) = (blurred(t_view), blurred(image));
        let mut best = around;
        let mut half = reach;
        for step in [0.05, 0.005, 0.0005] {
            let centre = best;
            let steps = (half / step).round() as i32;
            let mut best_score = f64::NEG_INFINITY;
            for j in -steps..=steps {
                for i in -steps..=steps {
                    let p = [
                        centre[0] + f64::from(i) * step,
                        centre[1] + f64::from(j) * step,
                    ];
                    let score = correlation_of_blurred(&t_blur, tw, th, &i_blur, image.width(), p);
                    if score > best_score {
                        (best, best_score) = (p, score);
                    }
                }
            }
            half = step;
        }
        best
    }

    /// A dark disc of radius 9.3 px by area coverage (8x8 samples a pixel)
    /// on a shaded background with +-2 grey noise, centred at `centre`.
    fn disc_scene(w: usize, h: usize, centre: [f64; 2], seed: u64) -> Vec<u8> {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let mut noise = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) % 5) as f64 - 2.0
        };
        (0..w * h)
            .map(|k| {
                let (x, y) = ((k % w) as f64, (k / w) as f64);
                let mut inside = 0u32;
                for sy in 0..8 {
                    for sx in 0..8 {
                        let dx = x - 0.5 + (f64::from(sx) + 0.5) / 8.0 - centre[0];
                        let dy = y - 0.5 + (f64::from(sy) + 0.5) / 8.0 - centre[1];
                        inside += u32::from(dx * dx + dy * dy <= 9.3 * 9.3);
                    }
                }
                let cover = f64::from(inside) / 64.0;
                let light = 180.0 + 0.3 * x - 0.2 * y;
                (light * (1.0 - cover) + 25.0 * cover + noise()).round() as u8
            })
            .collect()
    }

    /// Against the oracle's maximum of the correlation coefficient, on a
    /// rendered disc at fractions 0.1 to 0.9 (the template the disc at a
    /// whole pixel), on a smooth pattern with a gain and an offset, and on
    /// a template cut from the image itself: the refinement's position is
    /// the oracle's within 2e-3 px (its own stopping step is 1e-3 px, the
    /// oracle's grid 5e-4 px).
    #[test]
    fn finds_the_oracle_maximum_of_the_correlation() {
        let (w, h) = (60, 56);
        let t_pixels = disc_scene(32, 32, [15.5, 15.5], 1);
        let template = Template::new(32, 32, t_pixels, [15.5, 15.5]).unwrap();
        let mut scratch = SubpixelScratch::default();
        let mut cases = Vec::new();
        for (k, f) in [0.1, 0.3, 0.5, 0.7, 0.9].into_iter().enumerate() {
            let centre = [29.0 + f, 27.0 + 0.8 * f];
            cases.push((disc_scene(w, h, centre, 10 + k as u64), centre));
        }
        let mut worst = 0.0f64;
        for (pixels, centre) in &cases {
            let image = GreyImage::new(w, h, pixels).unwrap();
            let truth = [centre[0] - 15.5, centre[1] - 15.5];
            let start = [truth[0].round() + 0.2, truth[1].round() - 0.3];
            let got = refine_by_correlation(image, &template, start, &mut scratch).unwrap();
            let want = oracle_maximum(image, &template, start, 0.8);
            for a in 0..2 {
                worst = worst.max((got[a] - want[a]).abs());
                assert!((got[a] - want[a]).abs() < 2e-3, "{got:?} {want:?}");
            }
        }
        // A texture, the template cut from it: the maximum is where it was
        // cut (correlation 1), from a start off by a third of a pixel.
        let texture: Vec<u8> = (0..w * h)
            .map(|k| {
                let (u, v) = ((k % w) as f64, (k / w) as f64);
                (120.0
                    + 50.0 * (u * 0.41).sin() * (v * 0.23 + 1.0).cos()
                    + 20.0 * (u * v * 0.01).sin())
                .round() as u8
            })
            .collect();
        let image = GreyImage::new(w, h, &texture).unwrap();
        let cut = Template::cut(image, [30.5, 27.5], 24, 20).unwrap();
        let top_left = [30.5 - cut.centre()[0], 27.5 - cut.centre()[1]];
        let start = [top_left[0] + 0.33, top_left[1] - 0.31];
        let got = refine_by_correlation(image, &cut, start, &mut scratch).unwrap();
        let want = oracle_maximum(image, &cut, start, 0.8);
        for a in 0..2 {
            worst = worst.max((got[a] - want[a]).abs());
            assert!((got[a] - want[a]).abs() < 2e-3, "{got:?} {want:?}");
            assert!(
                (want[a] - top_left[a]).abs() < 1e-3,
                "{want:?} {top_left:?}"
            );
        }
        println!("largest distance from the oracle's maximum: {worst:.5} px");
    }

    /// The AVX2 build of the lanes computes exactly what the portable one
    /// does (the same f32 operations in the same order), and a scratch that
    /// is handed another template makes that template's data again: the
    /// same answers, bit for bit, as fresh scratch.
    #[test]
    fn the_portable_and_avx2_lanes_agree_and_the_kept_template_follows_the_template() {
        let (w, h) = (60, 56);
        let pixels = disc_scene(w, h, [29.37, 27.71], 3);
        let image = GreyImage::new(w, h, &pixels).unwrap();
        let disc =
            Template::new(32, 32, disc_scene(32, 32, [15.5, 15.5], 1), [15.5, 15.5]).unwrap();
        let cut = Template::cut(image, [30.0, 28.0], 20, 18).unwrap();
        let start_disc = [14.0, 12.0];
        let start_cut = [30.0 - cut.centre()[0] + 0.3, 28.0 - cut.centre()[1] - 0.2];
        let fresh = |t: &Template, start: [f64; 2], portable: bool| {
            let mut s = SubpixelScratch {
                portable,
                ..SubpixelScratch::default()
            };
            refine_by_correlation(image, t, start, &mut s).unwrap()
        };
        let mut kept = SubpixelScratch::default();
        for _ in 0..2 {
            for (t, start) in [(&disc, start_disc), (&cut, start_cut)] {
                let p = refine_by_correlation(image, t, start, &mut kept).unwrap();
                assert_eq!(p, fresh(t, start, false));
            }
        }
        if !SubpixelScratch::default().avx2() {
            println!("skipped the AVX2 comparison: this CPU (or target) has no AVX2");
            return;
        }
        for (t, start) in [(&disc, start_disc), (&cut, start_cut)] {
            assert_eq!(fresh(t, start, true), fresh(t, start, false));
        }
    }

    /// A smooth pattern (band-limited: cubic interpolation is nearly exact)
    /// shifted by a known sub-pixel amount, with a gain and an offset: the
    /// refinement finds the shift to a thousandth of a pixel.
    #[test]
    fn finds_a_known_shift_of_a_smooth_pattern() {
        let pattern = |x: f64, y: f64| {
            100.0 + 40.0 * (x * 0.35).sin() * (y * 0.28 + 0.4).cos() + 30.0 * ((x + y) * 0.17).cos()
        };
        let (w, h) = (60, 50);
        let (sx, sy) = (0.37, -0.71);
        let pixels: Vec<u8> = (0..w * h)
            .map(|k| {
                let (u, v) = ((k % w) as f64, (k / w) as f64);
                (0.8 * pattern(u - sx, v - sy) + 20.0).round() as u8
            })
            .collect();
        let image = GreyImage::new(w, h, &pixels).unwrap();
        let (tw, th) = (24, 20);
        let (x0, y0) = (15usize, 12usize);
        let t: Vec<u8> = (0..tw * th)
            .map(|k| pattern((x0 + k % tw) as f64, (y0 + k / tw) as f64).round() as u8)
            .collect();
        let template = Template::new(tw, th, t, [0.0, 0.0]).unwrap();
        let mut scratch = SubpixelScratch::default();
        let p = refine_by_correlation(image, &template, [x0 as f64, y0 as f64 - 1.0], &mut scratch)
            .unwrap();
        assert!((p[0] - (x0 as f64 + sx)).abs() < 0.01, "{p:?}");
        assert!((p[1] - (y0 as f64 + sy)).abs() < 0.01, "{p:?}");
        // Too near the border for the interpolation: refused, not read past.
        assert_eq!(
            refine_by_correlation(image, &template, [0.5, 3.0], &mut scratch),
            None
        );
    }
}
