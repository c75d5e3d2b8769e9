//! The seed head's tables through the API the tracking controller uses
//! (`chameleon::mpc::head`): robust invariance of pursuit, minimum-time saccades, no
//! saccade input outside every `K_N`.

use chameleon::config::Config;
use chameleon::messages::Axis;
use chameleon::mpc::axis::{AxisModel, AxisState};
use chameleon::mpc::head::HeadTables;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn tables() -> (Config, HeadTables) {
    let config = Config::embedded_default().expect("default configuration");
    let tables = HeadTables::load(&config).expect("default head tables");
    (config, tables)
}

fn error_state(e: f64, r: f64) -> AxisState {
    AxisState {
        p_pos: 0.0,
        v_pos_s: 0.0,
        e_pos: e,
        e_rate_pos_s: r,
    }
}

/// From random states of the pursuit's domain, 1,000 steps on the model (6.1) with
/// worst-case (vertex) and random target accelerations |w| <= w_max: the state never leaves
/// the domain, the window or the input bound. The head speed is held at zero for the law
/// (pursuit reads only e and e'; the speed bound is a separate clamp, module doc of head.rs).
#[test]
fn pursuit_domain_is_robustly_invariant() {
    let (config, tables) = tables();
    let w_max = config.mpc.pursuit.target_accel_max_pos_s2;
    let accel = f64::from(config.sides[0].ptu.accel_pos_s2);
    for side in ["right", "left"] {
        for axis in [Axis::Pan, Axis::Tilt] {
            let t = tables
                .axis(side, axis)
                .expect("every side and axis has tables");
            let model = AxisModel::new(t.sample_time_s());
            let window = t.window_pos();
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let mut starts = 0;
            while starts < 20 {
                let x0 = error_state(
                    rng.random_range(-window..window),
                    rng.random_range(-500.0..500.0),
                );
                if t.pursuit(&x0, 0.0).is_none() {
                    continue;
                }
                starts += 1;
                let mut x = x0;
                // The previous input, for the table's rate-of-change term: random at the
                // start, then the law's own.
                let mut before = rng.random_range(-accel..accel);
                for k in 0..1000 {
                    let u = t.pursuit(&x, before).unwrap_or_else(|| {
                        panic!("{side} {axis:?}: left the domain at step {k} from {x0:?}: {x:?}")
                    });
                    assert!(u.abs() <= accel * (1.0 + 1e-9), "input bound");
                    before = u;
                    let w = match (starts + k) % 3 {
                        0 => w_max,
                        1 => -w_max,
                        _ => rng.random_range(-w_max..w_max),
                    };
                    let next = model.step(&x, u, w);
                    x = error_state(next.e_pos, next.e_rate_pos_s);
                    assert!(x.e_pos.abs() <= window * (1.0 + 1e-6), "window left: {x:?}");
                }
            }
        }
    }
}

/// From random (x, w̄) in K_1, the nominal model with w̄ reaches T_set in exactly one step.
#[test]
fn saccade_reaches_the_terminal_set_in_its_steps() {
    let (config, tables) = tables();
    let range = config.mpc.saccade.target_accel_range_pos_s2;
    let t = tables.axis("right", Axis::Pan).expect("right pan");
    let model = AxisModel::new(t.sample_time_s());
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut found = 0;
    // Samples per steps_to_go N: every f_N must be exercised, not only f_1.
    let mut per_n = vec![0usize; t.max_horizon() + 1];
    for _ in 0..20_000 {
        let x = error_state(
            rng.random_range(-90.0..90.0),
            rng.random_range(-1500.0..1500.0),
        );
        let w = rng.random_range(-range..range);
        let Some(step) = t.saccade(&x, w) else {
            continue;
        };
        let n = step.steps_to_go;
        found += 1;
        per_n[n] += 1;
        let mut y = x;
        let mut u = step.u_pos_s2;
        for k in 0..n {
            y = model.step(&y, u, w);
            y.v_pos_s = 0.0;
            if k + 1 < n {
                let s = t.saccade(&y, w).expect("still in some K_N");
                assert_eq!(s.steps_to_go, n - k - 1);
                u = s.u_pos_s2;
            }
        }
        assert!(
            t.in_terminal_set(&y, w),
            "not in T_set after {n} steps from {x:?}: {y:?}"
        );
    }
    assert!(found > 100, "only {found} samples in some K_N");
    eprintln!("samples per steps_to_go (index N): {per_n:?}");
    for n in 1..=t.max_horizon() {
        assert!(
            per_n[n] >= 20,
            "only {} samples with N = {n}: {per_n:?}",
            per_n[n]
        );
    }
}

/// Outside every K_N the tables answer nothing (the tracker's braking curve takes over,
/// `control::braking`): a virtual target 5 to 70 deg away, at rest, is in no K_N (four
/// frames at the unit's acceleration move the head 18 positions); 20 positions, just
/// outside T_set, is.
#[test]
fn outside_every_k_n_the_tables_answer_nothing() {
    let (_, tables) = tables();
    for axis in [Axis::Pan, Axis::Tilt] {
        let t = tables.axis("left", axis).expect("left");
        for e in [-1400.0, -700.0, -100.0, 100.0, 700.0, 1400.0] {
            for w in [-1000.0, 0.0, 1000.0] {
                assert_eq!(
                    t.saccade(&error_state(e, 0.0), w),
                    None,
                    "{axis:?}: a table answers at e = {e}, w = {w}"
                );
            }
        }
        let step = t
            .saccade(&error_state(20.0, 0.0), 0.0)
            .unwrap_or_else(|| panic!("{axis:?}: 20 positions at rest is in no K_N"));
        assert!(step.steps_to_go >= 1 && step.steps_to_go <= t.max_horizon());
        assert!(step.u_pos_s2 > 0.0, "{axis:?}: accelerates away");
    }
}

/// The measurement behind `mpc.saccade.max_horizon` (thesis 6.3: a wider K_N against more
/// regions): the fraction of the tracking window box (|e| <= window, |e'| <= error-rate
/// range, |w̄| <= its range; in the tables' normalised units the cube [-1, 1]³) that
/// K_1 ∪ ... ∪ K_N holds, on a 41³ grid, for every `saccade_n*` table in a directory.
/// `CHAMELEON_SACCADE_TABLES=DIR cargo test --test tests saccade_coverage -- --ignored
/// --nocapture` (DIR from `chameleon tables generate` with a larger max_horizon).
#[test]
#[ignore = "measurement for the README (needs CHAMELEON_SACCADE_TABLES)"]
fn saccade_coverage_of_the_tracking_window() {
    use chameleon::mpc::table::Table;
    let Ok(dir) = std::env::var("CHAMELEON_SACCADE_TABLES") else {
        panic!("set CHAMELEON_SACCADE_TABLES to a directory of generated tables");
    };
    let mut files: Vec<(usize, std::path::PathBuf)> = std::fs::read_dir(&dir)
        .expect("tables directory")
        .filter_map(|e| {
            let path = e.ok()?.path();
            let name = path.file_name()?.to_str()?.to_owned();
            let n = name
                .strip_prefix("saccade_n")?
                .split('-')
                .next()?
                .parse()
                .ok()?;
            Some((n, path))
        })
        .collect();
    files.sort();
    let laws: Vec<Table> = files
        .iter()
        .map(|(_, p)| Table::load(p, None).expect("table"))
        .collect();
    const K: usize = 41;
    let grid = |i: usize| -1.0 + 2.0 * i as f64 / (K - 1) as f64;
    let mut held = vec![0usize; laws.len()];
    let mut u = [0.0];
    for i in 0..K {
        for j in 0..K {
            for k in 0..K {
                let theta = [grid(i), grid(j), grid(k)];
                if let Some(n) = laws
                    .iter()
                    .position(|t| t.law().evaluate(&theta, &mut u).is_some())
                {
                    for h in held.iter_mut().skip(n) {
                        *h += 1;
                    }
                }
            }
        }
    }
    let total = (K * K * K) as f64;
    for ((n, _), h) in files.iter().zip(&held) {
        eprintln!(
            "N = {n}: K_1..K_N hold {:.1} % of the tracking window box ({} regions in f_{n})",
            100.0 * *h as f64 / total,
            laws[n - 1].law().n_regions()
        );
    }
    // A longer horizon reaches T_set from more states.
    for w in held.windows(2) {
        assert!(w[1] > w[0], "coverage did not grow: {held:?}");
    }
}

/// Tables of the default configuration with the base-speed pursuit
/// (`mpc.pursuit.base_speed_target_accel_max_pos_s2`): the committed tables and the
/// base-speed one generated into a temporary directory.
fn tables_with_base_speed() -> (tempfile::TempDir, HeadTables) {
    let text = crate::support::default_with_base_speed_pursuit(8000.0);
    let dir = tempfile::tempdir().expect("temporary directory");
    let committed = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("mpc_tables");
    let text = text.replacen(
        "[mpc]\n",
        &format!(
            "[mpc]\ntables_dir = {:?}\n",
            dir.path().display().to_string()
        ),
        1,
    );
    let config = Config::from_toml(&text, "base-speed test").expect("configuration");
    for raw in chameleon::mpc::head::distinct_problems(&config).expect("problems") {
        let name = chameleon::mpc::head::file_name(&raw);
        let to = dir.path().join(&name);
        if raw.name == "pursuit_base" {
            let g = chameleon::mpc::table::Table::generate(&raw).expect("generated");
            g.table.write(&to).expect("written");
        } else {
            std::fs::copy(committed.join(&name), &to).expect("committed table");
        }
    }
    let tables = HeadTables::load(&config).expect("tables with the base-speed pursuit");
    (dir, tables)
}

/// A 4 deg sinusoid at 1.2 Hz (peak acceleration 4400 positions/s^2, more than twice the
/// unit's 2000; peak speed 590 positions/s, within the base speed of 1000) on the unit's
/// behaviour below its base speed (a speed step at once, `e+ = e + T e' - T^2 u + T^2/2 w`):
/// with the base-speed pursuit the error stays in the window for ten periods with speed
/// steps beyond the unit's acceleration and every speed within the base speed; the pursuit
/// of (6.1) alone leaves its domain.
#[test]
fn below_the_base_speed_the_pursuit_steps_the_speed_and_holds_what_outruns_the_ramp() {
    let (_dir, with_base) = tables_with_base_speed();
    let (_, plain) = tables();
    let run = |tables: &HeadTables| -> Result<(f64, f64), usize> {
        let t = tables.axis("right", Axis::Pan).expect("tables");
        let dt = t.sample_time_s();
        let (amp, omega) = (4.0 / 0.051_43, 2.0 * std::f64::consts::PI * 1.2);
        let (mut p, mut v, mut before) = (0.0_f64, amp * omega, 0.0);
        let (mut largest_step, mut fastest) = (0.0_f64, 0.0_f64);
        for k in 0..(10.0 / 1.2 / dt) as usize {
            let time = k as f64 * dt;
            let x = AxisState {
                p_pos: p,
                v_pos_s: v,
                e_pos: amp * (omega * time).sin() - p,
                e_rate_pos_s: amp * omega * (omega * time).cos() - v,
            };
            assert!(x.e_pos.abs() <= t.window_pos(), "step {k}: {x:?}");
            let u = t.pursuit(&x, before).ok_or(k)?;
            largest_step = largest_step.max(u.abs());
            v += dt * u;
            fastest = fastest.max(v.abs());
            p += dt * v;
            before = u;
        }
        Ok((largest_step, fastest))
    };
    let (largest_step, fastest) = run(&with_base).unwrap_or_else(|k| panic!("left at step {k}"));
    assert!(largest_step > 2000.0, "{largest_step}");
    assert!(fastest <= 1000.0 + 1e-6, "{fastest}");
    assert!(
        run(&plain).is_err(),
        "the pursuit of (6.1) held a target beyond its model"
    );
}

/// A base-speed pursuit that cannot exist (its target acceleration above what a speed step
/// per frame can answer) is refused with the keys named, not generated.
#[test]
fn an_impossible_base_speed_pursuit_names_its_keys() {
    let text = crate::support::default_with_base_speed_pursuit(40000.0);
    let config = Config::from_toml(&text, "base-speed test").expect("configuration");
    let message = match chameleon::mpc::head::distinct_problems(&config) {
        Ok(_) => panic!("a base-speed pursuit beyond base speed x frame rate was accepted"),
        Err(e) => e.to_string(),
    };
    assert!(
        message.contains("mpc.pursuit.base_speed_target_accel_max_pos_s2 = 40000")
            && message.contains("ptu.base_speed_pos_s = 1000"),
        "{message}"
    );
}
