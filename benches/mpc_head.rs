//! The default head's tables (issue 3): evaluation time of every committed
//! table (the pursuit of 6.2, the saccades f_1..f_N of 6.3)
//! next to clarabel solving the same problem online at the same states, and
//! the time to generate them all from `config/default.toml`.
//!
//! Targets on the 2-core machine: under 100 ns median per evaluation, at least
//! 1,000 times faster than the online solve, all tables in under a minute.
//!
//! The online baseline is [`OnlineMpc`]: the table's own problem (the LP for
//! 1- and ∞-norm costs), clarabel's default settings, set up once and only
//! `q(θ)`, `b(θ)` written per state.
//!
//! `cargo bench --bench mpc_head -- head_explicit` (evaluation only),
//! `-- head_online` (clarabel), `-- head_generate` (ten generations of all
//! tables: several minutes).

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use chameleon::config::Config;
use chameleon::mpc::ExplicitLaw;
use chameleon::mpc::head::{distinct_problems, file_name};
use chameleon::mpc::online::{OnlineMpc, domain_states};
use chameleon::mpc::problem::MpcProblem;
use chameleon::mpc::table::Table;
use criterion::{Criterion, criterion_group, criterion_main};

/// Random states in a table's domain, cycled through by the benches.
const STATES: usize = 1024;

struct Case {
    name: String,
    law: ExplicitLaw,
    online: OnlineMpc,
    states: Vec<Vec<f64>>,
}

fn config() -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/default.toml");
    match Config::load(&path) {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    }
}

/// Every committed table of the default head, with states in its domain.
fn cases() -> Vec<Case> {
    let problems = match distinct_problems(&config()) {
        Ok(p) => p,
        Err(e) => panic!("{e}"),
    };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("mpc_tables");
    problems
        .iter()
        .map(|raw| {
            let path = dir.join(file_name(raw));
            let table = match Table::load(&path, Some(raw)) {
                Ok(t) => t,
                Err(e) => panic!("{e}"),
            };
            let problem = match MpcProblem::from_raw(raw) {
                Ok(p) => p,
                Err(e) => panic!("{e}"),
            };
            let online = match OnlineMpc::new(&problem) {
                Ok(m) => m,
                Err(e) => panic!("{e}"),
            };
            let (lo, hi) = match problem.parameter_set().and_then(|s| s.bounding_box()) {
                Ok(b) => b,
                Err(e) => panic!("{e}"),
            };
            let law = table.law().clone();
            let states = domain_states(&law, &lo, &hi, STATES, 7);
            assert_eq!(
                states.len(),
                STATES,
                "{}: domain too thin to sample",
                raw.name
            );
            // The names carry the horizon already (`saccade_n2`, `pursuit`).
            let name = raw.name.clone();
            eprintln!("{name}: {:?}", law.stats());
            Case {
                name,
                law,
                online,
                states,
            }
        })
        .collect()
}

fn evaluation(c: &mut Criterion) {
    let mut cases = cases();
    let mut g = c.benchmark_group("head_explicit");
    for case in &cases {
        let mut k = 0usize;
        let mut u = vec![0.0; case.law.n_out()];
        g.bench_function(&case.name, |b| {
            b.iter(|| {
                k = (k + 1) % STATES;
                black_box(case.law.evaluate(black_box(&case.states[k]), &mut u));
            })
        });
    }
    g.finish();
    let mut g = c.benchmark_group("head_online_clarabel");
    g.sample_size(20).measurement_time(Duration::from_secs(3));
    for case in &mut cases {
        let mut k = 0usize;
        let mut u = vec![0.0; case.law.n_out()];
        g.bench_function(&case.name, |b| {
            b.iter(|| {
                k = (k + 1) % STATES;
                match case.online.solve(black_box(&case.states[k]), &mut u) {
                    Ok(s) => black_box(s),
                    Err(e) => panic!("{e}"),
                };
            })
        });
    }
    g.finish();
}

fn generation(c: &mut Criterion) {
    let problems = match distinct_problems(&config()) {
        Ok(p) => p,
        Err(e) => panic!("{e}"),
    };
    let mut g = c.benchmark_group("head_generate");
    g.sample_size(10).measurement_time(Duration::from_secs(60));
    g.bench_function("all_default_tables", |b| {
        b.iter(|| {
            for raw in &problems {
                match Table::generate(raw) {
                    Ok(t) => black_box(t),
                    Err(e) => panic!("{e}"),
                };
            }
        })
    });
    g.finish();
}

criterion_group!(benches, evaluation, generation);
criterion_main!(benches);
