//! Vision speed at 640x480 with a 32x32 template (issue 5): tracking in a
//! +-48 px window and whole-frame detection, each against the straightforward
//! implementation (direct NCC) in the same run.
//!
//! `cargo bench --bench vision_track`, or with a filter: `-- track`, `-- detect`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use chameleon::config::RingRegions;
use chameleon::sim::camera::Renderer;
use chameleon::sim::world::Background;
use chameleon::vision::geometry::{CameraPose, Intrinsics, direction};
use chameleon::vision::image::GreyImage;
use chameleon::vision::ncc::{NccScratch, Template};
use chameleon::vision::scan_detector::{DetectorSettings, ScanDetector};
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
    let mut detector =
        ScanDetector::new(template, DetectorSettings::default()).expect("survives the pyramid");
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

criterion_group!(benches, track, detect);
criterion_main!(benches);
