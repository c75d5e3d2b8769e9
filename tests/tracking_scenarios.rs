//! The seed's tracking experiments (thesis 7.3, Fig. 7.5 and 7.6) replayed
//! through the whole pipeline of the simulated head: rendered frames, vision,
//! the tracking controller, the real PTU driver session and the byte-level
//! emulator (binary protocol) in virtual time. The scenarios are the files
//! shipped in `config/tracking/`, on the manual's unit (2000 positions/s^2);
//! each runs with the MPC tables and with the PID baseline, and on a grid of
//! plant variations (`[sim.plant]`, `sim.camera.latency_frames`) that the
//! controller's model does not know of.
//!
//! What does not hold yet on this plant is an ignored test whose reason gives
//! the measured figure (docs/tracking.md has them all): issue 15 is open.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use chameleon::config::TrackingLaw;
use chameleon::replay::cli::{SimReport, simulate};
use chameleon::replay::metrics::TrackingMetrics;
use chameleon::replay::scenario::TrackingScenario;

/// A plant variation of the grid: configuration keys merged over the scenario's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Plant {
    /// The controller's model: the manual's unit, one frame of image delay.
    Nominal,
    /// The motors reach only 80 % of the acceleration they are set to.
    WeakMotors,
    /// Two frames of image delay instead of one.
    TwoFramesLate,
    /// A 10 ms exposure: frames smeared by the head's and the target's motion.
    Blur,
    /// Every command goes out up to 10 ms late (host scheduling jitter).
    Jitter,
}

const GRID: [Plant; 5] = [
    Plant::Nominal,
    Plant::WeakMotors,
    Plant::TwoFramesLate,
    Plant::Blur,
    Plant::Jitter,
];

impl Plant {
    fn overrides(self) -> toml::Table {
        let text = match self {
            Plant::Nominal => "",
            Plant::WeakMotors => "sim.plant.accel_pos_s2 = 1600.0\n",
            Plant::TwoFramesLate => "sim.camera.latency_frames = 2\n",
            Plant::Blur => "sim.plant.exposure_s = 0.01\n",
            Plant::Jitter => "sim.plant.command_jitter_s = 0.01\n",
        };
        match text.parse() {
            Ok(t) => t,
            Err(e) => panic!("{self:?}: {e}"),
        }
    }
}

fn path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/tracking")
        .join(format!("{name}.toml"))
}

/// One scenario's figures, each run once per test binary (several tests
/// look at the same runs).
fn run_on(name: &str, law: TrackingLaw, plant: Plant) -> TrackingMetrics {
    type Key = (String, bool, Plant);
    static RUNS: OnceLock<Mutex<HashMap<Key, TrackingMetrics>>> = OnceLock::new();
    let runs = RUNS.get_or_init(|| Mutex::new(HashMap::new()));
    let key = (name.to_string(), law == TrackingLaw::Mpc, plant);
    if let Some(m) = runs.lock().ok().and_then(|r| r.get(&key).cloned()) {
        return m;
    }
    let mut scenario = match TrackingScenario::load_varied(&path(name), &plant.overrides()) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    scenario.config.control.law = law;
    let report: SimReport = match simulate(&scenario, None, None) {
        Ok(r) => r,
        Err(e) => panic!("{name} {plant:?}: {e:#}"),
    };
    let m = report.sides[0].metrics.clone();
    if let Ok(mut r) = runs.lock() {
        r.insert(key, m.clone());
    }
    m
}

fn run(name: &str, law: TrackingLaw) -> TrackingMetrics {
    run_on(name, law, Plant::Nominal)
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

/// The target's RMS acceleration of a 4 deg sinusoid at `f` Hz, positions/s^2
/// (peak / sqrt 2, in the manual's 0.05143 deg positions).
fn sinusoid_rms_accel_pos_s2(f: f64) -> f64 {
    let peak_deg = 4.0 * (std::f64::consts::TAU * f).powi(2);
    peak_deg / std::f64::consts::SQRT_2 / (185.1428 / 3600.0)
}

#[test]
fn the_runs_are_the_drivers_and_as_long_as_the_seeds() {
    // Every figure comes through the real session and the emulator, binary.
    for name in SINUSOIDS.iter().chain(&ACCELERATIONS) {
        let s = match TrackingScenario::load(&path(name)) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        };
        let ptu = &s.config.sides[0].ptu;
        assert_eq!(
            ptu.port,
            chameleon::config::PtuPort::VirtualEmulator,
            "{name}"
        );
        assert_eq!(
            ptu.protocol,
            chameleon::config::PtuProtocol::Binary,
            "{name}"
        );
        assert_eq!(ptu.accel_pos_s2, 2000, "{name}: the manual's unit");
        if let Some(f) = name
            .strip_prefix("sinusoid_")
            .and_then(|f| f.strip_suffix("hz"))
            .and_then(|f| f.parse::<f64>().ok())
        {
            assert!(s.duration_s * f >= 10.0, "{name}: at least 10 periods");
        } else {
            // Until the target's speed nears the unit's top speed (140 of
            // 149 deg/s) or it reaches 140 deg of pan.
            assert!(s.duration_s >= 0.68, "{name}: {}", s.duration_s);
        }
    }
}

#[test]
fn no_shipped_scenario_hands_back_and_the_target_stays_in_view() {
    for name in SINUSOIDS.iter().chain(&ACCELERATIONS) {
        let m = run(name, TrackingLaw::Mpc);
        assert_eq!(m.handed_back, 0, "{name}: {m:#?}");
        assert!(m.in_view > 0.99, "{name}: {m:#?}");
    }
}

#[test]
fn at_0_7_hz_the_mpc_holds_the_target_in_the_window_on_every_plant() {
    // Peak target acceleration 77 deg/s^2, 75 % of the unit's 103. Measured:
    // 97.8 % in the window nominal and blurred, 98.0 % with jitter, 98.2 %
    // two frames late (docs/tracking.md, "The grid").
    for plant in GRID {
        let m = run_on("sinusoid_0.7hz", TrackingLaw::Mpc, plant);
        assert!(m.in_window > 0.85, "{plant:?}: {m:#?}");
        assert!(m.in_view > 0.99 && m.handed_back == 0, "{plant:?}: {m:#?}");
        assert!(m.tracking_at_end, "{plant:?}: {m:#?}");
    }
}

#[test]
fn the_plant_variations_change_the_run() {
    // Each variation reaches the loop: none gives the nominal run's figures.
    // Weak motors show only above the base speed (1000 positions/s, 51
    // deg/s: a stepper starts at any speed below it at once), so on a
    // constant acceleration; the others on the 0.7 Hz sinusoid.
    for (name, plant) in [
        ("constant_accel_105", Plant::WeakMotors),
        ("sinusoid_0.7hz", Plant::TwoFramesLate),
        ("sinusoid_0.7hz", Plant::Blur),
        ("sinusoid_0.7hz", Plant::Jitter),
    ] {
        let nominal = run_on(name, TrackingLaw::Mpc, Plant::Nominal);
        let varied = run_on(name, TrackingLaw::Mpc, plant);
        assert_ne!(varied, nominal, "{name} {plant:?}");
    }
}

#[test]
#[ignore = "issue 15 open: on the nominal plant the tuned PID is longer in the window at 0.7 Hz (98.7 against 97.8 %: the MPC misses only in the acquisition, the first 0.7 s; the MPC closer, 0.251 against 0.472 deg); docs/tracking.md"]
fn at_0_7_hz_the_mpc_beats_the_pid_on_every_plant() {
    for plant in GRID {
        let mpc = run_on("sinusoid_0.7hz", TrackingLaw::Mpc, plant);
        let pid = run_on("sinusoid_0.7hz", TrackingLaw::Pid, plant);
        assert!(
            // The PID with its searched gains (feed-forward of the estimated
            // speed) is longer in the window on the nominal plant (98.7
            // against 97.8 %), with the larger pursuit error (0.472 against
            // 0.251 deg, docs/tracking.md).
            mpc.in_window >= pid.in_window && mpc.rms_pursuit_error_deg < pid.rms_pursuit_error_deg,
            "{plant:?}: mpc {mpc:#?} pid {pid:#?}"
        );
    }
}

#[test]
fn from_0_7_to_0_8_hz_pursuit_alone_holds_the_target_after_the_start() {
    // Below the unit's acceleration (0.8 Hz: 101 of 103 deg/s^2).
    for name in &SINUSOIDS[..2] {
        let m = run(name, TrackingLaw::Mpc);
        assert!(m.in_window > 0.95, "{name}: {m:#?}");
        assert!(
            m.saccade_starts_s.iter().all(|&t| t < 1.0),
            "{name}: {m:#?}"
        );
    }
}

#[test]
fn at_0_9_hz_saccades_at_the_turns_keep_the_target_in_the_window() {
    // 128 deg/s^2 at the turns against the unit's 103: pursuit alone cannot
    // hold it there, the saccades at the turns bring it back. Measured: 90.3 %
    // in the window, 8 saccades, no loss (the tuned PID 31.8 %).
    let m = run("sinusoid_0.9hz", TrackingLaw::Mpc);
    assert!(m.in_window > 0.85 && m.losses == 0, "{m:#?}");
    assert!(m.saccades >= 2 && m.tracking_at_end, "{m:#?}");
}

#[test]
#[ignore = "issue 15 open: 1.0 Hz is 35.7 % in the window (10 saccades, 4 losses; the tuned PID 31.5 %); docs/tracking.md"]
fn at_1_0_hz_saccades_fire_at_the_direction_changes_and_bring_the_target_back() {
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
        assert!(from_turn < 0.15, "saccade at {t} s: {m:#?}");
    }
    assert!(m.in_window > 0.85 && m.losses == 0, "{m:#?}");
}

#[test]
fn a_constant_acceleration_below_the_units_is_held_by_pursuit_alone() {
    // 60 deg/s^2 against the unit's 103: in the window throughout, no
    // saccade, until the head would have to brake for the end of its travel.
    let m = run("constant_accel_60", TrackingLaw::Mpc);
    assert!(m.in_window > 0.99 && m.saccades == 0, "{m:#?}");
    assert!(m.losses == 0 && m.tracking_at_end, "{m:#?}");
}

#[test]
#[ignore = "cannot hold on the manual's unit: from 105 deg/s^2 the target out-accelerates the unit's 103 deg/s^2 and the error grows with the surplus (150: 13 deg at the end of the run); docs/tracking.md"]
fn constant_accelerations_to_150_deg_s2_lose_nothing() {
    for name in &ACCELERATIONS[..4] {
        let m = run(name, TrackingLaw::Mpc);
        assert!(m.losses == 0 && m.tracking_at_end, "{name}: {m:#?}");
    }
}

#[test]
#[ignore = "issue 15 open: the tuned PID's largest error is smaller at 105 deg/s^2 (7.47 against 8.48 deg; the MPC's is smaller or equal on every other run), and it is longer in the window at 0.7 Hz (98.7 against 97.8 %); docs/tracking.md"]
fn the_mpc_never_strays_further_than_the_tuned_pid_on_a_shipped_scenario() {
    // Against the PID with feed-forward and searched gains (config/default.toml,
    // `scripts/tracking-suite.py search`): the largest error is never larger,
    // and the time in the window is at least as long where the target's
    // acceleration stays within the unit's or far beyond it.
    for name in SINUSOIDS.iter().chain(&ACCELERATIONS) {
        let mpc = run(name, TrackingLaw::Mpc);
        let pid = run(name, TrackingLaw::Pid);
        assert!(
            mpc.max_error_deg <= pid.max_error_deg,
            "{name}: mpc {mpc:#?} pid {pid:#?}"
        );
    }
    the_mpc_is_at_least_as_long_in_the_window_on(&[
        "sinusoid_0.7hz",
        "sinusoid_0.8hz",
        "sinusoid_1.0hz",
        "constant_accel_60",
        "constant_accel_200",
        "constant_accel_300",
    ]);
}

#[test]
#[ignore = "issue 15 open: at 1.0 Hz the largest error is 4.55 deg, against the 4.0 deg a camera standing still would have had (every other seed's run is within it); docs/tracking.md"]
fn beyond_the_unit_the_camera_never_strays_further_than_standing_still() {
    // Graceful beyond capacity: never further from the target than a camera
    // left where it pointed at acquisition.
    for name in SINUSOIDS.iter().chain(&ACCELERATIONS) {
        let m = run(name, TrackingLaw::Mpc);
        assert!(
            m.max_error_deg <= m.standing_still_max_error_deg,
            "{name}: {m:#?}"
        );
    }
}

/// The MPC at least as long in the window as the tuned PID on each scenario.
fn the_mpc_is_at_least_as_long_in_the_window_on(names: &[&str]) {
    for name in names {
        let mpc = run(name, TrackingLaw::Mpc);
        let pid = run(name, TrackingLaw::Pid);
        assert!(
            mpc.in_window >= pid.in_window,
            "{name}: mpc {mpc:#?} pid {pid:#?}"
        );
    }
}

#[test]
#[ignore = "issue 15 open: the tuned PID is longer in the window at 0.7 Hz (98.7 against 97.8 %) and 105 deg/s^2 (78.4 against 67.6 %); the MPC is longer at 0.8 Hz (97.2 against 92.0 %), 0.9 Hz (90.3 against 31.8 %), 1.0 Hz (35.7 against 31.5 %) and 120 deg/s^2; docs/tracking.md"]
fn the_mpc_is_at_least_as_long_in_the_window_as_the_tuned_pid_on_every_shipped_scenario() {
    let every: Vec<&str> = SINUSOIDS.iter().chain(&ACCELERATIONS).copied().collect();
    the_mpc_is_at_least_as_long_in_the_window_on(&every);
}

#[test]
fn no_chatter_the_commanded_acceleration_stays_near_the_targets() {
    // The pursuit's rate-of-change term (mpc.pursuit.weight_input_rate):
    // measured 1540 against 1063 positions/s^2 at 0.7 Hz (1706 without it).
    for name in SINUSOIDS {
        let f: f64 = name["sinusoid_".len()..name.len() - 2]
            .parse()
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let m = run(name, TrackingLaw::Mpc);
        let target = sinusoid_rms_accel_pos_s2(f);
        assert!(
            m.rms_pursuit_input_pos_s2 <= 1.5 * target,
            "{name}: {} against {target}",
            m.rms_pursuit_input_pos_s2
        );
    }
}

#[test]
fn on_a_still_target_the_commands_stop_within_a_second_of_its_stop() {
    // The target moves 2 deg from 0.5 s to 1.0 s and then stands still.
    let m = run("still_target", TrackingLaw::Mpc);
    assert!(m.tracking_at_end && m.losses == 0, "{m:#?}");
    // Measured: the last pan command at 1.27 s (3.7 s with a hold rule that
    // asked for a standing head, docs/tracking.md).
    let last = last_command_s(&path("still_target"));
    assert!(
        last.is_some_and(|t| t <= 2.0),
        "last pan command at {last:?} s; {m:#?}"
    );
}

/// The time of the last pan speed command of a scenario's MPC run, seconds.
fn last_command_s(scenario_path: &Path) -> Option<f64> {
    let scenario = match TrackingScenario::load(scenario_path) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let dir = match tempfile::tempdir() {
        Ok(d) => d,
        Err(e) => panic!("{e}"),
    };
    let recording = dir.path().join("run.jsonl");
    if let Err(e) = simulate(&scenario, Some(&recording), None) {
        panic!("{e:#}");
    }
    let text = match std::fs::read_to_string(&recording) {
        Ok(t) => t,
        Err(e) => panic!("{e}"),
    };
    text.lines()
        .filter_map(|line| serde_json::from_str::<serde_json::Value>(line).ok())
        .filter(|v| v["kind"] == "cycle")
        .filter(|v| {
            v["commands"].as_array().is_some_and(|c| {
                c.iter()
                    .any(|c| c["kind"] == "velocity" && c["axis"] == "pan")
            })
        })
        .filter_map(|v| v["t_s"].as_f64())
        .next_back()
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
    // Lost once, on the dart (the hand-back is the loss), tracking again at the end.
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

/// Prints the figures of every shipped scenario on every plant, both laws
/// (`cargo test --test tests grid_report -- --ignored --nocapture`):
/// the tables of docs/tracking.md.
#[test]
#[ignore = "a report, not a check: prints the grid's figures"]
fn grid_report() {
    println!(
        "| scenario | plant | law | in window | saccades | losses | RMS error deg | largest deg | at end | RMS input pos/s^2 | commands/s |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for name in SINUSOIDS.iter().chain(&ACCELERATIONS) {
        for plant in GRID {
            for law in [TrackingLaw::Mpc, TrackingLaw::Pid] {
                let m = run_on(name, law, plant);
                println!(
                    "| {name} | {plant:?} | {} | {:.1} % | {} | {} | {:.3} | {:.2} | {} | {:.0} | {:.1} |",
                    if law == TrackingLaw::Mpc {
                        "mpc"
                    } else {
                        "pid"
                    },
                    100.0 * m.in_window,
                    m.saccades,
                    m.losses,
                    m.rms_pursuit_error_deg,
                    m.max_error_deg,
                    if m.tracking_at_end {
                        "tracking"
                    } else {
                        "FAILED"
                    },
                    m.rms_pursuit_input_pos_s2,
                    m.pursuit_commands_per_s
                );
            }
        }
    }
}

#[test]
fn every_held_out_scenario_loads_with_its_own_motion() {
    // config/tracking/suite/: `scripts/tracking-suite.py compare` runs them.
    let suite = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/tracking/suite");
    let mut motions = Vec::new();
    for entry in std::fs::read_dir(&suite).unwrap_or_else(|e| panic!("{e}")) {
        let path = entry.unwrap_or_else(|e| panic!("{e}")).path();
        let scenario = TrackingScenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert!(scenario.duration_s >= 8.0, "{}", path.display());
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}"));
        let file: toml::Table = text.parse().unwrap_or_else(|e| panic!("{e}"));
        let motion = file.get("target").cloned();
        assert!(!motions.contains(&motion), "{}: a copy", path.display());
        motions.push(motion);
    }
    assert_eq!(motions.len(), 11, "the suite's eleven scenarios");
}
