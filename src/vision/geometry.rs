//! Camera geometry: pixels, rays in the camera frame, and head-frame directions.
//!
//! Conventions (thesis Fig. 6.1, with the frames made explicit):
//! - Head frame: X forward, Y left, Z up. A direction is given by its azimuth
//!   (about +Z from X towards Y, so positive to the left) and elevation
//!   (positive up).
//! - Camera frame: the camera looks along its X axis; the image width runs
//!   along Y and the height along Z. Pixel column `u` grows to the right
//!   (towards -Y) and row `v` grows downwards (towards -Z).
//! - A side's unit is mounted with its pan zero at azimuth `mount_yaw`; the
//!   camera's orientation in the head frame is `Rz(mount_yaw + pan) * Ry(-tilt)`:
//!   pan first about the vertical, then tilt up about the new Y axis.
//!
//! The measured errors (delta-psi, delta-theta) of a ray are its azimuth and
//! elevation *in the camera frame*; the global errors are the head-frame
//! azimuth and elevation of the same ray minus the head's pan and tilt. The two
//! differ as soon as the camera is tilted, which is why the controller goes
//! through [`CameraPose::to_head`] (the IK of thesis 6.1) and never uses the
//! measured errors directly.

use nalgebra::{Rotation3, Vector3};

/// Pinhole intrinsics, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
}

impl Intrinsics {
    /// The camera-frame ray through pixel (u, v), not normalised (x = 1).
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new(
            1.0,
            -(u - self.cx_px) / self.fx_px,
            -(v - self.cy_px) / self.fy_px,
        )
    }

    /// The pixel a camera-frame ray goes through; `None` behind the camera.
    pub fn project(&self, ray: &Vector3<f64>) -> Option<[f64; 2]> {
        (ray.x > 1e-9).then(|| {
            [
                self.cx_px - self.fx_px * ray.y / ray.x,
                self.cy_px - self.fy_px * ray.z / ray.x,
            ]
        })
    }
}

/// Unit vector of a head-frame (or camera-frame) azimuth and elevation, degrees.
pub fn direction(azimuth_deg: f64, elevation_deg: f64) -> Vector3<f64> {
    let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

/// Azimuth and elevation of a vector, degrees.
pub fn azimuth_elevation(v: &Vector3<f64>) -> (f64, f64) {
    let azimuth = v.y.atan2(v.x).to_degrees();
    let elevation = v.z.atan2(v.x.hypot(v.y)).to_degrees();
    (azimuth, elevation)
}

/// Where a camera points: its unit's mount and axis angles, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    pub mount_yaw_deg: f64,
    pub pan_deg: f64,
    pub tilt_deg: f64,
}

impl CameraPose {
    /// Rotation taking camera-frame vectors to the head frame.
    pub fn head_from_camera(&self) -> Rotation3<f64> {
        let yaw = Rotation3::from_axis_angle(
            &Vector3::z_axis(),
            (self.mount_yaw_deg + self.pan_deg).to_radians(),
        );
        let tilt = Rotation3::from_axis_angle(&Vector3::y_axis(), -self.tilt_deg.to_radians());
        yaw * tilt
    }

    /// Head-frame direction of a camera-frame ray.
    pub fn to_head(&self, ray: &Vector3<f64>) -> Vector3<f64> {
        self.head_from_camera() * ray
    }

    /// Camera-frame ray of a head-frame direction.
    pub fn to_camera(&self, direction: &Vector3<f64>) -> Vector3<f64> {
        self.head_from_camera().inverse() * direction
    }
}

/// The measured errors (delta-psi, delta-theta) of a camera-frame ray, degrees.
pub fn measured_errors(ray: &Vector3<f64>) -> (f64, f64) {
    azimuth_elevation(ray)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const INTRINSICS: Intrinsics = Intrinsics {
        fx_px: 439.6,
        fy_px: 439.6,
        cx_px: 159.5,
        cy_px: 119.5,
    };

    #[test]
    fn principal_point_looks_along_the_axis() {
        let pose = CameraPose {
            mount_yaw_deg: -90.0,
            pan_deg: 30.0,
            tilt_deg: 10.0,
        };
        let d = pose.to_head(&INTRINSICS.ray(159.5, 119.5).normalize());
        let (az, el) = azimuth_elevation(&d);
        assert!(
            (az + 60.0).abs() < 1e-9 && (el - 10.0).abs() < 1e-9,
            "{az} {el}"
        );
    }

    #[test]
    fn right_of_centre_is_negative_azimuth_and_up_is_positive_elevation() {
        let (psi, theta) = measured_errors(&INTRINSICS.ray(200.0, 80.0));
        assert!(psi < 0.0 && theta > 0.0);
    }

    proptest! {
        #[test]
        fn pixel_ray_pixel_round_trip(u in 0.0..320.0f64, v in 0.0..240.0f64) {
            let p = INTRINSICS.project(&INTRINSICS.ray(u, v)).unwrap();
            prop_assert!((p[0] - u).abs() < 1e-9 && (p[1] - v).abs() < 1e-9);
        }

        #[test]
        fn head_camera_round_trip(az in -179.0..179.0f64, el in -80.0..80.0f64,
                                  yaw in -180.0..180.0f64, pan in -159.0..159.0f64, tilt in -46.0..31.0f64) {
            let pose = CameraPose { mount_yaw_deg: yaw, pan_deg: pan, tilt_deg: tilt };
            let d = direction(az, el);
            let back = pose.to_head(&pose.to_camera(&d));
            let (az2, el2) = azimuth_elevation(&back);
            prop_assert!((crate::config::wrap_deg(az2 - az)).abs() < 1e-9);
            prop_assert!((el2 - el).abs() < 1e-9);
        }
    }
}
