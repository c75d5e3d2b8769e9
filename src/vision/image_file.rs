//! Reading grey-scale frames from PGM/PPM/PNM and PNG files (the `vision
//! match` command and recorded cameras). Colour is converted to luma (Rec.
//! 601 weights, the `image` crate's `to_luma8`); 16-bit samples are scaled to
//! 8 bits.

use std::path::{Path, PathBuf};

use crate::vision::image::OwnedGreyImage;

/// Why an image file could not be read; every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImageFileError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a PNG or PNM image this build can decode: {message}")]
    Decode { path: PathBuf, message: String },
    #[error("{path}: {width}x{height} is larger than {MAX_IMAGE_SIDE_PX} pixels a side")]
    TooLarge {
        path: PathBuf,
        width: u32,
        height: u32,
    },
    #[error("{path}: {width}x{height} is over the bound of {max_pixels} pixels")]
    OverPixelBound {
        path: PathBuf,
        width: u32,
        height: u32,
        max_pixels: u64,
    },
}

/// Images wider or taller than this are refused rather than decoded.
pub(crate) const MAX_IMAGE_SIDE_PX: u32 = 16_384;

/// Reads an image file as 8-bit grey.
pub(crate) fn read_grey(path: &Path) -> Result<OwnedGreyImage, ImageFileError> {
    read_grey_bounded(path, u64::MAX)
}

/// [`read_grey`], refusing an image of more than `max_pixels` pixels before
/// decoding it (from the size in its header).
pub(crate) fn read_grey_bounded(
    path: &Path,
    max_pixels: u64,
) -> Result<OwnedGreyImage, ImageFileError> {
    let bytes = std::fs::read(path).map_err(|source| ImageFileError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    decode_grey_bounded(&bytes, path, max_pixels)
}

/// Decodes image bytes (PNG or PNM, told apart by their content) as 8-bit grey;
/// `path` only names the source in errors.
#[cfg(test)]
pub(crate) fn decode_grey(bytes: &[u8], path: &Path) -> Result<OwnedGreyImage, ImageFileError> {
    decode_grey_bounded(bytes, path, u64::MAX)
}

/// `decode_grey`, refusing more than `max_pixels` pixels before decoding.
pub(crate) fn decode_grey_bounded(
    bytes: &[u8],
    path: &Path,
    max_pixels: u64,
) -> Result<OwnedGreyImage, ImageFileError> {
    let decode = |message: String| ImageFileError::Decode {
        path: path.to_path_buf(),
        message,
    };
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| decode(e.to_string()))?;
    let (width, height) = reader
        .into_dimensions()
        .map_err(|e| decode(e.to_string()))?;
    if width > MAX_IMAGE_SIDE_PX || height > MAX_IMAGE_SIDE_PX {
        return Err(ImageFileError::TooLarge {
            path: path.to_path_buf(),
            width,
            height,
        });
    }
    if u64::from(width) * u64::from(height) > max_pixels {
        return Err(ImageFileError::OverPixelBound {
            path: path.to_path_buf(),
            width,
            height,
            max_pixels,
        });
    }
    let decoded = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| decode(e.to_string()))?
        .decode()
        .map_err(|e| decode(e.to_string()))?;
    let grey = decoded.to_luma8();
    let (w, h) = (grey.width() as usize, grey.height() as usize);
    OwnedGreyImage::new(w, h, grey.into_raw()).map_err(|e| decode(e.to_string()))
}

/// Encodes a grey image as binary PGM (P5), the format recordings are written in.
pub fn encode_pgm(width: usize, height: usize, pixels: &[u8]) -> Vec<u8> {
    let mut out = format!("P5\n{width} {height}\n255\n").into_bytes();
    out.extend_from_slice(pixels);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_round_trip() {
        let pixels: Vec<u8> = (0..12).map(|i| i * 20).collect();
        let bytes = encode_pgm(4, 3, &pixels);
        let back = decode_grey(&bytes, Path::new("mem.pgm")).unwrap();
        assert_eq!(back, OwnedGreyImage::new(4, 3, pixels).unwrap());
    }

    #[test]
    fn png_is_read_as_grey() {
        let rgb = image::RgbImage::from_fn(3, 2, |x, _| image::Rgb([(x * 100) as u8; 3]));
        let mut bytes = Vec::new();
        rgb.write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .unwrap();
        let grey = decode_grey(&bytes, Path::new("mem.png")).unwrap();
        assert_eq!(grey.view().row(1), &[0, 100, 200]);
    }

    #[test]
    fn garbage_names_the_file() {
        let e = decode_grey(b"not an image", Path::new("/tmp/x.png")).unwrap_err();
        assert!(e.to_string().starts_with("/tmp/x.png: "), "{e}");
        let e = read_grey(Path::new("/nonexistent/frame.pgm")).unwrap_err();
        assert!(matches!(e, ImageFileError::Read { .. }), "{e}");
    }
}
