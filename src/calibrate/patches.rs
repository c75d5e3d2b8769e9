//! Patches of a static scene tracked across the calibration's poses (pure: frames in,
//! pixel positions out).
//!
//! A patch is a blob-like spot of the scene: an extremum of the difference of two
//! Gaussian blurs (a band-pass that answers at the centre of any spot of about its
//! size, bright or dark), found on the first frame and refined to a fraction of a pixel.
//! Its template is cut there, centred on the sub-pixel position (bilinear), so that the
//! tracked point is the spot's centre: a lens that stretches the spot differently across
//! the image then stretches it about that point, and the match stays centred (an
//! off-centre point would move by the stretch times its offset).
//!
//! In each later frame a patch is found in two steps: a coarse search of the sum of
//! squared differences over a window around the predicted position (the prediction from
//! a rough model can be several pixels off near the corners), then Lucas-Kanade
//! (Gauss-Newton on the translation, Gaussian-weighted, bilinear samples) from the best
//! pixel, to a thousandth of a pixel.

/// What the detector and tracker use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PatchSettings {
    /// The template is (2 h + 1) pixels square.
    pub(crate) template_half_px: usize,
    /// Patches closer than this are not both kept.
    pub(crate) min_separation_px: f64,
    /// No patch centre nearer the border than this.
    pub(crate) border_px: f64,
    /// The coarse search covers +- this around the prediction.
    pub(crate) search_half_px: usize,
    /// Band-pass response (grey levels) below which a spot is too faint to track.
    pub(crate) min_response_grey: f64,
    /// At most this many patches.
    pub(crate) max_patches: usize,
    /// Blur of the band-pass, pixels (the smaller of the two Gaussians).
    pub(crate) blur_px: f64,
    /// A match is kept when the RMS difference to the template is below this.
    pub(crate) max_rms_grey: f64,
}

impl Default for PatchSettings {
    fn default() -> PatchSettings {
        PatchSettings {
            template_half_px: 7,
            min_separation_px: 20.0,
            border_px: 10.0,
            search_half_px: 10,
            min_response_grey: 8.0,
            max_patches: 40,
            blur_px: 2.0,
            max_rms_grey: 12.0,
        }
    }
}

/// A grey frame as floats.
#[derive(Debug, Clone)]
pub(crate) struct Frame {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) grey: Vec<f64>,
}

impl Frame {
    fn at(&self, u: usize, v: usize) -> f64 {
        self.grey[v * self.width + u]
    }

    /// Bilinear sample; `None` outside.
    pub(crate) fn sample(&self, u: f64, v: f64) -> Option<f64> {
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        let (u0, v0) = (u.floor() as usize, v.floor() as usize);
        if u0 + 1 >= self.width || v0 + 1 >= self.height {
            return None;
        }
        let (a, b) = (u - u0 as f64, v - v0 as f64);
        Some(
            (1.0 - a) * (1.0 - b) * self.at(u0, v0)
                + a * (1.0 - b) * self.at(u0 + 1, v0)
                + (1.0 - a) * b * self.at(u0, v0 + 1)
                + a * b * self.at(u0 + 1, v0 + 1),
        )
    }

    fn blurred(&self, sigma: f64) -> Frame {
        let radius = (3.0 * sigma).ceil() as isize;
        let kernel: Vec<f64> = (-radius..=radius)
            .map(|i| (-((i * i) as f64) / (2.0 * sigma * sigma)).exp())
            .collect();
        let total: f64 = kernel.iter().sum();
        let kernel: Vec<f64> = kernel.iter().map(|k| k / total).collect();
        let (w, h) = (self.width as isize, self.height as isize);
        let pass = |src: &[f64], horizontal: bool| -> Vec<f64> {
            let mut out = vec![0.0; src.len()];
            for v in 0..h {
                for u in 0..w {
                    let mut acc = 0.0;
                    for (k, weight) in kernel.iter().enumerate() {
                        let d = k as isize - radius;
                        let (x, y) = if horizontal {
                            ((u + d).clamp(0, w - 1), v)
                        } else {
                            (u, (v + d).clamp(0, h - 1))
                        };
                        acc += weight * src[(y * w + x) as usize];
                    }
                    out[(v * w + u) as usize] = acc;
                }
            }
            out
        };
        let once = pass(&self.grey, true);
        Frame {
            width: self.width,
            height: self.height,
            grey: pass(&once, false),
        }
    }
}

/// Centres of the spots worth tracking in a frame, strongest first (module doc).
pub(crate) fn detect(frame: &Frame, s: &PatchSettings) -> Vec<[f64; 2]> {
    let narrow = frame.blurred(s.blur_px);
    let wide = frame.blurred(1.6 * s.blur_px);
    let band: Vec<f64> = narrow
        .grey
        .iter()
        .zip(&wide.grey)
        .map(|(a, b)| a - b)
        .collect();
    let (w, h) = (frame.width, frame.height);
    let at = |u: usize, v: usize| band[v * w + u];
    let mut found: Vec<(f64, [f64; 2])> = Vec::new();
    let border = s.border_px.max(s.template_half_px as f64 + 2.0).ceil() as usize;
    if w <= 2 * border || h <= 2 * border {
        return Vec::new();
    }
    for v in border..h - border {
        for u in border..w - border {
            let c = at(u, v);
            if c.abs() < s.min_response_grey {
                continue;
            }
            let extremum = (0..9).filter(|&k| k != 4).all(|k| {
                let n = at(u + k % 3 - 1, v + k / 3 - 1);
                if c > 0.0 { c > n } else { c < n }
            });
            if !extremum {
                continue;
            }
            // Sub-pixel: the vertex of the parabola through each axis' three values.
            let vertex = |l: f64, m: f64, r: f64| {
                let d = l - 2.0 * m + r;
                if d.abs() > 1e-12 {
                    (0.5 * (l - r) / d).clamp(-0.5, 0.5)
                } else {
                    0.0
                }
            };
            let du = vertex(at(u - 1, v), c, at(u + 1, v));
            let dv = vertex(at(u, v - 1), c, at(u, v + 1));
            found.push((c.abs(), [u as f64 + du, v as f64 + dv]));
        }
    }
    found.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut kept: Vec<[f64; 2]> = Vec::new();
    for (_, p) in found {
        let far = kept
            .iter()
            .all(|q| (p[0] - q[0]).hypot(p[1] - q[1]) >= s.min_separation_px);
        if far {
            kept.push(p);
            if kept.len() == s.max_patches {
                break;
            }
        }
    }
    kept
}

/// A patch's template, sampled around its sub-pixel centre.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Patch {
    half: usize,
    values: Vec<f64>,
    weights: Vec<f64>,
}

impl Patch {
    /// The template centred at `at`; `None` too near the border.
    pub(crate) fn cut(frame: &Frame, at: [f64; 2], s: &PatchSettings) -> Option<Patch> {
        let half = s.template_half_px;
        let n = 2 * half + 1;
        let sigma = 0.5 * half as f64;
        let mut values = Vec::with_capacity(n * n);
        let mut weights = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (i as f64 - half as f64, j as f64 - half as f64);
                values.push(frame.sample(at[0] + x, at[1] + y)?);
                weights.push((-(x * x + y * y) / (2.0 * sigma * sigma)).exp());
            }
        }
        Some(Patch {
            half,
            values,
            weights,
        })
    }

    /// Weighted RMS difference to the frame at `at`; `None` if the template leaves it.
    fn rms(&self, frame: &Frame, at: [f64; 2]) -> Option<f64> {
        let n = 2 * self.half + 1;
        let (mut acc, mut total) = (0.0, 0.0);
        for j in 0..n {
            for i in 0..n {
                let k = j * n + i;
                let (x, y) = (i as f64 - self.half as f64, j as f64 - self.half as f64);
                let d = frame.sample(at[0] + x, at[1] + y)? - self.values[k];
                acc += self.weights[k] * d * d;
                total += self.weights[k];
            }
        }
        Some((acc / total).sqrt())
    }

    /// Where the patch is in `frame`, searched around `guess` (module doc); `None` when
    /// it is not there (left the image, occluded, or matched poorly).
    pub(crate) fn locate(
        &self,
        frame: &Frame,
        guess: [f64; 2],
        s: &PatchSettings,
    ) -> Option<[f64; 2]> {
        // Coarse: the best whole pixel of the window.
        let r = s.search_half_px as isize;
        let mut best: Option<(f64, [f64; 2])> = None;
        for dv in -r..=r {
            for du in -r..=r {
                let at = [guess[0].round() + du as f64, guess[1].round() + dv as f64];
                if let Some(e) = self.rms(frame, at)
                    && best.is_none_or(|(b, _)| e < b)
                {
                    best = Some((e, at));
                }
            }
        }
        let (_, mut p) = best?;
        // Fine: Lucas-Kanade on the translation.
        let n = 2 * self.half + 1;
        for _ in 0..30 {
            let (mut h11, mut h12, mut h22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for j in 0..n {
                for i in 0..n {
                    let k = j * n + i;
                    let (x, y) = (
                        p[0] + i as f64 - self.half as f64,
                        p[1] + j as f64 - self.half as f64,
                    );
                    let value = frame.sample(x, y)?;
                    let gx = frame.sample(x + 0.5, y)? - frame.sample(x - 0.5, y)?;
                    let gy = frame.sample(x, y + 0.5)? - frame.sample(x, y - 0.5)?;
                    let w = self.weights[k];
                    let e = self.values[k] - value;
                    h11 += w * gx * gx;
                    h12 += w * gx * gy;
                    h22 += w * gy * gy;
                    b1 += w * gx * e;
                    b2 += w * gy * e;
                }
            }
            let det = h11 * h22 - h12 * h12;
            if det.is_nan() || det.abs() <= 1e-9 {
                return None;
            }
            let du = (h22 * b1 - h12 * b2) / det;
            let dv = (h11 * b2 - h12 * b1) / det;
            p = [p[0] + du.clamp(-1.0, 1.0), p[1] + dv.clamp(-1.0, 1.0)];
            if du.hypot(dv) < 1e-4 {
                break;
            }
        }
        let rms = self.rms(frame, p)?;
        (rms <= s.max_rms_grey).then_some(p)
    }
}
