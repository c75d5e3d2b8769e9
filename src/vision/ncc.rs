//! Zero-mean normalised cross-correlation (OpenCV's TM_CCOEFF_NORMED) of a
//! template over an image, the measure thesis 7.3 tracks with.
//!
//! For the template T (n pixels) placed with its top-left corner at (x, y)
//! over the image patch I:
//!
//! ```text
//! R(x, y) = sum (T - mean T)(I - mean I) / sqrt(sum (T - mean T)^2 * sum (I - mean I)^2)
//!         = (n S_TI - S_T S_I) / sqrt((n S_TT - S_T^2) (n S_II - S_I^2))
//! ```
//!
//! with S_T, S_TT the template's sum and sum of squares, S_I, S_II the patch's
//! (read in O(1) from integral images, Lewis 1995), and S_TI the only term
//! that needs a pass over the template. R lies in [-1, 1], is invariant to a
//! gain and an offset of the image (a brightness change), and is defined as 0
//! on a flat patch (no evidence either way).
//!
//! [`score_map`] is the fast path: the sums are exact integers (u8 pixels,
//! i16 products summed in i32, templates of at most [`MAX_TEMPLATE_PX`]
//! pixels, i64 beyond), so the only rounding is the final division. [`score_map_direct`] computes the definition
//! literally in f64, position by position; it is the oracle the property tests
//! compare the fast path against, and the baseline the benches measure.
//!
//! It is an invariant of [`Template`] that it is not flat (n S_TT > S_T^2).

use crate::vision::image::{GreyImage, Rect};

/// A template and where its reference point (the target's centre) lies in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Template {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
    /// The pixels widened once, so that the inner product vectorises.
    wide: Vec<i16>,
    /// Template coordinates of the reference point (pixel centres at integers).
    centre: [f64; 2],
    sum: i64,
    /// n S_TT - S_T^2: n^2 times the variance.
    spread: i64,
}

/// Why a template cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TemplateError {
    #[error("a template needs at least 3x3 pixels, found {width}x{height}")]
    TooSmall { width: usize, height: usize },
    #[error("a {width}x{height} template has more than {MAX_TEMPLATE_PX} pixels")]
    TooLarge { width: usize, height: usize },
    #[error("a {width}x{height} template needs {expected} pixels, found {found}")]
    WrongSize {
        width: usize,
        height: usize,
        expected: usize,
        found: usize,
    },
    #[error("the template is flat (every pixel {grey}): it matches nothing")]
    Flat { grey: u8 },
    #[error("a {width}x{height} template around ({x:.1}, {y:.1}) does not fit in the image")]
    OutsideImage {
        x: f64,
        y: f64,
        width: usize,
        height: usize,
    },
}

impl Template {
    /// A template from row-major pixels, with its reference point at `centre`
    /// (template coordinates).
    pub fn new(
        width: usize,
        height: usize,
        pixels: Vec<u8>,
        centre: [f64; 2],
    ) -> Result<Template, TemplateError> {
        if width < 3 || height < 3 {
            return Err(TemplateError::TooSmall { width, height });
        }
        if width * height > MAX_TEMPLATE_PX {
            return Err(TemplateError::TooLarge { width, height });
        }
        if pixels.len() != width * height {
            return Err(TemplateError::WrongSize {
                width,
                height,
                expected: width * height,
                found: pixels.len(),
            });
        }
        let n = (width * height) as i64;
        let sum: i64 = pixels.iter().map(|&p| i64::from(p)).sum();
        let sum_sq: i64 = pixels.iter().map(|&p| i64::from(p) * i64::from(p)).sum();
        let spread = n * sum_sq - sum * sum;
        if spread == 0 {
            return Err(TemplateError::Flat { grey: pixels[0] });
        }
        let wide = pixels.iter().map(|&p| i16::from(p)).collect();
        Ok(Template {
            width,
            height,
            pixels,
            wide,
            centre,
            sum,
            spread,
        })
    }

    /// A template centred at the middle of its pixels.
    pub fn centred(width: usize, height: usize, pixels: Vec<u8>) -> Result<Self, TemplateError> {
        let centre = [(width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0];
        Template::new(width, height, pixels, centre)
    }

    /// Cuts a `width` x `height` template out of `image` so that the image
    /// point `at` is as near its middle as whole pixels allow; the reference
    /// point is `at` exactly (so a sub-pixel acquisition is not rounded away).
    pub fn cut(
        image: GreyImage<'_>,
        at: [f64; 2],
        width: usize,
        height: usize,
    ) -> Result<Template, TemplateError> {
        let outside = TemplateError::OutsideImage {
            x: at[0],
            y: at[1],
            width,
            height,
        };
        let x0 = (at[0] - (width as f64 - 1.0) / 2.0).round();
        let y0 = (at[1] - (height as f64 - 1.0) / 2.0).round();
        if !(x0 >= 0.0
            && y0 >= 0.0
            && x0 + width as f64 <= image.width() as f64
            && y0 + height as f64 <= image.height() as f64)
        {
            return Err(outside);
        }
        let (x0, y0) = (x0 as usize, y0 as usize);
        let pixels = (y0..y0 + height)
            .flat_map(|v| image.row(v)[x0..x0 + width].iter().copied())
            .collect();
        Template::new(
            width,
            height,
            pixels,
            [at[0] - x0 as f64, at[1] - y0 as f64],
        )
    }

    /// A synthetic dark disc of `radius_px` on a light surround, `size_px`
    /// square, centred; each pixel is the disc's area coverage (16x16
    /// supersampling), as a camera integrating over its pixel would see it.
    /// Zero-mean NCC ignores gain and offset, so only the shape matters.
    pub fn dark_disc(radius_px: f64, size_px: usize) -> Result<Template, TemplateError> {
        const SUB: usize = 16;
        let c = (size_px as f64 - 1.0) / 2.0;
        let pixels = (0..size_px * size_px)
            .map(|i| {
                let (u, v) = ((i % size_px) as f64, (i / size_px) as f64);
                let mut inside = 0usize;
                for sy in 0..SUB {
                    for sx in 0..SUB {
                        let dx = u - 0.5 + (sx as f64 + 0.5) / SUB as f64 - c;
                        let dy = v - 0.5 + (sy as f64 + 0.5) / SUB as f64 - c;
                        inside += usize::from(dx * dx + dy * dy <= radius_px * radius_px);
                    }
                }
                (255.0 * (1.0 - inside as f64 / (SUB * SUB) as f64)).round() as u8
            })
            .collect();
        Template::centred(size_px, size_px, pixels)
    }

    /// The template one pyramid level down (see
    /// [`half_size`](crate::vision::image::half_size)), its reference point
    /// moved with it.
    pub fn half_size(&self) -> Result<Template, TemplateError> {
        let view = GreyImage::new(self.width, self.height, &self.pixels).map_err(|e| {
            TemplateError::WrongSize {
                width: e.width,
                height: e.height,
                expected: e.expected,
                found: e.found,
            }
        })?;
        let half = crate::vision::image::half_size(view);
        let v = half.view();
        let (w, h) = (v.width(), v.height());
        Template::new(
            w,
            h,
            half.into_pixels(),
            [
                crate::vision::image::from_level0(self.centre[0], 1),
                crate::vision::image::from_level0(self.centre[1], 1),
            ],
        )
    }

    /// The `width` x `height` part of the template whose top-left pixel is
    /// (x, y) of this one, its reference point the same scene point (so a
    /// match of the part reports where the whole template's centre is).
    pub fn crop(
        &self,
        x: usize,
        y: usize,
        width: usize,
        height: usize,
    ) -> Result<Template, TemplateError> {
        let outside = TemplateError::OutsideImage {
            x: x as f64,
            y: y as f64,
            width,
            height,
        };
        if x + width > self.width || y + height > self.height {
            return Err(outside);
        }
        let pixels = (y..y + height)
            .flat_map(|v| self.pixels[v * self.width + x..v * self.width + x + width].to_vec())
            .collect();
        Template::new(
            width,
            height,
            pixels,
            [self.centre[0] - x as f64, self.centre[1] - y as f64],
        )
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    pub fn pixels(&self) -> &[u8] {
        &self.pixels
    }

    pub fn centre(&self) -> [f64; 2] {
        self.centre
    }

    /// The top-left positions at which the template lies wholly inside an
    /// image of `bounds` and its reference point within `half_window_px` of
    /// `predicted` (image coordinates); `None` if there are none.
    pub fn positions_around(
        &self,
        bounds: &Rect,
        predicted: [f64; 2],
        half_window_px: f64,
    ) -> Option<Rect> {
        let valid = self.valid_positions(bounds)?;
        let top_left = [predicted[0] - self.centre[0], predicted[1] - self.centre[1]];
        Rect::around(top_left, half_window_px, half_window_px, &valid)
    }

    /// Every top-left position at which the template lies inside `bounds`.
    pub fn valid_positions(&self, bounds: &Rect) -> Option<Rect> {
        (bounds.width >= self.width && bounds.height >= self.height).then(|| Rect {
            x: bounds.x,
            y: bounds.y,
            width: bounds.width - self.width + 1,
            height: bounds.height - self.height + 1,
        })
    }
}

/// NCC scores over a rectangle of top-left positions, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreMap {
    pub positions: Rect,
    pub scores: Vec<f64>,
}

/// The best position in a score map, top-left coordinates, and its score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    pub x: usize,
    pub y: usize,
    pub score: f64,
}

impl ScoreMap {
    pub fn at(&self, x: usize, y: usize) -> f64 {
        let p = &self.positions;
        self.scores[(y - p.y) * p.width + (x - p.x)]
    }

    /// The highest score (the first in row-major order on ties).
    pub fn peak(&self) -> Option<Peak> {
        let mut best: Option<(usize, f64)> = None;
        for (i, &s) in self.scores.iter().enumerate() {
            if best.is_none_or(|(_, b)| s > b) {
                best = Some((i, s));
            }
        }
        best.map(|(i, score)| Peak {
            x: self.positions.x + i % self.positions.width,
            y: self.positions.y + i / self.positions.width,
            score,
        })
    }

    /// Local maxima (strictly higher than every other score within
    /// `suppress_px` in x and y, ties to the first) scoring at least
    /// `min_score`, best first, at most `count` of them.
    pub fn local_maxima(&self, min_score: f64, suppress_px: usize, count: usize) -> Vec<Peak> {
        let p = &self.positions;
        let mut peaks = Vec::new();
        for j in 0..p.height {
            for i in 0..p.width {
                let s = self.scores[j * p.width + i];
                if s < min_score {
                    continue;
                }
                let is_max = (j.saturating_sub(suppress_px)..(j + suppress_px + 1).min(p.height))
                    .all(|jj| {
                        (i.saturating_sub(suppress_px)..(i + suppress_px + 1).min(p.width)).all(
                            |ii| {
                                let o = self.scores[jj * p.width + ii];
                                o < s || (o == s && (jj, ii) >= (j, i))
                            },
                        )
                    });
                if is_max {
                    peaks.push(Peak {
                        x: p.x + i,
                        y: p.y + j,
                        score: s,
                    });
                }
            }
        }
        peaks.sort_by(|a, b| b.score.total_cmp(&a.score));
        peaks.truncate(count);
        peaks
    }

    /// Sub-pixel top-left position of a peak: the vertex of the quadratic
    /// surface `a + b x + c y + d x^2 + e x y + f y^2` fitted by least
    /// squares to the 3x3 scores around it. On the map's edge, or where the
    /// fit is not a maximum, each axis falls back to a 1-D parabola, and an
    /// axis without both neighbours keeps the integer position. Offsets are
    /// clamped to half a pixel: beyond, the integer peak would be elsewhere.
    pub fn refine(&self, peak: &Peak) -> [f64; 2] {
        let p = &self.positions;
        let (i, j) = (peak.x - p.x, peak.y - p.y);
        let f = |di: isize, dj: isize| -> Option<f64> {
            let (ii, jj) = (i as isize + di, j as isize + dj);
            (ii >= 0 && jj >= 0 && (ii as usize) < p.width && (jj as usize) < p.height)
                .then(|| self.scores[jj as usize * p.width + ii as usize])
        };
        let parabola = |m: Option<f64>, c: f64, q: Option<f64>| -> f64 {
            match (m, q) {
                (Some(m), Some(q)) => {
                    let curvature = m - 2.0 * c + q;
                    if curvature < 0.0 {
                        (0.5 * (m - q) / curvature).clamp(-0.5, 0.5)
                    } else {
                        0.0
                    }
                }
                _ => 0.0,
            }
        };
        let c = peak.score;
        let full: Option<[[f64; 3]; 3]> = (|| {
            let mut g = [[0.0; 3]; 3];
            for (dj, row) in g.iter_mut().enumerate() {
                for (di, v) in row.iter_mut().enumerate() {
                    *v = f(di as isize - 1, dj as isize - 1)?;
                }
            }
            Some(g)
        })();
        if let Some(g) = full {
            // Least-squares coefficients on the 3x3 grid x, y in {-1, 0, 1}
            // (g[row y][column x]).
            let col = |x: usize| g[0][x] + g[1][x] + g[2][x];
            let row = |y: usize| g[y][0] + g[y][1] + g[y][2];
            let b = (col(2) - col(0)) / 6.0;
            let cy = (row(2) - row(0)) / 6.0;
            let d = (col(0) + col(2)) / 6.0 - col(1) / 3.0;
            let ff = (row(0) + row(2)) / 6.0 - row(1) / 3.0;
            let e = (g[2][2] - g[0][2] - g[2][0] + g[0][0]) / 4.0;
            // Vertex: [2d e; e 2f] [x; y] = -[b; c], a maximum iff negative definite.
            let det = 4.0 * d * ff - e * e;
            if d < 0.0 && det > 0.0 {
                let x = (-b * 2.0 * ff + cy * e) / det;
                let y = (-cy * 2.0 * d + b * e) / det;
                if x.abs() <= 0.5 && y.abs() <= 0.5 {
                    return [peak.x as f64 + x, peak.y as f64 + y];
                }
            }
        }
        [
            peak.x as f64 + parabola(f(-1, 0), c, f(1, 0)),
            peak.y as f64 + parabola(f(0, -1), c, f(0, 1)),
        ]
    }
}

/// Whether every position in `positions` puts the template inside the image.
fn fits(image: GreyImage<'_>, template: &Template, positions: &Rect) -> bool {
    positions.width > 0
        && positions.height > 0
        && positions.x + positions.width - 1 + template.width <= image.width()
        && positions.y + positions.height - 1 + template.height <= image.height()
}

/// The oracle: R(x, y) from its definition, in f64, one position at a time.
/// Returns `None` if a position puts the template outside the image.
pub fn score_map_direct(
    image: GreyImage<'_>,
    template: &Template,
    positions: Rect,
) -> Option<ScoreMap> {
    if !fits(image, template, &positions) {
        return None;
    }
    let (tw, th) = (template.width, template.height);
    let n = (tw * th) as f64;
    let t_mean = template.pixels.iter().map(|&p| f64::from(p)).sum::<f64>() / n;
    let mut scores = Vec::with_capacity(positions.width * positions.height);
    for y in positions.y..positions.y + positions.height {
        for x in positions.x..positions.x + positions.width {
            let patch = |k: usize| f64::from(image.at(x + k % tw, y + k / tw));
            let i_mean = (0..tw * th).map(patch).sum::<f64>() / n;
            let (mut cross, mut t_var, mut i_var) = (0.0, 0.0, 0.0);
            for (k, &t) in template.pixels.iter().enumerate() {
                let (dt, di) = (f64::from(t) - t_mean, patch(k) - i_mean);
                cross += dt * di;
                t_var += dt * dt;
                i_var += di * di;
            }
            scores.push(if i_var == 0.0 {
                0.0
            } else {
                cross / (t_var * i_var).sqrt()
            });
        }
    }
    Some(ScoreMap { positions, scores })
}

/// Reusable buffers of [`score_map`]: a tracker calls it every frame.
#[derive(Debug, Clone, Default)]
pub struct NccScratch {
    region: Vec<i16>,
    sum: Vec<i64>,
    sum_sq: Vec<i64>,
    cross: Vec<i32>,
}

/// The fast path: the same scores as [`score_map_direct`] (to rounding),
/// with the patch sums from integral images and exact integer arithmetic.
/// Returns `None` if a position puts the template outside the image.
pub fn score_map(
    image: GreyImage<'_>,
    template: &Template,
    positions: Rect,
    scratch: &mut NccScratch,
) -> Option<ScoreMap> {
    if !fits(image, template, &positions) {
        return None;
    }
    let (tw, th) = (template.width, template.height);
    let n = (tw * th) as i64;
    // The image region every position reads, widened to i16 once.
    let (rw, rh) = (positions.width + tw - 1, positions.height + th - 1);
    let region = &mut scratch.region;
    region.clear();
    for v in positions.y..positions.y + rh {
        region.extend(
            image.row(v)[positions.x..positions.x + rw]
                .iter()
                .map(|&p| i16::from(p)),
        );
    }
    // Integral images with a zero first row and column: entry (i, j) is the
    // sum over region rows < j and columns < i.
    let stride = rw + 1;
    let (sum, sum_sq) = (&mut scratch.sum, &mut scratch.sum_sq);
    sum.clear();
    sum.resize(stride * (rh + 1), 0);
    sum_sq.clear();
    sum_sq.resize(stride * (rh + 1), 0);
    for j in 0..rh {
        let (mut row_sum, mut row_sq) = (0i64, 0i64);
        for i in 0..rw {
            let p = i64::from(region[j * rw + i]);
            row_sum += p;
            row_sq += p * p;
            sum[(j + 1) * stride + i + 1] = sum[j * stride + i + 1] + row_sum;
            sum_sq[(j + 1) * stride + i + 1] = sum_sq[j * stride + i + 1] + row_sq;
        }
    }
    let rect_sum = |table: &[i64], i: usize, j: usize| {
        table[(j + th) * stride + i + tw]
            - table[j * stride + i + tw]
            - table[(j + th) * stride + i]
            + table[j * stride + i]
    };
    let spread_t = template.spread as f64;
    let cross_sums = &mut scratch.cross;
    cross_sums.clear();
    cross_sums.resize(positions.width * positions.height, 0);
    correlate(
        &template.wide,
        tw,
        region,
        rw,
        positions.width,
        positions.height,
        cross_sums,
    );
    let mut scores = Vec::with_capacity(positions.width * positions.height);
    for j in 0..positions.height {
        for i in 0..positions.width {
            let s_i = rect_sum(sum, i, j);
            let s_ii = rect_sum(sum_sq, i, j);
            let spread_i = n * s_ii - s_i * s_i;
            if spread_i == 0 {
                scores.push(0.0);
                continue;
            }
            let s_ti = i64::from(cross_sums[j * positions.width + i]);
            let cross = n * s_ti - template.sum * s_i;
            scores.push(cross as f64 / (spread_t * spread_i as f64).sqrt());
        }
    }
    Some(ScoreMap { positions, scores })
}

/// The most pixels a template may have: 255^2 per product summed over the
/// template stays within i32 (`correlate` accumulates in i32 lanes).
pub const MAX_TEMPLATE_PX: usize = (i32::MAX / (255 * 255)) as usize;

/// S_TI of every position: `out[j * pw + i]` is the sum over the template of
/// T times the region under it with its top-left corner at (i, j).
///
/// Dispatches at run time: on wide rows of positions to the row kernel, else
/// to the AVX2 column kernel where the CPU has it (16 products per
/// multiply-add instead of 8 with the SSE2 baseline). Both sum
/// the same integer products exactly, so they give the same sums; the
/// property tests compare whichever runs here with the direct oracle, and
/// `portable_and_dispatched_kernels_agree` the two kernels.
fn correlate(
    t: &[i16],
    tw: usize,
    region: &[i16],
    rw: usize,
    pw: usize,
    ph: usize,
    out: &mut [i32],
) {
    #[cfg(target_arch = "x86_64")]
    let avx2 = std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    let avx2 = false;
    if pw >= BY_ROWS_FROM_POSITIONS {
        #[cfg(target_arch = "x86_64")]
        if avx2 {
            // SAFETY: the CPU supports AVX2, checked above.
            unsafe { correlate_by_rows_avx2(t, tw, region, rw, pw, ph, out) };
            return;
        }
        correlate_by_rows(t, tw, region, rw, pw, ph, out);
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: the CPU supports AVX2, checked above.
        unsafe { correlate_avx2(t, tw, region, rw, pw, ph, out) };
        return;
    }
    correlate_portable(t, tw, region, rw, pw, ph, out);
}

/// From this many positions in a row on, [`correlate`] vectorises across
/// positions instead of across the template's columns: a template narrower
/// than the 16 lanes of the column kernels (the coarse levels' 8x8) would
/// otherwise run its products one at a time.
const BY_ROWS_FROM_POSITIONS: usize = 16;

/// The row kernel: each template pixel times a run of `pw` region pixels,
/// added to the row of sums of those positions. Contiguous, so it vectorises
/// at whatever width the target allows; the same exact integer sums as the
/// column kernels.
#[inline(always)]
fn correlate_by_rows(
    t: &[i16],
    tw: usize,
    region: &[i16],
    rw: usize,
    pw: usize,
    ph: usize,
    out: &mut [i32],
) {
    for (j, out_row) in out.chunks_exact_mut(pw).take(ph).enumerate() {
        out_row.fill(0);
        for (r, t_row) in t.chunks_exact(tw).enumerate() {
            let base = (j + r) * rw;
            for (c, &tv) in t_row.iter().enumerate() {
                let tv = i32::from(tv);
                let run = &region[base + c..base + c + pw];
                for (o, &p) in out_row.iter_mut().zip(run) {
                    *o += tv * i32::from(p);
                }
            }
        }
    }
}

/// [`correlate_by_rows`] compiled for AVX2 (8 i32 lanes instead of 4).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn correlate_by_rows_avx2(
    t: &[i16],
    tw: usize,
    region: &[i16],
    rw: usize,
    pw: usize,
    ph: usize,
    out: &mut [i32],
) {
    correlate_by_rows(t, tw, region, rw, pw, ph, out);
}

/// The AVX2 kernel: `vpmaddwd` multiplies 16 i16 pairs and adds adjacent
/// products into 8 i32 lanes; the whole template is accumulated in those
/// lanes and reduced once per position.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn correlate_avx2(
    t: &[i16],
    tw: usize,
    region: &[i16],
    rw: usize,
    pw: usize,
    ph: usize,
    out: &mut [i32],
) {
    use std::arch::x86_64::{
        __m256i, _mm256_add_epi32, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_setzero_si256,
        _mm256_storeu_si256,
    };
    const LANES: usize = 16;
    let whole = tw - tw % LANES;
    for j in 0..ph {
        for i in 0..pw {
            let mut acc = _mm256_setzero_si256();
            let mut tail = 0i32;
            for (r, t_row) in t.chunks_exact(tw).enumerate() {
                let start = (j + r) * rw + i;
                let i_row = &region[start..start + tw];
                for (tc, ic) in t_row[..whole]
                    .chunks_exact(LANES)
                    .zip(i_row[..whole].chunks_exact(LANES))
                {
                    // SAFETY: both chunks hold exactly 16 i16 = 32 bytes, and
                    // loadu has no alignment requirement.
                    let (a, b) = unsafe {
                        (
                            _mm256_loadu_si256(tc.as_ptr().cast::<__m256i>()),
                            _mm256_loadu_si256(ic.as_ptr().cast::<__m256i>()),
                        )
                    };
                    acc = _mm256_add_epi32(acc, _mm256_madd_epi16(a, b));
                }
                for (a, b) in t_row[whole..].iter().zip(&i_row[whole..]) {
                    tail += i32::from(*a) * i32::from(*b);
                }
            }
            let mut lanes = [0i32; 8];
            // SAFETY: `lanes` is 32 bytes; storeu has no alignment requirement.
            unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast::<__m256i>(), acc) };
            out[j * pw + i] = lanes.iter().sum::<i32>() + tail;
        }
    }
}

/// The portable kernel: for each position, all template rows into 8 i32
/// lanes of adjacent-pair products (the shape of SSE2's `pmaddwd`, which LLVM
/// recognises), reduced once per position.
fn correlate_portable(
    t: &[i16],
    tw: usize,
    region: &[i16],
    rw: usize,
    pw: usize,
    ph: usize,
    out: &mut [i32],
) {
    const LANES: usize = 16;
    let whole = tw - tw % LANES;
    for j in 0..ph {
        for i in 0..pw {
            let mut acc = [0i32; LANES / 2];
            let mut tail = 0i32;
            for (r, t_row) in t.chunks_exact(tw).enumerate() {
                let start = (j + r) * rw + i;
                let i_row = &region[start..start + tw];
                for (tc, ic) in t_row[..whole]
                    .chunks_exact(LANES)
                    .zip(i_row[..whole].chunks_exact(LANES))
                {
                    for l in 0..LANES / 2 {
                        acc[l] += i32::from(tc[2 * l]) * i32::from(ic[2 * l])
                            + i32::from(tc[2 * l + 1]) * i32::from(ic[2 * l + 1]);
                    }
                }
                for (a, b) in t_row[whole..].iter().zip(&i_row[whole..]) {
                    tail += i32::from(*a) * i32::from(*b);
                }
            }
            out[j * pw + i] = acc.iter().sum::<i32>() + tail;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn image_strategy() -> impl Strategy<Value = (usize, usize, Vec<u8>)> {
        (8usize..40, 8usize..40).prop_flat_map(|(w, h)| {
            (
                Just(w),
                Just(h),
                proptest::collection::vec(any::<u8>(), w * h),
            )
        })
    }

    proptest! {
        #[test]
        fn fast_scores_equal_the_direct_oracle(
            (w, h, pixels) in image_strategy(),
            tw in 3usize..8, th in 3usize..8,
            tx in 0usize..8, ty in 0usize..8,
            flat_rows in 0usize..4,
        ) {
            let mut pixels = pixels;
            // Flat stretches make flat patches, where both must say 0.
            for v in 0..flat_rows.min(h) {
                for u in 0..w { pixels[v * w + u] = 77; }
            }
            let image = GreyImage::new(w, h, &pixels).unwrap();
            let (tx, ty) = (tx.min(w - tw), ty.min(h - th));
            let t_pixels: Vec<u8> = (0..tw * th).map(|k| image.at(tx + k % tw, ty + k / tw)).collect();
            let Ok(template) = Template::centred(tw, th, t_pixels) else { return Ok(()) };
            let positions = template.valid_positions(&image.bounds()).unwrap();
            let direct = score_map_direct(image, &template, positions).unwrap();
            let fast = score_map(image, &template, positions, &mut NccScratch::default()).unwrap();
            for (a, b) in direct.scores.iter().zip(&fast.scores) {
                prop_assert!((a - b).abs() < 1e-9, "{a} vs {b}");
                prop_assert!((-1.0 - 1e-12..=1.0 + 1e-12).contains(b));
            }
            // The template is found where it was cut, with a perfect score.
            prop_assert!((fast.at(tx, ty) - 1.0).abs() < 1e-9);
        }

        #[test]
        fn scores_ignore_gain_and_offset((w, h, pixels) in image_strategy(),
                                         gain in 0.3..1.0f64, offset in 0.0..60.0f64) {
            let image = GreyImage::new(w, h, &pixels).unwrap();
            let t_pixels: Vec<u8> = (0..25).map(|k| image.at(2 + k % 5, 2 + k / 5)).collect();
            let Ok(template) = Template::centred(5, 5, t_pixels) else { return Ok(()) };
            // A gain then an offset, rounded to grey levels: equal up to the rounding.
            let changed: Vec<u8> = pixels.iter().map(|&p| (f64::from(p) * gain + offset).round() as u8).collect();
            let changed = GreyImage::new(w, h, &changed).unwrap();
            let positions = template.valid_positions(&image.bounds()).unwrap();
            let mut scratch = NccScratch::default();
            let a = score_map(image, &template, positions, &mut scratch).unwrap();
            let b = score_map(changed, &template, positions, &mut scratch).unwrap();
            prop_assert!((b.at(2, 2) - a.at(2, 2)).abs() < 0.05, "{} {}", a.at(2, 2), b.at(2, 2));
        }
    }

    #[test]
    fn portable_and_dispatched_kernels_agree() {
        let (tw, th, rw, rh) = (37, 5, 60, 12);
        let t: Vec<i16> = (0..tw * th).map(|k| ((k * 37) % 256) as i16).collect();
        let region: Vec<i16> = (0..rw * rh).map(|k| ((k * 101) % 256) as i16).collect();
        let (pw, ph) = (rw - tw + 1, rh - th + 1);
        let (mut a, mut b) = (vec![0; pw * ph], vec![0; pw * ph]);
        correlate(&t, tw, &region, rw, pw, ph, &mut a);
        correlate_portable(&t, tw, &region, rw, pw, ph, &mut b);
        assert_eq!(a, b);
        // The row kernel, on a region wide enough for the dispatch to pick it.
        let (tw8, rw8) = (8, 90);
        let t8: Vec<i16> = (0..tw8 * th).map(|k| ((k * 53) % 256) as i16).collect();
        let region8: Vec<i16> = (0..rw8 * rh).map(|k| ((k * 97) % 256) as i16).collect();
        let pw8 = rw8 - tw8 + 1;
        assert!(pw8 >= BY_ROWS_FROM_POSITIONS);
        let (mut c, mut d, mut e) = (vec![0; pw8 * ph], vec![0; pw8 * ph], vec![0; pw8 * ph]);
        correlate(&t8, tw8, &region8, rw8, pw8, ph, &mut c);
        correlate_portable(&t8, tw8, &region8, rw8, pw8, ph, &mut d);
        correlate_by_rows(&t8, tw8, &region8, rw8, pw8, ph, &mut e);
        assert_eq!(c, d);
        assert_eq!(e, d);
        let direct: i32 = (0..th)
            .flat_map(|r| (0..tw).map(move |k| (r, k)))
            .map(|(r, k)| i32::from(t[r * tw + k]) * i32::from(region[r * rw + k + 3]))
            .sum();
        assert_eq!(a[3], direct);
    }

    #[test]
    fn a_flat_template_is_refused() {
        assert_eq!(
            Template::centred(4, 4, vec![9; 16]),
            Err(TemplateError::Flat { grey: 9 })
        );
    }

    #[test]
    fn quadratic_refinement_finds_the_vertex_of_a_quadratic_map() {
        let positions = Rect {
            x: 10,
            y: 20,
            width: 7,
            height: 7,
        };
        let (x0, y0) = (13.3, 22.8);
        let scores = (0..49)
            .map(|k| {
                let (x, y) = ((10 + k % 7) as f64, (20 + k / 7) as f64);
                1.0 - 0.05 * (x - x0).powi(2) - 0.03 * (y - y0).powi(2) + 0.01 * (x - x0) * (y - y0)
            })
            .collect();
        let map = ScoreMap { positions, scores };
        let peak = map.peak().unwrap();
        assert_eq!((peak.x, peak.y), (13, 23));
        let [x, y] = map.refine(&peak);
        assert!((x - x0).abs() < 1e-9 && (y - y0).abs() < 1e-9, "{x} {y}");
    }

    #[test]
    fn a_disc_template_is_dark_inside_and_centred() {
        let t = Template::dark_disc(5.0, 16).unwrap();
        assert_eq!(t.centre(), [7.5, 7.5]);
        assert!(t.pixels()[7 * 16 + 7] == 0 && t.pixels()[0] == 255);
        let half = t.half_size().unwrap();
        assert_eq!((half.width(), half.centre()), (8, [3.5, 3.5]));
    }
}
