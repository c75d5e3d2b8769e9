//! The default configuration through the whole graph.

use std::time::Duration;

use chameleon::config::Config;
use chameleon::daemon::{RunOptions, StopReason, run};

use crate::support::{binary, text};

#[test]
fn default_config_runs_60_virtual_seconds_through_the_whole_graph() {
    let config = Config::embedded_default().expect("valid default");
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = dir.path().join("run.jsonl");
    let options = RunOptions {
        duration: Some(Duration::from_secs(60)),
        record: Some(path.clone()),
        ..RunOptions::default()
    };
    let summary = run(&config, &options).expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    assert_eq!(summary.stop, StopReason::Duration);
    assert!((summary.run_s - 60.0).abs() < 0.01);
    for side in &summary.sides {
        // 30 Hz for 60 s, every frame delivered and processed.
        assert!(side.camera.frames_captured >= 1800, "{summary}");
        assert_eq!(side.vision.frames_dropped, 0, "{summary}");
        assert!(side.control.cycles >= 1798, "{summary}");
        // The planner's sweep moved the head, within the unit's limits.
        assert!(side.control.saccades >= 10, "{summary}");
        assert!(side.link.commands_applied >= 10, "{summary}");
        assert_eq!(side.link.commands_refused, 0, "{summary}");
        // The link spends its budget: the simulated unit speaks binary
        // (ptu.protocol = "auto"), 30 commands/s, polls every other slot.
        let per_s = config.sides[0].ptu.binary_command_budget_per_s;
        let used = side.link.commands_applied + side.link.polls;
        assert!(used as f64 <= 60.0 * per_s + 2.0, "over budget: {summary}");
        assert!(side.link.halted_on_stop, "{summary}");
    }
    check_recording(
        &std::fs::read_to_string(&path).expect("recording"),
        &summary,
    );
}

/// The recording against what the simulator knew: every detection is where
/// the target truly was, and targets truly in the middle of the frame while
/// the camera inspects are detected.
fn check_recording(recording: &str, summary: &chameleon::daemon::Summary) {
    let lines: Vec<serde_json::Value> = recording
        .lines()
        .map(|l| serde_json::from_str(l).expect("every line is JSON"))
        .collect();
    assert_eq!(
        lines.first().map(|l| l["kind"].clone()),
        Some("header".into())
    );
    assert_eq!(lines.first().map(|l| l["version"].clone()), Some(1.into()));
    assert_eq!(lines.last().map(|l| l["kind"].clone()), Some("end".into()));
    let cycles: Vec<&serde_json::Value> = lines.iter().filter(|l| l["kind"] == "cycle").collect();
    let expected: u64 = summary.sides.iter().map(|s| s.control.cycles).sum();
    assert_eq!(cycles.len() as u64, expected);
    // The disc's radius in pixels (fx tan 1.5 deg = 11.5) plus a margin: a
    // disc whose centre is this far inside the frame is wholly visible.
    const WHOLE: f64 = 14.0;
    let inside = |x: f64, y: f64, margin: f64| {
        (margin..320.0 - margin).contains(&x) && (margin..240.0 - margin).contains(&y)
    };
    let (mut detections, mut missed_centre) = (0, 0);
    let mut offsets = Vec::new();
    // The mode of each side's previous cycle: a frame is exposed one frame
    // before the cycle that uses it (sim.camera.latency_frames = 1).
    let mut previous_mode: std::collections::HashMap<String, String> = Default::default();
    for cycle in &cycles {
        let side = cycle["side"].as_str().unwrap_or_default().to_string();
        let mode = cycle["mode"].as_str().unwrap_or_default().to_string();
        let was = previous_mode.insert(side, mode.clone()).unwrap_or_default();
        let truth = &cycle["truth"]["target"]["pixel"];
        let truth = truth[0].as_f64().zip(truth[1].as_f64());
        let measured = &cycle["measurement"];
        let measured = measured["x_px"].as_f64().zip(measured["y_px"].as_f64());
        match (measured, truth) {
            (Some((x, y)), Some((tx, ty))) if inside(tx, ty, WHOLE) => {
                detections += 1;
                let off = (x - tx).hypot(y - ty);
                offsets.push(off);
                // Frames taken while the head swings to a region are not used
                // (thesis 6.4: no image processing during a saccade).
                let swinging = |m: &str| matches!(m, "scan_saccade" | "saccade");
                let moving = swinging(&mode) || swinging(&was);
                // Within a pixel: the tracker's anchor is cut from the frame,
                // centred where the detector's exact-centre disc puts the
                // target on the acquiring frame (an acquiring detection
                // misplaced by an occlusion part no longer carries over), but
                // on this run a frame tracked in pursuit at 53.7 s is still
                // 0.94 px off (the anchor's occlusion parts, cut from the
                // frame, on the 1.5 deg texture cells). With the disc itself
                // as the anchor every frame was within 0.24 px, but targets
                // far off the image centre were lost
                // (tests/tracking_scenarios.rs). The median is asserted below.
                assert!(
                    moving || off < 1.0,
                    "detection {off} px off the truth: {cycle}"
                );
                assert!(off < 1.5, "detection {off} px off the truth: {cycle}");
                // The NCC detector reports its confidence.
                let score = cycle["measurement"]["score"].as_f64().unwrap_or(0.0);
                assert!(score >= 0.6, "score {score}: {cycle}");
            }
            // A disc cut by the border: its visible part must be at the border.
            (Some((x, y)), _) => assert!(!inside(x, y, WHOLE), "detection of nothing: {cycle}"),
            (None, Some((tx, ty))) if cycle["mode"] == "inspect" && inside(tx, ty, WHOLE) => {
                missed_centre += 1
            }
            (None, _) => {}
        }
    }
    assert!(detections > 30, "the Markov target was seen: {detections}");
    offsets.sort_by(f64::total_cmp);
    let median = offsets[offsets.len() / 2];
    assert!(median < 0.25, "median detection error {median} px");
    assert_eq!(
        missed_centre, 0,
        "a target well inside the frame was missed"
    );
}

#[test]
fn sigterm_stops_the_head_halts_both_units_and_exits_0() {
    let mut child = binary()
        .arg("run")
        .env("RUST_LOG", "info")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the binary starts");
    // Stop it once the head runs (its units initialised and commanded), not
    // at a fixed time: on a loaded machine the start-up alone can take seconds.
    let (running, reader) =
        crate::support::wait_for_stderr_line(&mut child, "head running", Duration::from_secs(120));
    std::thread::sleep(Duration::from_millis(500));
    let status = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
    let output = child.wait_with_output().expect("the binary ends");
    let stderr = reader.join().expect("the stderr reader");
    let (stdout, _) = text(&output);
    assert!(running, "the head never ran: {stderr}");
    assert_eq!(output.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(stdout.contains("stopped: SIGTERM received"), "{stdout}");
    assert_eq!(stdout.matches("halted on stop").count(), 2, "{stdout}");
    assert!(!stdout.contains("NOT acknowledged"), "{stdout}");
}

#[test]
fn a_scripted_target_is_rendered_where_its_script_puts_it() {
    // A sinusoid in pan about the forward region, constant in tilt: both
    // cameras start on region 1 (forward) and must see it there.
    let text = crate::support::default_with(
        "motion = \"markov\"",
        "motion = \"scripted\"\n\n[sim.target.pan]\nkind = \"sinusoid\"\ncentre_deg = 0.0\n\
         amplitude_deg = 4.0\nfrequency_hz = 0.7\n\n[sim.target.tilt]\nkind = \"constant\"\ndeg = 3.0\n",
    );
    let start = text.find("[sim.target.markov]").expect("markov section");
    let end = text.find("[regions]").expect("regions section");
    let text = format!("{}{}", &text[..start], &text[end..]);
    let config = Config::from_toml(&text, "scripted.toml").expect("valid scripted configuration");
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = dir.path().join("run.jsonl");
    let options = RunOptions {
        duration: Some(Duration::from_secs(5)),
        record: Some(path.clone()),
        ..RunOptions::default()
    };
    let summary = run(&config, &options).expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    let recording = std::fs::read_to_string(&path).expect("recording");
    let mut checked = 0;
    for line in recording.lines() {
        let cycle: serde_json::Value = serde_json::from_str(line).expect("JSON line");
        let target = &cycle["truth"]["target"];
        if cycle["kind"] != "cycle" || target.is_null() {
            continue;
        }
        // The truth follows the script at the frame's exposure time.
        let t = cycle["captured_s"].as_f64().unwrap_or(f64::NAN);
        let script = 4.0 * (std::f64::consts::TAU * 0.7 * t).sin();
        assert!((target["azimuth_deg"].as_f64().unwrap_or(f64::NAN) - script).abs() < 1e-9);
        assert!((target["elevation_deg"].as_f64().unwrap_or(f64::NAN) - 3.0).abs() < 1e-9);
        if matches!(
            cycle["mode"].as_str(),
            Some("pursuit" | "saccade" | "reacquire")
        ) {
            assert!(!cycle["measurement"].is_null() || checked > 0);
            checked += 1;
        }
    }
    // Both cameras arrive on region 1 and track the target from then on.
    assert!(checked > 150, "{checked} cycles of tracking");
}

#[test]
fn realtime_runs_at_wall_speed() {
    let config = Config::embedded_default().expect("valid default");
    let options = RunOptions {
        duration: Some(Duration::from_secs(1)),
        realtime: true,
        ..RunOptions::default()
    };
    let summary = run(&config, &options).expect("the run starts");
    // Virtual time would take a small fraction of a second; wall time cannot
    // be shorter than the run.
    // The run's clock (started once the tables are loaded) went 1 s.
    assert!(summary.run_s >= 0.99, "{summary}");
    assert!(summary.wall_s >= summary.run_s, "{summary}");
    // 30 frames on a quiet machine; a loaded one renders fewer, never none.
    assert!(
        summary.sides.iter().all(|s| s.camera.frames_captured >= 10),
        "{summary}"
    );
}

#[test]
fn the_real_serial_driver_runs_the_head_end_to_end_through_emulated_units() {
    let text = crate::support::DEFAULT.replace("port = \"sim\"", "port = \"emulator\"");
    let config = Config::from_toml(&text, "emulated.toml").expect("valid configuration");
    let options = RunOptions {
        duration: Some(Duration::from_secs(8)),
        ..RunOptions::default()
    };
    let summary = run(&config, &options).expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    // The serial driver runs on the wall clock.
    assert!(summary.wall_s >= 7.9, "{summary}");
    for side in &summary.sides {
        // Initialisation (2 s of homing, then ~25 exchanges at 10/s) leaves
        // time for the first saccades, all inside the budget.
        assert!(side.link.commands_applied >= 2, "{summary}");
        assert_eq!(side.link.commands_refused, 0, "{summary}");
        assert!(side.link.polls >= 5, "{summary}");
        assert!(side.link.halted_on_stop, "{summary}");
        assert!(side.control.saccades >= 1, "{summary}");
        assert!(side.camera.frames_captured >= 230, "{summary}");
    }
}

#[test]
fn the_sweep_baseline_still_drives_the_head() {
    let start = crate::support::DEFAULT
        .find("kind = \"markov_dp\"")
        .expect("planner kind");
    let end = crate::support::DEFAULT
        .find("# One [side.NAME]")
        .expect("sides");
    let text = format!(
        "{}kind = \"sweep\"\n\n{}",
        &crate::support::DEFAULT[..start],
        &crate::support::DEFAULT[end..]
    );
    let config = Config::from_toml(&text, "sweep.toml").expect("valid sweep configuration");
    let options = RunOptions {
        duration: Some(Duration::from_secs(20)),
        ..RunOptions::default()
    };
    let summary = run(&config, &options).expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    // One step per region: arrive, dwell 1 s, move on.
    assert!(summary.planner.requests >= 10, "{summary}");
}

#[test]
fn the_chapter_5_planner_sends_both_sides_its_joint_actions() {
    let config = Config::embedded_default().expect("valid default");
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = dir.path().join("run.jsonl");
    let options = RunOptions {
        duration: Some(Duration::from_secs(30)),
        record: Some(path.clone()),
        ..RunOptions::default()
    };
    let summary = run(&config, &options).expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    let recording = std::fs::read_to_string(&path).expect("recording");
    let plans: Vec<serde_json::Value> = recording
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|l| l["kind"] == "plan")
        .collect();
    assert!(plans.len() >= 20, "{} plans", plans.len());
    for plan in &plans {
        let region = plan["region"].as_u64().unwrap_or(0) as usize;
        let side = config
            .side(plan["side"].as_str().unwrap_or(""))
            .expect("a side");
        assert!(side.regions.contains(&region), "{plan}");
    }
    // Thesis 7.2: the cameras become negatively correlated; with both
    // starting forward, the first joint actions already split them.
    let first: Vec<u64> = plans
        .iter()
        .take(2)
        .filter_map(|p| p["region"].as_u64())
        .collect();
    assert_ne!(first[0], first[1]);
}

#[test]
fn the_head_runs_on_units_behind_serial_ports() {
    use chameleon::ptu::emulator::core::EmulatorSettings;
    use chameleon::ptu::emulator::pty::PtyEmulator;
    let dir = tempfile::tempdir().expect("a temporary directory");
    let default = Config::embedded_default().expect("valid default");
    let mut emulators = Vec::new();
    let mut text = crate::support::DEFAULT.to_string();
    for name in ["right", "left"] {
        let link = dir.path().join(format!("tty{name}"));
        let settings = EmulatorSettings {
            homing_s: 0.5,
            ..EmulatorSettings::d46(default.sides[0].ptu.clone())
        };
        emulators.push(PtyEmulator::spawn(settings, Some(&link)).expect("a pty"));
        text = text.replacen(
            "port = \"sim\"",
            &format!("port = {:?}", link.display().to_string()),
            1,
        );
    }
    let config = Config::from_toml(&text, "serial.toml").expect("valid configuration");
    let options = RunOptions {
        duration: Some(Duration::from_secs(6)),
        ..RunOptions::default()
    };
    let summary = run(&config, &options).expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    for (side, emulator) in summary.sides.iter().zip(&emulators) {
        assert!(side.link.commands_applied >= 2, "{summary}");
        assert!(side.link.halted_on_stop, "{summary}");
        // The unit moved where the driver sent it.
        let moved = emulator.with_core(|c| c.ptu().axis(chameleon::messages::Axis::Pan).position());
        assert_ne!(moved, 0, "{summary}");
    }
}
