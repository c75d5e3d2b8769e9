//! Planning time per step on the seed's cases: the current fast solver against the solver of
//! commit b06f60e (`planner_baseline/search.rs`, the baseline) and, where it is affordable, the
//! plain exhaustive recursion, all in the same run.
//!
//! Two measurements:
//! - criterion, on one state per case (the one after 10 `--no-target` steps: the belief is no
//!   longer the symmetric prior, the same every run);
//! - 50 states per case (steps 1..=50 of a `--no-target` run), each planned once by both solvers
//!   on one thread: the median and the slowest step, printed as a table (criterion's statistics
//!   are for one input; the targets are about the median and the worst state).
//!
//! `cargo bench --bench planner_step` (set `PLANNER_STEP_STATES=0` to skip the table, or a
//! smaller count for fewer states; `PLANNER_STEP_N5_STATES` likewise for the N = 5 rows).

#[path = "planner_baseline/search.rs"]
mod baseline;

use chameleon::planner::simulate::{RunOptions, planner_scanner, run};
use chameleon::planner::{Belief, NoDeadline, Planner, Scenario, SearchSettings, search};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The states after steps 1..=count of a `--no-target` run (planned at N = 2, which is quick
/// and gives the same kind of beliefs), each with the positions it is planned from.
fn states(file: &str, count: usize) -> (Scenario, Vec<(Belief, Vec<usize>)>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(file);
    let scenario = Scenario::from_file(&path).expect("scenario loads");
    let mut scanner =
        planner_scanner(&scenario, Some(2), SearchSettings::default()).expect("model");
    let trace = run(
        &scenario,
        &mut scanner,
        &RunOptions {
            steps: count + 1,
            seed: 0,
            with_target: false,
        },
    )
    .expect("run");
    let out = (1..=count)
        .map(|k| {
            let belief =
                Belief::try_new(trace.steps[k].belief.clone(), scenario.model.size()).expect("b");
            (belief, trace.steps[k - 1].action.clone())
        })
        .collect();
    (scenario, out)
}

fn bench_case(c: &mut Criterion, label: &str, file: &str, horizon: usize, exhaustive: bool) {
    let (scenario, states) = states(file, 10);
    let (belief, positions) = states[9].clone();
    let model = scenario.model.with_horizon(horizon).expect("horizon");
    let planner = Planner::with_settings(model.clone(), SearchSettings::serial());
    let fast = planner.plan(&belief, &positions).expect("plan");
    let old = baseline::plan(
        &model,
        belief.as_slice(),
        &positions,
        &baseline::SearchSettings::serial(),
    )
    .expect("plan");
    assert_eq!(old.action, fast.action, "{label}: baseline and new differ");
    let mut group = c.benchmark_group(label);
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(300));
    group.measurement_time(Duration::from_secs(2));
    group.bench_function("new, 1 thread", |b| {
        b.iter(|| planner.plan(black_box(&belief), black_box(&positions)))
    });
    group.bench_function("baseline b06f60e, 1 thread", |b| {
        b.iter(|| {
            baseline::plan(
                &model,
                black_box(belief.as_slice()),
                black_box(&positions),
                &baseline::SearchSettings::serial(),
            )
        })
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

fn median_and_max(mut v: Vec<Duration>) -> (Duration, Duration) {
    v.sort();
    (v[v.len() / 2], v[v.len() - 1])
}

/// The new solver, one pass (`search::plan`) and deepening from N = 1 (`plan_anytime` without
/// a deadline, as the daemon runs it), and, with `with_baseline`, the baseline, on `count`
/// states, one plan each, one thread; prints the medians and the slowest steps.
fn fifty_states(label: &str, file: &str, horizon: usize, count: usize, with_baseline: bool) {
    let (scenario, states) = states(file, count);
    let model = scenario.model.with_horizon(horizon).expect("horizon");
    let settings = SearchSettings::serial();
    let old_settings = baseline::SearchSettings::serial();
    let (mut new_t, mut deep_t, mut old_t) = (Vec::new(), Vec::new(), Vec::new());
    for (belief, positions) in &states {
        let t = Instant::now();
        let new = search::plan(&model, belief.as_slice(), positions, &settings).expect("plan");
        new_t.push(t.elapsed());
        if std::env::var_os("PLANNER_STEP_COUNTS").is_some() {
            let (_, stats) =
                search::plan_with_stats(&model, belief.as_slice(), positions, &settings)
                    .expect("plan");
            println!("{label} N={horizon}: {stats:?}");
        }
        let t = Instant::now();
        let deep =
            search::plan_anytime(&model, belief.as_slice(), positions, &settings, &NoDeadline)
                .expect("plan");
        deep_t.push(t.elapsed());
        assert_eq!(new, deep.plan, "{label}: one pass and deepening differ");
        if with_baseline {
            let t = Instant::now();
            let old =
                baseline::plan(&model, belief.as_slice(), positions, &old_settings).expect("plan");
            old_t.push(t.elapsed());
            assert_eq!(new.action, old.action, "{label}: baseline and new differ");
        }
    }
    let (nm, nx) = median_and_max(new_t);
    let (dm, dx) = median_and_max(deep_t);
    print!(
        "{label} N={horizon}, {count} states: one pass median {nm:?} slowest {nx:?}; \
         deepening median {dm:?} slowest {dx:?}"
    );
    if with_baseline {
        let (om, ox) = median_and_max(old_t);
        println!(
            "; baseline median {om:?} slowest {ox:?}; median ratio baseline/one pass {:.1}, \
             baseline/deepening {:.1}; slowest ratio {:.1}, {:.1}",
            om.as_secs_f64() / nm.as_secs_f64(),
            om.as_secs_f64() / dm.as_secs_f64(),
            ox.as_secs_f64() / nx.as_secs_f64(),
            ox.as_secs_f64() / dx.as_secs_f64(),
        );
    } else {
        println!();
    }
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
    bench_case(
        c,
        "2d_28_per_camera_h3",
        "scan_2d_hemisphere.toml",
        3,
        false,
    );
    let count: usize = std::env::var("PLANNER_STEP_STATES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(50);
    if count > 0 {
        fifty_states(
            "1d_four_cameras",
            "scan_1d_four_cameras.toml",
            4,
            count,
            true,
        );
        fifty_states(
            "2d_28_per_camera",
            "scan_2d_hemisphere.toml",
            4,
            count,
            true,
        );
    }
    // N = 5: the baseline takes minutes a step here, so only the new solver
    // (`PLANNER_STEP_N5_STATES`, default the same count, 0 skips it).
    let count5: usize = std::env::var("PLANNER_STEP_N5_STATES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(count);
    if count5 > 0 {
        fifty_states(
            "1d_four_cameras",
            "scan_1d_four_cameras.toml",
            5,
            count5,
            false,
        );
        fifty_states(
            "2d_28_per_camera",
            "scan_2d_hemisphere.toml",
            5,
            count5,
            false,
        );
    }
}

criterion_group!(benches, planner_step);
criterion_main!(benches);
