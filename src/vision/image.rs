//! Grey-scale images as the vision cores see them: a checked view of
//! row-major bytes, rectangles on it, and the 2x2 pyramid.
//!
//! Pixel (u, v) has its centre at the real coordinates (u, v): the
//! convention of [`Intrinsics`](crate::vision::geometry::Intrinsics), whose
//! principal point (w - 1) / 2 is the centre of the image.
//!
//! It is an invariant of [`GreyImage`] that `pixels.len() == width * height`.

/// A borrowed grey-scale image, row-major, one byte per pixel.
#[derive(Debug, Clone, Copy)]
pub struct GreyImage<'a> {
    width: usize,
    height: usize,
    pixels: &'a [u8],
}

/// An image whose size does not match its pixel buffer.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("a {width}x{height} image needs {expected} pixels, found {found}")]
pub struct ImageSizeError {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) expected: usize,
    pub(crate) found: usize,
}

impl<'a> GreyImage<'a> {
    pub fn new(width: usize, height: usize, pixels: &'a [u8]) -> Result<Self, ImageSizeError> {
        let expected = width.saturating_mul(height);
        if pixels.len() != expected {
            return Err(ImageSizeError {
                width,
                height,
                expected,
                found: pixels.len(),
            });
        }
        Ok(GreyImage {
            width,
            height,
            pixels,
        })
    }

    pub(crate) fn width(&self) -> usize {
        self.width
    }

    pub(crate) fn height(&self) -> usize {
        self.height
    }

    pub(crate) fn pixels(&self) -> &'a [u8] {
        self.pixels
    }

    /// Row `v` (must be < height).
    pub(crate) fn row(&self, v: usize) -> &'a [u8] {
        &self.pixels[v * self.width..(v + 1) * self.width]
    }

    pub(crate) fn at(&self, u: usize, v: usize) -> u8 {
        self.pixels[v * self.width + u]
    }

    /// The whole image as a rectangle.
    pub fn bounds(&self) -> Rect {
        Rect {
            x: 0,
            y: 0,
            width: self.width,
            height: self.height,
        }
    }
}

/// An owned grey-scale image (same invariant as [`GreyImage`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct OwnedGreyImage {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
}

impl OwnedGreyImage {
    pub(crate) fn new(
        width: usize,
        height: usize,
        pixels: Vec<u8>,
    ) -> Result<Self, ImageSizeError> {
        GreyImage::new(width, height, &pixels)?;
        Ok(OwnedGreyImage {
            width,
            height,
            pixels,
        })
    }

    pub(crate) fn view(&self) -> GreyImage<'_> {
        GreyImage {
            width: self.width,
            height: self.height,
            pixels: &self.pixels,
        }
    }

    pub(crate) fn into_pixels(self) -> Vec<u8> {
        self.pixels
    }
}

/// An axis-aligned rectangle of pixels: columns x..x+width, rows y..y+height.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    pub x: usize,
    pub y: usize,
    pub width: usize,
    pub height: usize,
}

impl Rect {
    /// The part of `self` inside `other`; `None` if they do not overlap.
    pub(crate) fn intersect(&self, other: &Rect) -> Option<Rect> {
        let x0 = self.x.max(other.x);
        let y0 = self.y.max(other.y);
        let x1 = (self.x + self.width).min(other.x + other.width);
        let y1 = (self.y + self.height).min(other.y + other.height);
        (x1 > x0 && y1 > y0).then(|| Rect {
            x: x0,
            y: y0,
            width: x1 - x0,
            height: y1 - y0,
        })
    }

    /// The rectangle of pixels within `half_width` (columns) and
    /// `half_height` (rows) of a real-valued centre, clipped to `bounds`.
    pub(crate) fn around(
        centre: [f64; 2],
        half_width: f64,
        half_height: f64,
        bounds: &Rect,
    ) -> Option<Rect> {
        if !(centre[0].is_finite() && centre[1].is_finite()) {
            return None;
        }
        let lo = |c: f64, h: f64| (c - h).ceil().max(0.0) as usize;
        let hi = |c: f64, h: f64| ((c + h).floor() + 1.0).max(0.0) as usize;
        let x0 = lo(centre[0], half_width);
        let y0 = lo(centre[1], half_height);
        let x1 = hi(centre[0], half_width);
        let y1 = hi(centre[1], half_height);
        (x1 > x0 && y1 > y0)
            .then(|| Rect {
                x: x0,
                y: y0,
                width: x1 - x0,
                height: y1 - y0,
            })
            .and_then(|r| r.intersect(bounds))
    }
}

/// The next pyramid level: each pixel the rounded mean of a 2x2 block (an odd
/// last row or column is dropped). Level-k pixel i covers level-0 pixels
/// 2^k i .. 2^k (i + 1), so its centre is at level-0 coordinate
/// 2^k i + (2^k - 1) / 2 (`to_level0`).
pub(crate) fn half_size(image: GreyImage<'_>) -> OwnedGreyImage {
    let (w, h) = (image.width / 2, image.height / 2);
    let mut pixels = Vec::with_capacity(w * h);
    for v in 0..h {
        let (r0, r1) = (image.row(2 * v), image.row(2 * v + 1));
        pixels.extend((0..w).map(|u| {
            let s = u16::from(r0[2 * u])
                + u16::from(r0[2 * u + 1])
                + u16::from(r1[2 * u])
                + u16::from(r1[2 * u + 1]);
            ((s + 2) / 4) as u8
        }));
    }
    OwnedGreyImage {
        width: w,
        height: h,
        pixels,
    }
}

/// A copy of the pixels of `rect`, which must lie inside the image.
pub(crate) fn crop(image: GreyImage<'_>, rect: &Rect) -> Option<OwnedGreyImage> {
    let inside = rect.intersect(&image.bounds())? == *rect;
    inside.then(|| OwnedGreyImage {
        width: rect.width,
        height: rect.height,
        pixels: (rect.y..rect.y + rect.height)
            .flat_map(|v| image.row(v)[rect.x..rect.x + rect.width].iter().copied())
            .collect(),
    })
}

/// Level-0 coordinate of a coordinate on pyramid level `level`.
#[cfg(test)]
pub(crate) fn to_level0(c: f64, level: u32) -> f64 {
    let scale = f64::from(1u32 << level);
    c * scale + (scale - 1.0) / 2.0
}

/// Coordinate on pyramid level `level` of a level-0 coordinate.
pub(crate) fn from_level0(c: f64, level: u32) -> f64 {
    let scale = f64::from(1u32 << level);
    (c - (scale - 1.0) / 2.0) / scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_buffer_of_the_wrong_size_is_refused() {
        let e = GreyImage::new(4, 3, &[0; 11]).unwrap_err();
        assert_eq!((e.expected, e.found), (12, 11));
    }

    #[test]
    fn half_size_averages_blocks_and_keeps_centres() {
        let pixels: Vec<u8> = (0..16).map(|i| (i * 10) as u8).collect();
        let image = GreyImage::new(4, 4, &pixels).unwrap();
        let half = half_size(image);
        // (0 + 10 + 40 + 50) / 4 = 25
        assert_eq!(half.view().at(0, 0), 25);
        assert_eq!((half.view().width(), half.view().height()), (2, 2));
        assert_eq!(to_level0(0.0, 1), 0.5);
        assert_eq!(from_level0(to_level0(3.25, 2), 2), 3.25);
    }

    #[test]
    fn around_clips_to_the_bounds() {
        let bounds = Rect {
            x: 0,
            y: 0,
            width: 100,
            height: 50,
        };
        let r = Rect::around([2.0, 48.5], 4.0, 4.0, &bounds).unwrap();
        assert_eq!((r.x, r.y, r.width, r.height), (0, 45, 7, 5));
        assert_eq!(Rect::around([-20.0, 10.0], 4.0, 4.0, &bounds), None);
    }
}
