//! The dark-disc detector: is the target in the frame, and where.
//!
//! This is the simple detector the foundation ships with: the pixels darker
//! than a threshold, if there are enough of them, and their centroid. It does
//! what it says, on the simulated target of thesis 7.3 (a black disc on a
//! lighter background), and nothing more: the template tracker with
//! normalised cross-correlation (thesis 7.3) replaces it for tracking.

use crate::messages::Detection;
use crate::vision::geometry::{Intrinsics, measured_errors};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DarkDiscDetector {
    /// A pixel strictly below this grey level counts as dark.
    pub dark_threshold_grey: u8,
    /// Fewer dark pixels than this is no detection.
    pub min_target_px: u32,
    pub intrinsics: Intrinsics,
}

impl DarkDiscDetector {
    /// Looks for the target in a row-major grey-scale image.
    ///
    /// Returns `None` when the image does not have `width * height` pixels.
    pub fn detect(&self, width: u32, height: u32, pixels: &[u8]) -> Option<Detection> {
        if pixels.len() != (width as usize) * (height as usize) || width == 0 {
            return None;
        }
        let (mut count, mut sum_u, mut sum_v) = (0u64, 0u64, 0u64);
        for (v, row) in pixels.chunks_exact(width as usize).enumerate() {
            for (u, &grey) in row.iter().enumerate() {
                if grey < self.dark_threshold_grey {
                    count += 1;
                    sum_u += u as u64;
                    sum_v += v as u64;
                }
            }
        }
        if count < u64::from(self.min_target_px) {
            return None;
        }
        let x_px = sum_u as f64 / count as f64;
        let y_px = sum_v as f64 / count as f64;
        let (delta_psi_deg, delta_theta_deg) = measured_errors(&self.intrinsics.ray(x_px, y_px));
        Some(Detection {
            x_px,
            y_px,
            area_px: count.min(u64::from(u32::MAX)) as u32,
            delta_psi_deg,
            delta_theta_deg,
            score: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn detector() -> DarkDiscDetector {
        DarkDiscDetector {
            dark_threshold_grey: 40,
            min_target_px: 5,
            intrinsics: Intrinsics {
                fx_px: 100.0,
                fy_px: 100.0,
                cx_px: 15.5,
                cy_px: 9.5,
            },
        }
    }

    #[test]
    fn finds_the_centroid_of_a_dark_square() {
        let (w, h) = (32u32, 20u32);
        let mut image = vec![128u8; (w * h) as usize];
        for v in 4..7 {
            for u in 20..23 {
                image[v * w as usize + u] = 10;
            }
        }
        let d = detector().detect(w, h, &image).unwrap();
        assert_eq!((d.x_px, d.y_px, d.area_px), (21.0, 5.0, 9));
        // Right of and above the principal point.
        assert!(d.delta_psi_deg < 0.0 && d.delta_theta_deg > 0.0);
    }

    #[test]
    fn too_few_dark_pixels_is_no_detection() {
        let mut image = vec![128u8; 32 * 20];
        image[40] = 0;
        assert_eq!(detector().detect(32, 20, &image), None);
    }

    #[test]
    fn a_frame_of_the_wrong_size_is_refused() {
        assert_eq!(detector().detect(32, 20, &[0u8; 10]), None);
    }
}
