//! A camera's intrinsics from a checkerboard calibration's YAML file, for
//! `side.NAME.camera.camera_info`.
//!
//! Two layouts carry the same fields (`image_width`, `image_height`,
//! `camera_matrix`, `distortion_coefficients`):
//! - ROS `camera_info` (`camera_calibration`'s `ost.yaml`): plain YAML,
//!   `distortion_model: plumb_bob` (or absent);
//! - OpenCV's `FileStorage` (`calibrateCamera` samples): `%YAML:1.0` and
//!   `!!opencv-matrix` tags. The directive is not valid YAML 1.2 ("%YAML 1.0"
//!   is), so it is rewritten before parsing; the tags are ignored.
//!
//! Both write the camera matrix row-major, `[fx 0 cx; 0 fy cy; 0 0 1]`, and
//! the distortion in OpenCV's order `[k1, k2, p1, p2, k3]` (4, 5 or more
//! entries; beyond 5 the rational model, which this program does not have).
//! Pure: text in, values out.

use yaml_rust2::{Yaml, YamlLoader};

/// A camera's image size, intrinsics and lens distortion: what a calibration
/// file says of it, and what `side.NAME.camera` holds (`CameraConfig::lens`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraInfo {
    pub width_px: u32,
    pub height_px: u32,
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    /// Brown-Conrady, OpenCV's order and meaning (as `vision::geometry`).
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
}

/// Why a file is not a usable calibration; the message names the field.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub(crate) struct CameraInfoError(String);

fn error(message: impl Into<String>) -> CameraInfoError {
    CameraInfoError(message.into())
}

/// Reads a ROS `camera_info` or OpenCV `FileStorage` YAML text.
pub(crate) fn parse(text: &str) -> Result<CameraInfo, CameraInfoError> {
    let text = match text.strip_prefix("%YAML:") {
        Some(rest) => format!("%YAML {rest}"),
        None => text.to_string(),
    };
    let documents =
        YamlLoader::load_from_str(&text).map_err(|e| error(format!("not YAML: {e}")))?;
    let root = documents
        .into_iter()
        .next()
        .ok_or_else(|| error("an empty file"))?;
    if !matches!(root, Yaml::Hash(_)) {
        return Err(error("expected a mapping of calibration fields"));
    }
    let model = &root["distortion_model"];
    if let Some(name) = model.as_str() {
        if name != "plumb_bob" {
            return Err(error(format!(
                "distortion_model {name:?}: only plumb_bob (k1, k2, p1, p2, k3) is supported"
            )));
        }
    }
    let width_px = size(&root, "image_width")?;
    let height_px = size(&root, "image_height")?;
    let k = matrix(&root, "camera_matrix", 9, 9)?;
    let d = matrix(&root, "distortion_coefficients", 4, 5)?;
    let zero_skew_pinhole = [k[1], k[3], k[6], k[7]].iter().all(|v| *v == 0.0) && k[8] == 1.0;
    if !zero_skew_pinhole {
        return Err(error(format!(
            "camera_matrix {k:?}: expected [fx 0 cx; 0 fy cy; 0 0 1] (no skew)"
        )));
    }
    let info = CameraInfo {
        width_px,
        height_px,
        fx_px: k[0],
        fy_px: k[4],
        cx_px: k[2],
        cy_px: k[5],
        k1: d[0],
        k2: d[1],
        p1: d[2],
        p2: d[3],
        k3: d.get(4).copied().unwrap_or(0.0),
    };
    if !(info.fx_px > 0.0 && info.fy_px > 0.0) {
        return Err(error(format!(
            "camera_matrix: focal lengths {} and {} must be positive",
            info.fx_px, info.fy_px
        )));
    }
    Ok(info)
}

fn size(root: &Yaml, key: &str) -> Result<u32, CameraInfoError> {
    root[key]
        .as_i64()
        .and_then(|v| u32::try_from(v).ok())
        .filter(|v| *v > 0)
        .ok_or_else(|| error(format!("{key}: expected a positive integer")))
}

fn number(value: &Yaml) -> Option<f64> {
    match value {
        Yaml::Integer(i) => Some(*i as f64),
        Yaml::Real(_) => value.as_f64(),
        _ => None,
    }
    .filter(|v| v.is_finite())
}

/// `key`'s `data` (a matrix written as `rows`, `cols`, `data`), with at
/// least `min` and at most `max` entries used (a longer distortion vector's
/// extra entries must be 0).
fn matrix(root: &Yaml, key: &str, min: usize, max: usize) -> Result<Vec<f64>, CameraInfoError> {
    let data = root[key]["data"]
        .as_vec()
        .ok_or_else(|| error(format!("{key}: expected a matrix with `data`")))?;
    let values: Vec<f64> = data
        .iter()
        .map(number)
        .collect::<Option<_>>()
        .ok_or_else(|| error(format!("{key}: `data` must be finite numbers")))?;
    if values.len() < min {
        return Err(error(format!(
            "{key}: {} entries, expected at least {min}",
            values.len()
        )));
    }
    if values.iter().skip(max).any(|v| *v != 0.0) {
        return Err(error(format!(
            "{key}: {} entries, of which only {max} are supported (the others must be 0)",
            values.len()
        )));
    }
    Ok(values.into_iter().take(max).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `camera_calibration`'s output for a 320 x 240 camera.
    const ROS: &str = "image_width: 320\nimage_height: 240\ncamera_name: right\n\
        camera_matrix:\n  rows: 3\n  cols: 3\n  data: [290.5, 0, 161.2, 0, 291.0, 119.4, 0, 0, 1]\n\
        distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [\
        -0.21, 0.05, 0.001, -0.002, 0.0]\n\
        rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n";

    /// OpenCV's FileStorage layout of the same calibration.
    const OPENCV: &str = "%YAML:1.0\n---\nimage_width: 320\nimage_height: 240\n\
        camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 2.905e+02, 0., 1.612e+02, 0., 2.91e+02, 1.194e+02, 0., 0., 1. ]\n\
        distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -2.1e-01, 5.e-02, 1.e-03, -2.e-03, 0. ]\n";

    #[test]
    fn both_layouts_give_the_same_intrinsics() {
        let expected = CameraInfo {
            width_px: 320,
            height_px: 240,
            fx_px: 290.5,
            fy_px: 291.0,
            cx_px: 161.2,
            cy_px: 119.4,
            k1: -0.21,
            k2: 0.05,
            p1: 0.001,
            p2: -0.002,
            k3: 0.0,
        };
        assert_eq!(parse(ROS), Ok(expected));
        assert_eq!(parse(OPENCV), Ok(expected));
    }

    #[test]
    fn four_coefficients_leave_k3_at_zero_and_the_rational_model_is_refused() {
        let four = ROS.replace(
            "data: [-0.21, 0.05, 0.001, -0.002, 0.0]",
            "data: [-0.2, 0.05, 0, 0]",
        );
        let info = parse(&four).expect("four coefficients");
        assert_eq!((info.k1, info.k3), (-0.2, 0.0));
        let rational = ROS.replace("plumb_bob", "rational_polynomial");
        assert!(
            parse(&rational)
                .unwrap_err()
                .to_string()
                .contains("rational_polynomial")
        );
        let eight = ROS.replace(
            "data: [-0.21, 0.05, 0.001, -0.002, 0.0]",
            "data: [-0.2, 0.05, 0, 0, 0, 0.3, 0, 0]",
        );
        assert!(parse(&eight).unwrap_err().to_string().contains("only 5"));
    }

    #[test]
    fn bad_files_name_the_field() {
        for (text, field) in [
            ("", "empty"),
            ("- 1\n- 2\n", "mapping"),
            ("image_width: [", "not YAML"),
            (
                &ROS.replace("image_width: 320", "image_width: -3") as &str,
                "image_width",
            ),
            (&ROS.replace("image_height: 240\n", ""), "image_height"),
            (
                &ROS.replace("290.5, 0, 161.2", "290.5, 0.3, 161.2"),
                "no skew",
            ),
            (
                &ROS.replace("290.5, 0, 161.2", "-290.5, 0, 161.2"),
                "positive",
            ),
            (&ROS.replace("data: [290.5", "data: [.nan"), "finite"),
            (&ROS.replace(", 0, 0, 1]", "]"), "at least 9"),
        ] {
            let message = parse(text).expect_err(field).to_string();
            assert!(message.contains(field), "{field}: {message}");
        }
    }
}
