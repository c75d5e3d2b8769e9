//! The seed's tracking experiments (thesis 7.3, Fig. 7.5 and 7.6) replayed
//! through the whole pipeline of the simulated head: rendered frames, vision,
//! the tracking controller, the PTU model. The scenarios are the files shipped
//! in `config/tracking/`; each runs with the MPC tables and with the PID
//! baseline.

use std::path::Path;

use chameleon::config::TrackingLaw;
use chameleon::replay::cli::{SimReport, simulate};
use chameleon::replay::metrics::TrackingMetrics;
use chameleon::replay::scenario::TrackingScenario;

fn run(name: &str, law: TrackingLaw) -> TrackingMetrics {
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

const SINUSOIDS: [&str; 4] = [
    "sinusoid_0.7hz",
    "sinusoid_0.8hz",
    "sinusoid_0.9hz",
    "sinusoid_1.0hz",
];
const ACCELERATIONS: [&str; 6] = [
    "constant_accel_60",
    "constant_accel_105",
    "constant_accel_120",
    "constant_accel_150",
    "constant_accel_200",
    "constant_accel_300",
];

#[test]
fn below_1_hz_pursuit_alone_keeps_the_target_in_the_window() {
    for name in &SINUSOIDS[..3] {
        let m = run(name, TrackingLaw::Mpc);
        assert_eq!(m.saccades, 0, "{name}: {m:#?}");
        assert!(m.in_window > 0.95, "{name}: {m:#?}");
        assert!(m.tracking_at_end && m.handed_back == 0, "{name}: {m:#?}");
    }
}

#[test]
fn at_1_hz_saccades_fire_at_the_direction_changes_and_bring_it_back() {
    let m = run("sinusoid_1.0hz", TrackingLaw::Mpc);
    assert!(m.saccades >= 2, "{m:#?}");
    // The target's direction changes at t = (k + 1/2) / 2 s (a sine at 1 Hz
    // turns at its peaks); every saccade starts within 0.2 s of one.
    for t in &m.saccade_starts_s {
        let turn = ((t - 0.25) * 2.0).round() / 2.0 + 0.25;
        assert!(
            (t - turn).abs() < 0.2,
            "saccade at {t} s, turn at {turn} s: {m:#?}"
        );
    }
    assert!(m.tracking_at_end && m.handed_back == 0, "{m:#?}");
    assert!(m.in_view > 0.99, "{m:#?}");
}

#[test]
fn under_constant_acceleration_saccades_grow_more_frequent_and_none_is_lost() {
    let mut per_second = Vec::new();
    for name in ACCELERATIONS {
        let m = run(name, TrackingLaw::Mpc);
        assert!(m.tracking_at_end && m.handed_back == 0, "{name}: {m:#?}");
        per_second.push(m.saccades as f64 / m.tracked_s.max(1e-9));
    }
    for pair in per_second[..4].windows(2) {
        assert!(pair[1] >= pair[0], "saccades per second {per_second:?}");
    }
    assert!(
        per_second[3] > per_second[0],
        "saccades per second {per_second:?}"
    );
}

#[test]
fn the_mpc_tables_are_no_worse_than_the_pid_baseline_and_better_at_the_hardest() {
    let mut better_at_hardest = 0;
    for name in SINUSOIDS.iter().chain(&ACCELERATIONS) {
        let mpc = run(name, TrackingLaw::Mpc);
        let pid = run(name, TrackingLaw::Pid);
        let outside = |m: &TrackingMetrics| 1.0 - m.in_window;
        assert!(
            mpc.rms_pursuit_error_deg <= pid.rms_pursuit_error_deg * 1.05 + 0.01,
            "{name}: RMS mpc {} pid {}",
            mpc.rms_pursuit_error_deg,
            pid.rms_pursuit_error_deg
        );
        assert!(
            outside(&mpc) <= outside(&pid) + 0.01,
            "{name}: outside the window mpc {} pid {}",
            outside(&mpc),
            outside(&pid)
        );
        let hardest = matches!(
            *name,
            "sinusoid_1.0hz" | "constant_accel_150" | "constant_accel_300"
        );
        if hardest && outside(&mpc) < 0.5 * outside(&pid) {
            better_at_hardest += 1;
        }
    }
    assert_eq!(
        better_at_hardest, 3,
        "the MPC halves the time outside the window at the hardest"
    );
}
