//! Vision against the renderer's ground truth (issue 5, "what must be shown").
//!
//! Frames are rendered by the simulator's camera at 640x480 (40 deg across,
//! with lens distortion) with sensor noise and the textured background, then
//! changed in image space the way a real scene would change them: brightness
//! (gain and offset), clutter (dark bars, small dark dots, bright discs), and
//! partial occlusion (a grey occluder over one side of the target). The truth
//! is where the camera model projects the target's centre.
//!
//! `cargo test --test tests vision_truth:: -- --nocapture` prints the figures.

use nalgebra::Vector3;
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use chameleon::config::{RingRegions, wrap_deg};
use chameleon::sim::camera::Renderer;
use chameleon::sim::world::Background;
use chameleon::vision::geometry::{
    CameraModel, CameraPose, Distortion, Intrinsics, MeasuredErrors, azimuth_elevation, direction,
    global_from_measured,
};
use chameleon::vision::image::GreyImage;
use chameleon::vision::ncc::{NccScratch, Template};
use chameleon::vision::scan_detector::{DetectorSettings, ScanDetector};
use chameleon::vision::target::{TargetVision, TargetVisionSettings, VisionMode};
use chameleon::vision::tracker::{
    TrackOutcome, Tracker, TrackerSettings, match_in_window_coarse_to_fine, match_in_window_direct,
};

const W: usize = 640;
const H: usize = 480;
const TARGET_RADIUS_DEG: f64 = 0.75;

fn model() -> CameraModel {
    CameraModel {
        intrinsics: Intrinsics {
            fx_px: 879.2,
            fy_px: 879.2,
            cx_px: 319.5,
            cy_px: 239.5,
        },
        distortion: Distortion {
            k1: -0.08,
            k2: 0.02,
            k3: 0.0,
            p1: 0.0004,
            p2: -0.0002,
        },
        mount: chameleon::vision::geometry::CameraMount::default(),
    }
}

fn target_radius_px() -> f64 {
    model().intrinsics.fx_px * TARGET_RADIUS_DEG.to_radians().tan()
}

struct Scene {
    renderer: Renderer,
    background: Background,
    rng: ChaCha8Rng,
}

impl Scene {
    fn new(seed: u64) -> Scene {
        let ring = RingRegions {
            count: 10,
            elevation_deg: 0.0,
        };
        Scene {
            renderer: Renderer::with_model(
                W as u32,
                H as u32,
                model(),
                TARGET_RADIUS_DEG,
                15,
                3.0,
                seed,
            )
            .expect("the test lens is invertible over the frame"),
            background: Background::new(seed, 1.5, &ring),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    fn render(&mut self, pose: &CameraPose, target: Option<Vector3<f64>>) -> Vec<u8> {
        let mut frame = Vec::new();
        self.renderer
            .render(pose, target, &self.background, &mut self.rng, &mut frame);
        frame
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Condition {
    Plain,
    Brighter,
    Darker,
    Clutter,
    Occluded,
}

const CONDITIONS: [Condition; 5] = [
    Condition::Plain,
    Condition::Brighter,
    Condition::Darker,
    Condition::Clutter,
    Condition::Occluded,
];

fn paint(frame: &mut [u8], inside: impl Fn(f64, f64) -> bool, grey: u8) {
    for (k, p) in frame.iter_mut().enumerate() {
        if inside((k % W) as f64, (k / W) as f64) {
            *p = grey;
        }
    }
}

/// Changes a rendered frame as `condition` says; `target` is the target's
/// true pixel (clutter keeps clear of it, the occluder covers part of it).
fn apply(condition: Condition, frame: &mut [u8], target: Option<[f64; 2]>, rng: &mut ChaCha8Rng) {
    let r = target_radius_px();
    match condition {
        Condition::Plain => {}
        Condition::Brighter => frame
            .iter_mut()
            .for_each(|p| *p = (1.25 * f64::from(*p) + 25.0).min(255.0) as u8),
        Condition::Darker => frame
            .iter_mut()
            .for_each(|p| *p = (0.55 * f64::from(*p) + 10.0) as u8),
        Condition::Clutter => {
            let clear =
                |x: f64, y: f64| target.is_none_or(|t| (x - t[0]).hypot(y - t[1]) > 4.0 * r);
            for _ in 0..12 {
                let (x, y) = (rng.random_range(20.0..620.0), rng.random_range(20.0..460.0));
                if !clear(x, y) {
                    continue;
                }
                match rng.random_range(0..3) {
                    // A dark bar, as long as the target is wide, 3 px thick.
                    0 => paint(frame, |u, v| (u - x).abs() <= r && (v - y).abs() <= 1.5, 20),
                    // A small dark dot, a third of the target's radius.
                    1 => paint(frame, |u, v| (u - x).hypot(v - y) <= r / 3.0, 20),
                    // A bright disc of the target's size.
                    _ => paint(frame, |u, v| (u - x).hypot(v - y) <= r, 245),
                }
            }
        }
        Condition::Occluded => {
            if let Some(t) = target {
                // A grey occluder from 0.7 r right of the centre: 9 percent of
                // the disc hidden, on one side.
                let grey = rng.random_range(80..200u8);
                let x0 = t[0] + 0.7 * r;
                paint(
                    frame,
                    |u, v| u >= x0 && u <= x0 + 3.0 * r && (v - t[1]).abs() <= 2.0 * r,
                    grey,
                );
            }
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn random_pose(rng: &mut ChaCha8Rng) -> CameraPose {
    CameraPose {
        mount_yaw_deg: -90.0,
        pan_deg: rng.random_range(-60.0..60.0),
        tilt_deg: rng.random_range(-25.0..25.0),
    }
}

/// A target at camera-frame angles (delta-psi, delta-theta) from the axis.
fn target_at(pose: &CameraPose, dpsi: f64, dtheta: f64) -> Vector3<f64> {
    pose.to_head(&direction(dpsi, dtheta))
}

fn true_pixel(pose: &CameraPose, target: &Vector3<f64>) -> [f64; 2] {
    model()
        .project(&pose.to_camera(target))
        .expect("the target is in front")
}

/// The detector with its four occlusion parts (strips of a quarter of the
/// template left out, `DetectorSettings::occlusion_strip_fraction`).
fn detector() -> ScanDetector {
    let settings = DetectorSettings {
        occlusion_strip_fraction: 0.25,
        ..DetectorSettings::default()
    };
    ScanDetector::dark_disc(target_radius_px(), settings)
        .expect("the disc template survives the pyramid")
}

struct Shot {
    condition: Condition,
    error_px: f64,
    measured_error_deg: f64,
    head_error_deg: f64,
    score: f64,
}

/// Detection on single frames: 40 frames per condition.
fn detection_shots() -> Vec<Shot> {
    let mut scene = Scene::new(11);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut detector = detector();
    let mut shots = Vec::new();
    for k in 0..200 {
        let condition = CONDITIONS[k % CONDITIONS.len()];
        let pose = random_pose(&mut rng);
        let (dpsi, dtheta) = (rng.random_range(-9.0..9.0), rng.random_range(-7.0..7.0));
        let target = target_at(&pose, dpsi, dtheta);
        let truth = true_pixel(&pose, &target);
        let mut frame = scene.render(&pose, Some(target));
        apply(condition, &mut frame, Some(truth), &mut rng);
        let image = GreyImage::new(W, H, &frame).unwrap();
        let outcome = detector.detect(image);
        let Some(found) = outcome.found else {
            panic!("frame {k} ({condition:?}): target at {truth:?} not found: {outcome:?}");
        };
        let measured = model().measured_errors(found.x_px, found.y_px).unwrap();
        let global = global_from_measured(measured, pose.tilt_deg);
        let (az, el) = azimuth_elevation(&target);
        let head_az = pose.mount_yaw_deg + pose.pan_deg + global.delta_pan_deg;
        let head_el = pose.tilt_deg + global.delta_tilt_deg;
        shots.push(Shot {
            condition,
            error_px: (found.x_px - truth[0]).hypot(found.y_px - truth[1]),
            measured_error_deg: (measured.delta_psi_deg - dpsi)
                .abs()
                .max((measured.delta_theta_deg - dtheta).abs()),
            head_error_deg: wrap_deg(head_az - az).abs().max((head_el - el).abs()),
            score: found.score,
        });
    }
    shots
}

#[test]
fn detection_locates_rendered_targets_to_a_quarter_pixel_and_a_tenth_of_a_degree() {
    let shots = detection_shots();
    for c in CONDITIONS {
        let of: Vec<&Shot> = shots.iter().filter(|s| s.condition == c).collect();
        let errors: Vec<f64> = of.iter().map(|s| s.error_px).collect();
        let worst = errors.iter().cloned().fold(0.0, f64::max);
        let median_px = median(errors);
        let worst_deg = of
            .iter()
            .map(|s| s.measured_error_deg.max(s.head_error_deg))
            .fold(0.0, f64::max);
        let min_score = of.iter().map(|s| s.score).fold(1.0, f64::min);
        eprintln!(
            "detection {c:?}: found {} of 40, median error {median_px:.3} px, worst {worst:.3} px, \
             worst angle error {worst_deg:.4} deg, lowest score {min_score:.3}",
            of.len()
        );
        assert_eq!(of.len(), 40);
        assert!(median_px < 0.25, "{c:?}: median {median_px} px");
        assert!(worst_deg < 0.1, "{c:?}: angle error {worst_deg} deg");
    }
    let all = median(shots.iter().map(|s| s.error_px).collect());
    eprintln!("detection all conditions: median error {all:.3} px");
    assert!(all < 0.25);
}

#[test]
fn no_false_detection_on_target_free_frames() {
    let mut scene = Scene::new(23);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut detector = detector();
    let (mut highest, mut false_detections) = (f64::MIN, 0);
    let frames = 200;
    for k in 0..frames {
        let condition = CONDITIONS[k % 4]; // occlusion needs a target
        let pose = random_pose(&mut rng);
        let mut frame = scene.render(&pose, None);
        apply(condition, &mut frame, None, &mut rng);
        let outcome = detector.detect(GreyImage::new(W, H, &frame).unwrap());
        highest = highest.max(outcome.best.map_or(f64::MIN, |b| b.score));
        false_detections += usize::from(outcome.found.is_some());
    }
    eprintln!(
        "target-free frames: {frames}, false detections {false_detections}, \
         highest best score {highest:.3} (detect_above {})",
        DetectorSettings::default().detect_above
    );
    assert_eq!(false_detections, 0);
}

/// How the tracker's anchor is made at acquisition.
#[derive(Debug, Clone, Copy, PartialEq)]
enum AnchorFrom {
    /// Cut from the acquiring frame ([`Tracker::acquire`]: a target known
    /// only from the frame).
    Frame,
    /// Cut from the acquiring frame centred where the detector's synthetic
    /// exact-centre disc puts the target on it
    /// ([`Tracker::acquire_with_model`]: what `TargetVision` does).
    Model,
}

fn acquire(
    tracker: &mut Tracker,
    image: GreyImage<'_>,
    at: [f64; 2],
    anchor: AnchorFrom,
    detector: &ScanDetector,
) {
    match anchor {
        AnchorFrom::Frame => tracker.acquire(image, at),
        AnchorFrom::Model => tracker.acquire_with_model(image, at, detector.template()),
    }
    .expect("the acquired target is inside the frame");
}

/// Tracking errors on ten sequences of 40 frames: (unoccluded, occluded),
/// pixels, and the template updates (all, while occluded).
struct TrackingFigures {
    clear: Vec<f64>,
    occluded: Vec<f64>,
    updates: usize,
    occluded_updates: usize,
}

fn track_sequences(settings: TrackerSettings, anchor: AnchorFrom) -> TrackingFigures {
    let mut scene = Scene::new(31);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut detector = detector();
    let (mut errors, mut occluded_errors, mut updates, mut frames) = (Vec::new(), Vec::new(), 0, 0);
    let mut occluded_updates = 0;
    for sequence in 0..10 {
        let pose = random_pose(&mut rng);
        let mut tracker = Tracker::new(settings).unwrap();
        // Constant camera-frame angular velocity: 2.5 to 8 px per frame.
        let (mut dpsi, mut dtheta) = (rng.random_range(-3.0..3.0), rng.random_range(-2.0..2.0));
        let (vpsi, vtheta) = (
            rng.random_range(0.15..0.5) * if dpsi > 0.0 { -1.0 } else { 1.0 },
            rng.random_range(-0.3..0.3),
        );
        let mut last: Option<[f64; 2]> = None;
        let mut velocity = [0.0, 0.0];
        for k in 0..40 {
            let target = target_at(&pose, dpsi, dtheta);
            let truth = true_pixel(&pose, &target);
            let mut frame = scene.render(&pose, Some(target));
            // Lighting drifts over the sequence; frames 15..25 are partly occluded.
            let gain = 1.0 - 0.4 * f64::from(k) / 40.0;
            frame
                .iter_mut()
                .for_each(|p| *p = (gain * f64::from(*p) + 20.0 * (1.0 - gain)) as u8);
            let occluded = (15..25).contains(&k);
            if occluded {
                apply(Condition::Occluded, &mut frame, Some(truth), &mut rng);
            }
            if sequence % 2 == 1 {
                apply(Condition::Clutter, &mut frame, Some(truth), &mut rng);
            }
            let image = GreyImage::new(W, H, &frame).unwrap();
            match last {
                None => {
                    let found = detector.detect(image).found.expect("acquired");
                    acquire(
                        &mut tracker,
                        image,
                        [found.x_px, found.y_px],
                        anchor,
                        &detector,
                    );
                    last = Some([found.x_px, found.y_px]);
                }
                Some(p) => {
                    let predicted = [p[0] + velocity[0], p[1] + velocity[1]];
                    let outcome = tracker.step(image, predicted);
                    let TrackOutcome::Tracked {
                        found,
                        template_updated,
                    } = outcome
                    else {
                        panic!("sequence {sequence} frame {k}: {outcome:?}");
                    };
                    let error = (found.x_px - truth[0]).hypot(found.y_px - truth[1]);
                    if occluded {
                        occluded_errors.push(error);
                    } else {
                        errors.push(error);
                    }
                    updates += usize::from(template_updated);
                    occluded_updates += usize::from(template_updated && occluded);
                    frames += 1;
                    velocity = [found.x_px - p[0], found.y_px - p[1]];
                    last = Some([found.x_px, found.y_px]);
                }
            }
            dpsi += vpsi;
            dtheta += vtheta;
        }
    }
    let _ = frames;
    TrackingFigures {
        clear: errors,
        occluded: occluded_errors,
        updates,
        occluded_updates,
    }
}

fn report(what: &str, f: &TrackingFigures) -> (f64, f64, f64, f64) {
    let worst = f.clear.iter().cloned().fold(0.0, f64::max);
    let worst_occluded = f.occluded.iter().cloned().fold(0.0, f64::max);
    let all = median(f.clear.iter().chain(&f.occluded).cloned().collect());
    let median_px = median(f.clear.clone());
    let median_occluded = median(f.occluded.clone());
    eprintln!(
        "tracking, {what}: {} frames, median error {all:.3} px; unoccluded {}: median \
         {median_px:.3} px, worst {worst:.3} px; occluded {}: median \
         {median_occluded:.3} px, worst {worst_occluded:.3} px; template updates {} \
         ({} while occluded)",
        f.clear.len() + f.occluded.len(),
        f.clear.len(),
        f.occluded.len(),
        f.updates,
        f.occluded_updates
    );
    (all, median_px, worst, median_occluded)
}

#[test]
fn tracking_follows_a_moving_target_through_brightness_change_and_occlusion() {
    // As the daemon tracks: the anchor cut where the detector's disc puts the target.
    let figures = track_sequences(TrackerSettings::default(), AnchorFrom::Model);
    assert_tracking_holds("anchor cut where the model puts the target", &figures);
}

/// The accuracy on tracked frames: medians under 0.25 px overall, in plain view and
/// occluded, and no frame a pixel off.
fn assert_tracking_holds(label: &str, figures: &TrackingFigures) {
    let (all, median_px, worst, median_occluded) = report(label, figures);
    assert!(all < 0.25, "{label}: median {all}");
    assert!(median_px < 0.25, "{label}: median {median_px}");
    assert!(worst < 1.0, "{label}: worst {worst}");
    assert!(
        median_occluded < 0.25,
        "{label}: occluded median {median_occluded}"
    );
}

#[test]
fn tracking_with_an_anchor_cut_from_the_frame_follows_through_occlusion_too() {
    // A target known only from the frame (a real camera's arbitrary target):
    // the anchor and its occlusion parts are cut from the acquiring frame.
    let figures = track_sequences(TrackerSettings::default(), AnchorFrom::Frame);
    assert_tracking_holds("anchor cut from the frame", &figures);
}

#[test]
fn without_occlusion_parts_the_tracker_is_pulled_by_the_occluder() {
    // The same sequences with the anchor's parts off: what the parts buy.
    let whole_only = TrackerSettings {
        occlusion_strip_fraction: 0.0,
        ..TrackerSettings::default()
    };
    let without = report(
        "whole anchor only",
        &track_sequences(whole_only, AnchorFrom::Model),
    );
    let with = report(
        "anchor cut where the model puts the target",
        &track_sequences(TrackerSettings::default(), AnchorFrom::Model),
    );
    assert!(
        without.3 > 2.0 * with.3,
        "occluded median {} against {}",
        without.3,
        with.3
    );
}

#[test]
fn after_an_acquisition_the_model_anchor_keeps_no_bias_of_the_acquiring_detection() {
    let before = reacquisition_errors(TrackerSettings::default(), AnchorFrom::Frame);
    let after = reacquisition_errors(TrackerSettings::default(), AnchorFrom::Model);
    for (what, r) in [
        ("anchor cut from the frame", before),
        ("anchor cut where the model puts the target", after),
    ] {
        eprintln!(
            "first second after acquisition, {what}: acquiring detections median {:.3} px, max \
             {:.3} px; tracked frames median {:.3} px, max {:.3} px; the detector alone on the \
             same frames median {:.3} px, max {:.3} px",
            r.acquired_median,
            r.acquired_max,
            r.tracked_median,
            r.tracked_max,
            r.detector_median,
            r.detector_max
        );
    }
    assert!(after.tracked_median < 0.25, "{after:?}");
    assert!(
        after.tracked_median < before.tracked_median,
        "{after:?} against {before:?}"
    );
    assert!(
        after.tracked_max < before.tracked_max,
        "{after:?} against {before:?}"
    );
    // The model-anchored tracker is as accurate as detecting every frame anew.
    assert!(after.tracked_max <= after.detector_max + 0.05, "{after:?}");
}

#[test]
fn fast_detection_equals_the_direct_scan_on_rendered_frames() {
    let mut scene = Scene::new(41);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut detector = detector();
    for k in 0..3 {
        let pose = random_pose(&mut rng);
        let target = target_at(
            &pose,
            rng.random_range(-9.0..9.0),
            rng.random_range(-7.0..7.0),
        );
        let truth = true_pixel(&pose, &target);
        let mut frame = scene.render(&pose, Some(target));
        apply(CONDITIONS[k + 1], &mut frame, Some(truth), &mut rng);
        let image = GreyImage::new(W, H, &frame).unwrap();
        let fast = detector.detect(image).found.expect("found");
        let direct = detector.detect_direct(image).found.expect("found");
        assert!(
            (fast.x_px - direct.x_px).abs() < 1e-9
                && (fast.y_px - direct.y_px).abs() < 1e-9
                && (fast.score - direct.score).abs() < 1e-9,
            "{fast:?} vs {direct:?}"
        );
    }
}

#[test]
fn coarse_to_fine_window_search_equals_the_exhaustive_direct_search() {
    let mut scene = Scene::new(53);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut scratch = NccScratch::default();
    for k in 0..12 {
        let pose = random_pose(&mut rng);
        let target = target_at(
            &pose,
            rng.random_range(-6.0..6.0),
            rng.random_range(-4.0..4.0),
        );
        let truth = true_pixel(&pose, &target);
        let first = scene.render(&pose, Some(target));
        let template = Template::cut(GreyImage::new(W, H, &first).unwrap(), truth, 32, 32).unwrap();
        let coarse = template.half_size().unwrap();
        // The target moved by up to 40 px; the window is predicted at the old place.
        let moved = target_at(
            &pose,
            rng.random_range(-6.0..6.0),
            rng.random_range(-4.0..4.0),
        );
        let moved_px = true_pixel(&pose, &moved);
        let predicted = [
            moved_px[0] + rng.random_range(-40.0..40.0),
            moved_px[1] + rng.random_range(-40.0..40.0),
        ];
        let mut frame = scene.render(&pose, Some(moved));
        apply(CONDITIONS[k % 4], &mut frame, Some(moved_px), &mut rng);
        let image = GreyImage::new(W, H, &frame).unwrap();
        let fast = match_in_window_coarse_to_fine(
            image,
            &template,
            &coarse,
            predicted,
            48.0,
            3,
            &mut scratch,
        )
        .unwrap();
        let direct = match_in_window_direct(image, &template, predicted, 48.0).unwrap();
        assert!(
            (fast.x_px - direct.x_px).abs() < 1e-9
                && (fast.y_px - direct.y_px).abs() < 1e-9
                && (fast.score - direct.score).abs() < 1e-9,
            "frame {k}: {fast:?} vs {direct:?}"
        );
    }
}

#[test]
fn target_vision_scans_tracks_and_scans_again_when_the_target_leaves() {
    let mut scene = Scene::new(61);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let settings = TargetVisionSettings {
        target_radius_deg: TARGET_RADIUS_DEG,
        ..TargetVisionSettings::default()
    };
    let mut vision = TargetVision::new(model(), settings).unwrap();
    let pose = random_pose(&mut rng);
    let mut errors = Vec::new();
    // 5 empty frames, 25 with the target moving, 5 empty, 5 with it elsewhere.
    for k in 0..40 {
        let target = match k {
            5..30 => Some(target_at(
                &pose,
                -4.0 + 0.3 * f64::from(k - 5),
                2.0 - 0.1 * f64::from(k - 5),
            )),
            35.. => Some(target_at(&pose, 5.0, -3.0)),
            _ => None,
        };
        let truth = target.map(|t| true_pixel(&pose, &t));
        let mut frame = scene.render(&pose, target);
        apply(Condition::Clutter, &mut frame, truth, &mut rng);
        let step = vision.step(GreyImage::new(W, H, &frame).unwrap());
        match (truth, step.detection) {
            (None, d) => {
                assert_eq!(d, None, "frame {k}: false detection {step:?}");
                assert_eq!(step.mode, VisionMode::Scanning, "frame {k}");
            }
            (Some(t), Some(d)) => {
                let expected_mode = if k == 5 || k == 35 {
                    VisionMode::Scanning
                } else {
                    VisionMode::Tracking
                };
                assert_eq!(step.mode, expected_mode, "frame {k}");
                errors.push((d.x_px - t[0]).hypot(d.y_px - t[1]));
                let m = model().measured_errors(t[0], t[1]).unwrap();
                assert!((d.delta_psi_deg - m.delta_psi_deg).abs() < 0.1);
                assert!((d.delta_theta_deg - m.delta_theta_deg).abs() < 0.1);
            }
            (Some(_), None) => panic!("frame {k}: target missed ({:?})", step.best),
        }
    }
    let worst = errors.iter().cloned().fold(0.0, f64::max);
    let median_px = median(errors);
    eprintln!("target vision: median error {median_px:.3} px, worst {worst:.3} px");
    assert!(median_px < 0.25 && worst < 1.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Render a target at a known head direction, measure it, invert the
    /// geometry: the direction comes back within a tenth of a degree.
    #[test]
    fn render_measure_invert_gives_the_direction_back(
        pan in -150.0..150.0f64, tilt in -45.0..30.0f64,
        dpsi in -9.0..9.0f64, dtheta in -7.0..7.0f64, seed in 0u64..1000,
    ) {
        let pose = CameraPose { mount_yaw_deg: 90.0, pan_deg: pan, tilt_deg: tilt };
        let target = target_at(&pose, dpsi, dtheta);
        let mut scene = Scene::new(seed);
        let frame = scene.render(&pose, Some(target));
        let found = detector().detect(GreyImage::new(W, H, &frame).unwrap()).found;
        prop_assert!(found.is_some(), "{:?}", detector().detect(GreyImage::new(W, H, &frame).unwrap()));
        let found = found.unwrap();
        let measured: MeasuredErrors = model().measured_errors(found.x_px, found.y_px).unwrap();
        let global = global_from_measured(measured, tilt);
        let back = direction(90.0 + pan + global.delta_pan_deg, tilt + global.delta_tilt_deg);
        let angle_deg = back.dot(&target).clamp(-1.0, 1.0).acos().to_degrees();
        prop_assert!(angle_deg < 0.1, "{angle_deg} deg");
    }
}

/// The default configuration's camera (`config/default.toml`): 320x240 over
/// 40 deg, no distortion, the target's radius 1.5 deg (11.5 px), texture
/// cells of 1.5 deg: cells as large as the disc's radius, the case where the
/// detector's occlusion parts sometimes misplace a target in plain view.
fn default_camera() -> (Renderer, CameraModel) {
    let model = CameraModel::pinhole(Intrinsics {
        fx_px: 439.6,
        fy_px: 439.6,
        cx_px: 159.5,
        cy_px: 119.5,
    });
    let renderer = Renderer::with_model(320, 240, model, 1.5, 15, 3.0, 71)
        .expect("a pinhole lens is invertible");
    (renderer, model)
}

/// Errors over the first second (30 frames) after an acquisition, pixels.
#[derive(Debug, Clone, Copy)]
struct ReacquisitionErrors {
    acquired_median: f64,
    acquired_max: f64,
    tracked_median: f64,
    tracked_max: f64,
    /// The detector run on each tracked frame on its own.
    detector_median: f64,
    detector_max: f64,
}

/// The tracker's error over the first second (30 frames) after an
/// acquisition, on still targets with the head still, for 60 acquisitions.
fn reacquisition_errors(settings: TrackerSettings, anchor: AnchorFrom) -> ReacquisitionErrors {
    let (mut renderer, model) = default_camera();
    let ring = RingRegions {
        count: 10,
        elevation_deg: 0.0,
    };
    let background = Background::new(71, 1.5, &ring);
    let mut rng = ChaCha8Rng::seed_from_u64(73);
    let radius_px = model.intrinsics.fx_px * 1.5f64.to_radians().tan();
    let mut detector = ScanDetector::dark_disc(radius_px, DetectorSettings::default())
        .expect("the disc template survives the pyramid");
    let (mut acquired, mut tracked, mut detected) = (Vec::new(), Vec::new(), Vec::new());
    let mut frame = Vec::new();
    for _ in 0..60 {
        let pose = random_pose(&mut rng);
        let (dpsi, dtheta) = (rng.random_range(-15.0..15.0), rng.random_range(-11.0..11.0));
        let target = target_at(&pose, dpsi, dtheta);
        let truth = model
            .project(&pose.to_camera(&target))
            .expect("the target is in front");
        renderer.render(&pose, Some(target), &background, &mut rng, &mut frame);
        let image = GreyImage::new(320, 240, &frame).unwrap();
        let found = detector.detect(image).found.expect("acquired");
        acquired.push((found.x_px - truth[0]).hypot(found.y_px - truth[1]));
        let mut tracker = Tracker::new(TrackerSettings {
            template_size_px: 32,
            ..settings
        })
        .unwrap();
        acquire(
            &mut tracker,
            image,
            [found.x_px, found.y_px],
            anchor,
            &detector,
        );
        let mut last = [found.x_px, found.y_px];
        for k in 0..30 {
            renderer.render(&pose, Some(target), &background, &mut rng, &mut frame);
            let image = GreyImage::new(320, 240, &frame).unwrap();
            let outcome = tracker.step(image, last);
            let TrackOutcome::Tracked { found, .. } = outcome else {
                panic!("frame {k} after acquisition at {truth:?}: {outcome:?}");
            };
            tracked.push((found.x_px - truth[0]).hypot(found.y_px - truth[1]));
            last = [found.x_px, found.y_px];
            let alone = detector.detect(image).found.expect("detected");
            detected.push((alone.x_px - truth[0]).hypot(alone.y_px - truth[1]));
        }
    }
    let max = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
    ReacquisitionErrors {
        acquired_median: median(acquired.clone()),
        acquired_max: max(&acquired),
        tracked_median: median(tracked.clone()),
        tracked_max: max(&tracked),
        detector_median: median(detected.clone()),
        detector_max: max(&detected),
    }
}

/// A still target acquired near the edge of the default camera's view (12
/// to 18 deg off its axis): the head holds still for 10 frames, turns at
/// 0.6 deg a frame until the target is on the axis in pan, then holds it
/// there for 75 frames with the small corrections pursuit makes (+-0.15 deg,
/// 1.6 px). Perspective stretches the disc radially by 1/cos^2 of its angle
/// off the axis (10 percent at 18 deg), so the anchor cut at acquisition no
/// longer looks like the target at the centre; while it was kept, its
/// occlusion parts, weighed on a target in plain view, each aligned one
/// edge of the narrower disc, and the reported position flipped between
/// them from frame to frame (the tracking controller's filter read the
/// flips as target speed). Over the frames held, every position is within
/// half a pixel of the truth and moves by less than half a pixel from one
/// frame to the next beyond what the truth does.
#[test]
fn a_still_target_acquired_near_the_edge_of_the_view_is_held_without_jumps() {
    const BOUND_PX: f64 = 0.5;
    let (mut renderer, model) = default_camera();
    let ring = RingRegions {
        count: 10,
        elevation_deg: 0.0,
    };
    let background = Background::new(71, 1.5, &ring);
    let mut rng = ChaCha8Rng::seed_from_u64(79);
    let mut frame = Vec::new();
    // Camera-frame angles of the target at acquisition, degrees.
    for (dpsi, dtheta) in [
        (-18.0, 0.0),
        (15.0, 0.0),
        (-15.0, 4.0),
        (16.0, 3.0),
        (-12.0, 0.0),
    ] {
        let start = CameraPose {
            mount_yaw_deg: -90.0,
            pan_deg: 30.0,
            tilt_deg: 0.0,
        };
        let target = target_at(&start, dpsi, dtheta);
        let goal_pan_deg = start.pan_deg + dpsi;
        let mut vision = TargetVision::new(model, TargetVisionSettings::default()).unwrap();
        let mut pan_deg = start.pan_deg;
        // (frame, error x, error y) of the frames held, pixels.
        let mut held: Vec<(u32, [f64; 2])> = Vec::new();
        let mut worst_turning = 0.0f64;
        for k in 0..120u32 {
            if k >= 10 {
                pan_deg += (goal_pan_deg - pan_deg).clamp(-0.6, 0.6);
            }
            let centred = (pan_deg - goal_pan_deg).abs() < 1e-9;
            let pose = CameraPose {
                pan_deg: if centred {
                    goal_pan_deg + 0.15 * (1.3 * f64::from(k)).sin()
                } else {
                    pan_deg
                },
                ..start
            };
            let truth = model
                .project(&pose.to_camera(&target))
                .expect("the target is in front");
            renderer.render(&pose, Some(target), &background, &mut rng, &mut frame);
            let step = vision.step(GreyImage::new(320, 240, &frame).unwrap());
            let Some(d) = step.detection else {
                panic!("target at {dpsi}, {dtheta} deg, frame {k}: not found ({step:?})");
            };
            if k > 0 {
                assert_eq!(
                    step.mode,
                    VisionMode::Tracking,
                    "{dpsi}, {dtheta} deg, frame {k}"
                );
            }
            let error = [d.x_px - truth[0], d.y_px - truth[1]];
            if centred {
                held.push((k, error));
            } else if k > 0 {
                worst_turning = worst_turning.max(error[0].hypot(error[1]));
            }
        }
        let worst = held
            .iter()
            .map(|(_, e)| e[0].hypot(e[1]))
            .fold(0.0, f64::max);
        let worst_jump = held
            .windows(2)
            .map(|w| (w[1].1[0] - w[0].1[0]).hypot(w[1].1[1] - w[0].1[1]))
            .fold(0.0, f64::max);
        eprintln!(
            "still target acquired at {dpsi}, {dtheta} deg: turning, worst error \
             {worst_turning:.2} px; {} frames held, worst error {worst:.2} px, largest \
             change of the error between frames {worst_jump:.2} px",
            held.len()
        );
        assert!(
            held.len() >= 75,
            "{dpsi}, {dtheta} deg: {} frames held",
            held.len()
        );
        assert!(
            worst < BOUND_PX,
            "{dpsi}, {dtheta} deg: worst error {worst} px"
        );
        assert!(
            worst_jump < BOUND_PX,
            "{dpsi}, {dtheta} deg: the error changed by {worst_jump} px between frames"
        );
    }
}

/// The fraction of the pixel (x, y) (a unit square around its centre) inside
/// the disc of `radius` around (u, v), from `SUB` x `SUB` samples; pixels
/// wholly inside or outside (their farthest point, at most sqrt(1/2) from
/// the centre, on one side of the circle) are not sampled.
fn disc_coverage(x: f64, y: f64, u: f64, v: f64, radius: f64) -> f64 {
    const SUB: usize = 32;
    let d = ((x - u).powi(2) + (y - v).powi(2)).sqrt();
    if d + std::f64::consts::FRAC_1_SQRT_2 < radius {
        return 1.0;
    }
    if d - std::f64::consts::FRAC_1_SQRT_2 > radius {
        return 0.0;
    }
    let mut inside = 0usize;
    for sy in 0..SUB {
        for sx in 0..SUB {
            let dx = x - 0.5 + (sx as f64 + 0.5) / SUB as f64 - u;
            let dy = y - 0.5 + (sy as f64 + 0.5) / SUB as f64 - v;
            inside += usize::from(dx * dx + dy * dy <= radius * radius);
        }
    }
    inside as f64 / (SUB * SUB) as f64
}

/// Pixel locking (issue 20): a dark disc of the target's radius rendered by
/// area coverage (the fraction of each pixel inside it, 32 x 32 samples a
/// pixel; the simulator's renderer samples each pixel's centre only, so its
/// disc is aliased and has no sub-pixel truth finer than its staircase) on
/// a light, smoothly shaded background with sensor noise, its centre at
/// fractions 0.1 .. 0.9 of a pixel on both axes (200 spots each). Two
/// estimators on the same frames: the 3x3 quadratic fit of the score map
/// (the tracker's and the detector's), and that fit refined by the
/// correlation itself (`best_of_refined`, what `vision match` reports). The
/// mean error of the refinement, on each axis and at every fraction, stays
/// under 0.02 px (the bound); the fit's is bounded at what it does.
/// The standard error of each mean is printed beside it (the noise's share
/// of the figure).
#[test]
fn sub_pixel_matches_are_not_locked_to_pixels() {
    const SPOTS: usize = 200;
    const BOUND_PX: f64 = 0.02;
    const QUADRATIC_BOUND_PX: f64 = 0.022;
    let radius = target_radius_px();
    let template = Template::dark_disc(radius, 32).unwrap();
    let (w, h) = (72usize, 72usize);
    let mut rng = ChaCha8Rng::seed_from_u64(20);
    let mut scratch = NccScratch::default();
    // Mean and standard error of the mean.
    let stats = |e: &[[f64; 2]], a: usize| {
        let n = e.len() as f64;
        let mean = e.iter().map(|p| p[a]).sum::<f64>() / n;
        let var = e.iter().map(|p| (p[a] - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, (var / n).sqrt())
    };
    let (mut worst, mut worst_quadratic) = (0.0f64, 0.0f64);
    println!("| fraction | ECC x | ECC y | quadratic x | quadratic y |");
    println!("|---|---|---|---|---|");
    for k in 1..=9 {
        let f = f64::from(k) / 10.0;
        let (mut err, mut err_quadratic) = (Vec::new(), Vec::new());
        for spot in 0..SPOTS {
            let (u, v) = (34.0 + (spot % 3) as f64 + f, 33.0 + (spot % 4) as f64 + f);
            let (gx, gy) = (rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4));
            let frame: Vec<u8> = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    let cover = disc_coverage(x, y, u, v, radius);
                    let light = 190.0 + gx * (x - 36.0) + gy * (y - 36.0);
                    let grey = light * (1.0 - cover) + 20.0 * cover;
                    (grey + rng.random_range(-2.0..2.0))
                        .round()
                        .clamp(0.0, 255.0)
                })
                .map(|g| g as u8)
                .collect();
            let image = GreyImage::new(w, h, &frame).unwrap();
            let predicted = [u.round() + 2.0, v.round() - 1.0];
            let positions = template
                .positions_around(&image.bounds(), predicted, 6.0)
                .unwrap();
            let (map, subpixel) = scratch
                .score_map_and_subpixel(image, &template, positions)
                .unwrap();
            let m = chameleon::vision::tracker::best_of_refined(image, map, &template, subpixel)
                .unwrap();
            err.push([m.x_px - u, m.y_px - v]);
            let q = map.refine(&map.peak().unwrap());
            let c = template.centre();
            err_quadratic.push([q[0] + c[0] - u, q[1] + c[1] - v]);
        }
        let cell = |(m, se): (f64, f64)| format!("{m:+.4} ({se:.4})");
        println!(
            "| {f:.1} | {} | {} | {} | {} |",
            cell(stats(&err, 0)),
            cell(stats(&err, 1)),
            cell(stats(&err_quadratic, 0)),
            cell(stats(&err_quadratic, 1)),
        );
        for a in 0..2 {
            worst = worst.max(stats(&err, a).0.abs());
            worst_quadratic = worst_quadratic.max(stats(&err_quadratic, a).0.abs());
        }
    }
    println!("worst bias: ECC {worst:.4} px, quadratic fit {worst_quadratic:.4} px");
    assert!(worst < BOUND_PX, "ECC: worst bias {worst} px");
    // The 3x3 fit does not meet the bound (0.0203 px at 0.7, the surface
    // being flatter at its top than a paraboloid; a Gaussian or a 5-point
    // fit is worse, 0.028 and 0.058 px): held to what it does, so it does
    // not get worse unseen.
    assert!(
        worst_quadratic < QUADRATIC_BOUND_PX,
        "quadratic fit: worst bias {worst_quadratic} px"
    );
}
