//! The calibration's shell over a rotation stage, and the simulated stage: a camera of
//! known truth on a perfect unit in front of a static scene of spots.
//!
//! [`collect`] is the procedure `chameleon calibrate` runs: it steps the stage through a
//! grid of poses, finds patches on each frame where no tracked patch is, tracks every
//! patch through the frames after (predicting each from its last sighting with the
//! configured pinhole model), and returns the observations for [`super::fit::fit`].

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::fit::{FitInput, Observation, UnitPose};
use super::patches::{Frame, Patch, PatchSettings, detect};
use crate::vision::geometry::{CameraModel, GeometryError, Intrinsics, direction};

/// A rotation stage with a camera on it: moves, reports where it is, takes a frame.
pub(crate) trait Stage {
    /// Goes to `pose` and waits until still; returns the angles the unit reports and a
    /// frame taken there.
    fn capture(&mut self, pose: UnitPose) -> anyhow::Result<(UnitPose, Frame)>;
}

/// The grid of poses: `pans` at each of `tilts`, in serpentine order so that each move
/// is one step (patches move little between frames).
pub(crate) fn grid(pans: &[f64], tilts: &[f64]) -> Vec<UnitPose> {
    let mut out = Vec::new();
    for (row, &tilt_deg) in tilts.iter().enumerate() {
        let mut line: Vec<f64> = pans.to_vec();
        if row % 2 == 1 {
            line.reverse();
        }
        out.extend(
            line.into_iter()
                .map(|pan_deg| UnitPose { pan_deg, tilt_deg }),
        );
    }
    out
}

/// `count` evenly spaced values over [-half, half].
pub(crate) fn steps(half: f64, count: usize) -> Vec<f64> {
    if count < 2 {
        return vec![0.0];
    }
    (0..count)
        .map(|i| -half + 2.0 * half * i as f64 / (count - 1) as f64)
        .collect()
}

/// Steps the stage through `poses`, tracking every patch from the frame it was first
/// found in (module doc).
pub(crate) fn collect(
    stage: &mut dyn Stage,
    poses: &[UnitPose],
    width_px: u32,
    height_px: u32,
    initial: Intrinsics,
    settings: &PatchSettings,
) -> anyhow::Result<FitInput> {
    let rough = CameraModel::pinhole(initial);
    let mut reported = Vec::with_capacity(poses.len());
    let mut observations = Vec::new();
    // Per patch: template, and the last pose and pixel it was seen at.
    let mut patches: Vec<(Patch, usize, [f64; 2])> = Vec::new();
    for (k, pose) in poses.iter().enumerate() {
        let (at, frame) = stage.capture(*pose)?;
        if frame.width != width_px as usize || frame.height != height_px as usize {
            anyhow::bail!(
                "the camera gave a {}x{} frame, the configuration says {width_px}x{height_px}",
                frame.width,
                frame.height
            );
        }
        reported.push(at);
        let mut seen_here: Vec<[f64; 2]> = Vec::new();
        for (j, (patch, last_pose, last_px)) in patches.iter_mut().enumerate() {
            // The rough model's view of the move from the last sighting, added to where
            // the patch was: its error is the lens' distortion over one step only.
            let before = reported[*last_pose];
            let Ok(ray) = rough.ray(last_px[0], last_px[1]) else {
                continue;
            };
            let d = before.base_from_unit() * ray;
            let Some(then) = rough.project(&(before.base_from_unit().inverse() * d)) else {
                continue;
            };
            let Some(now) = rough.project(&(at.base_from_unit().inverse() * d)) else {
                continue;
            };
            let guess = [last_px[0] + now[0] - then[0], last_px[1] + now[1] - then[1]];
            let margin = settings.template_half_px as f64 + settings.search_half_px as f64 + 2.0;
            if guess[0] < margin
                || guess[1] < margin
                || guess[0] > width_px as f64 - margin
                || guess[1] > height_px as f64 - margin
            {
                continue;
            }
            if let Some(found) = patch.locate(&frame, guess, settings) {
                observations.push(Observation {
                    pose: k,
                    patch: j,
                    u_px: found[0],
                    v_px: found[1],
                });
                *last_pose = k;
                *last_px = found;
                seen_here.push(found);
            }
        }
        // New patches where the scene came into view: spots far from every tracked one.
        for centre in detect(&frame, settings) {
            let new = seen_here
                .iter()
                .all(|q| (centre[0] - q[0]).hypot(centre[1] - q[1]) >= settings.min_separation_px);
            if new && let Some(p) = Patch::cut(&frame, centre, settings) {
                observations.push(Observation {
                    pose: k,
                    patch: patches.len(),
                    u_px: centre[0],
                    v_px: centre[1],
                });
                patches.push((p, k, centre));
                seen_here.push(centre);
            }
        }
    }
    Ok(FitInput {
        width_px,
        height_px,
        poses: reported,
        observations,
        initial,
        fit_k3: false,
    })
}

/// A static scene of Gaussian spots (bright and dark) on a plain background, fixed in
/// the unit's base frame.
#[derive(Debug, Clone)]
pub(crate) struct SpotScene {
    /// Direction, contrast (grey levels, signed).
    spots: Vec<(Vector3<f64>, f64)>,
    /// `1 / sigma^2` of a spot, sigma in radians: `exp(-(1 - cos a) / sigma^2)` is the
    /// Gaussian of the angle `a` to its centre (`1 - cos a ~ a^2 / 2`).
    inv_sigma2: f64,
    background_grey: f64,
}

impl SpotScene {
    /// `count` spots of angular size `sigma_deg`, spread over +-80 degrees of azimuth and
    /// +-60 of elevation, at least `min_separation_deg` apart; from `seed`.
    pub(crate) fn random(
        count: usize,
        sigma_deg: f64,
        min_separation_deg: f64,
        seed: u64,
    ) -> SpotScene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut spots: Vec<(Vector3<f64>, f64)> = Vec::new();
        let cos_sep = min_separation_deg.to_radians().cos();
        let mut tries = 0;
        while spots.len() < count && tries < 100 * count {
            tries += 1;
            let az = -80.0 + 160.0 * rng.random::<f64>();
            let el = -60.0 + 120.0 * rng.random::<f64>();
            let d = direction(az, el);
            if spots.iter().all(|(s, _)| s.dot(&d) < cos_sep) {
                let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                spots.push((d, sign * (60.0 + 40.0 * rng.random::<f64>())));
            }
        }
        SpotScene {
            spots,
            inv_sigma2: 1.0 / sigma_deg.to_radians().powi(2),
            background_grey: 128.0,
        }
    }

    /// A scene with nothing to track.
    #[cfg(test)]
    pub(crate) fn plain() -> SpotScene {
        SpotScene {
            spots: Vec::new(),
            inv_sigma2: 1.0,
            background_grey: 128.0,
        }
    }
}

/// The simulated stage: a camera of known model on a unit that goes exactly where it is
/// sent, sensor noise on every frame.
#[derive(Debug, Clone)]
pub(crate) struct SimStage {
    scene: SpotScene,
    truth: CameraModel,
    width: usize,
    height: usize,
    /// Every pixel's unit-frame ray through the true model, normalised.
    rays: Vec<Vector3<f64>>,
    noise_std_grey: f64,
    rng: ChaCha8Rng,
}

impl SimStage {
    pub(crate) fn new(
        scene: SpotScene,
        truth: &CameraModel,
        width: u32,
        height: u32,
        noise_std_grey: f64,
        seed: u64,
    ) -> Result<SimStage, GeometryError> {
        let rays = (0..height)
            .flat_map(|v| (0..width).map(move |u| (u, v)))
            .map(|(u, v)| truth.ray(f64::from(u), f64::from(v)).map(|r| r.normalize()))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(SimStage {
            scene,
            truth: *truth,
            width: width as usize,
            height: height as usize,
            rays,
            noise_std_grey,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    fn normal(&mut self) -> f64 {
        let u1: f64 = 1.0 - self.rng.random::<f64>();
        let u2: f64 = self.rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

impl Stage for SimStage {
    fn capture(&mut self, pose: UnitPose) -> anyhow::Result<(UnitPose, Frame)> {
        Ok((pose, self.render(pose)))
    }
}

impl SimStage {
    /// The frame the camera takes with its unit standing at `pose`.
    pub(crate) fn render(&mut self, pose: UnitPose) -> Frame {
        let rotation = pose.base_from_unit();
        let axis = rotation * Vector3::x();
        // Only the spots within 80 degrees of the optical axis can be in a 90-degree view.
        let cos_view = 80f64.to_radians().cos();
        let sigma_rad = 1.0 / self.scene.inv_sigma2.sqrt();
        let cut = 1.0 - (5.0 * sigma_rad).cos();
        let i = &self.truth.intrinsics;
        // Five sigmas in pixels, with room for the lens' local magnification.
        let reach = (5.0 * sigma_rad * i.fx_px.max(i.fy_px) * 1.5).ceil() as isize + 2;
        let (w, h) = (self.width as isize, self.height as isize);
        let mut grey = vec![self.scene.background_grey; self.rays.len()];
        for (d, contrast) in &self.scene.spots {
            if d.dot(&axis) <= cos_view {
                continue;
            }
            let d = rotation.inverse() * d;
            // Only the pixels around where the spot lands; each still sees it through
            // its own exact ray, so a projection beyond the lens model's fold only costs
            // a box of pixels that see nothing of it.
            let Some([u, v]) = self.truth.project(&d) else {
                continue;
            };
            if !(u.is_finite() && v.is_finite()) {
                continue;
            }
            let (cu, cv) = (u.round() as isize, v.round() as isize);
            if cu + reach < 0 || cv + reach < 0 || cu - reach >= w || cv - reach >= h {
                continue;
            }
            for y in (cv - reach).max(0)..(cv + reach + 1).min(h) {
                for x in (cu - reach).max(0)..(cu + reach + 1).min(w) {
                    let index = (y * w + x) as usize;
                    let off = 1.0 - self.rays[index].dot(&d);
                    if off < cut {
                        grey[index] += contrast * (-off * self.scene.inv_sigma2).exp();
                    }
                }
            }
        }
        for g in grey.iter_mut() {
            let noisy = *g + self.noise_std_grey * self.normal();
            *g = (noisy + 0.5).floor().clamp(0.0, 255.0);
        }
        Frame {
            width: self.width,
            height: self.height,
            grey,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::fit::tests::wide_camera;
    use super::super::fit::{Acceptance, CalibrationError, fit};
    use super::*;

    fn configured() -> Intrinsics {
        // What a user would first write for a 90-degree lens on a 320 px sensor.
        Intrinsics {
            fx_px: 160.0,
            fy_px: 160.0,
            cx_px: 159.5,
            cy_px: 119.5,
        }
    }

    #[test]
    fn calibrates_the_simulated_head_from_its_own_frames() {
        let truth = wide_camera();
        let scene = SpotScene::random(220, 0.9, 7.0, 3);
        let mut stage = SimStage::new(scene, &truth, 320, 240, 3.0, 11).unwrap();
        let poses = grid(&steps(30.0, 7), &steps(30.0, 5));
        let input = collect(
            &mut stage,
            &poses,
            320,
            240,
            configured(),
            &PatchSettings::default(),
        )
        .unwrap();
        let c = fit(&input, &Acceptance::default()).unwrap();
        let (t, f) = (&truth.intrinsics, &c.model.intrinsics);
        eprintln!("{c:#?}");
        assert!((f.fx_px / t.fx_px - 1.0).abs() < 0.005, "fx {}", f.fx_px);
        assert!((f.fy_px / t.fy_px - 1.0).abs() < 0.005, "fy {}", f.fy_px);
        assert!((f.cx_px - t.cx_px).abs() < 2.0, "cx {}", f.cx_px);
        assert!((f.cy_px - t.cy_px).abs() < 2.0, "cy {}", f.cy_px);
        let (tm, fm) = (&truth.mount, &c.model.mount);
        assert!(
            (tm.roll_deg - fm.roll_deg).abs() < 0.05,
            "roll {}",
            fm.roll_deg
        );
        assert!(
            (tm.pitch_deg - fm.pitch_deg).abs() < 0.05,
            "pitch {}",
            fm.pitch_deg
        );
        assert!((tm.yaw_deg - fm.yaw_deg).abs() < 0.05, "yaw {}", fm.yaw_deg);
        assert!(c.median_px < 0.1, "median {} px", c.median_px);
    }

    #[test]
    fn a_plain_scene_is_refused_for_too_little_texture() {
        let truth = wide_camera();
        let mut stage = SimStage::new(SpotScene::plain(), &truth, 320, 240, 3.0, 11).unwrap();
        let poses = grid(&steps(30.0, 7), &steps(30.0, 5));
        let input = collect(
            &mut stage,
            &poses,
            320,
            240,
            configured(),
            &PatchSettings::default(),
        )
        .unwrap();
        let e = fit(&input, &Acceptance::default()).unwrap_err();
        assert!(
            matches!(e, CalibrationError::TooFewPatches { have: 0, .. }),
            "{e}"
        );
    }
}
