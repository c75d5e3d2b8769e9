//! Frames exposed while the head turns fast are not searched whole (thesis
//! 6.4: no image processing during saccades), but a held target is still
//! tracked in its window; the head's speed comes from the unit's pose at
//! consecutive frames.

use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use chameleon::config::RingRegions;
use chameleon::sim::camera::Renderer;
use chameleon::sim::world::Background;
use chameleon::vision::geometry::{CameraModel, CameraPose, Intrinsics, direction};
use chameleon::vision::image::GreyImage;
use chameleon::vision::target::{HeadMotion, TargetVision, TargetVisionSettings, VisionMode};

const W: u32 = 320;
const H: u32 = 240;

fn intrinsics() -> Intrinsics {
    Intrinsics {
        fx_px: 439.6,
        fy_px: 439.6,
        cx_px: 159.5,
        cy_px: 119.5,
    }
}

/// A 320x240 frame of the default camera with the target `offset_deg`
/// (azimuth, elevation) from the optical axis, and where it projects.
fn frame(offset_deg: (f64, f64), noise_seed: u64) -> (Vec<u8>, [f64; 2]) {
    let mut renderer = Renderer::new(W, H, intrinsics(), 1.5, 15, 3.0, 1);
    let ring = RingRegions {
        count: 10,
        elevation_deg: 0.0,
    };
    let background = Background::new(1, 1.5, &ring);
    let pose = CameraPose {
        mount_yaw_deg: -90.0,
        pan_deg: 20.0,
        tilt_deg: 0.0,
    };
    let target = pose.to_head(&direction(offset_deg.0, offset_deg.1));
    let mut pixels = Vec::new();
    renderer.render(
        &pose,
        Some(target),
        &background,
        &mut ChaCha8Rng::seed_from_u64(noise_seed),
        &mut pixels,
    );
    let at = intrinsics()
        .project(&pose.to_camera(&target))
        .expect("in front");
    (pixels, at)
}

fn vision() -> TargetVision {
    TargetVision::new(
        CameraModel::pinhole(intrinsics()),
        TargetVisionSettings::default(),
    )
    .expect("valid")
}

#[test]
fn head_speed_is_the_speed_at_exposure_exact_on_a_ramp() {
    let mut motion = HeadMotion::default();
    let ms = Duration::from_millis;
    assert_eq!(motion.observe(ms(0), Some([10.0, 0.0])), None);
    // Two frames: the mean over their interval, 3 deg of pan and 4 of tilt
    // in 50 ms, 5 deg / 0.05 s.
    let speed = motion.observe(ms(50), Some([13.0, 4.0])).expect("a speed");
    assert!((speed - 100.0).abs() < 1e-9, "{speed}");
    // A constant acceleration of 200 deg/s^2 on pan from 30 deg/s, sampled
    // at uneven times: from the third frame on, the speed at each exposure.
    let mut motion = HeadMotion::default();
    let pan = |t: f64| 5.0 + 30.0 * t + 100.0 * t * t;
    let mut estimates = Vec::new();
    for t in [0.0, 0.033, 0.067, 0.1, 0.15] {
        estimates.push(motion.observe(Duration::from_secs_f64(t), Some([pan(t), -2.0])));
    }
    for (k, t) in [(2, 0.067), (3, 0.1), (4, 0.15)] {
        let truth = 30.0 + 200.0 * t;
        let got = estimates[k].expect("a speed");
        assert!((got - truth).abs() < 1e-6, "t {t}: {got} against {truth}");
    }
    // A frame without a pose forgets; the next ones start again.
    assert_eq!(motion.observe(ms(200), None), None);
    assert_eq!(motion.observe(ms(250), Some([13.0, 4.0])), None);
    assert_eq!(motion.observe(ms(300), Some([13.0, 4.0])), Some(0.0));
}

#[test]
fn a_fast_frame_is_not_searched_whole_and_a_slow_one_is() {
    let limit = TargetVisionSettings::default().scan_max_head_speed_deg_s;
    let (pixels, at) = frame((-2.0, 1.0), 3);
    let image = GreyImage::new(W as usize, H as usize, &pixels).expect("sized");
    let mut v = vision();
    let step = v.step_moving(image, Some(limit * 2.0));
    assert_eq!(step.mode, VisionMode::NotSearched);
    assert!(step.detection.is_none() && step.best.is_none());
    // At the limit the frame is searched, and the target is where it is.
    let step = v.step_moving(image, Some(limit));
    assert_eq!(step.mode, VisionMode::Scanning);
    let found = step.detection.expect("found");
    assert!(
        (found.x_px - at[0]).hypot(found.y_px - at[1]) < 0.5,
        "{found:?} {at:?}"
    );
    // An unknown speed (a camera without poses) is searched too.
    let mut v = vision();
    assert!(v.step_moving(image, None).detection.is_some());
}

#[test]
fn a_held_target_is_tracked_while_the_head_turns_fast() {
    let mut v = vision();
    let (first, _) = frame((-2.0, 1.0), 3);
    let image = GreyImage::new(W as usize, H as usize, &first).expect("sized");
    assert!(v.step(image).detection.is_some(), "acquired");
    // The target slides 0.4 deg a frame across the image (the head turning).
    for k in 1u32..6 {
        let (pixels, at) = frame((-2.0 + 0.4 * f64::from(k), 1.0), 3 + u64::from(k));
        let image = GreyImage::new(W as usize, H as usize, &pixels).expect("sized");
        let step = v.step_moving(image, Some(500.0));
        assert_eq!(step.mode, VisionMode::Tracking, "frame {k}");
        let found = step.detection.expect("tracked");
        assert!(
            (found.x_px - at[0]).hypot(found.y_px - at[1]) < 0.5,
            "frame {k}: {found:?} {at:?}"
        );
    }
    // Moved away while fast: lost, and the frame is not searched whole.
    let (pixels, _) = frame((12.0, -8.0), 20);
    let image = GreyImage::new(W as usize, H as usize, &pixels).expect("sized");
    let step = v.step_moving(image, Some(500.0));
    assert_eq!(step.mode, VisionMode::NotSearched);
    // The head still again: searched whole, found at its new place.
    let step = v.step_moving(image, Some(0.0));
    assert_eq!(step.mode, VisionMode::Scanning);
    assert!(step.detection.is_some());
}
