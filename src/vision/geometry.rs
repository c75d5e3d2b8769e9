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
//!
//! ## Lens distortion (Brown-Conrady)
//! A camera-frame ray `(1, y, z)` has the *normalised image coordinates*
//! `(x_n, y_n) = (-y, -z)` (right and down, as pixels grow). The lens moves
//! them to the distorted coordinates (OpenCV's `k1, k2, p1, p2, k3` model):
//!
//! ```text
//! r^2 = x_n^2 + y_n^2,   radial = 1 + k1 r^2 + k2 r^4 + k3 r^6
//! x_d = x_n radial + 2 p1 x_n y_n + p2 (r^2 + 2 x_n^2)
//! y_d = y_n radial + p1 (r^2 + 2 y_n^2) + 2 p2 x_n y_n
//! u = cx + fx x_d,   v = cy + fy y_d
//! ```
//!
//! The forward map has no closed-form inverse; [`Distortion::undistort`]
//! inverts it by Newton iteration on the 2x2 system, started at the distorted
//! point (the lens moves points by a small fraction of the radius), and says
//! so when it does not converge, or converges beyond the fold of the model
//! (a root where the Jacobian turns the image over), instead of returning a
//! wrong ray.
//!
//! ## The IK of thesis 6.1 (Fig. 6.1, 6.2), derived
//! The measured errors (delta-psi, delta-theta) are the azimuth and elevation
//! of the target's ray in the camera frame: `c_T = [cos dth cos dps,
//! cos dth sin dps, sin dth]`. The camera's orientation is
//! `Rz(mount_yaw + pan) * Ry(-tilt)`, so the head-frame direction is
//! `w_T = Rz(mount_yaw + pan) * Ry(-tilt) * c_T`. A rotation about the
//! vertical only adds to the azimuth, hence with `w' = Ry(-tilt) * c_T`:
//!
//! ```text
//! w'_x = cos dth cos dps cos tilt - sin dth sin tilt
//! w'_y = cos dth sin dps
//! w'_z = cos dth cos dps sin tilt + sin dth cos tilt
//! Delta-psi   = atan2(w'_y, w'_x)                       (global pan error)
//! Delta-theta = atan2(w'_z, hypot(w'_x, w'_y)) - tilt   (global tilt error)
//! ```
//!
//! The global errors depend on the tilt and not on the pan or the mount (the
//! thesis' printed `arcsin`/`arctan` pair and its `Ry(theta) Rz(psi)` order
//! cannot be right: tilt must act first on the camera-frame ray). At zero tilt
//! `Delta-psi = delta-psi` exactly, and `Delta-theta = delta-theta`. The
//! forward model `Kim` (`measured_from_global`, in the tests) and this IK
//! ([`global_from_measured`]) are each other's inverse for |elevation| < 90
//! degrees, which the property tests check.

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
    pub(crate) fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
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
    pub(crate) fn head_from_camera(&self) -> Rotation3<f64> {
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
pub(crate) fn measured_errors(ray: &Vector3<f64>) -> (f64, f64) {
    azimuth_elevation(ray)
}

/// Radial (k1, k2, k3) and tangential (p1, p2) distortion coefficients of
/// the Brown-Conrady model (see the module doc), dimensionless, on
/// normalised image coordinates. The default is no distortion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub k3: f64,
    pub p1: f64,
    pub p2: f64,
}

/// Newton iterations [`Distortion::undistort`] allows before giving up.
const UNDISTORT_MAX_ITERATIONS: usize = 20;
/// Residual, in normalised coordinates, under which a point is undistorted:
/// 1e-12 is about 1e-9 pixel at any focal length a camera has.
const UNDISTORT_TOLERANCE: f64 = 1e-12;

/// Why a pixel could not be turned into a ray.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GeometryError {
    #[error(
        "undistortion of ({x_d}, {y_d}) did not converge (residual {residual:e}): \
         the point is outside the region where the distortion model is invertible"
    )]
    UndistortDiverged { x_d: f64, y_d: f64, residual: f64 },
}

impl Distortion {
    /// True when every coefficient is zero (the pinhole model).
    pub(crate) fn is_none(&self) -> bool {
        *self == Distortion::default()
    }

    /// Distorted normalised coordinates of undistorted ones (module doc).
    pub(crate) fn distort(&self, x: f64, y: f64) -> [f64; 2] {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        [
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        ]
    }

    /// Jacobian of [`Distortion::distort`] at (x, y), row-major.
    fn jacobian(&self, x: f64, y: f64) -> [[f64; 2]; 2] {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d radial / d r^2
        let d_radial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let (dr_dx, dr_dy) = (2.0 * x * d_radial, 2.0 * y * d_radial);
        [
            [
                radial + x * dr_dx + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
                x * dr_dy + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
            ],
            [
                y * dr_dx + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
                radial + y * dr_dy + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
            ],
        ]
    }

    /// Undistorted normalised coordinates of distorted ones, by Newton
    /// iteration from the distorted point (module doc).
    pub(crate) fn undistort(&self, x_d: f64, y_d: f64) -> Result<[f64; 2], GeometryError> {
        if self.is_none() {
            return Ok([x_d, y_d]);
        }
        let (mut x, mut y) = (x_d, y_d);
        let mut residual = f64::INFINITY;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let [fx, fy] = self.distort(x, y);
            let (ex, ey) = (fx - x_d, fy - y_d);
            residual = ex.hypot(ey);
            let [[a, b], [c, d]] = self.jacobian(x, y);
            let det = a * d - b * c;
            if residual < UNDISTORT_TOLERANCE {
                // A root beyond the fold of the model (where the lens would
                // turn the image over) solves the equations too, but it is not
                // where the light came from: accept only an orientation-
                // preserving Jacobian (positive determinant and trace).
                if det > 0.0 && a + d > 0.0 {
                    return Ok([x, y]);
                }
                break;
            }
            if !det.is_finite() || det.abs() < 1e-12 {
                break;
            }
            x -= (d * ex - b * ey) / det;
            y -= (a * ey - c * ex) / det;
        }
        Err(GeometryError::UndistortDiverged { x_d, y_d, residual })
    }
}

/// How the camera sits on its unit: the rotation from the camera's own frame
/// to the frame the unit turns (the "unit frame": where a perfectly mounted
/// camera's frame would be), degrees. `unit_from_camera = Rz(yaw) *
/// Ry(-pitch) * Rx(roll)`: yaw positive to the left, pitch positive up (as
/// pan and tilt), roll positive clockwise as the camera sees it (about its
/// optical axis, X). A real camera bolted on a PTU is off by a degree or two
/// in each, which is the whole tracking window; `chameleon calibrate` measures
/// them. The default is the perfect mount.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CameraMount {
    pub(crate) roll_deg: f64,
    pub(crate) pitch_deg: f64,
    pub(crate) yaw_deg: f64,
}

impl CameraMount {
    pub(crate) fn is_identity(&self) -> bool {
        *self == CameraMount::default()
    }

    /// Rotation taking camera-frame vectors to the unit frame.
    pub(crate) fn unit_from_camera(&self) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw_deg.to_radians())
            * Rotation3::from_axis_angle(&Vector3::y_axis(), -self.pitch_deg.to_radians())
            * Rotation3::from_axis_angle(&Vector3::x_axis(), self.roll_deg.to_radians())
    }
}

/// A camera's full model: pinhole intrinsics, lens distortion and its
/// rotation on the unit. Rays are given in the *unit frame* (the camera frame
/// of a perfectly mounted camera), so that everything downstream (measured
/// errors, the IK of 6.1) sees the mount corrected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    pub intrinsics: Intrinsics,
    pub distortion: Distortion,
    pub mount: CameraMount,
}

impl CameraModel {
    /// A model without distortion, perfectly mounted.
    pub fn pinhole(intrinsics: Intrinsics) -> CameraModel {
        CameraModel {
            intrinsics,
            distortion: Distortion::default(),
            mount: CameraMount::default(),
        }
    }

    /// The unit-frame ray seen at pixel (u, v) of the distorted image (x = 1
    /// for a perfectly mounted camera; not normalised).
    pub(crate) fn ray(&self, u: f64, v: f64) -> Result<Vector3<f64>, GeometryError> {
        let i = &self.intrinsics;
        let [x, y] = self
            .distortion
            .undistort((u - i.cx_px) / i.fx_px, (v - i.cy_px) / i.fy_px)?;
        let ray = Vector3::new(1.0, -x, -y);
        if self.mount.is_identity() {
            return Ok(ray);
        }
        Ok(self.mount.unit_from_camera() * ray)
    }

    /// The pixel of the distorted image a unit-frame ray lands on; `None`
    /// behind the camera.
    pub fn project(&self, ray: &Vector3<f64>) -> Option<[f64; 2]> {
        let ray = if self.mount.is_identity() {
            *ray
        } else {
            self.mount.unit_from_camera().inverse() * ray
        };
        (ray.x > 1e-9).then(|| {
            let i = &self.intrinsics;
            let [x_d, y_d] = self.distortion.distort(-ray.y / ray.x, -ray.z / ray.x);
            [i.cx_px + i.fx_px * x_d, i.cy_px + i.fy_px * y_d]
        })
    }

    /// The measured errors (delta-psi, delta-theta) of pixel (u, v), degrees.
    pub fn measured_errors(&self, u: f64, v: f64) -> Result<MeasuredErrors, GeometryError> {
        let (delta_psi_deg, delta_theta_deg) = measured_errors(&self.ray(u, v)?);
        Ok(MeasuredErrors {
            delta_psi_deg,
            delta_theta_deg,
        })
    }
}

/// Tracking errors measured in the camera frame (thesis Fig. 6.1b), degrees:
/// azimuth (positive left) and elevation (positive up) of the target's ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredErrors {
    pub delta_psi_deg: f64,
    pub delta_theta_deg: f64,
}

/// Global tracking errors (thesis 6.1: Delta-psi = psi_t - psi, Delta-theta =
/// theta_t - theta), degrees: what the pan and tilt must move by to centre the
/// target. Delta-psi is wrapped into (-180, 180].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalErrors {
    pub delta_pan_deg: f64,
    pub delta_tilt_deg: f64,
}

/// The IK of thesis 6.1 / Fig. 6.2: global errors from the measured ones and
/// the head's tilt (derivation in the module doc; the pan does not enter).
pub fn global_from_measured(measured: MeasuredErrors, tilt_deg: f64) -> GlobalErrors {
    let (dps, dth) = (
        measured.delta_psi_deg.to_radians(),
        measured.delta_theta_deg.to_radians(),
    );
    let (st, ct) = tilt_deg.to_radians().sin_cos();
    let w_x = dth.cos() * dps.cos() * ct - dth.sin() * st;
    let w_y = dth.cos() * dps.sin();
    let w_z = dth.cos() * dps.cos() * st + dth.sin() * ct;
    GlobalErrors {
        delta_pan_deg: crate::config::wrap_deg(w_y.atan2(w_x).to_degrees()),
        delta_tilt_deg: w_z.atan2(w_x.hypot(w_y)).to_degrees() - tilt_deg,
    }
}

/// The forward model `Kim` of thesis Fig. 6.2: the measured errors of a
/// target at the given global errors from a head tilted by `tilt_deg`.
/// It is the inverse of [`global_from_measured`] for |tilt + Delta-theta| < 90.
#[cfg(test)]
pub(crate) fn measured_from_global(global: GlobalErrors, tilt_deg: f64) -> MeasuredErrors {
    // The target's head-frame direction relative to the pan, then the tilt
    // undone: c_T = Ry(tilt) * direction(Delta-psi, tilt + Delta-theta).
    let w = direction(global.delta_pan_deg, tilt_deg + global.delta_tilt_deg);
    let untilt = Rotation3::from_axis_angle(&Vector3::y_axis(), tilt_deg.to_radians());
    let (delta_psi_deg, delta_theta_deg) = measured_errors(&(untilt * w));
    MeasuredErrors {
        delta_psi_deg,
        delta_theta_deg,
    }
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

    #[test]
    fn ik_at_zero_tilt_is_the_identity() {
        let m = MeasuredErrors {
            delta_psi_deg: 7.0,
            delta_theta_deg: -4.0,
        };
        let g = global_from_measured(m, 0.0);
        assert!((g.delta_pan_deg - 7.0).abs() < 1e-12);
        assert!((g.delta_tilt_deg + 4.0).abs() < 1e-12);
    }

    #[test]
    fn ik_differs_from_the_measured_errors_when_tilted() {
        // Tilted up 30 degrees, a target straight right in the image is at a
        // larger head azimuth offset (the circle of constant elevation shrinks)
        // and slightly lower than the optical axis.
        let m = MeasuredErrors {
            delta_psi_deg: -10.0,
            delta_theta_deg: 0.0,
        };
        let g = global_from_measured(m, 30.0);
        assert!(g.delta_pan_deg < -11.0, "{g:?}");
        assert!(g.delta_tilt_deg < -0.5, "{g:?}");
    }

    #[test]
    fn ik_agrees_with_the_camera_pose_rotation() {
        let pose = CameraPose {
            mount_yaw_deg: 90.0,
            pan_deg: -35.0,
            tilt_deg: 22.0,
        };
        let m = MeasuredErrors {
            delta_psi_deg: 6.0,
            delta_theta_deg: -3.0,
        };
        let (az, el) = azimuth_elevation(&pose.to_head(&direction(6.0, -3.0)));
        let g = global_from_measured(m, pose.tilt_deg);
        assert!((crate::config::wrap_deg(az - 90.0 + 35.0) - g.delta_pan_deg).abs() < 1e-9);
        assert!((el - 22.0 - g.delta_tilt_deg).abs() < 1e-9);
    }

    #[test]
    fn mount_angles_turn_the_optical_axis_as_pan_and_tilt_do() {
        // Yaw left and pitch up move the optical axis left and up; roll keeps it.
        let axis = |m: CameraMount| azimuth_elevation(&(m.unit_from_camera() * Vector3::x()));
        let (az, el) = axis(CameraMount {
            yaw_deg: 2.0,
            ..CameraMount::default()
        });
        assert!((az - 2.0).abs() < 1e-12 && el.abs() < 1e-12);
        let (az, el) = axis(CameraMount {
            pitch_deg: 1.5,
            ..CameraMount::default()
        });
        assert!(az.abs() < 1e-12 && (el - 1.5).abs() < 1e-12);
        let (az, el) = axis(CameraMount {
            roll_deg: 3.0,
            ..CameraMount::default()
        });
        assert!(az.abs() < 1e-12 && el.abs() < 1e-12);
        // Roll clockwise as the camera sees it: the image's right (-Y) goes down.
        let right = CameraMount {
            roll_deg: 10.0,
            ..CameraMount::default()
        }
        .unit_from_camera()
            * -Vector3::y();
        assert!(right.z < 0.0, "{right}");
    }

    #[test]
    fn undistortion_reports_a_point_outside_the_invertible_region() {
        // Strong barrel distortion folds over at r^2 = -1 / (3 k1): no
        // undistorted point reaches distorted radius 2.
        let d = Distortion {
            k1: -0.3,
            ..Distortion::default()
        };
        assert!(matches!(
            d.undistort(2.0, 0.0),
            Err(GeometryError::UndistortDiverged { .. })
        ));
    }

    fn arbitrary_distortion() -> impl Strategy<Value = Distortion> {
        (
            -0.4..0.4f64,
            -0.2..0.2f64,
            -0.05..0.05f64,
            -0.005..0.005f64,
            -0.005..0.005f64,
        )
            .prop_map(|(k1, k2, k3, p1, p2)| Distortion { k1, k2, k3, p1, p2 })
    }

    proptest! {
        #[test]
        fn distort_undistort_round_trip(d in arbitrary_distortion(),
                                        x in -0.4..0.4f64, y in -0.3..0.3f64) {
            let [xd, yd] = d.distort(x, y);
            let [x2, y2] = d.undistort(xd, yd).unwrap();
            prop_assert!((x2 - x).abs() < 1e-10 && (y2 - y).abs() < 1e-10, "{x2} {y2}");
        }

        #[test]
        fn distorted_pixel_ray_pixel_round_trip(d in arbitrary_distortion(),
                                                u in 0.0..640.0f64, v in 0.0..480.0f64) {
            let model = CameraModel {
                intrinsics: Intrinsics { fx_px: 879.2, fy_px: 879.2, cx_px: 319.5, cy_px: 239.5 },
                distortion: d,
                mount: CameraMount::default(),
            };
            let p = model.project(&model.ray(u, v).unwrap()).unwrap();
            prop_assert!((p[0] - u).abs() < 1e-7 && (p[1] - v).abs() < 1e-7, "{p:?}");
        }

        #[test]
        fn a_rotated_camera_projects_its_own_rays_back(
            roll in -3.0..3.0f64, pitch in -3.0..3.0f64, yaw in -3.0..3.0f64,
            u in 0.0..320.0f64, v in 0.0..240.0f64) {
            let mount = CameraMount { roll_deg: roll, pitch_deg: pitch, yaw_deg: yaw };
            let model = CameraModel { mount, ..CameraModel::pinhole(INTRINSICS) };
            let p = model.project(&model.ray(u, v).unwrap()).unwrap();
            prop_assert!((p[0] - u).abs() < 1e-8 && (p[1] - v).abs() < 1e-8, "{p:?}");
            // The unit-frame ray is the perfectly mounted camera's ray turned by the mount.
            let straight = CameraModel::pinhole(INTRINSICS).ray(u, v).unwrap();
            let turned = mount.unit_from_camera() * straight;
            prop_assert!((model.ray(u, v).unwrap() - turned).norm() < 1e-12);
        }

        #[test]
        fn ik_inverts_kim(dpan in -60.0..60.0f64, dtilt in -40.0..40.0f64, tilt in -46.0..31.0f64) {
            let g = GlobalErrors { delta_pan_deg: dpan, delta_tilt_deg: dtilt };
            let back = global_from_measured(measured_from_global(g, tilt), tilt);
            prop_assert!((back.delta_pan_deg - dpan).abs() < 1e-9);
            prop_assert!((back.delta_tilt_deg - dtilt).abs() < 1e-9);
        }

        #[test]
        fn kim_inverts_ik(dpsi in -30.0..30.0f64, dtheta in -25.0..25.0f64, tilt in -46.0..31.0f64) {
            let m = MeasuredErrors { delta_psi_deg: dpsi, delta_theta_deg: dtheta };
            let back = measured_from_global(global_from_measured(m, tilt), tilt);
            prop_assert!((back.delta_psi_deg - dpsi).abs() < 1e-9);
            prop_assert!((back.delta_theta_deg - dtheta).abs() < 1e-9);
        }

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
