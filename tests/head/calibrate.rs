//! `chameleon calibrate` on a side whose unit is on a serial device: the real driver
//! session over the tty layer to an emulated PTU-D46 on a pty (`chameleon ptu-emulator`,
//! a separate process, as on a bench), the simulated camera rendered at the poses the
//! unit reports. The fit must recover the simulated camera's known rotation on its unit;
//! a unit that is not there, or does not match the configuration, is an error naming
//! the port, never a panic.

use std::path::Path;

use crate::head::hardware::EmulatedUnit;
use crate::support::{DEFAULT, binary, text, write};

/// The simulated camera's rotation on its unit (roll, pitch, yaw), unknown to the
/// configuration.
const TRUTH_DEG: [f64; 3] = [2.0, -1.5, 2.5];

/// The default configuration with the right side's unit on `port` (`pan_max_pos` as
/// given) and a 90-degree camera with a distorted lens, rotated on its unit by
/// `TRUTH_DEG`.
fn config(port: &Path, pan_max_pos: i32) -> String {
    let mut text = DEFAULT.to_string();
    for (from, to) in [
        (
            "fx_px = 439.6\nfy_px = 439.6\ncx_px = 159.5\ncy_px = 119.5\n",
            "fx_px = 160.0\nfy_px = 161.0\ncx_px = 161.0\ncy_px = 118.5\n".to_string(),
        ),
        ("k1 = 0.0\nk2 = 0.0\n", "k1 = -0.2\nk2 = 0.04\n".to_string()),
        (
            "# roll_deg = 0.0\n# pitch_deg = 0.0\n# yaw_deg = 0.0\n",
            format!(
                "sim_roll_deg = {}\nsim_pitch_deg = {}\nsim_yaw_deg = {}\n",
                TRUTH_DEG[0], TRUTH_DEG[1], TRUTH_DEG[2]
            ),
        ),
        ("port = \"sim\"", format!("port = \"{}\"", port.display())),
        ("pan_max_pos = 3090", format!("pan_max_pos = {pan_max_pos}")),
    ] {
        assert!(text.contains(from), "the default has no {from:?}");
        text = text.replacen(from, &to, 1);
    }
    text
}

fn calibrate(config: &Path) -> std::process::Output {
    binary()
        .args(["calibrate", "--side", "right", "--json", "--config"])
        .arg(config)
        .output()
        .expect("the binary runs")
}

#[test]
fn calibrate_drives_a_unit_on_a_serial_port_and_recovers_the_cameras_rotation() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let port = dir.path().join("right-ptu");
    let _unit = EmulatedUnit::start(&port);
    let config = write(dir.path(), "head.toml", &config(&port, 3090));
    let output = calibrate(&config);
    let (stdout, stderr) = text(&output);
    assert!(output.status.success(), "{stdout}\n{stderr}");
    let result: serde_json::Value = serde_json::from_str(&stdout).expect("JSON on stdout");
    let value = |name: &str| {
        result["parameters"][name]["value"]
            .as_f64()
            .unwrap_or_else(|| panic!("no {name} in {result}"))
    };
    for (name, truth) in ["roll_deg", "pitch_deg", "yaw_deg"].iter().zip(TRUTH_DEG) {
        let found = value(name);
        assert!(
            (found - truth).abs() < 0.05,
            "{name}: {found}, truth {truth}"
        );
    }
    for (name, truth) in [("fx_px", 160.0), ("fy_px", 161.0)] {
        let found = value(name);
        assert!((found / truth - 1.0).abs() < 0.005, "{name}: {found}");
    }
    for (name, truth) in [("cx_px", 161.0), ("cy_px", 118.5)] {
        let found = value(name);
        assert!((found - truth).abs() < 2.0, "{name}: {found}");
    }
    let median = result["median_px"].as_f64().expect("a median");
    assert!(median < 0.1, "median {median} px");
    let toml = result["toml"].as_str().expect("the TOML to paste");
    assert!(toml.contains("roll_deg"), "{toml}");
}

#[test]
fn calibrate_with_no_unit_on_the_port_names_the_port() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let port = dir.path().join("right-ptu");
    let config = write(dir.path(), "head.toml", &config(&port, 3090));
    let output = calibrate(&config);
    let (stdout, stderr) = text(&output);
    assert_eq!(output.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(
        stderr.contains(&format!("side.right.ptu.port {}", port.display())),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn calibrate_on_a_unit_that_does_not_match_the_configuration_names_the_port_and_the_key() {
    // The configuration gives the unit more pan than it has: the driver refuses the
    // unit before anything moves.
    let dir = tempfile::tempdir().expect("a temporary directory");
    let port = dir.path().join("right-ptu");
    let _unit = EmulatedUnit::start(&port);
    let config = write(dir.path(), "head.toml", &config(&port, 3500));
    let output = calibrate(&config);
    let (stdout, stderr) = text(&output);
    assert_eq!(output.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(
        stderr.contains(&port.display().to_string()) && stderr.contains("lie outside the unit's"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
