//! The NCC's cross term in the frequency domain, for large search areas.
//!
//! The numerator of [`ncc`](crate::vision::ncc)'s score,
//! `n S_TI - S_T S_I = n sum (T - mean T) I`, is the correlation of the
//! zero-mean template with the image region. By the correlation theorem
//! (Lewis 1995, "Fast normalized cross-correlation", the numerator by FFT and
//! the denominators from running sums), on a W x H grid at least as large as
//! the region, the circular correlation
//!
//! ```text
//! c(x, y) = IDFT( DFT(I) conj(DFT(T')) )(x, y),   T' = T - mean T, zero-padded
//! ```
//!
//! equals the linear one at every valid top-left position (x + u < W and
//! y + v < H never wrap there). Cost: three 2-D transforms of W x H
//! (the template's is kept while the template and the grid stay the same),
//! O(W H log(W H)), against the direct O(positions x template pixels): it wins
//! on large areas with large templates (the crossover is measured:
//! [`prefers_fft`]).
//!
//! The transforms are real-to-complex along rows (realfft, W/2 + 1 columns
//! kept) and complex along columns (rustfft), with transposes between, in
//! f64. Rounding: the image region has its mean taken off first (which the
//! zero-mean template ignores), so the error scales with the region's
//! contrast, not its brightness; against the direct f64 definition the
//! scores agree to `FFT_SCORE_TOLERANCE` (tests below and in `ncc`).
//! Grid sides are the next products of 2, 3 and 5 (rustfft's fast radices).

use std::sync::Arc;

use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use rustfft::{Fft, FftPlanner};

use crate::vision::ncc_kernels::Kernel;

/// How far the FFT path's scores may be from the direct definition's, on
/// patches whose grey levels are not all equal (flat ones are 0 on both paths).
#[cfg(test)]
pub(crate) const FFT_SCORE_TOLERANCE: f64 = 1e-9;

/// The smallest 2^a 3^b 5^c at least `n`, even if `even` (the real
/// transform's fast path).
pub(crate) fn fast_size(n: usize, even: bool) -> usize {
    let mut best = usize::MAX;
    let mut p2 = 1usize;
    while p2 < 2 * n.max(1) {
        let mut p3 = p2;
        while p3 < 2 * n.max(1) {
            let mut p5 = p3;
            while p5 < 2 * n.max(1) {
                if p5 >= n && p5 < best && (!even || p5 % 2 == 0) {
                    best = p5;
                }
                p5 *= 5;
            }
            p3 *= 3;
        }
        p2 *= 2;
    }
    best
}

/// Whether the frequency-domain cross term is expected to be faster than
/// `kernel` for a `tw` x `th` template over `pw` x `ph` positions. Both paths
/// share the window sums and the score rows, so only the cross terms are
/// compared: the kernels' products (rows of positions padded to 16 and to 4
/// rows, template rows to quads) against the two transforms of the grid
/// (the template's spectrum is kept across searches). The constants are
/// least-squares fits to `cargo bench --bench vision_track -- ncc_fft`
/// (templates 16, 32, 64 over the six areas of benches/opencv_compare.py;
/// docs/vision.md, "Frequency domain").
pub(crate) fn prefers_fft(kernel: Kernel, tw: usize, th: usize, pw: usize, ph: usize) -> bool {
    direct_cost_ns(kernel, tw, th, pw, ph) > fft_cost_ns(tw, th, pw, ph)
}

/// The kernels' cross term: nanoseconds per product.
fn direct_cost_ns(kernel: Kernel, tw: usize, th: usize, pw: usize, ph: usize) -> f64 {
    let per_product = match kernel {
        Kernel::Portable => DIRECT_NS_PER_PRODUCT_PORTABLE,
        Kernel::Avx2 => DIRECT_NS_PER_PRODUCT_AVX2,
        // Not measured (the benchmark machine has AVX2 only): scaled by the
        // products a dot-product instruction makes, 32 and 64 against the
        // 16 of AVX2's vpmaddwd (ncc_kernels).
        Kernel::AvxVnni => DIRECT_NS_PER_PRODUCT_AVX2 / 2.0,
        Kernel::Avx512Vnni => DIRECT_NS_PER_PRODUCT_AVX2 / 4.0,
    };
    let products =
        (pw.div_ceil(16) * 16 * ph.div_ceil(4) * 4) as f64 * (tw.div_ceil(4) * 4 * th) as f64;
    products * per_product
}

/// The frequency domain's cross term: nanoseconds per grid point and log2
/// of the grid.
fn fft_cost_ns(tw: usize, th: usize, pw: usize, ph: usize) -> f64 {
    let grid = (fast_size(pw + tw - 1, true) * fast_size(ph + th - 1, false)) as f64;
    grid * grid.log2() * FFT_NS_PER_POINT_LOG
}

/// Measured on an AMD EPYC (AVX2, no AVX-512), docs/vision.md.
const DIRECT_NS_PER_PRODUCT_AVX2: f64 = 0.039;
/// `cargo bench --bench vision_track -- ncc_search_t32`, the portable
/// kernel's 64x64, 128x128 and 320x240 rows less the shared part.
const DIRECT_NS_PER_PRODUCT_PORTABLE: f64 = 0.165;
const FFT_NS_PER_POINT_LOG: f64 = 0.59;

/// The plans and buffers of the frequency-domain cross term; once grown to a
/// search's size (and its template's spectrum made), a search allocates
/// nothing.
pub(crate) struct FftCorrelation {
    real: RealFftPlanner<f64>,
    complex: FftPlanner<f64>,
    plans: Option<Plans>,
    /// The region's spectrum (rows, then transposed: W/2+1 columns of H).
    spectrum: Vec<Complex<f64>>,
    transposed: Vec<Complex<f64>>,
    row_in: Vec<f64>,
    row_out: Vec<f64>,
    scratch: Vec<Complex<f64>>,
    /// The template whose spectrum `template_spectrum` is, and the grid.
    template_key: Option<TemplateKey>,
    template_spectrum: Vec<Complex<f64>>,
}

impl Default for FftCorrelation {
    fn default() -> Self {
        FftCorrelation {
            real: RealFftPlanner::new(),
            complex: FftPlanner::new(),
            plans: None,
            spectrum: Vec::new(),
            transposed: Vec::new(),
            row_in: Vec::new(),
            row_out: Vec::new(),
            scratch: Vec::new(),
            template_key: None,
            template_spectrum: Vec::new(),
        }
    }
}

impl std::fmt::Debug for FftCorrelation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FftCorrelation")
            .field("grid", &self.plans.as_ref().map(|p| (p.width, p.height)))
            .finish_non_exhaustive()
    }
}

impl Clone for FftCorrelation {
    /// Plans and buffers are caches: a clone starts without them.
    fn clone(&self) -> Self {
        FftCorrelation::default()
    }
}

struct Plans {
    width: usize,
    height: usize,
    rows_forward: Arc<dyn RealToComplex<f64>>,
    rows_inverse: Arc<dyn ComplexToReal<f64>>,
    columns_forward: Arc<dyn Fft<f64>>,
    columns_inverse: Arc<dyn Fft<f64>>,
}

#[derive(PartialEq)]
struct TemplateKey {
    width: usize,
    height: usize,
    grid: (usize, usize),
    pixels: Vec<u8>,
}

/// A region of an image: `width` x `height` pixels, row `v` given by `row(v)`.
pub(crate) struct Region<'a> {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) row: &'a dyn Fn(usize) -> &'a [u8],
}

impl FftCorrelation {
    /// Forgets the kept template spectrum: the next search transforms its
    /// template again, as a search that is handed a new template each time
    /// must (benches: the comparison with OpenCV's `matchTemplate`).
    pub(crate) fn forget_template(&mut self) {
        self.template_key = None;
    }

    /// `out[y * pw + x] = sum_{u,v} (T(u, v) - mean T) I(x + u, y + v)` for
    /// the `pw` x `ph` top-left positions of a `tw` x `th` template (row-major
    /// pixels) over `region` (`pw + tw - 1` x `ph + th - 1`). `None` if the
    /// sizes do not agree (or a transform refuses its buffers).
    pub(crate) fn cross_terms(
        &mut self,
        region: &Region<'_>,
        template: (usize, usize, &[u8]),
        out: &mut Vec<f64>,
    ) -> Option<()> {
        let (tw, th, t_pixels) = template;
        let (rw, rh) = (region.width, region.height);
        if tw == 0 || th == 0 || rw < tw || rh < th || t_pixels.len() != tw * th {
            return None;
        }
        let (pw, ph) = (rw - tw + 1, rh - th + 1);
        let (gw, gh) = (fast_size(rw, true), fast_size(rh, false));
        self.plan(gw, gh);
        let plans = self.plans.as_ref()?;
        let cw = gw / 2 + 1;
        let scratch_len = plans
            .rows_forward
            .get_scratch_len()
            .max(plans.rows_inverse.get_scratch_len())
            .max(plans.columns_forward.get_inplace_scratch_len())
            .max(plans.columns_inverse.get_inplace_scratch_len());
        self.scratch.resize(scratch_len, Complex::default());
        self.row_in.resize(gw, 0.0);
        self.row_out.resize(gw, 0.0);
        self.spectrum.resize(cw * gh, Complex::default());
        self.transposed.resize(cw * gh, Complex::default());

        // The template's spectrum, conjugated, unless it is the last one's.
        let key = TemplateKey {
            width: tw,
            height: th,
            grid: (gw, gh),
            pixels: Vec::new(),
        };
        let same_template = self.template_key.as_ref().is_some_and(|k| {
            k.width == key.width
                && k.height == key.height
                && k.grid == key.grid
                && k.pixels == t_pixels
        });
        if !same_template {
            let mean = t_pixels.iter().map(|&p| f64::from(p)).sum::<f64>() / (tw * th) as f64;
            let rows = |v: usize, row_in: &mut [f64]| {
                for (o, &p) in row_in.iter_mut().zip(&t_pixels[v * tw..(v + 1) * tw]) {
                    *o = f64::from(p) - mean;
                }
            };
            self.transform(th, &rows)?;
            self.template_spectrum.clear();
            self.template_spectrum
                .extend(self.transposed.iter().map(|c| c.conj()));
            self.template_key = Some(TemplateKey {
                pixels: t_pixels.to_vec(),
                ..key
            });
        }

        // The region's spectrum, its mean taken off (rounding only: the
        // template is zero-mean).
        let mean = (0..rh)
            .map(|v| {
                (region.row)(v)[..rw]
                    .iter()
                    .map(|&p| u64::from(p))
                    .sum::<u64>()
            })
            .sum::<u64>() as f64
            / (rw * rh) as f64;
        let rows = |v: usize, row_in: &mut [f64]| {
            for (o, &p) in row_in.iter_mut().zip(&(region.row)(v)[..rw]) {
                *o = f64::from(p) - mean;
            }
        };
        self.transform(rh, &rows)?;
        for (r, t) in self.transposed.iter_mut().zip(&self.template_spectrum) {
            *r *= *t;
        }
        let plans = self.plans.as_ref()?;
        plans
            .columns_inverse
            .process_with_scratch(&mut self.transposed, &mut self.scratch);
        transpose::transpose(&self.transposed, &mut self.spectrum, gh, cw);
        let scale = 1.0 / (gw * gh) as f64;
        out.clear();
        out.resize(pw * ph, 0.0);
        for (y, out_row) in out.chunks_exact_mut(pw).enumerate() {
            let row = &mut self.spectrum[y * cw..(y + 1) * cw];
            // The row spectrum of a real row: its DC (and, W even, its
            // Nyquist) bin is real; rounding left a trace there.
            row[0].im = 0.0;
            row[cw - 1].im = 0.0;
            plans
                .rows_inverse
                .process_with_scratch(row, &mut self.row_out, &mut self.scratch)
                .ok()?;
            for (o, &c) in out_row.iter_mut().zip(&self.row_out) {
                *o = c * scale;
            }
        }
        Some(())
    }

    /// Makes (or keeps) the plans of a `gw` x `gh` grid.
    fn plan(&mut self, gw: usize, gh: usize) {
        if self
            .plans
            .as_ref()
            .is_some_and(|p| p.width == gw && p.height == gh)
        {
            return;
        }
        self.plans = Some(Plans {
            width: gw,
            height: gh,
            rows_forward: self.real.plan_fft_forward(gw),
            rows_inverse: self.real.plan_fft_inverse(gw),
            columns_forward: self.complex.plan_fft_forward(gh),
            columns_inverse: self.complex.plan_fft_inverse(gh),
        });
    }

    /// The 2-D forward transform of the grid whose first `rows` rows are
    /// given by `fill(v, row)` (the rest zero), into `transposed`
    /// (W/2 + 1 columns of H, each a column's spectrum).
    fn transform(&mut self, rows: usize, fill: &dyn Fn(usize, &mut [f64])) -> Option<()> {
        let plans = self.plans.as_ref()?;
        let (gw, gh) = (plans.width, plans.height);
        let cw = gw / 2 + 1;
        for v in 0..gh {
            let spectrum_row = &mut self.spectrum[v * cw..(v + 1) * cw];
            if v >= rows {
                spectrum_row.fill(Complex::default());
                continue;
            }
            self.row_in.fill(0.0);
            fill(v, &mut self.row_in);
            plans
                .rows_forward
                .process_with_scratch(&mut self.row_in, spectrum_row, &mut self.scratch)
                .ok()?;
        }
        transpose::transpose(&self.spectrum, &mut self.transposed, cw, gh);
        plans
            .columns_forward
            .process_with_scratch(&mut self.transposed, &mut self.scratch);
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_sizes_are_smooth_and_minimal() {
        assert_eq!(fast_size(1, false), 1);
        assert_eq!(fast_size(7, false), 8);
        assert_eq!(fast_size(7, true), 8);
        assert_eq!(fast_size(11, false), 12);
        assert_eq!(fast_size(15, true), 16);
        assert_eq!(fast_size(15, false), 15);
        assert_eq!(fast_size(481, false), 486);
        assert_eq!(fast_size(640, true), 640);
        assert_eq!(fast_size(641, true), 648);
    }

    /// Against the sum itself on a small random region, odd sizes.
    #[test]
    fn cross_terms_equal_the_sums() {
        let (rw, rh, tw, th) = (23usize, 17usize, 5usize, 7usize);
        let region_px: Vec<u8> = (0..rw * rh)
            .map(|k| ((k * 7919 + 13) % 251) as u8)
            .collect();
        let t: Vec<u8> = (0..tw * th)
            .map(|k| ((k * 104_729 + 5) % 241) as u8)
            .collect();
        let row = |v: usize| &region_px[v * rw..(v + 1) * rw];
        let region = Region {
            width: rw,
            height: rh,
            row: &row,
        };
        let mut fft = FftCorrelation::default();
        let mut out = Vec::new();
        fft.cross_terms(&region, (tw, th, &t), &mut out).unwrap();
        let t_mean = t.iter().map(|&p| f64::from(p)).sum::<f64>() / (tw * th) as f64;
        let (pw, ph) = (rw - tw + 1, rh - th + 1);
        assert_eq!(out.len(), pw * ph);
        for y in 0..ph {
            for x in 0..pw {
                let mut s = 0.0;
                for v in 0..th {
                    for u in 0..tw {
                        s += (f64::from(t[v * tw + u]) - t_mean)
                            * f64::from(region_px[(y + v) * rw + x + u]);
                    }
                }
                assert!(
                    (out[y * pw + x] - s).abs() < 1e-8,
                    "{x},{y}: {} vs {s}",
                    out[y * pw + x]
                );
            }
        }
        // The template's spectrum is kept: a second call gives the same.
        let first = out.clone();
        fft.cross_terms(&region, (tw, th, &t), &mut out).unwrap();
        assert_eq!(first, out);
        // Forgotten, it is made again: the same cross terms.
        fft.forget_template();
        assert!(fft.template_key.is_none());
        fft.cross_terms(&region, (tw, th, &t), &mut out).unwrap();
        assert_eq!(first, out);
        // Wrong sizes are refused.
        assert!(
            fft.cross_terms(&region, (tw, th, &t[1..]), &mut out)
                .is_none()
        );
    }
}
