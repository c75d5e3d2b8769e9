//! Vision speed at 640x480 with a 32x32 template (issue 5): tracking in a
//! +-48 px window and whole-frame detection, each against the straightforward
//! implementation (direct NCC) in the same run.
//!
//! `scan_30hz`: what scanning costs per camera while a side dwells on an empty
//! region (30 frames of one pose, fresh sensor noise each): `TargetVision`,
//! which does not search a frame that has not changed, against the full
//! coarse-to-fine scan of every frame, at 640x480 and at the default
//! configuration's 320x240. One iteration is 30 frames (one camera-second):
//! both cameras at 30 Hz cost twice the median per second.
//!
//! `cargo bench --bench vision_track`, or with a filter: `-- track`, `-- detect`,
//! `-- scan_30hz`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use chameleon::config::RingRegions;
use chameleon::sim::camera::Renderer;
use chameleon::sim::world::Background;
use chameleon::vision::geometry::{CameraModel, CameraPose, Intrinsics, direction};
use chameleon::vision::image::GreyImage;
use chameleon::vision::ncc::{NccScratch, Template};
use chameleon::vision::scan_detector::{DetectorSettings, ScanDetector};
use chameleon::vision::target::{TargetVision, TargetVisionSettings};
use chameleon::vision::tracker::{
    match_in_window, match_in_window_coarse_to_fine, match_in_window_direct,
};

const W: usize = 640;
const H: usize = 480;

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

criterion_group!(benches, track, detect, scan_30hz);
criterion_main!(benches);
