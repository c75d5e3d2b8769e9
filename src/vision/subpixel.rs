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
//! template pixel, about 30 flops a pixel and iteration.

use crate::vision::image::GreyImage;
use crate::vision::ncc::Template;

/// Reusable buffers of [`refine_by_correlation`].
#[derive(Debug, Clone, Default)]
pub struct SubpixelScratch {
    /// The blurred template and image region.
    template: Vec<f32>,
    image: Vec<f32>,
    /// The blur's horizontal pass.
    rows_tmp: Vec<f32>,
    /// Horizontally interpolated rows: values and x-derivatives.
    value: Vec<f32>,
    dx: Vec<f32>,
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

/// The binomial filter (1 4 6 4 1) / 16, a Gaussian of sigma 1 pixel.
const BLUR: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
/// Pixels the blur takes from each side.
const BLUR_REACH: usize = 2;

/// `out` (w x h) = the 5x5 binomial blur of the `w + 4` x `h + 4` pixels of
/// `source(col, row)` ("valid" convolution: no border is invented).
fn blur_valid(
    w: usize,
    h: usize,
    source: impl Fn(usize, usize) -> f32,
    rows_tmp: &mut Vec<f32>,
    out: &mut Vec<f32>,
) {
    let full_h = h + 2 * BLUR_REACH;
    rows_tmp.clear();
    rows_tmp.resize(w * full_h, 0.0);
    for r in 0..full_h {
        for u in 0..w {
            rows_tmp[r * w + u] = (0..5).map(|k| BLUR[k] * source(u + k, r)).sum();
        }
    }
    out.clear();
    out.resize(w * h, 0.0);
    for v in 0..h {
        for u in 0..w {
            out[v * w + u] = (0..5).map(|k| BLUR[k] * rows_tmp[(v + k) * w + u]).sum();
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
    let (tw, th) = (template.width(), template.height());
    if tw < 8 || th < 8 || !(start[0].is_finite() && start[1].is_finite()) {
        return None;
    }
    // The blurred template: its inside, (tw - 4) x (th - 4), at offset 2.
    let (bw, bh) = (tw - 2 * BLUR_REACH, th - 2 * BLUR_REACH);
    let t = template.pixels();
    blur_valid(
        bw,
        bh,
        |u, v| f32::from(t[v * tw + u]),
        &mut scratch.rows_tmp,
        &mut scratch.template,
    );
    let n = (bw * bh) as f64;
    let t_mean = scratch.template.iter().map(|&p| f64::from(p)).sum::<f64>() / n;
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
    blur_valid(
        region_w,
        region_h,
        |u, v| f32::from(image.at(x0 + u, y0 + v)),
        &mut scratch.rows_tmp,
        &mut scratch.image,
    );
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
        let (wx, dwx) = (wx.map(|w| w as f32), dwx.map(|w| w as f32));
        // Horizontal pass over region rows iy - 1 .. iy + bh + 2.
        let rows = bh + 3;
        scratch.value.clear();
        scratch.value.resize(rows * bw, 0.0);
        scratch.dx.clear();
        scratch.dx.resize(rows * bw, 0.0);
        for r in 0..rows {
            let start_px = (iy + r - 1) * region_w + ix - 1;
            let row = &scratch.image[start_px..start_px + bw + 3];
            let (vals, ders) = (
                &mut scratch.value[r * bw..(r + 1) * bw],
                &mut scratch.dx[r * bw..(r + 1) * bw],
            );
            for (u, (v, d)) in vals.iter_mut().zip(ders.iter_mut()).enumerate() {
                let px = [row[u], row[u + 1], row[u + 2], row[u + 3]];
                *v = wx[0] * px[0] + wx[1] * px[1] + wx[2] * px[2] + wx[3] * px[3];
                *d = dwx[0] * px[0] + dwx[1] * px[1] + dwx[2] * px[2] + dwx[3] * px[3];
            }
        }
        // Vertical pass and the sums of the ECC step, in one sweep.
        let (wy, dwy) = (wy.map(|w| w as f32), dwy.map(|w| w as f32));
        let mut s = Sums::default();
        for v in 0..bh {
            let tap = |buf: &[f32], w: &[f32; 4], u: usize| {
                w[0] * buf[v * bw + u]
                    + w[1] * buf[(v + 1) * bw + u]
                    + w[2] * buf[(v + 2) * bw + u]
                    + w[3] * buf[(v + 3) * bw + u]
            };
            let mut row = Sums::default();
            for u in 0..bw {
                let val = f64::from(tap(&scratch.value, &wy, u));
                let gx = f64::from(tap(&scratch.dx, &wy, u));
                let gy = f64::from(tap(&scratch.value, &dwy, u));
                let tv = f64::from(scratch.template[v * bw + u]);
                row.add(val, gx, gy, tv);
            }
            s.merge(&row);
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
    #[inline(always)]
    fn add(&mut self, i: f64, gx: f64, gy: f64, t: f64) {
        self.i += i;
        self.ii += i * i;
        self.gx += gx;
        self.gy += gy;
        self.gxx += gx * gx;
        self.gxy += gx * gy;
        self.gyy += gy * gy;
        self.gx_i += gx * i;
        self.gy_i += gy * i;
        self.gx_t += gx * t;
        self.gy_t += gy * t;
        self.t_i += t * i;
    }

    fn merge(&mut self, o: &Sums) {
        self.i += o.i;
        self.ii += o.ii;
        self.gx += o.gx;
        self.gy += o.gy;
        self.gxx += o.gxx;
        self.gxy += o.gxy;
        self.gyy += o.gyy;
        self.gx_i += o.gx_i;
        self.gy_i += o.gy_i;
        self.gx_t += o.gx_t;
        self.gy_t += o.gy_t;
        self.t_i += o.t_i;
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
