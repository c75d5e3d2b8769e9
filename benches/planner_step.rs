//! Planning time per step on the seed's cases, the fast solver against the plain exhaustive
//! recursion in the same run. The state is the one after 10 `--no-target` steps (the belief
//! is no longer the symmetric prior), the same every run.
//!
//! `cargo bench --bench planner_step`

use chameleon::planner::simulate::{RunOptions, planner_scanner, run};
use chameleon::planner::{Belief, Planner, Scenario, SearchSettings};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

fn state_after_ten_steps(file: &str, horizon: usize) -> (Planner, Belief, Vec<usize>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(file);
    let scenario = Scenario::from_file(&path).expect("scenario loads");
    let mut scanner =
        planner_scanner(&scenario, Some(horizon), SearchSettings::default()).expect("model");
    let trace = run(
        &scenario,
        &mut scanner,
        &RunOptions {
            steps: 11,
            seed: 0,
            with_target: false,
        },
    )
    .expect("run");
    let last = &trace.steps[10];
    let previous = &trace.steps[9];
    let belief = Belief::try_new(last.belief.clone(), scenario.model.size()).expect("belief");
    (scanner.planner, belief, previous.action.clone())
}

fn bench_case(c: &mut Criterion, label: &str, file: &str, horizon: usize, exhaustive: bool) {
    let (planner, belief, positions) = state_after_ten_steps(file, horizon);
    let fast = planner.plan(&belief, &positions).expect("plan");
    let serial = Planner::with_settings(planner.model().clone(), SearchSettings::serial());
    let mut group = c.benchmark_group(label);
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(3));
    group.bench_function("fast, 2 threads", |b| {
        b.iter(|| planner.plan(black_box(&belief), black_box(&positions)))
    });
    group.bench_function("fast, 1 thread", |b| {
        b.iter(|| serial.plan(black_box(&belief), black_box(&positions)))
    });
    if exhaustive {
        let oracle = planner.plan_exhaustive(&belief, &positions).expect("plan");
        assert_eq!(
            oracle.action, fast.action,
            "{label}: fast and exhaustive differ"
        );
        group.bench_function("exhaustive", |b| {
            b.iter(|| planner.plan_exhaustive(black_box(&belief), black_box(&positions)))
        });
    }
    group.finish();
}

fn planner_step(c: &mut Criterion) {
    bench_case(c, "1d_two_cameras_h3", "scan_1d_two_cameras.toml", 3, true);
    bench_case(
        c,
        "1d_four_cameras_h3",
        "scan_1d_four_cameras.toml",
        3,
        true,
    );
    bench_case(c, "2d_28_per_camera_h2", "scan_2d_hemisphere.toml", 2, true);
    bench_case(
        c,
        "2d_28_per_camera_h3",
        "scan_2d_hemisphere.toml",
        3,
        false,
    );
}

criterion_group!(benches, planner_step);
criterion_main!(benches);
