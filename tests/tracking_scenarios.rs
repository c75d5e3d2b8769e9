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

const ACCELERATIONS: [&str; 6] = [
    "constant_accel_60",
    "constant_accel_105",
    "constant_accel_120",
    "constant_accel_150",
    "constant_accel_200",
    "constant_accel_300",
];

#[test]
fn no_shipped_scenario_loses_the_target_and_it_stays_in_view() {
    let sinusoids = [
        "sinusoid_0.7hz",
        "sinusoid_0.8hz",
        "sinusoid_0.9hz",
        "sinusoid_1.0hz",
    ];
    for name in sinusoids.iter().chain(&ACCELERATIONS) {
        let m = run(name, TrackingLaw::Mpc);
        assert!(m.tracking_at_end && m.handed_back == 0, "{name}: {m:#?}");
        assert!(m.in_view > 0.99, "{name}: {m:#?}");
    }
}

#[test]
fn at_0_7_and_0_8_hz_pursuit_holds_the_target_after_the_start() {
    // Saccades only in the first second, the start-up transient (the target
    // starts at its top speed, the head at rest); pursuit alone after it.
    for name in ["sinusoid_0.7hz", "sinusoid_0.8hz"] {
        let m = run(name, TrackingLaw::Mpc);
        assert!(m.in_window > 0.9, "{name}: {m:#?}");
        assert!(
            m.saccade_starts_s.iter().all(|&t| t < 1.0),
            "{name}: {m:#?}"
        );
    }
}

#[test]
fn constant_accelerations_to_120_deg_s2_are_held_by_pursuit_alone() {
    for name in &ACCELERATIONS[..3] {
        let m = run(name, TrackingLaw::Mpc);
        assert_eq!(m.saccades, 0, "{name}: {m:#?}");
        assert!(m.in_window > 0.99, "{name}: {m:#?}");
    }
}

#[test]
fn a_0_7_hz_sinusoid_stays_in_the_window_and_the_mpc_beats_the_pid_there() {
    let mpc = run("sinusoid_0.7hz", TrackingLaw::Mpc);
    let pid = run("sinusoid_0.7hz", TrackingLaw::Pid);
    assert!(mpc.in_window > 0.9, "{mpc:#?}");
    assert!(mpc.tracking_at_end && mpc.handed_back == 0, "{mpc:#?}");
    assert!(mpc.in_window > pid.in_window, "mpc {mpc:#?} pid {pid:#?}");
    assert!(
        mpc.rms_pursuit_error_deg < pid.rms_pursuit_error_deg,
        "mpc {mpc:#?} pid {pid:#?}"
    );
}

#[test]
fn constant_accelerations_up_to_300_deg_s2_are_never_lost_and_the_mpc_holds_them_better() {
    // The seed lost the target above 150 deg/s^2 (7.3).
    for name in ACCELERATIONS {
        let mpc = run(name, TrackingLaw::Mpc);
        let pid = run(name, TrackingLaw::Pid);
        assert!(
            mpc.tracking_at_end && mpc.handed_back == 0,
            "{name}: {mpc:#?}"
        );
        assert!(mpc.in_view > 0.99, "{name}: {mpc:#?}");
        assert!(
            mpc.in_window > pid.in_window,
            "{name}: mpc {mpc:#?} pid {pid:#?}"
        );
        assert!(
            mpc.max_error_deg < pid.max_error_deg,
            "{name}: mpc {mpc:#?} pid {pid:#?}"
        );
    }
}
