//! `head.backend = "hardware"`: the real head's graph, driven here by
//! emulated units on ptys (`chameleon ptu-emulator`, separate processes, as a
//! bench would run them) and recorded cameras. It holds no simulated world:
//! the run says so, and no cycle of its recording carries simulation truth.

use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use crate::support::{DEFAULT, binary, cycles, text, write};

/// An emulated unit on a pty, its path a symlink at `link`; killed on drop.
pub(crate) struct EmulatedUnit {
    pub(crate) child: Child,
}

impl EmulatedUnit {
    pub(crate) fn start(link: &Path) -> EmulatedUnit {
        EmulatedUnit::start_homing(link, 0.3)
    }

    /// A unit whose homing (at power-up, on `R` and after the power cycle
    /// SIGUSR1 makes) takes `homing_s`.
    pub(crate) fn start_homing(link: &Path, homing_s: f64) -> EmulatedUnit {
        let child = binary()
            .args([
                "ptu-emulator",
                "--homing-s",
                &homing_s.to_string(),
                "--link",
            ])
            .arg(link)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("the emulator starts");
        let unit = EmulatedUnit { child };
        let start = Instant::now();
        while !link.exists() {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "no pty at {}",
                link.display()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        unit
    }
}

impl Drop for EmulatedUnit {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Frames of both sides from a short simulated run (`--record-frames`).
fn recorded_frames(dir: &Path) -> PathBuf {
    let frames = dir.join("frames");
    let output = binary()
        .args(["run", "--duration", "8", "--record-frames"])
        .arg(&frames)
        .output()
        .expect("the binary runs");
    let (stdout, stderr) = text(&output);
    assert!(output.status.success(), "{stdout}\n{stderr}");
    frames
}

/// `text` with the first `from` after the line `table` replaced by `to`.
fn replace_in_table(text: &str, table: &str, from: &str, to: &str) -> String {
    let start = text
        .find(&format!("\n{table}\n"))
        .unwrap_or_else(|| panic!("no {table}"));
    let at = start
        + text[start..]
            .find(from)
            .unwrap_or_else(|| panic!("no {from:?} in {table}"));
    format!("{}{to}{}", &text[..at], &text[at + from.len()..])
}

/// The default configuration on the real head: every side's unit on `ports`
/// and camera replaying `frames/NAME`.
fn hardware_config(frames: &Path, ports: &[(&str, PathBuf)]) -> String {
    let mut config = DEFAULT.replacen("backend = \"sim\"", "backend = \"hardware\"", 1);
    for (side, port) in ports {
        config = replace_in_table(
            &config,
            &format!("[side.{side}.camera]"),
            "source = \"sim\"",
            &format!(
                "source = \"recorded\"\nrecorded_dir = {:?}",
                frames.join(side).display().to_string()
            ),
        );
        config = replace_in_table(
            &config,
            &format!("[side.{side}.ptu]"),
            "port = \"sim\"",
            &format!("port = {:?}", port.display().to_string()),
        );
    }
    config
}

#[test]
fn the_hardware_backend_runs_the_head_with_no_simulated_world() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let frames = recorded_frames(dir.path());
    let ports: Vec<(&str, PathBuf)> = ["right", "left"]
        .into_iter()
        .map(|side| (side, dir.path().join(format!("{side}.tty"))))
        .collect();
    let _units: Vec<EmulatedUnit> = ports.iter().map(|(_, p)| EmulatedUnit::start(p)).collect();
    let config = write(
        dir.path(),
        "hardware.toml",
        &hardware_config(&frames, &ports),
    );
    let record = dir.path().join("run.jsonl");
    let output = binary()
        .args(["run", "--duration", "6", "--config"])
        .arg(&config)
        .arg("--record")
        .arg(&record)
        .output()
        .expect("the binary runs");
    let (stdout, stderr) = text(&output);
    assert!(output.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("world: none (hardware backends)"),
        "the graph holds no simulated world: {stdout}"
    );
    assert!(!stdout.contains("NOT halted"), "{stdout}");
    let recording = std::fs::read(&record).expect("the recording exists");
    let header = std::str::from_utf8(&recording)
        .ok()
        .and_then(|text| text.lines().next())
        .unwrap_or_default();
    assert!(
        header.starts_with("{\"kind\":\"header\"") && header.contains("\"time\":\"wall\""),
        "a wall-clock run: {header}"
    );
    let cycles = cycles(&recording);
    assert!(
        cycles.len() > 30,
        "the head cycled: {} cycles",
        cycles.len()
    );
    // Nothing simulated reached the recording: no truth in any cycle.
    assert!(
        cycles.iter().all(|c| c.contains("\"truth\":null")),
        "a cycle with simulation truth"
    );
    // The units answered: the head saw them available.
    assert!(
        cycles.iter().any(|c| c.contains("\"available\":true")),
        "the emulated units never answered"
    );
}

#[test]
fn the_hardware_backend_refuses_simulated_parts_with_their_positions() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let config = write(
        dir.path(),
        "hardware.toml",
        &DEFAULT.replacen("backend = \"sim\"", "backend = \"hardware\"", 1),
    );
    let output = binary()
        .arg("check-config")
        .arg(&config)
        .output()
        .expect("the binary runs");
    let (stdout, stderr) = text(&output);
    assert_eq!(output.status.code(), Some(2), "{stdout}\n{stderr}");
    let all = format!("{stdout}{stderr}");
    for key in [
        "side.right.ptu.port",
        "side.right.camera.source",
        "side.left.ptu.port",
        "side.left.camera.source",
    ] {
        assert!(all.contains(key), "{key} is not named: {all}");
    }
}
