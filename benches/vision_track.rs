//! Vision speed at 640x480 with a 32x32 template (issue 5): tracking in a
//! +-48 px window and whole-frame detection, each against the straightforward
//! implementation (direct NCC) in the same run.
//!
//! `track` also times the whole [`Tracker::step`] as the daemon runs it (the
//! detector's disc as the anchor, its occlusion parts weighed on an occluded
//! frame).
//!
//! `scan_30hz`: what scanning costs per camera while a side dwells on an empty
//! region (30 frames of one pose, fresh sensor noise each): `TargetVision`,
//! which does not search a frame that has not changed, against the full
//! coarse-to-fine scan of every frame, at 640x480 and at the default
//! configuration's 320x240. One iteration is 30 frames (one camera-second):
//! both cameras at 30 Hz cost twice the median per second.
//!
//! `scan_moving`: what scanning costs while the head moves: one scanning step
//! of the default head (a saccade of one region, 36 deg of pan on the
//! simulated PTU-D46 of `config/default.toml`, then the planner's 1 s
//! dwell), 320x240 frames at 30 Hz with fresh noise, the target not there.
//! `TargetVision::step_moving` with the head's speed from the frames' poses
//! (frames exposed faster than `scan_max_head_speed_deg_s` are not searched
//! whole) against `TargetVision::step`, which searches every changed frame
//! whole (the path before). One iteration is the whole step; the per-frame
//! cost is the median over the frame count, both cameras at 30 Hz cost 60
//! of those a second.
//!
//! `ncc_search`: the score map and its peak on the search areas of
//! benches/opencv_compare.py, with every kernel this CPU has.
//!
//! `ncc_fft`: the cross term by the kernels (the best this CPU has) against
//! the frequency domain (`ncc_fft`), score map and peak, on the same areas
//! with templates of 16x16, 32x32 and 64x64: the crossover of
//! `ncc_fft::prefers_fft` is read off it. `auto` is the default choice,
//! `fft_new_template` the FFT with the template's spectrum made again every
//! search (the library keeps it while the template stays the same).
//!
//! `subpixel`: the search of the OpenCV comparison's 64x64 and 96x96 areas
//! alone, with the sub-pixel refinement `vision match` adds
//! (`best_of_refined`), and the refinement alone on the search's map.
//!
//! `cargo bench --bench vision_track`, or with a filter: `-- track`, `-- detect`,
//! `-- scan_30hz`, `-- scan_moving`, `-- ncc_search`, `-- ncc_fft`, `-- subpixel`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use chameleon::config::{Config, RingRegions};
use chameleon::messages::Axis;
use chameleon::ptu::motion::unit::SimPtu;
use chameleon::sim::camera::Renderer;
use chameleon::sim::world::Background;
use chameleon::vision::geometry::{CameraModel, CameraPose, Intrinsics, direction};
use chameleon::vision::image::{GreyImage, Rect};
use chameleon::vision::ncc::{CrossTerm, NccScratch, Template};
use chameleon::vision::ncc_kernels::Kernel;
use chameleon::vision::scan_detector::{DetectorSettings, ScanDetector};
use chameleon::vision::target::{HeadMotion, TargetVision, TargetVisionSettings};
use chameleon::vision::tracker::{
    Tracker, TrackerSettings, best_of_refined, match_in_window, match_in_window_coarse_to_fine,
    match_in_window_direct,
};

const W: usize = 640;
const H: usize = 480;

/// The search areas of the OpenCV comparison (benches/opencv_compare.py).
const COMPARISON_AREAS: [(usize, usize); 6] = [
    (64, 64),
    (96, 96),
    (128, 128),
    (192, 192),
    (320, 240),
    (640, 480),
];

/// A `w` x `h` area in the middle of the frame.
fn centred_area(w: usize, h: usize) -> Rect {
    Rect {
        x: (W - w) / 2,
        y: (H - h) / 2,
        width: w,
        height: h,
    }
}

/// A rendered 640x480 frame with the target about 40 px right of and 25 px
/// above the centre, and where it projects.
fn frame() -> (Vec<u8>, [f64; 2]) {
    let intrinsics = Intrinsics {
        fx_px: 879.2,
        fy_px: 879.2,
        cx_px: 319.5,
        cy_px: 239.5,
    };
    let mut renderer = Renderer::new(W as u32, H as u32, intrinsics, 0.75, 15, 3.0, 1);
    let ring = RingRegions {
        count: 10,
        elevation_deg: 0.0,
    };
    let background = Background::new(1, 1.5, &ring);
    let pose = CameraPose {
        mount_yaw_deg: -90.0,
        pan_deg: 10.0,
        tilt_deg: 5.0,
    };
    let target = pose.to_head(&direction(-2.6, 1.6));
    let mut pixels = Vec::new();
    renderer.render(
        &pose,
        Some(target),
        &background,
        &mut ChaCha8Rng::seed_from_u64(2),
        &mut pixels,
    );
    let at = intrinsics
        .project(&pose.to_camera(&target))
        .expect("in front");
    (pixels, at)
}

fn track(c: &mut Criterion) {
    let (pixels, at) = frame();
    let image = GreyImage::new(W, H, &pixels).expect("sized");
    let template = Template::cut(image, at, 32, 32).expect("inside");
    // Predicted a few pixels off, as after a frame of motion.
    let predicted = [at[0] - 6.0, at[1] + 4.0];
    let mut scratch = NccScratch::default();
    let coarse = template.half_size().expect("not flat at half size");
    let mut group = c.benchmark_group("track_640x480_t32_w48");
    group.bench_function("coarse_to_fine", |b| {
        b.iter(|| {
            match_in_window_coarse_to_fine(
                black_box(image),
                &template,
                &coarse,
                predicted,
                48.0,
                3,
                &mut scratch,
            )
        })
    });
    group.bench_function("exhaustive_integral_images", |b| {
        b.iter(|| match_in_window(black_box(image), &template, predicted, 48.0, &mut scratch))
    });
    group.bench_function("direct", |b| {
        b.iter(|| match_in_window_direct(black_box(image), &template, predicted, 48.0))
    });
    // The whole tracking step as the daemon runs it: the current template
    // coarse to fine in the window, then the anchor (the detector's disc)
    // aligned within 2 px, on the plain frame (the whole anchor scores above
    // the gate) and with a grey occluder over the disc's right side (the
    // four occlusion parts and their strips are weighed too).
    let radius_px = 879.2 * 0.75f64.to_radians().tan();
    let detector = ScanDetector::dark_disc(radius_px, DetectorSettings::default())
        .expect("the disc template survives the pyramid");
    let mut occluded = pixels.clone();
    for (k, p) in occluded.iter_mut().enumerate() {
        let (u, v) = ((k % W) as f64, (k / W) as f64);
        if u >= at[0] + 0.7 * radius_px
            && u <= at[0] + 3.7 * radius_px
            && (v - at[1]).abs() <= 2.0 * radius_px
        {
            *p = 140;
        }
    }
    for (what, frame) in [("plain", &pixels), ("occluded", &occluded)] {
        let image = GreyImage::new(W, H, frame).expect("sized");
        let mut tracker = Tracker::new(TrackerSettings::default()).expect("valid settings");
        tracker
            .acquire_with_model(
                GreyImage::new(W, H, &pixels).expect("sized"),
                at,
                detector.template(),
            )
            .expect("inside");
        group.bench_function(format!("tracker_step_model_anchor_{what}"), |b| {
            b.iter_batched_ref(
                || tracker.clone(),
                |t| t.step(black_box(image), predicted),
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

fn detect(c: &mut Criterion) {
    let (pixels, _) = frame();
    let image = GreyImage::new(W, H, &pixels).expect("sized");
    let template = Template::dark_disc(11.5, 32).expect("not flat");
    // With the four occlusion parts, as the ground-truth tests detect.
    let settings = DetectorSettings {
        occlusion_strip_fraction: 0.25,
        ..DetectorSettings::default()
    };
    let mut detector = ScanDetector::new(template, settings).expect("survives the pyramid");
    let mut group = c.benchmark_group("detect_640x480_t32");
    group.bench_function("coarse_to_fine", |b| {
        b.iter(|| detector.detect(black_box(image)))
    });
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(20));
    group.bench_function("direct_full_frame", |b| {
        b.iter(|| detector.detect_direct(black_box(image)))
    });
    group.finish();
}

/// 30 target-free frames of one pose at `w` x `h`, 40 degrees across.
fn dwell(w: u32, h: u32) -> (Vec<Vec<u8>>, CameraModel) {
    let f = f64::from(w) / 2.0 / 20f64.to_radians().tan();
    let intrinsics = Intrinsics {
        fx_px: f,
        fy_px: f,
        cx_px: (f64::from(w) - 1.0) / 2.0,
        cy_px: (f64::from(h) - 1.0) / 2.0,
    };
    let mut renderer = Renderer::new(w, h, intrinsics, 1.5, 15, 3.0, 7);
    let ring = RingRegions {
        count: 10,
        elevation_deg: 0.0,
    };
    let background = Background::new(7, 1.5, &ring);
    let pose = CameraPose {
        mount_yaw_deg: -90.0,
        pan_deg: 20.0,
        tilt_deg: 0.0,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let frames = (0..30)
        .map(|_| {
            let mut pixels = Vec::new();
            renderer.render(&pose, None, &background, &mut rng, &mut pixels);
            pixels
        })
        .collect();
    (frames, CameraModel::pinhole(intrinsics))
}

fn scan_30hz(c: &mut Criterion) {
    let mut group = c.benchmark_group("scan_30hz");
    for (w, h) in [(640u32, 480u32), (320, 240)] {
        let (frames, model) = dwell(w, h);
        let images: Vec<GreyImage<'_>> = frames
            .iter()
            .map(|f| GreyImage::new(w as usize, h as usize, f).expect("sized"))
            .collect();
        let vision = TargetVision::new(model, TargetVisionSettings::default()).expect("valid");
        group.bench_function(format!("{w}x{h}_30_frames_target_vision"), |b| {
            b.iter_batched(
                || vision.clone(),
                |mut v| {
                    for image in &images {
                        black_box(v.step(*image));
                    }
                },
                BatchSize::SmallInput,
            )
        });
        let radius_px = model.intrinsics.fx_px * 1.5f64.to_radians().tan();
        let mut detector =
            ScanDetector::dark_disc(radius_px, DetectorSettings::default()).expect("disc");
        group.bench_function(format!("{w}x{h}_30_frames_full_scan_each"), |b| {
            b.iter(|| {
                for image in &images {
                    black_box(detector.detect(*image));
                }
            })
        });
    }
    group.finish();
}

/// One scanning step of the default head's right side: the frames (320x240,
/// no target), their exposure times and the unit's pose at each.
/// Exposure times with the unit's (pan, tilt), degrees.
type Poses = Vec<(Duration, [f64; 2])>;

fn scanning_step() -> (Vec<Vec<u8>>, Poses, CameraModel) {
    let config = Config::embedded_default().expect("the default is valid");
    let side = &config.sides[0];
    let camera = &side.camera;
    let intrinsics = Intrinsics {
        fx_px: camera.lens.fx_px,
        fy_px: camera.lens.fy_px,
        cx_px: camera.lens.cx_px,
        cy_px: camera.lens.cy_px,
    };
    let period = Duration::from_secs_f64(1.0 / config.head.frame_rate_hz);
    let deg_per_pos = side.ptu.deg_per_pos();
    // From region 1 (forward) to region 2, 36 deg further right.
    let from_deg = config.regions.azimuth_deg(1) - side.mount_yaw_deg;
    let to_deg = config.regions.azimuth_deg(2) - side.mount_yaw_deg;
    let mut unit = SimPtu::starting_at(&side.ptu, (from_deg / deg_per_pos).round() as i32, 0);
    unit.axis_mut(Axis::Pan)
        .set_target((to_deg / deg_per_pos).round() as i32)
        .expect("inside the limits");
    let mut renderer = Renderer::new(
        camera.lens.width_px,
        camera.lens.height_px,
        intrinsics,
        1.5,
        15,
        3.0,
        7,
    );
    let background = Background::new(7, 1.5, &config.regions);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let (mut frames, mut poses) = (Vec::new(), Vec::new());
    let mut settled_at = None;
    for k in 0u32.. {
        let t = period * k;
        unit.advance_to(t);
        let (pan_deg, tilt_deg) = unit.angles_deg();
        let settled = unit.axis(Axis::Pan).is_settled();
        if settled && settled_at.is_none() {
            settled_at = Some(t);
        }
        if settled_at.is_some_and(|s| t >= s + Duration::from_secs_f64(config.planner.step_s)) {
            break;
        }
        let pose = CameraPose {
            mount_yaw_deg: side.mount_yaw_deg,
            pan_deg,
            tilt_deg,
        };
        let mut pixels = Vec::new();
        renderer.render(&pose, None, &background, &mut rng, &mut pixels);
        frames.push(pixels);
        poses.push((t, [pan_deg, tilt_deg]));
    }
    (frames, poses, CameraModel::pinhole(intrinsics))
}

fn scan_moving(c: &mut Criterion) {
    let (frames, poses, model) = scanning_step();
    let (w, h) = (320, 240);
    let images: Vec<GreyImage<'_>> = frames
        .iter()
        .map(|f| GreyImage::new(w, h, f).expect("sized"))
        .collect();
    let vision = TargetVision::new(model, TargetVisionSettings::default()).expect("valid");
    let n = images.len();
    let mut motion = HeadMotion::default();
    let speeds: Vec<Option<f64>> = poses
        .iter()
        .map(|(t, pose)| motion.observe(*t, Some(*pose)))
        .collect();
    let fast = speeds
        .iter()
        .filter(|s| {
            s.is_some_and(|s| s > TargetVisionSettings::default().scan_max_head_speed_deg_s)
        })
        .count();
    eprintln!(
        "scan_moving: {n} frames in the step, {fast} exposed above the speed limit, peak {:.0} deg/s",
        speeds.iter().flatten().fold(0.0f64, |a, b| a.max(*b))
    );
    // The whole step, and its saccade alone (up to the first frame exposed
    // with the head settled): what a head in motion costs per frame.
    let moving = poses
        .windows(2)
        .position(|w| w[0].1 == w[1].1)
        .map_or(n, |k| k + 1);
    let mut group = c.benchmark_group("scan_moving_320x240");
    for (what, count) in [("step", n), ("saccade", moving)] {
        let (images, speeds) = (&images[..count], &speeds[..count]);
        group.bench_function(format!("{what}_{count}_frames_speed_gated"), |b| {
            b.iter_batched(
                || vision.clone(),
                |mut v| {
                    for (image, speed) in images.iter().zip(speeds) {
                        black_box(v.step_moving(*image, *speed));
                    }
                },
                BatchSize::SmallInput,
            )
        });
        group.bench_function(format!("{what}_{count}_frames_every_frame_searched"), |b| {
            b.iter_batched(
                || vision.clone(),
                |mut v| {
                    for image in images {
                        black_box(v.step(*image));
                    }
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

/// The NCC search itself (issue 20) on the areas of the OpenCV comparison
/// (benches/opencv_compare.py), a 32x32 template cut from the frame: the
/// score map and its peak with every kernel this CPU has, warm scratch.
fn ncc_search(c: &mut Criterion) {
    let (pixels, at) = frame();
    let image = GreyImage::new(W, H, &pixels).expect("sized");
    let template = Template::cut(image, at, 32, 32).expect("inside");
    let mut group = c.benchmark_group("ncc_search_t32");
    for (w, h) in COMPARISON_AREAS {
        let area = centred_area(w, h);
        let positions = template.valid_positions(&area).expect("fits");
        for kernel in Kernel::available() {
            let mut scratch = NccScratch::with_kernel(kernel);
            group.bench_function(format!("{w}x{h}/{}", kernel.name()), |b| {
                b.iter(|| {
                    scratch
                        .score_map(black_box(image), &template, positions)
                        .and_then(|m| m.peak())
                })
            });
        }
    }
    group.finish();
}

/// The cross term by the kernels against the frequency domain, and the
/// default's choice, on the comparison's areas and three template sizes.
fn ncc_fft(c: &mut Criterion) {
    let (pixels, at) = frame();
    let image = GreyImage::new(W, H, &pixels).expect("sized");
    let mut group = c.benchmark_group("ncc_fft");
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(2));
    for t in [16usize, 32, 64] {
        let template = Template::cut(image, at, t, t).expect("inside");
        for (w, h) in COMPARISON_AREAS {
            let area = centred_area(w, h);
            let Some(positions) = template.valid_positions(&area) else {
                continue;
            };
            for (name, mut scratch) in [
                ("kernel", NccScratch::with_cross_term(CrossTerm::Kernel)),
                ("fft", NccScratch::with_cross_term(CrossTerm::Fft)),
                ("auto", NccScratch::default()),
            ] {
                group.bench_function(format!("t{t}/{w}x{h}/{name}"), |b| {
                    b.iter(|| {
                        scratch
                            .score_map(black_box(image), &template, positions)
                            .and_then(|m| m.peak())
                    })
                });
            }
            // The template's spectrum made again for every search, as
            // matchTemplate does (it is handed the template each call).
            let mut scratch = NccScratch::with_cross_term(CrossTerm::Fft);
            group.bench_function(format!("t{t}/{w}x{h}/fft_new_template"), |b| {
                b.iter(|| {
                    scratch.forget_template();
                    scratch
                        .score_map(black_box(image), &template, positions)
                        .and_then(|m| m.peak())
                })
            });
        }
    }
    group.finish();
}

/// What the sub-pixel refinement adds to a search: the OpenCV comparison's
/// 64x64 area (benches/opencv_compare.py: the template cut 5 px right of and
/// 3 px above the area's middle), the search alone and the search with the
/// refinement `vision match` reports, the same scratch kept warm.
fn subpixel(c: &mut Criterion) {
    let (pixels, _) = frame();
    let image = GreyImage::new(W, H, &pixels).expect("sized");
    let mut group = c.benchmark_group("subpixel");
    for (w, h) in [(64usize, 64usize), (96, 96)] {
        let area = centred_area(w, h);
        let t = 32;
        let top_left = [area.x + (w - t) / 2 + 5, area.y + (h - t) / 2 - 3];
        let centre = [
            top_left[0] as f64 + (t as f64 - 1.0) / 2.0,
            top_left[1] as f64 + (t as f64 - 1.0) / 2.0,
        ];
        let template = Template::cut(image, centre, t, t).expect("inside");
        let positions = template.valid_positions(&area).expect("fits");
        let mut scratch = NccScratch::default();
        group.bench_function(format!("{w}x{h}/search"), |b| {
            b.iter(|| {
                scratch
                    .score_map(black_box(image), &template, positions)
                    .and_then(|m| m.peak())
            })
        });
        group.bench_function(format!("{w}x{h}/search_and_subpixel"), |b| {
            b.iter(|| {
                let (map, subpixel) = scratch
                    .score_map_and_subpixel(black_box(image), &template, positions)
                    .expect("fits");
                best_of_refined(image, map, &template, subpixel)
            })
        });
        // The refinement alone (with the peak and the quadratic fit it
        // starts from) on a copy of the last map, its scratch warm.
        let (map, subpixel) = scratch
            .score_map_and_subpixel(image, &template, positions)
            .expect("fits");
        let (map, mut subpixel) = (map.clone(), subpixel.clone());
        group.bench_function(format!("{w}x{h}/subpixel_alone"), |b| {
            b.iter(|| best_of_refined(black_box(image), &map, &template, &mut subpixel))
        });
    }
    group.finish();
}

criterion_group!(
    benches,
    track,
    detect,
    scan_30hz,
    scan_moving,
    ncc_search,
    ncc_fft,
    subpixel
);
criterion_main!(benches);
