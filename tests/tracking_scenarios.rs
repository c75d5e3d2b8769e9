//! The seed's tracking experiments (thesis 7.3, Fig. 7.5 and 7.6) replayed
//! through the whole pipeline of the simulated head: rendered frames, vision,
//! the tracking controller, the PTU model. The scenarios are the files shipped
//! in `config/tracking/`; each runs with the MPC tables and with the PID
//! baseline.

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Mutex, OnceLock};

use chameleon::config::TrackingLaw;
use chameleon::replay::cli::{SimReport, simulate};
use chameleon::replay::metrics::TrackingMetrics;
use chameleon::replay::scenario::TrackingScenario;

/// One scenario's figures, each run once per test binary (several tests
/// look at the same runs).
fn run(name: &str, law: TrackingLaw) -> TrackingMetrics {
    static RUNS: OnceLock<Mutex<HashMap<(String, bool), TrackingMetrics>>> = OnceLock::new();
    let runs = RUNS.get_or_init(|| Mutex::new(HashMap::new()));
    let key = (name.to_string(), law == TrackingLaw::Mpc);
    if let Some(m) = runs.lock().ok().and_then(|r| r.get(&key).cloned()) {
        return m;
    }
    let m = simulate_scenario(name, law);
    if let Ok(mut r) = runs.lock() {
        r.insert(key, m.clone());
    }
    m
}

fn simulate_scenario(name: &str, law: TrackingLaw) -> TrackingMetrics {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/tracking")
        .join(format!("{name}.toml"));
    let mut scenario = match TrackingScenario::load(&path) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    scenario.config.control.law = law;
    let report: SimReport = match simulate(&scenario, None, None) {
        Ok(r) => r,
        Err(e) => panic!("{name}: {e:#}"),
    };
    report.sides[0].metrics.clone()
}

const ACCELERATIONS: [&str; 6] = [
    "constant_accel_60",
    "constant_accel_105",
    "constant_accel_120",
    "constant_accel_150",
    "constant_accel_200",
    "constant_accel_300",
];

const SINUSOIDS: [&str; 4] = [
    "sinusoid_0.7hz",
    "sinusoid_0.8hz",
    "sinusoid_0.9hz",
    "sinusoid_1.0hz",
];

#[test]
fn no_shipped_scenario_loses_the_target_and_it_stays_in_view() {
    for name in SINUSOIDS.iter().chain(&ACCELERATIONS) {
        let m = run(name, TrackingLaw::Mpc);
        assert!(m.tracking_at_end && m.handed_back == 0, "{name}: {m:#?}");
        assert!(m.in_view > 0.99, "{name}: {m:#?}");
    }
}

#[test]
fn from_0_7_to_0_9_hz_pursuit_alone_holds_the_target_after_the_start() {
    // Thesis 7.3, Fig. 7.5. A saccade at most in the first second, the
    // start-up transient (the target starts at its top speed, the head at
    // rest); pursuit alone after it.
    for name in &SINUSOIDS[..3] {
        let m = run(name, TrackingLaw::Mpc);
        assert!(m.in_window > 0.95, "{name}: {m:#?}");
        assert!(
            m.saccade_starts_s.iter().all(|&t| t < 1.0),
            "{name}: {m:#?}"
        );
    }
}

#[test]
fn at_1_0_hz_saccades_fire_at_the_direction_changes_and_bring_the_target_back() {
    // Peak target acceleration 158 deg/s^2, beyond the pursuit's w_max: after
    // the start-up transient pursuit fails near the turning points of
    // sin(2 pi t), at t = 0.25 + k / 2, where the acceleration peaks.
    let m = run("sinusoid_1.0hz", TrackingLaw::Mpc);
    let later: Vec<f64> = m
        .saccade_starts_s
        .iter()
        .copied()
        .filter(|&t| t > 1.0)
        .collect();
    assert!(later.len() >= 2, "{m:#?}");
    for t in &later {
        let from_turn = ((t - 0.25) * 2.0 - ((t - 0.25) * 2.0).round()).abs() / 2.0;
        assert!(
            from_turn < 0.15,
            "saccade at {t} s, {from_turn} s from a turn: {m:#?}"
        );
    }
    // ... and bring it back: in the window most of the time, never lost.
    assert!(m.in_window > 0.85, "{m:#?}");
    assert!(m.losses == 0 && m.handed_back == 0, "{m:#?}");
}

#[test]
fn constant_accelerations_to_150_deg_s2_are_held_by_pursuit_alone() {
    // The seed needed saccades from 60 deg/s^2 on and lost the target above 150.
    for name in &ACCELERATIONS[..4] {
        let m = run(name, TrackingLaw::Mpc);
        assert_eq!(m.saccades, 0, "{name}: {m:#?}");
        assert!(m.in_window > 0.99, "{name}: {m:#?}");
    }
}

#[test]
fn saccades_grow_more_frequent_with_the_acceleration() {
    // Fig. 7.6: over the same travel (30 to about 62 deg) the harder the
    // target accelerates, the more often pursuit fails; per second of run.
    let rates: Vec<f64> = ACCELERATIONS
        .iter()
        .map(|name| {
            let m = run(name, TrackingLaw::Mpc);
            m.saccades as f64 / m.tracked_s
        })
        .collect();
    assert!(rates.windows(2).all(|w| w[1] >= w[0]), "{rates:?}");
    assert!(rates[5] > rates[0], "{rates:?}");
}

#[test]
fn the_mpc_is_no_worse_than_the_pid_on_every_shipped_scenario() {
    // In the window at least as long and a smaller RMS pursuit error, and
    // clearly better on the hardest (1.0 Hz, 300 deg/s^2).
    for name in SINUSOIDS.iter().chain(&ACCELERATIONS) {
        let mpc = run(name, TrackingLaw::Mpc);
        let pid = run(name, TrackingLaw::Pid);
        assert!(
            mpc.in_window >= pid.in_window,
            "{name}: mpc {mpc:#?} pid {pid:#?}"
        );
        assert!(
            mpc.rms_pursuit_error_deg <= pid.rms_pursuit_error_deg,
            "{name}: mpc {mpc:#?} pid {pid:#?}"
        );
        if ACCELERATIONS.contains(name) {
            // The seed lost the target above 150 deg/s^2 (7.3): the MPC
            // loses none up to 300, and its largest error is the smaller.
            assert!(
                mpc.max_error_deg < pid.max_error_deg,
                "{name}: mpc {mpc:#?} pid {pid:#?}"
            );
        }
        if *name == "sinusoid_1.0hz" || *name == "constant_accel_300" {
            assert!(
                mpc.in_window > pid.in_window + 0.05,
                "{name}: mpc {mpc:#?} pid {pid:#?}"
            );
        }
    }
}

/// The side's modes in the recording, each run of equal modes once, with the
/// time it began.
fn mode_runs(recording: &Path) -> Vec<(f64, String)> {
    let text = match std::fs::read_to_string(recording) {
        Ok(t) => t,
        Err(e) => panic!("{}: {e}", recording.display()),
    };
    let mut runs: Vec<(f64, String)> = Vec::new();
    for line in text.lines() {
        let Ok(value) = serde_json::from_str::<serde_json::Value>(line) else {
            panic!("not JSON: {line}");
        };
        if value["kind"] != "cycle" {
            continue;
        }
        let (Some(t), Some(mode)) = (value["t_s"].as_f64(), value["mode"].as_str()) else {
            panic!("a cycle without time or mode: {line}");
        };
        if runs.last().is_none_or(|(_, m)| m != mode) {
            runs.push((t, mode.to_string()));
        }
    }
    runs
}

#[test]
fn the_whole_story_found_tracked_lost_on_a_dart_handed_back_and_found_again() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/tracking/whole_story.toml");
    let scenario = match TrackingScenario::load(&path) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let dir = match tempfile::tempdir() {
        Ok(d) => d,
        Err(e) => panic!("{e}"),
    };
    let recording = dir.path().join("whole_story.jsonl");
    let report = match simulate(&scenario, Some(&recording), None) {
        Ok(r) => r,
        Err(e) => panic!("{e:#}"),
    };
    let m = &report.sides[0].metrics;
    // Found by scanning, not in view at the start.
    assert!(m.acquired_after_s.is_some_and(|t| t > 1.0), "{m:#?}");
    // Lost once, on the dart, handed back once, tracking again at the end.
    assert_eq!((m.losses, m.handed_back), (1, 1), "{m:#?}");
    assert!(m.tracking_at_end, "{m:#?}");
    let runs = mode_runs(&recording);
    let modes: Vec<&str> = runs.iter().map(|(_, m)| m.as_str()).collect();
    // scan saccade to a region ... pursuit ... reacquire (the dart at 3.5 s)
    // ... scanning again (hand-back) ... scan saccade ... pursuit.
    let at = |mode: &str, after: usize| {
        modes
            .iter()
            .skip(after)
            .position(|m| *m == mode)
            .map(|i| i + after)
    };
    let first_saccade = at("scan_saccade", 0).unwrap_or_else(|| panic!("{runs:?}"));
    let pursuit = at("pursuit", first_saccade).unwrap_or_else(|| panic!("{runs:?}"));
    let lost = at("reacquire", pursuit).unwrap_or_else(|| panic!("{runs:?}"));
    assert!(runs[lost].0 > 3.5 && runs[lost].0 < 3.8, "{runs:?}");
    let scanning = at("inspect", lost).unwrap_or_else(|| panic!("{runs:?}"));
    let again = at("scan_saccade", scanning).unwrap_or_else(|| panic!("{runs:?}"));
    assert!(at("pursuit", again).is_some(), "{runs:?}");
}
