//! The calibration fit (pure: no I/O, no clock): the camera's intrinsics, distortion and
//! rotation on its unit, and the directions of the tracked patches, from where the patches
//! were seen at every pose of the unit.
//!
//! The unit is the rotation stage: at pose k the camera's unit frame is turned by
//! `R_k = Rz(pan_k) * Ry(-tilt_k)` (geometry.rs), the unit's *reported* angles taken as
//! exact; patch j is a fixed direction `d_j` (azimuth, elevation) in the unit's base frame
//! (the scene is far: only directions matter). The camera sees it in its own frame at
//! `X_c = M^T R_k^T d_j`, M the mount rotation (`CameraMount`).
//!
//! As the thesis (4.1.3) does, the error is geometric, in 3-D in the camera frame: the
//! observed pixel, undistorted, gives the back-projected ray `U = K^-1 x` (4.6); the point
//! of the ray nearest `X_c` is `X* = U (U^T X_c) / (U^T U)` (4.7, 4.8), and the error is
//! `D = X* - X_c` (4.9), three numbers per observation; `f(p) = 1/2 d^T d` (4.10) is
//! minimised over all observations at once. The thesis iterates Gauss-Newton with the
//! Hessian `J^T J` (4.14); here the `levenberg-marquardt` crate's damped version of the
//! same iteration does it (robust to the poor start a rough focal length gives), and
//! `J^T J` at the optimum gives the standard errors. Residuals are reported in pixels
//! (the reprojection), which is what a user can judge.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{Rotation3, Vector3};
use nalgebra034 as na;

use crate::vision::geometry::{
    CameraModel, CameraMount, CameraPose, Distortion, Intrinsics, azimuth_elevation, direction,
};

/// The unit's reported angles at one pose, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct UnitPose {
    pub(crate) pan_deg: f64,
    pub(crate) tilt_deg: f64,
}

impl UnitPose {
    /// Rotation from the unit frame at this pose to the unit's base frame.
    pub(crate) fn base_from_unit(&self) -> Rotation3<f64> {
        CameraPose {
            mount_yaw_deg: 0.0,
            pan_deg: self.pan_deg,
            tilt_deg: self.tilt_deg,
        }
        .head_from_camera()
    }
}

/// Patch `patch` seen at pixel (u, v) at pose `pose`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Observation {
    pub(crate) pose: usize,
    pub(crate) patch: usize,
    pub(crate) u_px: f64,
    pub(crate) v_px: f64,
}

/// Everything the fit needs.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FitInput {
    pub(crate) width_px: u32,
    pub(crate) height_px: u32,
    pub(crate) poses: Vec<UnitPose>,
    pub(crate) observations: Vec<Observation>,
    /// The starting point: the configured intrinsics (distortion and mount start at 0).
    pub(crate) initial: Intrinsics,
    /// Fit k3 too (wide lenses); else it stays 0.
    pub(crate) fit_k3: bool,
}

/// What the fit must reach to be accepted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Acceptance {
    pub(crate) min_poses: usize,
    /// Spread of the poses, degrees, in pan and in tilt.
    pub(crate) min_pan_span_deg: f64,
    pub(crate) min_tilt_span_deg: f64,
    /// Patches seen at `min_poses_per_patch` poses or more.
    pub(crate) min_patches: usize,
    pub(crate) min_poses_per_patch: usize,
    pub(crate) max_median_px: f64,
    pub(crate) max_worst_px: f64,
    /// Standard errors beyond which a parameter is not determined by the data.
    pub(crate) max_focal_std_fraction: f64,
    pub(crate) max_centre_std_px: f64,
    pub(crate) max_rotation_std_deg: f64,
}

impl Default for Acceptance {
    fn default() -> Acceptance {
        Acceptance {
            // A 5 x 3 grid is the least that separates the camera's yaw and pitch from
            // the patches' own directions (the tilt must vary, pan.rs of the fit doc).
            min_poses: 15,
            min_pan_span_deg: 20.0,
            min_tilt_span_deg: 20.0,
            min_patches: 6,
            min_poses_per_patch: 5,
            // A tracked patch is located to a tenth of a pixel or better; a median of
            // half a pixel means the model or the tracking is wrong.
            max_median_px: 0.5,
            max_worst_px: 3.0,
            max_focal_std_fraction: 0.002,
            max_centre_std_px: 1.0,
            max_rotation_std_deg: 0.02,
        }
    }
}

/// A parameter with its standard error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Estimate {
    pub(crate) value: f64,
    pub(crate) std: f64,
}

/// The accepted fit.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Calibration {
    pub(crate) model: CameraModel,
    /// fx, fy, cx, cy, k1, k2, p1, p2, k3, roll, pitch, yaw with standard errors (k3's is 0
    /// when it was not fitted).
    pub(crate) parameters: Vec<(&'static str, Estimate)>,
    /// Reprojection residuals, pixels.
    pub(crate) median_px: f64,
    pub(crate) worst_px: f64,
    pub(crate) observations: usize,
    /// Observations left out as outliers (a patch the tracker lost).
    pub(crate) outliers: usize,
    pub(crate) patches: usize,
    pub(crate) poses: usize,
    /// Directions of the patches in the unit's base frame (azimuth, elevation), degrees.
    pub(crate) patch_directions_deg: Vec<(f64, f64)>,
}

/// Why a calibration is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(crate) enum CalibrationError {
    #[error(
        "too few poses: {have}, at least {need} spread over {pan_span:.0}+ degrees of pan and \
         {tilt_span:.0}+ degrees of tilt are needed (found {have_pan:.1} and {have_tilt:.1})"
    )]
    TooFewPoses {
        have: usize,
        need: usize,
        pan_span: f64,
        tilt_span: f64,
        have_pan: f64,
        have_tilt: f64,
    },
    #[error(
        "too little texture: {have} patches were tracked over {per_patch} poses or more, at \
         least {need} are needed (point the camera at a scene with more detail: posters, \
         shelves, a brick wall)"
    )]
    TooFewPatches {
        have: usize,
        need: usize,
        per_patch: usize,
    },
    #[error(
        "poorly conditioned: {parameter} is not determined by these observations (standard \
         error {std:.4} {unit}, at most {limit} accepted): widen the grid of poses or add texture \
         near the image corners"
    )]
    PoorConditioning {
        parameter: &'static str,
        std: f64,
        limit: f64,
        unit: &'static str,
    },
    #[error(
        "poor residuals: median {median_px:.3} px, worst {worst_px:.2} px (at most {max_median} \
         and {max_worst} accepted): the scene moved, the unit slipped, or the lens needs k3"
    )]
    PoorResiduals {
        median_px: f64,
        worst_px: f64,
        max_median: f64,
        max_worst: f64,
    },
    #[error("the fit did not converge ({0})")]
    NoConvergence(String),
}

/// Index of the first patch parameter; before it: fx fy cx cy k1 k2 p1 p2 k3 roll pitch yaw.
const CAMERA_PARAMS: usize = 12;
const NAMES: [&str; CAMERA_PARAMS] = [
    "fx_px",
    "fy_px",
    "cx_px",
    "cy_px",
    "k1",
    "k2",
    "p1",
    "p2",
    "k3",
    "roll_deg",
    "pitch_deg",
    "yaw_deg",
];
const K3: usize = 8;

fn model_of(p: &[f64]) -> CameraModel {
    CameraModel {
        intrinsics: Intrinsics {
            fx_px: p[0],
            fy_px: p[1],
            cx_px: p[2],
            cy_px: p[3],
        },
        distortion: Distortion {
            k1: p[4],
            k2: p[5],
            p1: p[6],
            p2: p[7],
            k3: p[8],
        },
        mount: CameraMount {
            roll_deg: p[9],
            pitch_deg: p[10],
            yaw_deg: p[11],
        },
    }
}

/// The least-squares problem of the module doc over the free parameters (all of `full`
/// but k3 when it is not fitted).
struct Problem {
    observations: Vec<Observation>,
    rotations: Vec<Rotation3<f64>>,
    /// Every parameter, camera then (azimuth, elevation) per patch.
    full: Vec<f64>,
    /// Indices into `full` of the parameters the fit moves.
    free: Vec<usize>,
}

/// Error of one observation when its pixel cannot be undistorted with the current
/// parameters: large, so the step that led there is rejected.
const UNDISTORTABLE: f64 = 1.0;

impl Problem {
    /// The thesis' 3-D error (4.9) of every observation, stacked.
    fn errors(&self, full: &[f64]) -> Vec<f64> {
        let model = model_of(full);
        let straight = CameraModel {
            mount: CameraMount::default(),
            ..model
        };
        let camera_from_unit = model.mount.unit_from_camera().inverse();
        let mut out = Vec::with_capacity(3 * self.observations.len());
        for o in &self.observations {
            let j = CAMERA_PARAMS + 2 * o.patch;
            let d = direction(full[j], full[j + 1]);
            let x_c = camera_from_unit * (self.rotations[o.pose].inverse() * d);
            match straight.ray(o.u_px, o.v_px) {
                Ok(u) => {
                    // (4.7, 4.8): the point of the ray nearest X_c; (4.9) the error.
                    let x_star = u * (u.dot(&x_c) / u.dot(&u));
                    let e = x_star - x_c;
                    out.extend([e.x, e.y, e.z]);
                }
                Err(_) => out.extend([UNDISTORTABLE; 3]),
            }
        }
        out
    }

    fn with_free(&self, x: &[f64]) -> Vec<f64> {
        let mut full = self.full.clone();
        for (&i, &v) in self.free.iter().zip(x) {
            full[i] = v;
        }
        full
    }

    /// Reprojection error of each observation, pixels (`None`: behind the camera).
    fn pixel_errors(&self, full: &[f64]) -> Vec<f64> {
        let model = model_of(full);
        self.observations
            .iter()
            .map(|o| {
                let j = CAMERA_PARAMS + 2 * o.patch;
                let d = direction(full[j], full[j + 1]);
                match model.project(&(self.rotations[o.pose].inverse() * d)) {
                    Some([u, v]) => (u - o.u_px).hypot(v - o.v_px),
                    None => f64::INFINITY,
                }
            })
            .collect()
    }

    /// The camera's columns by central differences (the distortion makes them long to
    /// write out); the patches' columns exactly: the error (4.9) is `(P - I) X_c` with `P`
    /// the projection on the ray, linear in the patch's direction, and each patch moves
    /// only its own observations' rows.
    fn jacobian_of(&self, full: &[f64]) -> na::DMatrix<f64> {
        let m = 3 * self.observations.len();
        let mut jac = na::DMatrix::zeros(m, self.free.len());
        let mut probe = full.to_vec();
        let mut patch_column = vec![None; full.len()];
        for (col, &i) in self.free.iter().enumerate() {
            if i >= CAMERA_PARAMS {
                patch_column[i] = Some(col);
                continue;
            }
            let h = 1e-6 * (1.0 + full[i].abs());
            probe[i] = full[i] + h;
            let plus = self.errors(&probe);
            probe[i] = full[i] - h;
            let minus = self.errors(&probe);
            probe[i] = full[i];
            for r in 0..m {
                jac[(r, col)] = (plus[r] - minus[r]) / (2.0 * h);
            }
        }
        let model = model_of(full);
        let straight = CameraModel {
            mount: CameraMount::default(),
            ..model
        };
        let camera_from_unit = model.mount.unit_from_camera().inverse();
        let per_deg = 1f64.to_radians();
        for (row, o) in self.observations.iter().enumerate() {
            let Ok(u) = straight.ray(o.u_px, o.v_px) else {
                continue;
            };
            let j = CAMERA_PARAMS + 2 * o.patch;
            let (az, el) = (full[j].to_radians(), full[j + 1].to_radians());
            let d_az = Vector3::new(-el.cos() * az.sin(), el.cos() * az.cos(), 0.0) * per_deg;
            let d_el = Vector3::new(-el.sin() * az.cos(), -el.sin() * az.sin(), el.cos()) * per_deg;
            let to_camera = camera_from_unit * self.rotations[o.pose].inverse();
            for (k, dd) in [(j, d_az), (j + 1, d_el)] {
                let Some(col) = patch_column[k] else { continue };
                let dx = to_camera * dd;
                let de = u * (u.dot(&dx) / u.dot(&u)) - dx;
                for (a, value) in [de.x, de.y, de.z].into_iter().enumerate() {
                    jac[(3 * row + a, col)] = value;
                }
            }
        }
        jac
    }
}

impl LeastSquaresProblem<f64, na::Dyn, na::Dyn> for Problem {
    type ResidualStorage = na::VecStorage<f64, na::Dyn, na::U1>;
    type JacobianStorage = na::VecStorage<f64, na::Dyn, na::Dyn>;
    type ParameterStorage = na::VecStorage<f64, na::Dyn, na::U1>;

    fn set_params(&mut self, x: &na::DVector<f64>) {
        self.full = self.with_free(x.as_slice());
    }

    fn params(&self) -> na::DVector<f64> {
        na::DVector::from_iterator(self.free.len(), self.free.iter().map(|&i| self.full[i]))
    }

    fn residuals(&self) -> Option<na::DVector<f64>> {
        Some(na::DVector::from_vec(self.errors(&self.full)))
    }

    fn jacobian(&self) -> Option<na::DMatrix<f64>> {
        Some(self.jacobian_of(&self.full))
    }
}

fn span(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let max = values.clone().fold(f64::NEG_INFINITY, f64::max);
    let min = values.fold(f64::INFINITY, f64::min);
    if max >= min { max - min } else { 0.0 }
}

/// The observations of the patches seen at `min_poses` poses or more, those patches
/// renumbered 0.. in order; and, for each new number, the patch's number in `observations`.
fn dense(observations: &[Observation], min_poses: usize) -> (Vec<Observation>, Vec<usize>) {
    let count = observations.iter().map(|o| o.patch + 1).max().unwrap_or(0);
    let mut seen = vec![0usize; count];
    for o in observations {
        seen[o.patch] += 1;
    }
    let mut renumber = vec![None; count];
    let mut old_of_new = Vec::new();
    for (j, &n) in seen.iter().enumerate() {
        if n >= min_poses {
            renumber[j] = Some(old_of_new.len());
            old_of_new.push(j);
        }
    }
    let kept = observations
        .iter()
        .filter_map(|o| renumber[o.patch].map(|patch| Observation { patch, ..*o }))
        .collect();
    (kept, old_of_new)
}

fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::INFINITY;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Fits the camera (module doc), or says why the observations cannot give a trustworthy
/// one.
pub(crate) fn fit(input: &FitInput, accept: &Acceptance) -> Result<Calibration, CalibrationError> {
    let pan_span = span(input.poses.iter().map(|p| p.pan_deg));
    let tilt_span = span(input.poses.iter().map(|p| p.tilt_deg));
    if input.poses.len() < accept.min_poses
        || pan_span < accept.min_pan_span_deg
        || tilt_span < accept.min_tilt_span_deg
    {
        return Err(CalibrationError::TooFewPoses {
            have: input.poses.len(),
            need: accept.min_poses,
            pan_span: accept.min_pan_span_deg,
            tilt_span: accept.min_tilt_span_deg,
            have_pan: pan_span,
            have_tilt: tilt_span,
        });
    }
    let valid: Vec<Observation> = input
        .observations
        .iter()
        .filter(|o| o.pose < input.poses.len() && o.u_px.is_finite() && o.v_px.is_finite())
        .copied()
        .collect();
    let (mut observations, mut kept_patches) = dense(&valid, accept.min_poses_per_patch);
    let too_few = |patches: usize| CalibrationError::TooFewPatches {
        have: patches,
        need: accept.min_patches,
        per_patch: accept.min_poses_per_patch,
    };
    if kept_patches.len() < accept.min_patches {
        return Err(too_few(kept_patches.len()));
    }
    // The start: configured intrinsics, no distortion, a perfect mount, and each patch's
    // direction from its first sighting through that camera.
    let patches = kept_patches.len();
    let mut full = vec![0.0; CAMERA_PARAMS + 2 * patches];
    let i = &input.initial;
    full[..4].copy_from_slice(&[i.fx_px, i.fy_px, i.cx_px, i.cy_px]);
    let rotations: Vec<Rotation3<f64>> = input.poses.iter().map(UnitPose::base_from_unit).collect();
    let start = CameraModel::pinhole(*i);
    for j in 0..patches {
        if let Some(o) = observations.iter().find(|o| o.patch == j) {
            let ray = start.intrinsics.ray(o.u_px, o.v_px);
            let (az, el) = azimuth_elevation(&(rotations[o.pose] * ray));
            full[CAMERA_PARAMS + 2 * j] = az;
            full[CAMERA_PARAMS + 2 * j + 1] = el;
        }
    }
    let solve = |observations: Vec<Observation>, full: Vec<f64>| {
        let free: Vec<usize> = (0..full.len())
            .filter(|&k| k != K3 || input.fit_k3)
            .collect();
        let problem = Problem {
            observations,
            rotations: rotations.clone(),
            full,
            free,
        };
        let (problem, report) = LevenbergMarquardt::new()
            .with_patience(200)
            .minimize(problem);
        if report.termination.was_usage_issue() {
            return Err(CalibrationError::NoConvergence(format!(
                "{:?}",
                report.termination
            )));
        }
        Ok(problem)
    };
    let mut problem = solve(observations.clone(), full)?;
    // One round of outlier rejection: a patch the tracker lost for a frame or two gives a
    // few observations far off; everything within 5 medians (and 1 px) stays. Patches left
    // with too few observations go too, their fitted directions carried over for the rest.
    let errors = problem.pixel_errors(&problem.full);
    let limit = (5.0 * median(&errors)).max(1.0);
    let kept: Vec<Observation> = observations
        .iter()
        .zip(&errors)
        .filter(|(_, e)| **e <= limit)
        .map(|(o, _)| *o)
        .collect();
    let outliers = observations.len() - kept.len();
    if outliers > 0 {
        let (again, survivors) = dense(&kept, accept.min_poses_per_patch);
        if survivors.len() < accept.min_patches {
            return Err(too_few(survivors.len()));
        }
        let mut full = problem.full[..CAMERA_PARAMS].to_vec();
        for &old in &survivors {
            let j = CAMERA_PARAMS + 2 * old;
            full.extend([problem.full[j], problem.full[j + 1]]);
        }
        observations = again;
        kept_patches = survivors.iter().map(|&k| kept_patches[k]).collect();
        problem = solve(observations.clone(), full)?;
    }
    let patches = kept_patches.len();
    let free = problem.free.clone();
    let full = problem.full.clone();
    let pixel_errors = problem.pixel_errors(&full);
    let median_px = median(&pixel_errors);
    let worst_px = pixel_errors.iter().copied().fold(0.0, f64::max);
    // Standard errors from J^T J (4.14) and the residual variance.
    let jac = problem.jacobian_of(&full);
    let residuals = problem.errors(&full);
    let dof = residuals.len().saturating_sub(free.len()).max(1);
    let sigma2 = residuals.iter().map(|r| r * r).sum::<f64>() / dof as f64;
    let jtj = jac.transpose() * &jac;
    let cov = jtj.clone().try_inverse();
    let std_of = |k: usize| -> f64 {
        match (&cov, free.iter().position(|&f| f == k)) {
            (Some(c), Some(col)) => (sigma2 * c[(col, col)]).max(0.0).sqrt(),
            (None, Some(_)) => f64::INFINITY,
            (_, None) => 0.0,
        }
    };
    let parameters: Vec<(&'static str, Estimate)> = (0..CAMERA_PARAMS)
        .map(|k| {
            (
                NAMES[k],
                Estimate {
                    value: full[k],
                    std: std_of(k),
                },
            )
        })
        .collect();
    for (k, limit, unit) in [
        (0, accept.max_focal_std_fraction * full[0], "px"),
        (1, accept.max_focal_std_fraction * full[1], "px"),
        (2, accept.max_centre_std_px, "px"),
        (3, accept.max_centre_std_px, "px"),
        (9, accept.max_rotation_std_deg, "deg"),
        (10, accept.max_rotation_std_deg, "deg"),
        (11, accept.max_rotation_std_deg, "deg"),
    ] {
        let std = std_of(k);
        if std.is_nan() || std > limit {
            return Err(CalibrationError::PoorConditioning {
                parameter: NAMES[k],
                std,
                limit,
                unit,
            });
        }
    }
    if !(median_px <= accept.max_median_px && worst_px <= accept.max_worst_px) {
        return Err(CalibrationError::PoorResiduals {
            median_px,
            worst_px,
            max_median: accept.max_median_px,
            max_worst: accept.max_worst_px,
        });
    }
    Ok(Calibration {
        model: model_of(&full),
        parameters,
        median_px,
        worst_px,
        observations: observations.len(),
        outliers,
        patches,
        poses: input.poses.len(),
        patch_directions_deg: (0..patches)
            .map(|j| (full[CAMERA_PARAMS + 2 * j], full[CAMERA_PARAMS + 2 * j + 1]))
            .collect(),
    })
}

impl Calibration {
    /// The `[side.NAME.camera]` keys to paste.
    pub(crate) fn toml(&self, side: &str) -> String {
        let m = &self.model;
        let (i, d, r) = (&m.intrinsics, &m.distortion, &m.mount);
        format!(
            "[side.{side}.camera]\n\
             fx_px = {:.3}\nfy_px = {:.3}\ncx_px = {:.3}\ncy_px = {:.3}\n\
             k1 = {:.6}\nk2 = {:.6}\nk3 = {:.6}\np1 = {:.6}\np2 = {:.6}\n\
             roll_deg = {:.4}\npitch_deg = {:.4}\nyaw_deg = {:.4}\n",
            i.fx_px,
            i.fy_px,
            i.cx_px,
            i.cy_px,
            d.k1,
            d.k2,
            d.k3,
            d.p1,
            d.p2,
            r.roll_deg,
            r.pitch_deg,
            r.yaw_deg
        )
    }
}

/// Where a model puts patch direction `d` (base frame) at pose `pose`: the observation a
/// perfect tracker would make. For tests and the simulated shell.
#[cfg(test)]
pub(crate) fn predict(model: &CameraModel, pose: &UnitPose, d: &Vector3<f64>) -> Option<[f64; 2]> {
    let [u, v] = model.project(&(pose.base_from_unit().inverse() * d))?;
    Some([u, v])
}

#[cfg(test)]
pub(crate) mod tests {
    use super::super::sim::grid;
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A 90-degree lens (320 px across, barrel distortion), rotated on its unit by 1 to 3
    /// degrees in each angle: the truth the tests must recover.
    pub(crate) fn wide_camera() -> CameraModel {
        CameraModel {
            intrinsics: Intrinsics {
                fx_px: 200.0,
                fy_px: 201.5,
                cx_px: 162.3,
                cy_px: 118.1,
            },
            distortion: Distortion {
                k1: -0.2,
                k2: 0.04,
                k3: 0.0,
                p1: 0.001,
                p2: -0.0005,
            },
            mount: CameraMount {
                roll_deg: 2.0,
                pitch_deg: -1.5,
                yaw_deg: 2.5,
            },
        }
    }

    fn normal(rng: &mut ChaCha8Rng) -> f64 {
        use rand::RngExt;
        let u1: f64 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Observations of `patches` by `truth` at `poses`, with Gaussian pixel noise.
    fn observe(
        truth: &CameraModel,
        poses: &[UnitPose],
        patches: &[(f64, f64)],
        noise_px: f64,
        seed: u64,
    ) -> Vec<Observation> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::new();
        for (k, pose) in poses.iter().enumerate() {
            for (j, &(az, el)) in patches.iter().enumerate() {
                if let Some([u, v]) = predict(truth, pose, &direction(az, el))
                    && (4.0..316.0).contains(&u)
                    && (4.0..236.0).contains(&v)
                {
                    out.push(Observation {
                        pose: k,
                        patch: j,
                        u_px: u + noise_px * normal(&mut rng),
                        v_px: v + noise_px * normal(&mut rng),
                    });
                }
            }
        }
        out
    }

    pub(crate) fn patch_grid() -> Vec<(f64, f64)> {
        let mut out = Vec::new();
        for az in [-40.0, -28.0, -16.0, -4.0, 8.0, 20.0, 32.0, 44.0] {
            for el in [-27.0, -14.0, -1.0, 12.0, 25.0] {
                out.push((az + 0.37 * el, el + 0.11 * az));
            }
        }
        out
    }

    fn input(truth: &CameraModel, poses: Vec<UnitPose>, noise_px: f64) -> FitInput {
        let observations = observe(truth, &poses, &patch_grid(), noise_px, 7);
        FitInput {
            width_px: 320,
            height_px: 240,
            poses,
            observations,
            // The configuration's guess: 10 % off in focal length, the image centre.
            initial: Intrinsics {
                fx_px: 180.0,
                fy_px: 180.0,
                cx_px: 159.5,
                cy_px: 119.5,
            },
            fit_k3: false,
        }
    }

    #[test]
    fn recovers_a_rotated_wide_camera_from_noisy_observations() {
        let truth = wide_camera();
        let poses = grid(
            &[-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0],
            &[-30.0, -15.0, 0.0, 15.0, 30.0],
        );
        let c = fit(&input(&truth, poses, 0.05), &Acceptance::default()).unwrap();
        let (t, f) = (&truth.intrinsics, &c.model.intrinsics);
        assert!((f.fx_px / t.fx_px - 1.0).abs() < 0.005, "{c:?}");
        assert!((f.fy_px / t.fy_px - 1.0).abs() < 0.005, "{c:?}");
        assert!(
            (f.cx_px - t.cx_px).abs() < 2.0 && (f.cy_px - t.cy_px).abs() < 2.0,
            "{c:?}"
        );
        let (tm, fm) = (&truth.mount, &c.model.mount);
        for (a, b) in [
            (tm.roll_deg, fm.roll_deg),
            (tm.pitch_deg, fm.pitch_deg),
            (tm.yaw_deg, fm.yaw_deg),
        ] {
            assert!((a - b).abs() < 0.05, "rotation {a} vs {b}: {c:?}");
        }
        assert!(c.median_px < 0.1, "{c:?}");
        // Each standard error says how far off the value may be: within 4 of them.
        for (name, e) in &c.parameters {
            let truth_value = match *name {
                "fx_px" => t.fx_px,
                "fy_px" => t.fy_px,
                "cx_px" => t.cx_px,
                "cy_px" => t.cy_px,
                "roll_deg" => tm.roll_deg,
                "pitch_deg" => tm.pitch_deg,
                "yaw_deg" => tm.yaw_deg,
                _ => continue,
            };
            assert!(
                (e.value - truth_value).abs() < 4.0 * e.std + 1e-9,
                "{name}: {} +- {} vs {truth_value}",
                e.value,
                e.std
            );
        }
    }

    #[test]
    fn too_few_poses_are_refused_with_the_reason() {
        let truth = wide_camera();
        let poses = grid(&[-10.0, 0.0, 10.0], &[0.0, 10.0]);
        let e = fit(&input(&truth, poses, 0.05), &Acceptance::default()).unwrap_err();
        assert!(
            matches!(e, CalibrationError::TooFewPoses { have: 6, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("too few poses: 6"), "{e}");
    }

    #[test]
    fn a_scene_without_texture_is_refused() {
        let truth = wide_camera();
        let poses = grid(&[-30.0, -15.0, 0.0, 15.0, 30.0], &[-20.0, 0.0, 20.0]);
        let mut i = input(&truth, poses, 0.05);
        i.observations.retain(|o| o.patch < 3);
        let e = fit(&i, &Acceptance::default()).unwrap_err();
        assert!(
            matches!(e, CalibrationError::TooFewPatches { have, .. } if have <= 3),
            "{e}"
        );
        assert!(e.to_string().contains("too little texture"), "{e}");
    }

    #[test]
    fn a_grid_without_tilt_cannot_tell_the_yaw_from_the_scene() {
        // At one tilt the camera's yaw is the same as turning the whole scene: the
        // poses span no tilt, so they are refused before the fit.
        let truth = wide_camera();
        let poses = grid(
            &[-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0],
            &[0.0, 0.0, 0.0],
        );
        let e = fit(&input(&truth, poses, 0.05), &Acceptance::default()).unwrap_err();
        assert!(e.to_string().contains("degrees of tilt"), "{e}");
    }

    #[test]
    fn poor_tracking_is_refused() {
        let truth = wide_camera();
        let poses = grid(
            &[-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0],
            &[-30.0, -15.0, 0.0, 15.0, 30.0],
        );
        let e = fit(&input(&truth, poses, 1.5), &Acceptance::default()).unwrap_err();
        assert!(
            matches!(
                e,
                CalibrationError::PoorResiduals { .. } | CalibrationError::PoorConditioning { .. }
            ),
            "{e}"
        );
    }
}
