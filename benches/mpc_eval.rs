//! Online evaluation time of explicit laws (target: < 100 ns median on the 2-core machine),
//! next to clarabel solving the same QP/LP online at the same states ([`OnlineMpc`]: the
//! problem itself, default settings, set up once).
//!
//! `cargo bench --bench mpc_eval`

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use chameleon::mpc::ExplicitLaw;
use chameleon::mpc::online::OnlineMpc;
use chameleon::mpc::problem::MpcProblem;
use criterion::{Criterion, criterion_group, criterion_main};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const PROBLEMS: [&str; 3] = [
    "double_integrator_lqr",
    "double_integrator_free",
    "double_integrator_infnorm",
];

struct Case {
    name: &'static str,
    law: ExplicitLaw,
    online: OnlineMpc,
    states: Vec<[f64; 2]>,
}

fn case(name: &'static str) -> Case {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/problems")
        .join(format!("{name}.toml"));
    let p = MpcProblem::from_file(&path).expect("problem file");
    let mpqp = p.condense().expect("condense").mpqp(p.rho).expect("mpqp");
    let sol = mpqp.solve().expect("explicit solution");
    let online = OnlineMpc::new(&p).expect("online solver");
    let law = ExplicitLaw::new(&sol.regions, p.n_u()).expect("law");
    // Random states in the domain (rejection sampling in the state box).
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut states = Vec::new();
    while states.len() < 1024 {
        let x = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)];
        if law.locate(&x).is_some() {
            states.push(x);
        }
    }
    eprintln!("{name}: {:?}", law.stats());
    Case {
        name,
        law,
        online,
        states,
    }
}

fn bench(c: &mut Criterion) {
    let mut cases: Vec<Case> = PROBLEMS.iter().map(|n| case(n)).collect();
    let mut g = c.benchmark_group("explicit");
    for cs in &cases {
        let mut k = 0usize;
        let mut u = [0.0];
        g.bench_function(cs.name, |b| {
            b.iter(|| {
                k = (k + 1) & 1023;
                black_box(cs.law.evaluate(black_box(&cs.states[k]), &mut u));
            })
        });
    }
    g.finish();
    let mut g = c.benchmark_group("online_clarabel");
    g.sample_size(20).measurement_time(Duration::from_secs(3));
    for cs in &mut cases {
        let mut k = 0usize;
        let mut u = [0.0];
        g.bench_function(cs.name, |b| {
            b.iter(|| {
                k = (k + 1) & 1023;
                black_box(
                    cs.online
                        .solve(black_box(&cs.states[k]), &mut u)
                        .expect("online solve"),
                );
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
