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
use crate::vision::ncc_fft::{self, FftCorrelation, Region};
use crate::vision::ncc_kernels::{self, GROUP, Kernel, ROWS, Shape};
use crate::vision::subpixel::SubpixelScratch;

/// A template and where its reference point (the target's centre) lies in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Template {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
    /// The pixels minus 128 as i8, four a u32, rows padded to whole quads:
    /// the signed operand of the cross-term kernels ([`ncc_kernels`]).
    signed_quads: Vec<u32>,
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
    pub(crate) fn new(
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
        let quads_per_row = width.div_ceil(4);
        let signed_quads = pixels
            .chunks_exact(width)
            .flat_map(|row| {
                (0..quads_per_row).map(move |q| {
                    u32::from_le_bytes(std::array::from_fn(|b| {
                        // p - 128 as i8 is p with its top bit flipped.
                        row.get(4 * q + b).map_or(0, |&p| p ^ 0x80)
                    }))
                })
            })
            .collect();
        Ok(Template {
            width,
            height,
            pixels,
            signed_quads,
            centre,
            sum,
            spread,
        })
    }

    /// A template centred at the middle of its pixels.
    pub(crate) fn centred(
        width: usize,
        height: usize,
        pixels: Vec<u8>,
    ) -> Result<Self, TemplateError> {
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
    pub(crate) fn crop(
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

    pub(crate) fn width(&self) -> usize {
        self.width
    }

    pub(crate) fn height(&self) -> usize {
        self.height
    }

    pub(crate) fn pixels(&self) -> &[u8] {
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
    pub(crate) positions: Rect,
    pub(crate) scores: Vec<f64>,
    /// Positions whose image patch is flat (score 0 by definition: no
    /// evidence either way).
    pub(crate) flat_positions: usize,
}

/// The best position in a score map, top-left coordinates, and its score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    pub(crate) x: usize,
    pub(crate) y: usize,
    pub(crate) score: f64,
}

impl ScoreMap {
    #[cfg(test)]
    pub(crate) fn at(&self, x: usize, y: usize) -> f64 {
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
    pub(crate) fn local_maxima(
        &self,
        min_score: f64,
        suppress_px: usize,
        count: usize,
    ) -> Vec<Peak> {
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
pub(crate) fn score_map_direct(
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
    let mut flat_positions = 0;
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
                flat_positions += 1;
                0.0
            } else {
                cross / (t_var * i_var).sqrt()
            });
        }
    }
    Some(ScoreMap {
        positions,
        scores,
        flat_positions,
    })
}

/// Reusable buffers of the fast path, and the score map it fills: a tracker
/// searches every frame, and a warm search allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct NccScratch {
    /// The region as quads ([`ncc_kernels`] module doc).
    quads: Vec<u32>,
    /// One region row padded with zeros, for building its quads.
    row_bytes: Vec<u8>,
    /// sum (T - 128) I per position, rows of `groups * GROUP`.
    cross: Vec<i32>,
    /// Sums and sums of squares of each region column over the template's rows.
    column_sum: Vec<u32>,
    column_sq: Vec<u32>,
    /// Prefix sums along a row of the column sums, and the window sums.
    prefix_sum: Vec<u32>,
    prefix_sq: Vec<u32>,
    window_sum: Vec<i32>,
    window_sq: Vec<i32>,
    /// The kernel, if not the best the CPU has (tests and benches).
    kernel: Option<Kernel>,
    /// How the cross term is computed, if not by [`ncc_fft::prefers_fft`].
    cross_term: Option<CrossTerm>,
    /// The frequency-domain path's plans and buffers, and its cross terms
    /// sum (T - mean T) I, rows of the positions' width.
    fft: FftCorrelation,
    fft_cross: Vec<f64>,
    map: ScoreMap,
    subpixel: SubpixelScratch,
}

impl Default for ScoreMap {
    fn default() -> Self {
        ScoreMap {
            positions: Rect {
                x: 0,
                y: 0,
                width: 0,
                height: 0,
            },
            scores: Vec::new(),
            flat_positions: 0,
        }
    }
}

/// How the cross term S_TI is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CrossTerm {
    /// The exact integer kernels ([`ncc_kernels`]): O(positions x template).
    Kernel,
    /// The frequency domain ([`ncc_fft`]): O(grid log grid).
    Fft,
}

impl NccScratch {
    /// Scratch whose searches compute the cross term by `cross_term` always,
    /// whatever the sizes (tests and benches; by default the faster one for
    /// each search, [`ncc_fft::prefers_fft`]).
    pub fn with_cross_term(cross_term: CrossTerm) -> NccScratch {
        NccScratch {
            cross_term: Some(cross_term),
            ..NccScratch::default()
        }
    }

    /// Forgets the frequency domain's kept template spectrum (see
    /// [`FftCorrelation::forget_template`]); buffers and plans stay.
    pub fn forget_template(&mut self) {
        self.fft.forget_template();
    }

    /// How a search of a `tw` x `th` template over `pw` x `ph` positions
    /// computes its cross term.
    pub fn cross_term_for(&self, tw: usize, th: usize, pw: usize, ph: usize) -> CrossTerm {
        self.cross_term.unwrap_or_else(|| {
            if ncc_fft::prefers_fft(self.kernel(), tw, th, pw, ph) {
                CrossTerm::Fft
            } else {
                CrossTerm::Kernel
            }
        })
    }

    /// Scratch whose searches compute the cross term by `kernel` always (if
    /// this CPU supports it; else the best it has), whatever the sizes
    /// (tests and benches of the kernels).
    pub fn with_kernel(kernel: Kernel) -> NccScratch {
        NccScratch {
            kernel: kernel.is_supported().then_some(kernel),
            cross_term: Some(CrossTerm::Kernel),
            ..NccScratch::default()
        }
    }

    /// The kernel this scratch's searches run.
    pub(crate) fn kernel(&self) -> Kernel {
        self.kernel.unwrap_or_else(Kernel::best)
    }

    /// The fast path: the same scores as [`score_map_direct`] (to rounding:
    /// every sum is an exact integer, the only rounding is the final division
    /// and square root), in this scratch's map. `None` if a position puts the
    /// template outside the image. Allocates nothing once the buffers have
    /// grown to the size of the search.
    pub fn score_map(
        &mut self,
        image: GreyImage<'_>,
        template: &Template,
        positions: Rect,
    ) -> Option<&ScoreMap> {
        if !fits(image, template, &positions) {
            return None;
        }
        let (tw, th) = (template.width, template.height);
        let (pw, ph) = (positions.width, positions.height);
        let (rw, rh) = (pw + tw - 1, ph + th - 1);
        let kernel = self.kernel();
        let cross_term = self.cross_term_for(tw, th, pw, ph);
        let out_stride = match cross_term {
            CrossTerm::Kernel => self.kernel_cross_terms(image, template, positions)?,
            CrossTerm::Fft => {
                let row = |v: usize| &image.row(positions.y + v)[positions.x..positions.x + rw];
                let region = Region {
                    width: rw,
                    height: rh,
                    row: &row,
                };
                self.fft
                    .cross_terms(&region, (tw, th, &template.pixels), &mut self.fft_cross)?;
                pw
            }
        };
        // Window sums by running column sums (exact in u32: at most
        // MAX_TEMPLATE_PX x 255^2 < 2^32 in a window).
        self.column_sum.clear();
        self.column_sum.resize(rw, 0);
        self.column_sq.clear();
        self.column_sq.resize(rw, 0);
        let region_row = |v: usize| &image.row(positions.y + v)[positions.x..positions.x + rw];
        for v in 0..th - 1 {
            for ((s, q), &p) in self
                .column_sum
                .iter_mut()
                .zip(&mut self.column_sq)
                .zip(region_row(v))
            {
                *s += u32::from(p);
                *q += u32::from(p) * u32::from(p);
            }
        }
        let consts = ScoreConstants {
            n: (tw * th) as f64,
            spread_t: template.spread as f64,
            sum_t: template.sum as f64,
        };
        let map = &mut self.map;
        map.positions = positions;
        map.scores.clear();
        map.scores.resize(pw * ph, 0.0);
        map.flat_positions = 0;
        self.prefix_sum.resize(rw + 1, 0);
        self.prefix_sq.resize(rw + 1, 0);
        self.window_sum.resize(pw, 0);
        self.window_sq.resize(pw, 0);
        for j in 0..ph {
            // Add the window's new bottom row, score, remove its top row.
            for ((s, q), &p) in self
                .column_sum
                .iter_mut()
                .zip(&mut self.column_sq)
                .zip(region_row(j + th - 1))
            {
                *s += u32::from(p);
                *q += u32::from(p) * u32::from(p);
            }
            // Window sums as differences of prefix sums along the row (mod
            // 2^32: the prefix may wrap, a window's sum is below 2^31).
            let (mut ps, mut pq) = (0u32, 0u32);
            for (((&s, &q), out_s), out_q) in self
                .column_sum
                .iter()
                .zip(&self.column_sq)
                .zip(&mut self.prefix_sum[1..])
                .zip(&mut self.prefix_sq[1..])
            {
                ps = ps.wrapping_add(s);
                pq = pq.wrapping_add(q);
                *out_s = ps;
                *out_q = pq;
            }
            // Slices of equal length: no bounds checks, vectorised.
            let (sum_lo, sum_hi) = (&self.prefix_sum[..pw], &self.prefix_sum[tw..tw + pw]);
            let (sq_lo, sq_hi) = (&self.prefix_sq[..pw], &self.prefix_sq[tw..tw + pw]);
            for ((ws, (&lo, &hi)), (wq, (&qlo, &qhi))) in self
                .window_sum
                .iter_mut()
                .zip(sum_lo.iter().zip(sum_hi))
                .zip(self.window_sq.iter_mut().zip(sq_lo.iter().zip(sq_hi)))
            {
                *ws = hi.wrapping_sub(lo) as i32;
                *wq = qhi.wrapping_sub(qlo) as i32;
            }
            let out = &mut map.scores[j * pw..(j + 1) * pw];
            map.flat_positions += match cross_term {
                CrossTerm::Kernel => score_row(
                    kernel,
                    &consts,
                    &self.cross[j * out_stride..j * out_stride + pw],
                    &self.window_sum,
                    &self.window_sq,
                    out,
                ),
                CrossTerm::Fft => score_row(
                    kernel,
                    &consts,
                    &self.fft_cross[j * out_stride..j * out_stride + pw],
                    &self.window_sum,
                    &self.window_sq,
                    out,
                ),
            };
            for ((s, q), &p) in self
                .column_sum
                .iter_mut()
                .zip(&mut self.column_sq)
                .zip(region_row(j))
            {
                *s -= u32::from(p);
                *q -= u32::from(p) * u32::from(p);
            }
        }
        Some(&self.map)
    }

    /// The kernels' cross terms sum (T - 128) I into `cross`; returns its
    /// row stride. The caller has checked that the positions fit.
    fn kernel_cross_terms(
        &mut self,
        image: GreyImage<'_>,
        template: &Template,
        positions: Rect,
    ) -> Option<usize> {
        let (tw, th) = (template.width, template.height);
        let (pw, ph) = (positions.width, positions.height);
        let (rw, rh) = (pw + tw - 1, ph + th - 1);
        let shape = Shape {
            quads_per_row: tw.div_ceil(4),
            template_rows: th,
            groups: pw.div_ceil(GROUP),
            rows: ph.div_ceil(ROWS) * ROWS,
            quad_stride: pw.div_ceil(GROUP) * GROUP + 4 * tw.div_ceil(4),
        };
        let qs = shape.quad_stride;
        // The region's quads; rows past the region (padding) are zero.
        self.quads.resize(shape.quads_len(), 0);
        self.row_bytes.resize(qs + 3, 0);
        for (j, quad_row) in self.quads.chunks_exact_mut(qs).enumerate() {
            if j < rh {
                let v = positions.y + j;
                self.row_bytes[..rw].copy_from_slice(&image.row(v)[positions.x..positions.x + rw]);
                self.row_bytes[rw..].fill(0);
                for (x, q) in quad_row.iter_mut().enumerate() {
                    let b = &self.row_bytes[x..x + 4];
                    *q = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                }
            } else {
                quad_row.fill(0);
            }
        }
        self.cross.resize(shape.out_len(), 0);
        if !ncc_kernels::cross_sums(
            self.kernel(),
            &shape,
            &self.quads,
            &template.signed_quads,
            &mut self.cross,
        ) {
            // Unreachable: the buffers were sized from the shape just above.
            return None;
        }
        Some(shape.groups * GROUP)
    }
}

impl NccScratch {
    /// [`NccScratch::score_map`], and the buffers of the sub-pixel
    /// refinement that usually follows it.
    pub fn score_map_and_subpixel(
        &mut self,
        image: GreyImage<'_>,
        template: &Template,
        positions: Rect,
    ) -> Option<(&ScoreMap, &mut SubpixelScratch)> {
        self.score_map(image, template, positions)?;
        Some((&self.map, &mut self.subpixel))
    }
}

/// What every position's score needs besides its own sums.
struct ScoreConstants {
    n: f64,
    spread_t: f64,
    sum_t: f64,
}

/// A position's cross term as a path computes it, and the score's
/// numerator `n S_TI - S_T S_I` from it.
trait CrossTermSum: Copy {
    fn numerator(self, c: &ScoreConstants, window_sum: f64) -> f64;
}

/// The integer kernels' sum (T - 128) I: S_TI = it + 128 S_I.
impl CrossTermSum for i32 {
    #[inline(always)]
    fn numerator(self, c: &ScoreConstants, si: f64) -> f64 {
        let s_ti = f64::from(self) + 128.0 * si;
        c.n * s_ti - c.sum_t * si
    }
}

/// The frequency domain's sum (T - mean T) I, so n S_TI - S_T S_I = n times it.
impl CrossTermSum for f64 {
    #[inline(always)]
    fn numerator(self, c: &ScoreConstants, _si: f64) -> f64 {
        c.n * self
    }
}

/// One row of scores from the cross terms (either path's, [`CrossTermSum`])
/// and the window sums; returns how many of its patches are flat. In f64
/// throughout, and for the kernels' integer sums exact until the division:
/// every product is of integers below 2^27 and 2^27 (n S_II, S_I^2, n S_TI,
/// S_T S_I all below 2^47), so f64 represents them and their differences
/// exactly, as the i64 arithmetic would. Compiled for AVX-512 / AVX2 where
/// the CPU has them (the conversions, square roots and divisions then go 8
/// or 4 a instruction).
fn score_row<X: CrossTermSum>(
    kernel: Kernel,
    c: &ScoreConstants,
    cross: &[X],
    window_sum: &[i32],
    window_sq: &[i32],
    out: &mut [f64],
) -> usize {
    #[cfg(target_arch = "x86_64")]
    {
        if kernel == Kernel::Avx512Vnni {
            // SAFETY: the kernel is only chosen where the CPU has AVX-512 F
            // (Kernel::is_supported); the DQ conversions are in the same
            // check's CPUs and are tested for below.
            if std::arch::is_x86_feature_detected!("avx512dq") {
                return unsafe { score_row_avx512(c, cross, window_sum, window_sq, out) };
            }
        }
        if kernel != Kernel::Portable {
            // SAFETY: every kernel but the portable one needs AVX2
            // (Kernel::is_supported).
            return unsafe { score_row_avx2(c, cross, window_sum, window_sq, out) };
        }
    }
    let _ = kernel;
    score_row_portable(c, cross, window_sum, window_sq, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq")]
unsafe fn score_row_avx512<X: CrossTermSum>(
    c: &ScoreConstants,
    cross: &[X],
    window_sum: &[i32],
    window_sq: &[i32],
    out: &mut [f64],
) -> usize {
    score_row_portable(c, cross, window_sum, window_sq, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn score_row_avx2<X: CrossTermSum>(
    c: &ScoreConstants,
    cross: &[X],
    window_sum: &[i32],
    window_sq: &[i32],
    out: &mut [f64],
) -> usize {
    score_row_portable(c, cross, window_sum, window_sq, out)
}

#[inline(always)]
fn score_row_portable<X: CrossTermSum>(
    c: &ScoreConstants,
    cross: &[X],
    window_sum: &[i32],
    window_sq: &[i32],
    out: &mut [f64],
) -> usize {
    let mut flat = 0usize;
    for (((o, &x), &s), &q) in out.iter_mut().zip(cross).zip(window_sum).zip(window_sq) {
        let (si, sii) = (f64::from(s), f64::from(q));
        let spread_i = c.n * sii - si * si;
        let score = x.numerator(c, si) / (c.spread_t * spread_i).sqrt();
        let is_flat = spread_i == 0.0;
        flat += usize::from(is_flat);
        *o = if is_flat { 0.0 } else { score };
    }
    flat
}

/// [`NccScratch::score_map`], the map copied out (one allocation).
pub(crate) fn score_map(
    image: GreyImage<'_>,
    template: &Template,
    positions: Rect,
    scratch: &mut NccScratch,
) -> Option<ScoreMap> {
    scratch.score_map(image, template, positions).cloned()
}

/// The most pixels a template may have: 255 x 128 per product summed over
/// the template stays within i32 (the kernels accumulate in i32 lanes), and
/// 255^2 per pixel within u32 (the window sums).
pub(crate) const MAX_TEMPLATE_PX: usize = (i32::MAX / (255 * 255)) as usize;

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
            let mut fft = NccScratch::with_cross_term(CrossTerm::Fft);
            let by_fft = fft.score_map(image, &template, positions).unwrap();
            prop_assert_eq!(by_fft.flat_positions, direct.flat_positions);
            for (a, b) in direct.scores.iter().zip(&by_fft.scores) {
                prop_assert!((a - b).abs() < ncc_fft::FFT_SCORE_TOLERANCE, "fft: {a} vs {b}");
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

    /// Every kernel, on the tracker's 32x32 template over areas of every
    /// padding case, gives the direct oracle's scores to 1e-12.
    #[test]
    fn every_kernel_gives_the_direct_scores() {
        let (w, h) = (90, 70);
        let pixels: Vec<u8> = (0..w * h)
            .map(|k| {
                let (u, v) = ((k % w) as f64, (k / w) as f64);
                (128.0 + 60.0 * (u * 0.31).sin() * (v * 0.17).cos() + ((k * 7919) % 23) as f64)
                    as u8
            })
            .collect();
        let image = GreyImage::new(w, h, &pixels).unwrap();
        let template = Template::cut(image, [40.0, 30.0], 32, 32).unwrap();
        for (pw, ph) in [(33, 33), (1, 1), (17, 5), (59, 39)] {
            let positions = Rect {
                x: 0,
                y: 0,
                width: pw,
                height: ph,
            };
            let direct = score_map_direct(image, &template, positions).unwrap();
            for kernel in Kernel::available() {
                let mut scratch = NccScratch::with_kernel(kernel);
                assert_eq!(scratch.kernel(), kernel);
                let fast = scratch.score_map(image, &template, positions).unwrap();
                for (a, b) in direct.scores.iter().zip(&fast.scores) {
                    assert!(
                        (a - b).abs() < 1e-12,
                        "{} {pw}x{ph}: {a} vs {b}",
                        kernel.name()
                    );
                }
                assert_eq!(fast.scores.len(), pw * ph);
            }
            let mut fft = NccScratch::with_cross_term(CrossTerm::Fft);
            let by_fft = fft.score_map(image, &template, positions).unwrap();
            assert_eq!(by_fft.scores.len(), pw * ph);
            for (a, b) in direct.scores.iter().zip(&by_fft.scores) {
                assert!(
                    (a - b).abs() < ncc_fft::FFT_SCORE_TOLERANCE,
                    "fft {pw}x{ph}: {a} vs {b}"
                );
            }
        }
    }

    /// The frequency domain's rounding is worst where the patches have least
    /// contrast (the score divides by it): a bright region of +-1 grey
    /// texture with one contrasty corner, templates of 3x3 to 40x40 over
    /// every valid position. The largest difference from the direct
    /// definition is printed and bounded by FFT_SCORE_TOLERANCE.
    #[test]
    fn the_fft_path_gives_the_direct_scores_on_low_contrast() {
        let (w, h) = (97, 83);
        let pixels: Vec<u8> = (0..w * h)
            .map(|k| {
                let (u, v) = (k % w, k / w);
                if u < 20 && v < 20 {
                    ((k * 7919) % 256) as u8
                } else {
                    230 + ((k * 104_729 + 3) % 3) as u8
                }
            })
            .collect();
        let image = GreyImage::new(w, h, &pixels).unwrap();
        let mut worst = 0.0f64;
        let mut fft = NccScratch::with_cross_term(CrossTerm::Fft);
        for (tw, th) in [(3, 3), (8, 5), (16, 16), (32, 32), (40, 40)] {
            let template = Template::cut(image, [30.0, 30.0], tw, th).unwrap();
            let positions = template.valid_positions(&image.bounds()).unwrap();
            let direct = score_map_direct(image, &template, positions).unwrap();
            let by_fft = fft.score_map(image, &template, positions).unwrap();
            assert_eq!(by_fft.flat_positions, direct.flat_positions);
            for (a, b) in direct.scores.iter().zip(&by_fft.scores) {
                worst = worst.max((a - b).abs());
            }
        }
        println!("largest FFT score difference from the direct: {worst:e}");
        assert!(worst < ncc_fft::FFT_SCORE_TOLERANCE, "{worst}");
    }

    /// The default chooses by the measured costs (docs/vision.md,
    /// "Frequency domain"): a single position or a small template over a
    /// small area by the kernels (AVX2 and up), the tracker's 32x32 template over its
    /// 97x97 positions and a whole 640x480 frame by the FFT with the AVX2
    /// and portable kernels; the VNNI kernels keep the tracker's window (and
    /// AVX-512 VNNI the whole frame).
    #[test]
    fn the_cross_term_is_chosen_by_size() {
        use ncc_fft::prefers_fft;
        for kernel in [
            Kernel::Portable,
            Kernel::Avx2,
            Kernel::AvxVnni,
            Kernel::Avx512Vnni,
        ] {
            assert!(prefers_fft(kernel, 64, 64, 257, 177), "{kernel:?}");
        }
        for kernel in [Kernel::Portable, Kernel::Avx2, Kernel::AvxVnni] {
            assert!(prefers_fft(kernel, 32, 32, 609, 449), "{kernel:?}");
        }
        for kernel in [Kernel::Avx2, Kernel::AvxVnni, Kernel::Avx512Vnni] {
            assert!(!prefers_fft(kernel, 32, 32, 1, 1), "{kernel:?}");
            assert!(!prefers_fft(kernel, 64, 64, 1, 1), "{kernel:?}");
            assert!(!prefers_fft(kernel, 8, 8, 20, 20), "{kernel:?}");
        }
        // The portable kernel, about four times slower than AVX2's, only on
        // the smallest searches.
        assert!(!prefers_fft(Kernel::Portable, 3, 3, 8, 8));
        assert!(prefers_fft(Kernel::Portable, 64, 64, 1, 1));
        for kernel in [Kernel::Portable, Kernel::Avx2] {
            assert!(prefers_fft(kernel, 32, 32, 97, 97), "{kernel:?}");
            assert!(prefers_fft(kernel, 32, 32, 33, 33), "{kernel:?}");
        }
        // AVX-512 VNNI (its cost scaled, not measured) keeps the kernel for
        // the 32x32 template even over a whole frame.
        assert!(!prefers_fft(Kernel::Avx512Vnni, 32, 32, 97, 97));
        assert!(!prefers_fft(Kernel::Avx512Vnni, 32, 32, 609, 449));
        // The 16x16 template over a 640x480 frame: the two within 1 % on AVX2
        // (measured), the kernel chosen.
        assert!(!prefers_fft(Kernel::Avx2, 16, 16, 625, 465));
        let scratch = NccScratch::default();
        let expected = if prefers_fft(scratch.kernel(), 32, 32, 97, 97) {
            CrossTerm::Fft
        } else {
            CrossTerm::Kernel
        };
        assert_eq!(scratch.cross_term_for(32, 32, 97, 97), expected);
        let forced = NccScratch::with_cross_term(CrossTerm::Kernel);
        assert_eq!(forced.cross_term_for(32, 32, 609, 449), CrossTerm::Kernel);
        let by_kernel = NccScratch::with_kernel(Kernel::Portable);
        assert_eq!(
            by_kernel.cross_term_for(32, 32, 609, 449),
            CrossTerm::Kernel
        );
    }

    #[test]
    fn a_flat_image_has_only_flat_positions() {
        let pixels = vec![90u8; 40 * 30];
        let image = GreyImage::new(40, 30, &pixels).unwrap();
        let template = Template::dark_disc(4.0, 12).unwrap();
        let positions = template.valid_positions(&image.bounds()).unwrap();
        let mut scratch = NccScratch::default();
        let map = scratch.score_map(image, &template, positions).unwrap();
        assert_eq!(map.flat_positions, map.scores.len());
        assert_eq!(
            score_map_direct(image, &template, positions)
                .unwrap()
                .flat_positions,
            map.scores.len()
        );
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
        let map = ScoreMap {
            positions,
            scores,
            flat_positions: 0,
        };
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
