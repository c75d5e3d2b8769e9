//! Shared helpers: the binary, temporary files, the default configuration.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub const DEFAULT: &str = include_str!("../../config/default.toml");

pub fn binary() -> Command {
    Command::new(env!("CARGO_BIN_EXE_chameleon"))
}

/// The default configuration with `from` replaced by `to` (which must occur).
pub fn default_with(from: &str, to: &str) -> String {
    assert!(DEFAULT.contains(from), "the default has no {from:?}");
    DEFAULT.replacen(from, to, 1)
}

/// The default configuration with the base-speed pursuit on, withstanding
/// `target_accel_max_pos_s2` (`mpc.pursuit.base_speed_target_accel_max_pos_s2`).
pub fn default_with_base_speed_pursuit(target_accel_max_pos_s2: f64) -> String {
    default_with(
        "base_speed_target_accel_max_pos_s2 = 0.0\n",
        &format!("base_speed_target_accel_max_pos_s2 = {target_accel_max_pos_s2:?}\n"),
    )
}

pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("the temporary directory is writable");
    path
}

pub fn text(output: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// 1-based line of the first occurrence of `needle` in `text`.
pub fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .map(|i| i + 1)
        .unwrap_or_else(|| panic!("{needle:?} not found"))
}

/// The `cycle` lines of a recording: what the head did, without the header
/// (which names the configuration file and the seed, so two runs from
/// different files or seeds always differ there).
pub fn cycles(recording: &[u8]) -> Vec<&str> {
    let text = std::str::from_utf8(recording).expect("a recording is UTF-8");
    text.lines()
        .filter(|line| line.starts_with("{\"kind\":\"cycle\""))
        .collect()
}

/// Takes `child`'s stderr and reads it on a thread until it ends; returns once
/// a line containing `needle` has been read (true) or `within` has passed
/// (false), with the thread that hands back everything read.
pub fn wait_for_stderr_line(
    child: &mut std::process::Child,
    needle: &'static str,
    within: std::time::Duration,
) -> (bool, std::thread::JoinHandle<String>) {
    use std::io::BufRead;
    let pipe = child.stderr.take().expect("stderr is piped");
    let (seen_tx, seen_rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut lines = String::new();
        for line in std::io::BufReader::new(pipe).lines() {
            let Ok(line) = line else { break };
            if line.contains(needle) {
                let _ = seen_tx.send(());
            }
            lines.push_str(&line);
            lines.push('\n');
        }
        lines
    });
    (seen_rx.recv_timeout(within).is_ok(), reader)
}
