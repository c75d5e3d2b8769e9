//! Tracking scenarios through the real driver session and the byte-level
//! emulator in virtual time (`ptu.link = "emulator"`): deterministic, and the
//! binary protocol against ASCII (issue 9).

use std::path::Path;

use chameleon::config::{PtuPort, PtuProtocol};
use chameleon::replay::cli::{SideReport, simulate};
use chameleon::replay::scenario::TrackingScenario;

use crate::support::{binary, cycles, text, write};

/// A shipped scenario with every side on the emulator in virtual time,
/// speaking `protocol`.
fn scenario(name: &str, protocol: PtuProtocol) -> TrackingScenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/tracking")
        .join(format!("{name}.toml"));
    let mut scenario = match TrackingScenario::load(&path) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    for side in &mut scenario.config.sides {
        side.ptu.port = PtuPort::VirtualEmulator;
        side.ptu.protocol = protocol;
    }
    scenario
}

fn run(name: &str, protocol: PtuProtocol) -> SideReport {
    match simulate(&scenario(name, protocol), None, None) {
        Ok(report) => report.sides[0].clone(),
        Err(e) => panic!("{name}: {e:#}"),
    }
}

#[test]
fn same_scenario_and_seed_same_recording_through_the_emulator() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    // The key as a scenario file writes it, through the command line.
    let scenario = write(
        dir.path(),
        "s.toml",
        &format!(
            "base_config = {:?}\nduration_s = 3.0\nseed = 3\n\
             [target.pan]\nkind = \"sinusoid\"\ncentre_deg = 44.0\namplitude_deg = 4.0\nfrequency_hz = 0.7\n\
             [target.tilt]\nkind = \"constant\"\ndeg = 0.0\n\
             [config]\nside.right.ptu.link = \"emulator\"\n",
            Path::new(env!("CARGO_MANIFEST_DIR")).join("config/default.toml")
        ),
    );
    let model = write(
        dir.path(),
        "model.toml",
        &std::fs::read_to_string(&scenario)
            .expect("just written")
            .replace("link = \"emulator\"", "link = \"model\""),
    );
    let mut recordings = Vec::new();
    for (run, file) in [("a", &scenario), ("b", &scenario), ("model", &model)] {
        let record = dir.path().join(format!("{run}.jsonl"));
        let output = binary()
            .args(["sim", "--json", "--scenario"])
            .arg(file)
            .arg("--record")
            .arg(&record)
            .output()
            .expect("the binary runs");
        let (stdout, stderr) = text(&output);
        assert!(output.status.success(), "{stdout}\n{stderr}");
        assert!(
            stdout.contains("\"commands_per_s\""),
            "the link's rates are reported: {stdout}"
        );
        recordings.push(std::fs::read(&record).expect("the recording exists"));
    }
    assert!(
        recordings[0].len() > 20_000,
        "a real recording: {} bytes",
        recordings[0].len()
    );
    // The cycles, not the files: the header names the scenario file.
    let (a, b, model) = (
        cycles(&recordings[0]),
        cycles(&recordings[1]),
        cycles(&recordings[2]),
    );
    assert!(a.len() > 80, "a real run: {} cycles", a.len());
    assert!(a == b, "two runs through the emulator differ");
    // The key took effect: the emulated unit's timing is not the model's.
    assert!(a != model, "the emulator run is the model run");
}

#[test]
fn through_the_emulator_binary_tracks_better_than_ascii() {
    let ascii = run("constant_accel_60", PtuProtocol::Ascii);
    let binary = run("constant_accel_60", PtuProtocol::Binary);
    // The control rate: binary's budget is three times ASCII's.
    assert!(
        binary.link.commands_per_s > 1.5 * ascii.link.commands_per_s,
        "binary {:?}, ascii {:?}",
        binary.link,
        ascii.link
    );
    assert!(
        binary.metrics.in_window > ascii.metrics.in_window + 0.2,
        "in window: binary {}, ascii {}",
        binary.metrics.in_window,
        ascii.metrics.in_window
    );
    // Binary pursues (ASCII never settles into pursuit on this run) and its
    // largest error is smaller.
    assert!(
        binary.metrics.rms_pursuit_error_deg > 0.0,
        "{:#?}",
        binary.metrics
    );
    assert!(
        binary.metrics.max_error_deg < ascii.metrics.max_error_deg,
        "largest error: binary {}, ascii {}",
        binary.metrics.max_error_deg,
        ascii.metrics.max_error_deg
    );
    assert_eq!(binary.metrics.handed_back, 0, "{:#?}", binary.metrics);
}

const SHIPPED: [&str; 10] = [
    "sinusoid_0.7hz",
    "sinusoid_0.8hz",
    "sinusoid_0.9hz",
    "sinusoid_1.0hz",
    "constant_accel_60",
    "constant_accel_105",
    "constant_accel_120",
    "constant_accel_150",
    "constant_accel_200",
    "constant_accel_300",
];

/// The README's table, and its claim that binary beats ASCII on every shipped
/// scenario (more commands a second, the target longer in the window):
/// `cargo test --test tests ptu_protocol_table -- --ignored --nocapture`.
#[test]
#[ignore = "prints and checks the README's ASCII/binary table (all shipped scenarios, about a minute)"]
fn ptu_protocol_table() {
    println!(
        "| scenario | ASCII commands/s | ASCII RMS pursuit | ASCII outside window | ASCII losses / hand-backs | binary commands/s | binary RMS pursuit | binary outside window | binary losses / hand-backs |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for name in SHIPPED {
        let title = scenario(name, PtuProtocol::Ascii).name;
        let mut row = format!("| {title} |");
        let mut figures = Vec::new();
        for protocol in [PtuProtocol::Ascii, PtuProtocol::Binary] {
            let side = run(name, protocol);
            figures.push((side.link.commands_per_s, side.metrics.in_window));
            let m = &side.metrics;
            // No pursuit cycle at all: there is no pursuit error to give.
            let rms = if m.rms_pursuit_error_deg > 0.0 {
                format!("{:.2} deg", m.rms_pursuit_error_deg)
            } else {
                "no pursuit".to_string()
            };
            row += &format!(
                " {:.1} | {rms} | {:.1} % | {} / {} |",
                side.link.commands_per_s,
                100.0 * (1.0 - m.in_window),
                m.losses,
                m.handed_back
            );
        }
        println!("{row}");
        let [(ascii_rate, ascii_in), (binary_rate, binary_in)] = figures[..] else {
            unreachable!("two protocols")
        };
        assert!(binary_rate > ascii_rate, "{name}: commands/s {row}");
        assert!(binary_in > ascii_in, "{name}: in window {row}");
    }
}

#[test]
fn sim_set_puts_a_key_over_the_scenario_and_a_bad_one_is_named() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let scenario = write(
        dir.path(),
        "s.toml",
        "duration_s = 1.0\ncontroller = \"mpc\"\n\
         [target.pan]\nkind = \"constant\"\ndeg = 44.0\n\
         [target.tilt]\nkind = \"constant\"\ndeg = 0.0\n",
    );
    let sim = |settings: &[&str]| {
        let mut command = binary();
        command.args(["sim", "--json", "--scenario"]).arg(&scenario);
        for s in settings {
            command.args(["--set", s]);
        }
        command.output().expect("the binary runs")
    };
    // The baseline through --set, over the scenario's `controller`.
    let output = sim(&["control.law=\"pid\"", "control.pid.kp_per_s=6"]);
    let (stdout, stderr) = text(&output);
    assert!(output.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("\"controller\": \"pid\""), "{stdout}");
    // Not TOML, and a value the configuration refuses: exit 2, the key named.
    for (bad, says) in [
        ("control.pid.kp_per_s=abc", "not a TOML value"),
        (
            "control.pid.kp_per_s=-1",
            "expected a number from 0 to 1000",
        ),
        ("control.pid", "KEY=VALUE"),
    ] {
        let output = sim(&[bad]);
        let (_, stderr) = text(&output);
        assert_eq!(output.status.code(), Some(2), "{bad}: {stderr}");
        assert!(stderr.contains(says), "{bad}: {stderr}");
        if bad.contains('=') {
            assert!(stderr.contains("control.pid.kp_per_s"), "{bad}: {stderr}");
        }
    }
}
