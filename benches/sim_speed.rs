//! How fast the simulated head runs: simulated seconds per wall second for
//! the default configuration, through the whole task graph, and the cost of
//! the pieces that dominate it (rendering a frame, detecting in it).
//!
//! `cargo bench --bench sim_speed`; the README quotes the medians.

use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use chameleon::config::Config;
use chameleon::daemon::{RunOptions, run};
use chameleon::sim::camera::Renderer;
use chameleon::sim::world::Background;
use chameleon::vision::detector::DarkDiscDetector;
use chameleon::vision::geometry::{CameraPose, Intrinsics, direction};

const SIMULATED_S: u64 = 10;

fn whole_graph(c: &mut Criterion) {
    let config = Config::embedded_default().expect("the embedded default is valid");
    let options = RunOptions {
        duration: Some(Duration::from_secs(SIMULATED_S)),
        ..RunOptions::default()
    };
    let mut group = c.benchmark_group("default_config");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(30));
    // Throughput in "elements" = simulated seconds: criterion then prints
    // simulated seconds per wall second directly.
    group.throughput(Throughput::Elements(SIMULATED_S));
    group.bench_function("run_10_simulated_s", |b| {
        b.iter(|| run(&config, &options).expect("the run starts"))
    });
    group.finish();
}

fn frame_pieces(c: &mut Criterion) {
    let config = Config::embedded_default().expect("the embedded default is valid");
    let side = &config.sides[0];
    let intrinsics = Intrinsics {
        fx_px: side.camera.lens.fx_px,
        fy_px: side.camera.lens.fy_px,
        cx_px: side.camera.lens.cx_px,
        cy_px: side.camera.lens.cy_px,
    };
    let mut renderer = Renderer::new(
        side.camera.lens.width_px,
        side.camera.lens.height_px,
        intrinsics,
        1.5,
        15,
        3.0,
        1,
    );
    let background = Background::new(1, 1.5, &config.regions);
    let pose = CameraPose {
        mount_yaw_deg: -90.0,
        pan_deg: 54.0,
        tilt_deg: 5.0,
    };
    let target = Some(direction(-35.0, 6.0));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut frame = Vec::new();
    let mut group = c.benchmark_group("frame");
    group.throughput(Throughput::Elements(
        u64::from(side.camera.lens.width_px) * u64::from(side.camera.lens.height_px),
    ));
    // A head on the move: every frame from a new pose (no cached background).
    let mut pan_deg = 0.0;
    group.bench_function("render_320x240_moving", |b| {
        b.iter(|| {
            pan_deg += 0.01;
            let pose = CameraPose { pan_deg, ..pose };
            renderer.render(&pose, target, &background, &mut rng, &mut frame)
        })
    });
    group.bench_function("render_320x240_still", |b| {
        b.iter(|| renderer.render(&pose, target, &background, &mut rng, &mut frame))
    });
    let detector = DarkDiscDetector {
        dark_threshold_grey: 40,
        min_target_px: 12,
        intrinsics,
    };
    group.bench_function("detect_320x240", |b| {
        b.iter(|| {
            detector.detect(
                side.camera.lens.width_px,
                side.camera.lens.height_px,
                &frame,
            )
        })
    });
    group.finish();
}

criterion_group!(benches, frame_pieces, whole_graph);
criterion_main!(benches);
