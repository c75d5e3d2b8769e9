//! The simulated camera: renders grey-scale frames from the head's pose.
//!
//! Each pixel's ray (fixed by the intrinsics, computed once) is turned into
//! the head frame with the camera's pose; it sees the target if it lies within
//! the target's angular radius of the target direction (a dark disc, thesis
//! 7.3), the background otherwise. Gaussian sensor noise is added from a table
//! of normal samples drawn once from the seed, indexed by a hash of the
//! pixel and a per-frame key drawn from the camera's random stream: much
//! cheaper than a Box-Muller per pixel, and as reproducible.

use nalgebra::Vector3;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::sim::world::Background;
use crate::vision::geometry::{CameraModel, CameraPose, GeometryError, Intrinsics};

const NOISE_TABLE_LEN: usize = 1 << 14;

#[derive(Debug, Clone)]
pub struct Renderer {
    pub(crate) width: u32,
    pub(crate) height: u32,
    /// The camera as it really is (lens and mount): the rays are its.
    model: CameraModel,
    rays: Vec<Vector3<f64>>,
    target_cos_radius: f64,
    target_grey: f64,
    noise: Vec<f64>,
    /// Per-pixel sums of a blurred exposure (reused between frames).
    exposure_sum: Vec<f64>,
    /// The noise-free background of the last pose rendered: a head holding
    /// still (most frames) costs a copy instead of a texture lookup per pixel.
    background_cache: Option<(CameraPose, Vec<f64>)>,
}

/// The target as the renderer needs it: a head-frame unit direction.
pub(crate) type TargetDirection = Option<Vector3<f64>>;

impl Renderer {
    pub fn new(
        width: u32,
        height: u32,
        intrinsics: Intrinsics,
        target_radius_deg: f64,
        target_grey: u8,
        noise_std_grey: f64,
        seed: u64,
    ) -> Renderer {
        let rays = (0..height)
            .flat_map(|v| (0..width).map(move |u| (u, v)))
            .map(|(u, v)| intrinsics.ray(f64::from(u), f64::from(v)).normalize())
            .collect();
        Renderer::from_rays(
            width,
            height,
            CameraModel::pinhole(intrinsics),
            rays,
            target_radius_deg,
            target_grey,
            noise_std_grey,
            seed,
        )
    }

    /// A renderer for a camera with lens distortion: each pixel sees the ray
    /// its distorted position undistorts to, so frames show the distortion
    /// that [`CameraModel::ray`] removes. Fails if a pixel lies outside the
    /// region where the distortion model is invertible.
    #[allow(clippy::too_many_arguments)]
    pub fn with_model(
        width: u32,
        height: u32,
        model: CameraModel,
        target_radius_deg: f64,
        target_grey: u8,
        noise_std_grey: f64,
        seed: u64,
    ) -> Result<Renderer, GeometryError> {
        let rays = (0..height)
            .flat_map(|v| (0..width).map(move |u| (u, v)))
            .map(|(u, v)| model.ray(f64::from(u), f64::from(v)).map(|r| r.normalize()))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Renderer::from_rays(
            width,
            height,
            model,
            rays,
            target_radius_deg,
            target_grey,
            noise_std_grey,
            seed,
        ))
    }

    #[allow(clippy::too_many_arguments)]
    fn from_rays(
        width: u32,
        height: u32,
        model: CameraModel,
        rays: Vec<Vector3<f64>>,
        target_radius_deg: f64,
        target_grey: u8,
        noise_std_grey: f64,
        seed: u64,
    ) -> Renderer {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6e6f_6973_6500_0001);
        let noise = (0..NOISE_TABLE_LEN)
            .map(|_| {
                // Box-Muller, once per table entry.
                let u1: f64 = 1.0 - rng.random::<f64>();
                let u2: f64 = rng.random();
                noise_std_grey * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            })
            .collect();
        Renderer {
            width,
            height,
            model,
            rays,
            target_cos_radius: target_radius_deg.to_radians().cos(),
            target_grey: f64::from(target_grey),
            noise,
            exposure_sum: Vec::new(),
            background_cache: None,
        }
    }

    /// The pixel a head-frame direction is drawn at from `pose` (distorted
    /// and rotated as the rays are: what the truth of a frame must say);
    /// `None` behind the camera.
    pub(crate) fn pixel_of(&self, pose: &CameraPose, direction: &Vector3<f64>) -> Option<[f64; 2]> {
        let ray = pose.to_camera(direction);
        if self.model.distortion.is_none() && self.model.mount.is_identity() {
            // The pinhole's own arithmetic: the truth of configurations
            // without distortion or mount stays byte-identical.
            return self.model.intrinsics.project(&ray);
        }
        self.model.project(&ray)
    }

    /// Renders one frame into `out` (resized to width * height).
    pub fn render(
        &mut self,
        pose: &CameraPose,
        target: TargetDirection,
        background: &Background,
        rng: &mut ChaCha8Rng,
        out: &mut Vec<u8>,
    ) {
        let rotation = pose.head_from_camera();
        let frame_key = rng.next_u64();
        self.refresh_background(pose, background);
        let clean_background = self
            .background_cache
            .as_ref()
            .map_or(&[][..], |(_, g)| g.as_slice());
        out.clear();
        out.reserve(self.rays.len());
        for (index, (ray, &behind)) in self.rays.iter().zip(clean_background).enumerate() {
            let clean = match target {
                Some(t) if (rotation * ray).dot(&t) >= self.target_cos_radius => self.target_grey,
                _ => behind,
            };
            let noise = self.noise[noise_index(frame_key, index)];
            // +0.5 and truncation rounds without the libm call `round` is here.
            out.push((clean + noise + 0.5).clamp(0.0, 255.0) as u8);
        }
    }
}

impl Renderer {
    /// Renders one frame exposed over several instants: each pixel is the
    /// mean of the noise-free scene it saw at each of them (motion blur, from
    /// the camera's and the target's motion during the exposure), then the
    /// sensor noise is added once. Equal consecutive instants are rendered
    /// once with their weight, so a still head costs one render.
    pub(crate) fn render_exposure(
        &mut self,
        instants: &[(CameraPose, TargetDirection)],
        background: &Background,
        rng: &mut ChaCha8Rng,
        out: &mut Vec<u8>,
    ) {
        if instants.len() <= 1 {
            if let Some((pose, target)) = instants.first() {
                self.render(pose, *target, background, rng, out);
            }
            return;
        }
        let frame_key = rng.next_u64();
        let mut sum = std::mem::take(&mut self.exposure_sum);
        sum.clear();
        sum.resize(self.rays.len(), 0.0);
        let mut start = 0;
        while start < instants.len() {
            let mut end = start + 1;
            while end < instants.len() && instants[end] == instants[start] {
                end += 1;
            }
            let (pose, target) = &instants[start];
            let weight = (end - start) as f64;
            let rotation = pose.head_from_camera();
            self.refresh_background(pose, background);
            let behind = self
                .background_cache
                .as_ref()
                .map_or(&[][..], |(_, g)| g.as_slice());
            for ((acc, ray), &grey) in sum.iter_mut().zip(&self.rays).zip(behind) {
                let clean = match target {
                    Some(t) if (rotation * ray).dot(t) >= self.target_cos_radius => {
                        self.target_grey
                    }
                    _ => grey,
                };
                *acc += weight * clean;
            }
            start = end;
        }
        let n = instants.len() as f64;
        out.clear();
        out.extend(sum.iter().enumerate().map(|(index, acc)| {
            let noise = self.noise[noise_index(frame_key, index)];
            (acc / n + noise + 0.5).clamp(0.0, 255.0) as u8
        }));
        self.exposure_sum = sum;
    }

    /// Makes the cache hold the noise-free background seen from `pose`. It is
    /// reused only for exactly the same pose: the cache never changes a frame.
    fn refresh_background(&mut self, pose: &CameraPose, background: &Background) {
        let cached = matches!(&self.background_cache, Some((p, _)) if p == pose);
        if !cached {
            let rotation = pose.head_from_camera();
            let mut greys = self
                .background_cache
                .take()
                .map(|(_, v)| v)
                .unwrap_or_default();
            greys.clear();
            greys.extend(
                self.rays
                    .iter()
                    .map(|ray| background.grey(&(rotation * ray))),
            );
            self.background_cache = Some((*pose, greys));
        }
    }
}

/// Index into the noise table for one pixel of one frame (a multiply-xorshift
/// hash: cheap, and without visible structure at this table size).
fn noise_index(frame_key: u64, pixel: usize) -> usize {
    let mut z = frame_key ^ (pixel as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 32)).wrapping_mul(0xd6e8_feb8_6659_fd93);
    (z >> 50) as usize % NOISE_TABLE_LEN
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::RingRegions;
    use crate::vision::geometry::{CameraMount, direction};

    fn renderer(noise: f64) -> Renderer {
        let intrinsics = Intrinsics {
            fx_px: 439.6,
            fy_px: 439.6,
            cx_px: 159.5,
            cy_px: 119.5,
        };
        Renderer::new(320, 240, intrinsics, 1.5, 15, noise, 1)
    }

    #[test]
    fn the_target_appears_where_geometry_projects_it() {
        let mut r = renderer(0.0);
        let ring = RingRegions {
            count: 10,
            elevation_deg: 0.0,
        };
        let bg = Background::new(1, 1.5, &ring);
        let pose = CameraPose {
            mount_yaw_deg: -90.0,
            pan_deg: 20.0,
            tilt_deg: 5.0,
        };
        let target = direction(-75.0, 8.0);
        let mut frame = Vec::new();
        r.render(
            &pose,
            Some(target),
            &bg,
            &mut ChaCha8Rng::seed_from_u64(0),
            &mut frame,
        );
        let expected = r.pixel_of(&pose, &target).unwrap();
        let (mut n, mut su, mut sv) = (0.0, 0.0, 0.0);
        for (i, &g) in frame.iter().enumerate() {
            if g < 40 {
                n += 1.0;
                su += (i % 320) as f64;
                sv += (i / 320) as f64;
            }
        }
        assert!(n > 100.0);
        assert!((su / n - expected[0]).abs() < 0.5 && (sv / n - expected[1]).abs() < 0.5);
        // The disc's area matches its angular radius: pi (f * tan r)^2.
        let area = std::f64::consts::PI * (439.6 * 1.5f64.to_radians().tan()).powi(2);
        assert!((n - area).abs() / area < 0.1, "{n} vs {area}");
    }

    #[test]
    fn a_turning_camera_smears_the_target_over_its_path() {
        // Exposed over 8 instants while the pan turns by 1 degree: the disc's
        // dark core narrows and a grey smear of 1 degree (7.7 px) widens it
        // along the image's width; one instant gives the sharp disc.
        let mut r = renderer(0.0);
        let ring = RingRegions {
            count: 10,
            elevation_deg: 0.0,
        };
        let bg = Background::new(1, 1.5, &ring);
        let target = Some(direction(-70.0, 0.0));
        let instants: Vec<_> = (0..8)
            .map(|i| {
                let pose = CameraPose {
                    mount_yaw_deg: -90.0,
                    pan_deg: 20.0 + f64::from(i) / 7.0,
                    tilt_deg: 0.0,
                };
                (pose, target)
            })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (mut sharp, mut blurred) = (Vec::new(), Vec::new());
        r.render_exposure(&instants[..1], &bg, &mut rng, &mut sharp);
        r.render_exposure(&instants, &bg, &mut rng, &mut blurred);
        // The row through the disc's centre: the pixels darker than 40 (the
        // disc's grey is 15, the background's at least 60) and those the
        // target changes at all (against the same exposure without it).
        let without: Vec<_> = instants.iter().map(|(p, _)| (*p, None)).collect();
        let (mut sharp_bg, mut blurred_bg) = (Vec::new(), Vec::new());
        r.render_exposure(&without[..1], &bg, &mut rng, &mut sharp_bg);
        r.render_exposure(&without, &bg, &mut rng, &mut blurred_bg);
        let row = |f: &[u8], b: &[u8]| -> (usize, usize) {
            let (line, back) = (&f[120 * 320..121 * 320], &b[120 * 320..121 * 320]);
            let dark = line.iter().filter(|&&g| g < 40).count();
            let changed = line.iter().zip(back).filter(|(g, h)| g != h).count();
            (dark, changed)
        };
        let (sharp_core, sharp_extent) = row(&sharp, &sharp_bg);
        let (blur_core, blur_extent) = row(&blurred, &blurred_bg);
        // 1 degree at 439.6 px per radian, sampled at 8 instants 1/7 deg apart.
        let smear_px = 439.6 * 1f64.to_radians();
        let core_lost = sharp_core as f64 - blur_core as f64;
        assert!(
            (core_lost - smear_px).abs() < 3.0,
            "{blur_core} vs {sharp_core}"
        );
        let grown = blur_extent as f64 - sharp_extent as f64;
        assert!((grown - smear_px).abs() < 2.0, "{grown} vs {smear_px}");
        // A still camera over the same exposure is the sharp frame.
        let still = vec![instants[0]; 8];
        let mut same = Vec::new();
        r.render_exposure(&still, &bg, &mut ChaCha8Rng::seed_from_u64(0), &mut same);
        let mut again = Vec::new();
        r.render_exposure(
            &instants[..1],
            &bg,
            &mut ChaCha8Rng::seed_from_u64(0),
            &mut again,
        );
        assert_eq!(same, again);
    }

    /// The camera of `config/bring-up/`: the default lens, rotated on its
    /// unit by roll 2.0, pitch -1.5 and yaw 2.5 degrees.
    fn rotated_camera() -> CameraModel {
        CameraModel {
            mount: CameraMount {
                roll_deg: 2.0,
                pitch_deg: -1.5,
                yaw_deg: 2.5,
            },
            ..CameraModel::pinhole(INTRINSICS)
        }
    }

    const INTRINSICS: Intrinsics = Intrinsics {
        fx_px: 439.6,
        fy_px: 439.6,
        cx_px: 159.5,
        cy_px: 119.5,
    };
    /// The manual's unit: 185.1428 arc-seconds per position.
    const DEG_PER_POS: f64 = 185.1428 / 3600.0;
    const MOUNT_YAW_DEG: f64 = -90.0;

    /// Unit poses (pan, tilt, degrees) and target directions relative to
    /// them (azimuth, elevation offsets, degrees) spread over the view.
    const POSES: [(f64, f64); 5] = [
        (44.0, 0.0),
        (47.5, 0.3),
        (30.0, -12.0),
        (52.0, 18.0),
        (-20.0, 28.0),
    ];
    const OFFSETS: [(f64, f64); 5] = [
        (0.0, 0.0),
        (3.0, -1.0),
        (-8.0, 5.0),
        (12.0, 9.0),
        (-15.0, -10.0),
    ];

    /// The target's angles the tracker takes from a detection at `pixel` of a
    /// frame exposed at `pose`, positions (the conversion `control::tracking`
    /// runs on every detection).
    fn tracker_angles_pos(model: &CameraModel, pose: &CameraPose, pixel: [f64; 2]) -> [f64; 2] {
        let m = model.measured_errors(pixel[0], pixel[1]).unwrap();
        let detection = crate::messages::Detection {
            x_px: pixel[0],
            y_px: pixel[1],
            area_px: 0,
            delta_psi_deg: m.delta_psi_deg,
            delta_theta_deg: m.delta_theta_deg,
            score: None,
        };
        let head_pos = [pose.pan_deg / DEG_PER_POS, pose.tilt_deg / DEG_PER_POS];
        crate::control::tracking::target_angles_pos(&detection, head_pos, DEG_PER_POS)
    }

    /// The unit's angles that centre a head-frame direction, degrees.
    fn truth_deg(target: &Vector3<f64>) -> [f64; 2] {
        let (az, el) = crate::vision::geometry::azimuth_elevation(target);
        [crate::config::wrap_deg(az - MOUNT_YAW_DEG), el]
    }

    fn pose(pan_deg: f64, tilt_deg: f64) -> CameraPose {
        CameraPose {
            mount_yaw_deg: MOUNT_YAW_DEG,
            pan_deg,
            tilt_deg,
        }
    }

    #[test]
    fn a_calibrated_rotated_camera_gives_the_tracker_the_true_target_angles() {
        // Where the rotated camera draws a target, the calibrated model and
        // the tracker's conversion turn back into the unit's angles of the
        // target: the renderer and the tracker agree on the rotation.
        let (truth, calibrated) = (rotated_camera(), rotated_camera());
        let r = Renderer::with_model(320, 240, truth, 1.5, 15, 0.0, 1).unwrap();
        let mut worst = 0.0f64;
        for (pan, tilt) in POSES {
            let pose = pose(pan, tilt);
            for (daz, del) in OFFSETS {
                let target = pose.to_head(&direction(daz, del));
                let pixel = r.pixel_of(&pose, &target).unwrap();
                let angles = tracker_angles_pos(&calibrated, &pose, pixel);
                let want = truth_deg(&target);
                for k in 0..2 {
                    worst = worst.max((angles[k] * DEG_PER_POS - want[k]).abs());
                }
            }
        }
        assert!(worst < 1e-9, "worst {worst:e} deg");
        // Read as a straight camera's, the same pixel is off by about the
        // mount's angles (the camera turned left and down sees the unit's
        // line of sight right and up): the mount does enter the conversion.
        let pose = pose(44.0, 0.0);
        let target = pose.to_head(&direction(0.0, 0.0));
        let pixel = r.pixel_of(&pose, &target).unwrap();
        let straight = tracker_angles_pos(&CameraModel::pinhole(INTRINSICS), &pose, pixel);
        let off = [straight[0] * DEG_PER_POS - 44.0, straight[1] * DEG_PER_POS];
        assert!(
            (off[0] + 2.5).abs() < 0.1 && (off[1] - 1.5).abs() < 0.1,
            "{off:?}"
        );
    }

    #[test]
    fn the_tracker_reads_a_rotated_cameras_frames_as_well_as_a_straight_ones() {
        // Rendered (sensor noise 3 grey levels) and found by the tracker's
        // vision: the rotated, calibrated camera's angles are as close to the
        // truth as a straight camera's, within the vision's sub-pixel error.
        let ring = RingRegions {
            count: 10,
            elevation_deg: 0.0,
        };
        let bg = Background::new(1, 1.5, &ring);
        let worst = |model: CameraModel| {
            let mut r = Renderer::with_model(320, 240, model, 1.5, 15, 3.0, 1).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let mut frame = Vec::new();
            let mut worst = 0.0f64;
            for (pan, tilt) in POSES {
                let pose = pose(pan, tilt);
                for (daz, del) in &OFFSETS[..3] {
                    let target = pose.to_head(&direction(*daz, *del));
                    r.render(&pose, Some(target), &bg, &mut rng, &mut frame);
                    let mut vision = crate::vision::target::TargetVision::new(
                        model,
                        crate::vision::target::TargetVisionSettings::default(),
                    )
                    .unwrap();
                    let image = crate::vision::image::GreyImage::new(320, 240, &frame).unwrap();
                    let found = vision.step(image).detection.unwrap();
                    let angles = tracker_angles_pos(&model, &pose, [found.x_px, found.y_px]);
                    let want = truth_deg(&target);
                    for k in 0..2 {
                        worst = worst.max((angles[k] * DEG_PER_POS - want[k]).abs());
                    }
                }
            }
            worst
        };
        let (rotated, straight) = (
            worst(rotated_camera()),
            worst(CameraModel::pinhole(INTRINSICS)),
        );
        assert!(
            rotated < 0.03 && straight < 0.03,
            "rotated {rotated} deg, straight {straight} deg"
        );
    }

    #[test]
    fn the_truth_pixel_of_a_rotated_camera_is_where_it_draws_the_target() {
        let mut r = Renderer::with_model(320, 240, rotated_camera(), 1.5, 15, 0.0, 1).unwrap();
        let ring = RingRegions {
            count: 10,
            elevation_deg: 0.0,
        };
        let bg = Background::new(1, 1.5, &ring);
        let pose = pose(44.0, 0.0);
        let target = pose.to_head(&direction(0.0, 0.0));
        let mut frame = Vec::new();
        r.render(
            &pose,
            Some(target),
            &bg,
            &mut ChaCha8Rng::seed_from_u64(0),
            &mut frame,
        );
        let (mut n, mut su, mut sv) = (0.0, 0.0, 0.0);
        for (i, &g) in frame.iter().enumerate() {
            if g < 40 {
                n += 1.0;
                su += (i % 320) as f64;
                sv += (i / 320) as f64;
            }
        }
        let [u, v] = r.pixel_of(&pose, &target).unwrap();
        assert!(n > 100.0);
        assert!(
            (su / n - u).abs() < 0.5 && (sv / n - v).abs() < 0.5,
            "{} {} vs {u} {v}",
            su / n,
            sv / n
        );
        // 2.5 degrees of yaw and 1.5 of pitch from the image centre.
        assert!(u > 159.5 + 15.0 && v < 119.5 - 8.0, "{u} {v}");
    }

    #[test]
    fn noise_has_the_configured_spread() {
        let r = renderer(3.0);
        let spread: f64 = r.noise.iter().map(|x| x * x).sum::<f64>() / r.noise.len() as f64;
        assert!((spread.sqrt() - 3.0).abs() < 0.1);
    }
}
