//! The binary as a service: signals, the status socket, systemd's notify
//! protocol, start-up checks, rotation and plots.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use chameleon::config::Config;
use chameleon::ptu::binary::command::BinaryCommand;
use chameleon::ptu::emulator::core::EmulatorSettings;
use chameleon::ptu::emulator::pty::PtyEmulator;

use crate::relay::relay;
use crate::support::{DEFAULT, binary, text};

/// The default with the status socket at `socket` and each side's port
/// replaced, in side order.
fn config_text(ports: &[&str], socket: &Path) -> String {
    let mut text = DEFAULT.replace(
        "status_socket = \"auto\"",
        &format!("status_socket = {:?}", socket.display().to_string()),
    );
    for port in ports {
        text = text.replacen("port = \"sim\"", &format!("port = {port:?}"), 1);
    }
    text
}

fn signal(child: &Child, name: &str) {
    let status = Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
}

fn start(config: &Path, extra: &[&str]) -> Child {
    binary()
        .arg("run")
        .arg("--config")
        .arg(config)
        .args(extra)
        // The tests read its info lines ("head running", ...).
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts")
}

/// `chameleon status --json`, parsed; `None` while the socket is not there.
fn status(socket: &Path) -> Option<serde_json::Value> {
    let output = binary()
        .args(["status", "--json", "--socket"])
        .arg(socket)
        .output()
        .ok()?;
    if !output.status.success() {
        return None;
    }
    serde_json::from_slice(&output.stdout).ok()
}

/// Waits until the head says it runs (READY reached).
fn wait_running(socket: &Path, child: &mut Child, within: Duration) -> serde_json::Value {
    let until = Instant::now() + within;
    loop {
        if let Some(s) = status(socket) {
            if s["state"] == "running" {
                return s;
            }
        }
        if let Ok(Some(exit)) = child.try_wait() {
            panic!("the head ended before it ran: {exit}");
        }
        assert!(Instant::now() < until, "the head did not become ready");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn sigterm_halts_both_units_through_the_serial_driver_then_exits_0() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let unit = Config::embedded_default().expect("valid default").sides[0]
        .ptu
        .clone();
    let mut emulators = Vec::new();
    let mut relays = Vec::new();
    for name in ["right", "left"] {
        let settings = EmulatorSettings {
            homing_s: 0.5,
            ..EmulatorSettings::d46(unit.clone())
        };
        let unit_link = dir.path().join(format!("unit-{name}"));
        emulators.push(PtyEmulator::spawn(settings, Some(&unit_link)).expect("a pty"));
        relays.push(relay(&unit_link, &dir.path().join(format!("tty-{name}"))));
    }
    let ports: Vec<String> = relays
        .iter()
        .map(|r| r.link.display().to_string())
        .collect();
    let socket = dir.path().join("status.sock");
    let config = crate::support::write(
        dir.path(),
        "head.toml",
        &config_text(&[&ports[0], &ports[1]], &socket),
    );
    let record = dir.path().join("run.jsonl");
    let mut child = start(&config, &["--record", &record.display().to_string()]);
    let running = wait_running(&socket, &mut child, Duration::from_secs(20));
    // The halt in the protocol each side speaks (ASCII `H`, binary opcode 168).
    let halts: Vec<Vec<u8>> = ["right", "left"]
        .iter()
        .map(|name| {
            let side = running["sides"]
                .as_array()
                .and_then(|sides| sides.iter().find(|s| s["name"] == *name))
                .unwrap_or_else(|| panic!("side {name}: {running}"));
            match side["ptu"]["protocol"].as_str() {
                Some("binary") => BinaryCommand::Halt.encode(),
                Some("ascii") => b"H ".to_vec(),
                other => panic!("side {name}: protocol {other:?}"),
            }
        })
        .collect();
    // Let the planner's first saccades start.
    std::thread::sleep(Duration::from_millis(1500));
    let before: Vec<usize> = relays.iter().map(|r| r.sent().len()).collect();
    let sent_at = Instant::now();
    signal(&child, "TERM");
    let output = child.wait_with_output().expect("the binary ends");
    let stop_ms = sent_at.elapsed().as_secs_f64() * 1e3;
    let (stdout, stderr) = text(&output);
    eprintln!("SIGTERM to exit: {stop_ms:.1} ms");
    assert_eq!(output.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(stdout.contains("stopped: SIGTERM received"), "{stdout}");
    // The halt reached each unit after the signal, before the process
    // ended, and was the last thing sent (repeated until acknowledged).
    for ((relay, mark), halt) in relays.iter().zip(before).zip(&halts) {
        let after = relay.sent().split_off(mark);
        assert!(
            after.ends_with(halt),
            "no halt {halt:?} sent last to {}: {after:?}",
            relay.link.display(),
        );
    }
    for emulator in &emulators {
        std::thread::sleep(Duration::from_millis(300));
        assert!(
            emulator.with_core(|c| !c.ptu().is_moving()),
            "a unit still moves"
        );
    }
    // The recording was closed with its end line.
    let recording = std::fs::read_to_string(&record).expect("the recording");
    let last: serde_json::Value =
        serde_json::from_str(recording.lines().last().unwrap_or("")).expect("a JSON line");
    assert_eq!(last["kind"], "end", "{last}");
    assert_eq!(last["reason"], "SIGTERM received");
    // The socket is gone with the process.
    assert!(!socket.exists());
    // The bound: at the D46's 10 commands/s, the exchange in flight and then
    // the halt take at most two command slots (200 ms); the rest is margin for
    // a loaded machine. Measured: 13 to 126 ms (README).
    assert!(stop_ms < 300.0, "stopping took {stop_ms:.0} ms");
}

#[test]
fn sighup_with_a_broken_configuration_keeps_the_running_one() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let socket = dir.path().join("status.sock");
    let good = config_text(&[], &socket);
    let config = crate::support::write(dir.path(), "head.toml", &good);
    let mut child = start(&config, &[]);
    let first = wait_running(&socket, &mut child, Duration::from_secs(20));
    assert_eq!(first["config_reloads"], 0);
    // A broken file: refused, the head goes on.
    std::fs::write(
        &config,
        good.replace("frame_rate_hz = 30.0", "frame_rate_hz = 0.0"),
    )
    .expect("writable");
    signal(&child, "HUP");
    std::thread::sleep(Duration::from_millis(700));
    assert!(
        child.try_wait().ok().flatten().is_none(),
        "the head stopped"
    );
    let after_broken = status(&socket).expect("the head still answers");
    assert_eq!(after_broken["state"], "running");
    assert_eq!(after_broken["config_reloads"], 0);
    let frames_then = after_broken["sides"][0]["frames"].as_u64().unwrap_or(0);
    // A key that needs a restart: refused too, saying so.
    std::fs::write(
        &config,
        good.replacen("mount_yaw_deg = -90.0", "mount_yaw_deg = -80.0", 1),
    )
    .expect("writable");
    signal(&child, "HUP");
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(status(&socket).expect("answers")["config_reloads"], 0);
    // A live key: applied.
    std::fs::write(&config, good.replace("keep_files = 4", "keep_files = 7")).expect("writable");
    signal(&child, "HUP");
    std::thread::sleep(Duration::from_millis(500));
    let applied = status(&socket).expect("answers");
    assert_eq!(applied["config_reloads"], 1, "{applied}");
    // It kept running on the old configuration all along: 30 frames/s.
    let frames_now = applied["sides"][0]["frames"].as_u64().unwrap_or(0);
    assert!(
        frames_now > frames_then + 20,
        "{frames_then} -> {frames_now}"
    );
    let rate = applied["sides"][0]["frame_rate_hz"].as_f64().unwrap_or(0.0);
    assert!((25.0..35.0).contains(&rate), "{rate} frames/s");
    signal(&child, "TERM");
    let output = child.wait_with_output().expect("the binary ends");
    let (stdout, stderr) = text(&output);
    assert_eq!(output.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(
        stderr.contains("configuration reload refused, the running configuration stays"),
        "{stderr}"
    );
    let line = crate::support::line_of(DEFAULT, "frame_rate_hz = 30.0");
    assert!(
        stderr.contains(&format!("head.toml:{line}:")) && stderr.contains("`head.frame_rate_hz`"),
        "{stderr}"
    );
    assert!(
        stderr.contains("`side.right.mount_yaw_deg` changed: needs a restart"),
        "{stderr}"
    );
    assert!(
        stderr.contains("changed=[\"record.keep_files\"]"),
        "{stderr}"
    );
}

#[test]
fn status_json_and_events_while_the_head_runs_on_emulated_units() {
    let unit = Config::embedded_default().expect("valid default").sides[0]
        .ptu
        .clone();
    let dir = tempfile::tempdir().expect("a temporary directory");
    let socket = dir.path().join("status.sock");
    let config = crate::support::write(
        dir.path(),
        "head.toml",
        &config_text(&["emulator", "emulator"], &socket),
    );
    let mut child = start(&config, &[]);
    let mut events = binary()
        .args(["status", "--events", "--socket"])
        .arg(&socket)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the client starts");
    wait_running(&socket, &mut child, Duration::from_secs(20));
    // The events client may have started before the socket: start another.
    if events.try_wait().ok().flatten().is_some() {
        events = binary()
            .args(["status", "--events", "--json", "--socket"])
            .arg(&socket)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("the client starts");
    }
    std::thread::sleep(Duration::from_millis(3000));
    let snapshot = status(&socket).expect("a snapshot");
    // Only the socket's owner and group may open it.
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(&socket)
        .expect("the socket")
        .permissions()
        .mode();
    assert_eq!(mode & 0o777, 0o660, "{mode:o}");
    assert_eq!(snapshot["version"], 1);
    assert_eq!(snapshot["state"], "running");
    let sides = snapshot["sides"].as_array().expect("sides");
    assert_eq!(sides.len(), 2);
    let budget = unit.binary_command_budget_per_s;
    assert!(budget > unit.command_budget_per_s, "{budget}");
    for side in sides {
        let rate = side["frame_rate_hz"].as_f64().unwrap_or(0.0);
        assert!((25.0..35.0).contains(&rate), "{side}");
        assert!(side["frames"].as_u64().unwrap_or(0) > 60, "{side}");
        assert!(side["control_cycles"].as_u64().unwrap_or(0) > 60, "{side}");
        assert!(side["mode"].is_string(), "{side}");
        assert_eq!(side["head"]["available"], true, "{side}");
        assert_eq!(side["ptu"]["link"], "emulator", "{side}");
        assert_eq!(side["ptu"]["available"], true, "{side}");
        // The emulator has the binary protocol: `auto` speaks it, and the
        // budget in force is binary's (30/s), not ASCII's (10/s).
        assert_eq!(side["ptu"]["protocol"], "binary", "{side}");
        assert_eq!(side["command_budget_per_s"], budget, "{side}");
        let commands = side["command_rate_per_s"].as_f64().unwrap_or(-1.0);
        assert!((0.0..=budget * 1.05).contains(&commands), "{side}");
        // The link's measured rate: exchanges go, within the budget.
        let measured = side["ptu"]["measured_commands_per_s"]
            .as_f64()
            .unwrap_or(-1.0);
        assert!(measured > 0.0 && measured <= budget * 1.05, "{side}");
        // The driver read the unit's `O`: the emulator's 30 V and 86 degF.
        assert_eq!(side["ptu"]["supply_v"], 30.0, "{side}");
        assert_eq!(side["ptu"]["temperature_f"], 86.0, "{side}");
        // Left for the tracking controller.
        assert!(side["target_estimate"].is_null(), "{side}");
    }
    // The planner's requests are there.
    assert!(
        snapshot["planner"]["last_requests"]
            .as_array()
            .is_some_and(|r| !r.is_empty()),
        "{snapshot}"
    );
    // The planner's belief (the default planner is the chapter-5 one, over
    // the ring's 10 regions): a distribution's figures, with the regions the
    // cameras were sent to.
    let belief = &snapshot["planner"]["belief"];
    let figure = |key: &str| {
        belief[key]
            .as_f64()
            .unwrap_or_else(|| panic!("belief.{key}: {snapshot}"))
    };
    let region = belief["most_likely_region"].as_u64().unwrap_or(0);
    assert!((1..=10).contains(&region), "{snapshot}");
    for key in ["absent", "most_likely_probability", "in_view"] {
        assert!((0.0..=1.0).contains(&figure(key)), "{key}: {snapshot}");
    }
    assert!(
        figure("absent") + figure("most_likely_probability") <= 1.0 + 1e-9,
        "{snapshot}"
    );
    // Neither certain nor knowing nothing: 0 < H < log2(11) bits.
    let entropy = figure("entropy_bits");
    assert!(entropy > 0.0 && entropy < 11f64.log2(), "{snapshot}");
    // Two cameras each on a region with some probability of the target.
    assert!(figure("in_view") > 0.0, "{snapshot}");
    // The human form names both sides and the belief.
    let human = binary()
        .args(["status", "--socket"])
        .arg(&socket)
        .output()
        .expect("status runs");
    let (human, _) = text(&human);
    assert!(
        human.contains("side right:") && human.contains("side left:"),
        "{human}"
    );
    assert!(
        human.contains("binary protocol (link measured")
            && human.contains(&format!("of a budget of {budget:.1}")),
        "{human}"
    );
    assert!(
        human.contains("belief: most likely region") && human.contains("bits"),
        "{human}"
    );
    signal(&child, "TERM");
    let output = child.wait_with_output().expect("the binary ends");
    assert_eq!(output.status.code(), Some(0));
    // The event stream ends with the head; it saw saccades and the stop.
    let events = events.wait_with_output().expect("the client ends");
    let (events, _) = text(&events);
    assert!(events.contains("saccade_start"), "{events}");
    assert!(events.contains("stopping"), "{events}");
}

#[test]
fn ready_and_watchdog_reach_systemd_through_the_notify_socket() {
    use std::os::unix::net::UnixDatagram;
    let dir = tempfile::tempdir().expect("a temporary directory");
    let notify = dir.path().join("notify.sock");
    let listener = UnixDatagram::bind(&notify).expect("a datagram socket");
    listener
        .set_read_timeout(Some(Duration::from_millis(200)))
        .expect("a timeout");
    let config = crate::support::write(
        dir.path(),
        "head.toml",
        &DEFAULT.replace("status_socket = \"auto\"", "status_socket = \"off\""),
    );
    let child = binary()
        .args(["run", "--realtime", "--config"])
        .arg(&config)
        .env("NOTIFY_SOCKET", &notify)
        .env("WATCHDOG_USEC", "400000")
        .env_remove("WATCHDOG_PID")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let mut messages = Vec::new();
    let until = Instant::now() + Duration::from_secs(15);
    let mut buffer = [0u8; 4096];
    while Instant::now() < until
        && messages
            .iter()
            .filter(|m: &&String| m.contains("WATCHDOG=1"))
            .count()
            < 3
    {
        if let Ok(n) = listener.recv(&mut buffer) {
            messages.push(String::from_utf8_lossy(&buffer[..n]).into_owned());
        }
    }
    signal(&child, "TERM");
    let output = child.wait_with_output().expect("the binary ends");
    while let Ok(n) = listener.recv(&mut buffer) {
        messages.push(String::from_utf8_lossy(&buffer[..n]).into_owned());
    }
    assert_eq!(output.status.code(), Some(0));
    let ready = messages.iter().position(|m| m.contains("READY=1"));
    let first_ping = messages.iter().position(|m| m.contains("WATCHDOG=1"));
    assert!(ready.is_some(), "{messages:?}");
    assert!(first_ping > ready, "pings only after READY: {messages:?}");
    assert!(
        messages
            .iter()
            .any(|m| m.contains("STATUS=running: right ")),
        "{messages:?}"
    );
    assert!(
        messages.iter().any(|m| m.contains("STOPPING=1")),
        "{messages:?}"
    );
}

#[test]
fn a_missing_port_is_named_and_the_head_does_not_start() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let socket = dir.path().join("status.sock");
    let missing = dir.path().join("ttyUSB9");
    let config = crate::support::write(
        dir.path(),
        "head.toml",
        // The right side's port exists (a character device), the left one's not.
        &config_text(&["/dev/null", &missing.display().to_string()], &socket),
    );
    let output = binary()
        .args(["run", "--config"])
        .arg(&config)
        .output()
        .expect("the binary runs");
    let (_, stderr) = text(&output);
    assert_eq!(output.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "serial port {} (`side.left.ptu.port`) does not exist",
            missing.display()
        )),
        "{stderr}"
    );
    assert!(!socket.exists(), "nothing was started");
    // The exit codes are in --help.
    let help = binary().arg("--help").output().expect("help");
    assert!(
        text(&help)
            .0
            .contains("3 a serial port, camera or MPC table")
    );
}

#[test]
fn a_rotated_recording_loses_no_line_and_every_file_plots() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let record = dir.path().join("run.jsonl");
    let config = crate::support::write(
        dir.path(),
        "head.toml",
        &DEFAULT
            .replace("max_bytes = 268435456", "max_bytes = 65536")
            .replace("keep_files = 4", "keep_files = 1000"),
    );
    let output = binary()
        .args(["run", "--duration", "10", "--config"])
        .arg(&config)
        .arg("--record")
        .arg(&record)
        .output()
        .expect("the binary runs");
    let (stdout, stderr) = text(&output);
    assert_eq!(output.status.code(), Some(0), "{stdout}\n{stderr}");
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.path())
        .expect("the directory")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().contains("run.jsonl"))
        .collect();
    // Oldest first: run.jsonl.N .. run.jsonl.1, run.jsonl.
    let number = |p: &PathBuf| {
        p.extension()
            .and_then(|e| e.to_str())
            .and_then(|e| e.parse::<u32>().ok())
            .unwrap_or(0)
    };
    files.sort_by_key(|p| std::cmp::Reverse(number(p)));
    assert!(files.len() >= 3, "{files:?}");
    let mut cycles = 0;
    let mut header = None;
    for file in &files {
        let text = std::fs::read_to_string(file).expect("readable");
        assert!(text.len() <= 65536, "{file:?}: {} bytes", text.len());
        let first = text.lines().next().unwrap_or("");
        assert!(first.contains("\"kind\":\"header\""), "{file:?}");
        match &header {
            None => header = Some(first.to_string()),
            Some(h) => assert_eq!(h, first),
        }
        cycles += text
            .lines()
            .filter(|l| l.contains("\"kind\":\"cycle\""))
            .count();
        let out = file.with_extension("svg");
        let plot = binary()
            .arg("plot")
            .arg("--record")
            .arg(file)
            .arg("--out")
            .arg(&out)
            .output()
            .expect("plot runs");
        assert_eq!(plot.status.code(), Some(0), "{:?}", text_of(&plot));
        let svg = std::fs::read_to_string(&out).expect("the plot");
        // Every side the file has cycles of is drawn (a run may end just after a
        // rotation, with one cycle of one side in the last file).
        for side in ["right", "left"] {
            let has_cycles = text.lines().any(|l| {
                l.contains("\"kind\":\"cycle\"") && l.contains(&format!("\"side\":\"{side}\""))
            });
            if has_cycles {
                assert!(
                    svg.contains(&format!("{side}: pan")) && svg.contains(&format!("{side}: tilt")),
                    "{file:?}: {side} not drawn"
                );
            }
        }
    }
    // Every cycle the summary counted is in exactly one file.
    let counted: usize = stdout
        .lines()
        .filter(|l| l.starts_with("side "))
        .filter_map(|l| {
            l.split(", ")
                .nth(1)
                .and_then(|c| c.split(' ').next())
                .and_then(|c| c.parse::<usize>().ok())
        })
        .sum();
    assert_eq!(cycles, counted, "{stdout}");
}

fn text_of(output: &std::process::Output) -> (String, String) {
    text(output)
}

#[test]
fn sigterm_while_the_units_still_home_does_not_wait_for_them() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let socket = dir.path().join("status.sock");
    let config = crate::support::write(
        dir.path(),
        "head.toml",
        &config_text(&["emulator", "emulator"], &socket),
    );
    let mut child = start(&config, &[]);
    // The daemon's emulated units power up and home for 2 s when the graph
    // starts ("head running"); the stop comes 0.5 s into their homing (not at
    // a fixed time from the process' start: the tables load first).
    let (running, reader) =
        crate::support::wait_for_stderr_line(&mut child, "head running", Duration::from_secs(120));
    std::thread::sleep(Duration::from_millis(500));
    let sent_at = Instant::now();
    signal(&child, "TERM");
    let output = child.wait_with_output().expect("the binary ends");
    let stop_ms = sent_at.elapsed().as_secs_f64() * 1e3;
    let stderr = reader.join().expect("the stderr reader");
    let (stdout, _) = text(&output);
    assert!(running, "the head never ran: {stderr}");
    assert_eq!(output.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(stdout.contains("stopped: SIGTERM received"), "{stdout}");
    assert!(stop_ms < 300.0, "stopping took {stop_ms:.0} ms: {stderr}");
}

/// `WatchdogSec` of the shipped unit file.
fn unit_watchdog() -> Duration {
    let unit = include_str!("../../config/chameleon.service");
    let seconds = unit
        .lines()
        .find_map(|l| l.trim().strip_prefix("WatchdogSec="))
        .and_then(|v| v.trim().parse::<f64>().ok())
        .expect("the unit file sets WatchdogSec in seconds");
    Duration::from_secs_f64(seconds)
}

#[test]
fn a_stalled_control_loop_stops_the_watchdog_pings_while_the_process_lives() {
    use std::os::unix::net::UnixDatagram;
    let dir = tempfile::tempdir().expect("a temporary directory");
    let notify = dir.path().join("notify.sock");
    let listener = UnixDatagram::bind(&notify).expect("a datagram socket");
    listener
        .set_read_timeout(Some(Duration::from_millis(50)))
        .expect("a timeout");
    let config = crate::support::write(
        dir.path(),
        "head.toml",
        &DEFAULT.replace("status_socket = \"auto\"", "status_socket = \"off\""),
    );
    // A 1 s watchdog (the unit file's, scaled down so the test is short):
    // pings every 0.5 s while the loops cycle.
    let watchdog = Duration::from_secs(1);
    let stall_at_s = 3.0;
    let mut child = binary()
        .args(["run", "--realtime", "--config"])
        .arg(&config)
        .env("NOTIFY_SOCKET", &notify)
        .env("WATCHDOG_USEC", watchdog.as_micros().to_string())
        .env_remove("WATCHDOG_PID")
        // The test-only hook (`daemon::fault`): the right side's loop starves.
        .env(
            chameleon::daemon::fault::STALL_CONTROL,
            format!("right@{stall_at_s}"),
        )
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let mut ready_at = None;
    let mut pings = Vec::new();
    let mut buffer = [0u8; 4096];
    let until = Instant::now() + Duration::from_secs(20);
    // Listen until the pings have been gone for three watchdog periods.
    while Instant::now() < until {
        if let Ok(n) = listener.recv(&mut buffer) {
            let message = String::from_utf8_lossy(&buffer[..n]).into_owned();
            if message.contains("READY=1") && ready_at.is_none() {
                ready_at = Some(Instant::now());
            }
            if message.contains("WATCHDOG=1") {
                pings.push(Instant::now());
            }
        }
        if let (Some(ready), Some(last)) = (ready_at, pings.last()) {
            if ready.elapsed().as_secs_f64() > stall_at_s && last.elapsed() > watchdog * 3 {
                break;
            }
        }
    }
    // Still alive: only systemd would end it now.
    let alive = child.try_wait().expect("the child can be polled").is_none();
    signal(&child, "TERM");
    let output = child.wait_with_output().expect("the binary ends");
    let (_, stderr) = text(&output);
    assert!(alive, "the process ended by itself: {stderr}");
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    let ready = ready_at.expect("READY came");
    let after = |t: &Instant| t.duration_since(ready).as_secs_f64();
    let times: Vec<f64> = pings.iter().map(after).collect();
    println!("WATCHDOG=1 pings, seconds after READY: {times:?}");
    // Pings while the loops ran, about every half watchdog period...
    let before: Vec<f64> = times.iter().copied().filter(|&t| t < stall_at_s).collect();
    assert!(before.len() >= 4, "pings {times:?}");
    let mut gaps: Vec<f64> = before.windows(2).map(|w| w[1] - w[0]).collect();
    gaps.sort_by(f64::total_cmp);
    let median_gap = gaps[gaps.len() / 2];
    let half = watchdog.as_secs_f64() / 2.0;
    assert!(
        (0.8 * half..1.3 * half).contains(&median_gap),
        "median ping interval {median_gap} s against {half} s: {times:?}"
    );
    // ...and none once the right loop stalled, but the check that follows
    // the stall (it still sees the cycles before it). READY came within a
    // publish period (0.25 s) of the run's start.
    let last = times.last().copied().unwrap_or(0.0);
    assert!(
        last < stall_at_s + half + 0.35,
        "a ping after the stall: {times:?}"
    );
    assert!(
        stderr.contains("control loop stalled") && stderr.contains("right"),
        "{stderr}"
    );
    // Under the unit file's WatchdogSec the same holds: pings every half
    // period, so a healthy loop is never killed, and a stalled one is killed
    // at most 1.5 periods after it stalled.
    let unit = unit_watchdog();
    let period = chameleon::daemon::service::check_period(Some(unit));
    assert!(
        period * 2 <= unit,
        "{period:?} against WatchdogSec {unit:?}"
    );
    assert!(
        unit >= Duration::from_secs(1),
        "WatchdogSec {unit:?} leaves a loaded machine no slack"
    );
}

/// Issue-19 point 2 on the running daemon: a unit that goes silent with its
/// adapter still there (the emulator process stopped, its pty open) is a lost
/// link in the status and the event stream within a few seconds, the control
/// side sends it nothing meanwhile, and it is back once it answers again.
/// The daemon of `config` running, a JSON events client subscribed, and a
/// status snapshot 1.5 s in with the first side's unit available.
fn running_with_events(config: &Path, socket: &Path) -> (Child, Child, serde_json::Value) {
    let mut child = start(config, &[]);
    wait_running(socket, &mut child, Duration::from_secs(60));
    let events = binary()
        .args(["status", "--events", "--json", "--socket"])
        .arg(socket)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the events client starts");
    std::thread::sleep(Duration::from_millis(1500));
    let before = status(socket).expect("a snapshot");
    assert_eq!(before["sides"][0]["ptu"]["available"], true, "{before}");
    (child, events, before)
}

#[test]
fn a_silent_unit_is_unavailable_in_the_status_and_commanded_nothing_until_it_answers() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let socket = dir.path().join("status.sock");
    let pty = dir.path().join("right.pty");
    let unit = super::hardware::EmulatedUnit::start(&pty);
    let config = crate::support::write(
        dir.path(),
        "head.toml",
        &config_text(&[&pty.display().to_string(), "emulator"], &socket),
    );
    let (child, mut events, _before) = running_with_events(&config, &socket);
    let right = |s: &serde_json::Value| s["sides"][0].clone();
    // The unit goes silent: its process stopped, the pty still open.
    let pid = unit.child.id().to_string();
    let stopped = Command::new("kill").args(["-STOP", &pid]).status();
    assert!(stopped.is_ok_and(|s| s.success()));
    let silent_at = Instant::now();
    let lost = loop {
        let now = status(&socket);
        if let Some(s) = now.filter(|s| right(s)["ptu"]["available"] == false) {
            break s;
        }
        assert!(
            silent_at.elapsed() < Duration::from_secs(10),
            "still available 10 s after the unit went silent"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let took_s = silent_at.elapsed().as_secs_f64();
    assert_eq!(right(&lost)["head"]["available"], false, "{lost}");
    // Nothing is commanded to a unit the link cannot hear.
    let applied = right(&lost)["ptu"]["commands_applied"].as_u64();
    std::thread::sleep(Duration::from_millis(1500));
    let later = status(&socket).expect("a snapshot");
    assert_eq!(right(&later)["ptu"]["available"], false, "{later}");
    assert_eq!(
        right(&later)["ptu"]["commands_applied"].as_u64(),
        applied,
        "{later}"
    );
    // It answers again: the link comes back.
    let resumed = Command::new("kill").args(["-CONT", &pid]).status();
    assert!(resumed.is_ok_and(|s| s.success()));
    let back_at = Instant::now();
    loop {
        if status(&socket).is_some_and(|s| right(&s)["ptu"]["available"] == true) {
            break;
        }
        assert!(
            back_at.elapsed() < Duration::from_secs(30),
            "not available 30 s after the unit answered again"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    signal(&child, "TERM");
    let output = child.wait_with_output().expect("the binary ends");
    let _ = events.kill();
    let events = events.wait_with_output().expect("the events client ends");
    let events = String::from_utf8_lossy(&events.stdout);
    println!("lost after {took_s:.2} s of silence");
    assert!(
        events
            .lines()
            .any(|l| l.contains("\"ptu_link_lost\"") && l.contains("\"right\"")),
        "no ptu_link_lost event for right: {events}"
    );
    assert_eq!(output.status.code(), Some(0), "{:?}", text(&output));
    drop(unit);
}

/// A command the daemon sent, parsed as the emulated unit parses its input.
#[derive(Debug)]
struct Sent {
    /// When its last byte passed the relay.
    at: Instant,
    text: String,
    /// A position or speed target (ASCII `PP`/`PO`/`PS` and the tilt's, or
    /// binary 129/130, 135/136, 222, 234).
    motion: bool,
}

/// The commands in what the daemon sent: a byte >= 128 where no ASCII command
/// is being typed is a binary opcode followed by its arguments (dropped when
/// the next argument byte is later than the unit's partial-command timeout),
/// anything else ASCII up to a space or line end.
fn commands_sent(chunks: &[(Instant, Vec<u8>)]) -> Vec<Sent> {
    use chameleon::ptu::ascii::command::{AxisItem, Command as Ascii};
    use chameleon::ptu::binary::command::argument_len;
    let timeout = EmulatorSettings::d46(
        Config::embedded_default().expect("valid default").sides[0]
            .ptu
            .clone(),
    )
    .binary_partial_timeout;
    let mut sent = Vec::new();
    let mut typed: Vec<u8> = Vec::new();
    let mut partial: Option<(u8, Vec<u8>, Instant)> = None;
    let binary = |at: Instant, opcode: u8, args: &[u8], sent: &mut Vec<Sent>| {
        let decoded = BinaryCommand::decode(opcode, args);
        let motion = matches!(
            decoded,
            Ok(BinaryCommand::Position(..)
                | BinaryCommand::Speed(..)
                | BinaryCommand::PositionsAndSpeeds { .. }
                | BinaryCommand::Speeds { .. })
        );
        sent.push(Sent {
            at,
            text: format!("{decoded:?}"),
            motion,
        });
    };
    for (at, bytes) in chunks {
        for &byte in bytes {
            if let Some((opcode, mut args, last)) = partial.take() {
                if at.duration_since(last) <= timeout {
                    args.push(byte);
                    if Some(args.len()) == argument_len(opcode) {
                        binary(*at, opcode, &args, &mut sent);
                    } else {
                        partial = Some((opcode, args, *at));
                    }
                    continue;
                }
            }
            if byte >= 128 && typed.is_empty() {
                match argument_len(byte) {
                    Some(0) | None => binary(*at, byte, &[], &mut sent),
                    Some(_) => partial = Some((byte, Vec::new(), *at)),
                }
                continue;
            }
            match byte {
                b' ' | b'\r' | b'\n' if !typed.is_empty() => {
                    let text = String::from_utf8_lossy(&typed).into_owned();
                    typed.clear();
                    let motion = matches!(
                        Ascii::parse(&text),
                        Some(Ascii::Set(
                            _,
                            AxisItem::Position | AxisItem::Offset | AxisItem::Speed,
                            _
                        ))
                    );
                    sent.push(Sent {
                        at: *at,
                        text,
                        motion,
                    });
                }
                b' ' | b'\r' | b'\n' => {}
                _ => typed.push(byte),
            }
        }
    }
    sent
}

/// The time the relay passed the first byte of `needle` in `chunks` among
/// those that passed at or after `from`.
fn first_passed(chunks: &[(Instant, Vec<u8>)], from: Instant, needle: &[u8]) -> Option<Instant> {
    let bytes: Vec<(Instant, u8)> = chunks
        .iter()
        .filter(|(at, _)| *at >= from)
        .flat_map(|(at, b)| b.iter().map(move |&byte| (*at, byte)))
        .collect();
    let plain: Vec<u8> = bytes.iter().map(|&(_, b)| b).collect();
    let index = plain.windows(needle.len()).position(|w| w == needle)?;
    bytes.get(index).map(|&(at, _)| at)
}

/// Issue-19 point 2, the power cycle, on the running daemon: a unit that
/// resets while the daemon runs (the emulator process power-cycled with
/// SIGUSR1: banner, then a 3 s homing answering nothing) is unavailable in
/// the status within a bound of its banner and throughout the homing, is sent
/// no position or speed meanwhile (the relay between the daemon and the unit
/// keeps every byte), gives one `ptu_link_lost` and then one `ptu_connected`
/// event, and is available, scanned or tracked and commanded again once it is
/// initialised after the homing.
#[test]
fn a_unit_that_power_cycles_is_unavailable_while_it_homes_and_commanded_again_after() {
    let homing_s = 3.0;
    let dir = tempfile::tempdir().expect("a temporary directory");
    let socket = dir.path().join("status.sock");
    let unit_link = dir.path().join("right.unit");
    let unit = super::hardware::EmulatedUnit::start_homing(&unit_link, homing_s);
    let relay = relay(&unit_link, &dir.path().join("right.pty"));
    let config = crate::support::write(
        dir.path(),
        "head.toml",
        &config_text(&[&relay.link.display().to_string(), "emulator"], &socket),
    );
    let (child, mut events, before) = running_with_events(&config, &socket);
    let right = |s: &serde_json::Value| s["sides"][0].clone();
    let losses_before = right(&before)["ptu"]["link_losses"].as_u64();
    // The power cycle.
    let pid = unit.child.id().to_string();
    let cycled = Command::new("kill").args(["-USR1", &pid]).status();
    assert!(cycled.is_ok_and(|s| s.success()));
    let cycled_at = Instant::now();
    // The status until the side is available again.
    let mut samples: Vec<(Instant, serde_json::Value)> = Vec::new();
    // The run's time of the first snapshot that says unavailable.
    let mut down_t_s = None;
    let back = loop {
        if let Some(s) = status(&socket) {
            let side = right(&s);
            if side["ptu"]["available"] == false && down_t_s.is_none() {
                down_t_s = s["t_s"].as_f64();
            }
            samples.push((Instant::now(), side.clone()));
            let seen_down = samples.iter().any(|(_, s)| s["ptu"]["available"] == false);
            if seen_down && side["ptu"]["available"] == true {
                break side;
            }
        }
        assert!(
            cycled_at.elapsed() < Duration::from_secs(30),
            "not available again 30 s after the power cycle: {:?}",
            samples.last()
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let back_at = samples.last().map_or(cycled_at, |(at, _)| *at);
    // The banner is the power-up: the homing ends `homing_s` after it at the latest.
    let banner_at = first_passed(&relay.answered_timed(), cycled_at, b"Pan-Tilt Controller")
        .expect("the unit printed its banner after the power cycle");
    let homing_end = banner_at + Duration::from_secs_f64(homing_s);
    let since_banner = |t: Instant| t.saturating_duration_since(banner_at).as_secs_f64();
    let (down_at, _) = samples
        .iter()
        .find(|(_, s)| s["ptu"]["available"] == false)
        .expect("seen unavailable");
    let lost_after_s = since_banner(*down_at);
    let unavailable_s = back_at.duration_since(*down_at).as_secs_f64();
    println!(
        "banner {:.3} s after SIGUSR1; unavailable in the status {lost_after_s:.2} s after \
         the banner, for {unavailable_s:.2} s (homing {homing_s} s), available again \
         {:.2} s after the banner; {} status samples",
        banner_at.duration_since(cycled_at).as_secs_f64(),
        since_banner(back_at),
        samples.len()
    );
    // Seen at once (the banner), not after a silence bound, and well within the homing.
    assert!(
        lost_after_s < 1.5,
        "unavailable {lost_after_s:.2} s after the banner"
    );
    // Unavailable from then on until the homing is over; the unit cannot be
    // back before it answers.
    let frozen = samples
        .iter()
        .find(|(_, s)| s["ptu"]["available"] == false)
        .map(|(_, s)| s["ptu"]["commands_applied"].as_u64());
    for (at, side) in samples
        .iter()
        .filter(|(at, _)| at >= down_at && *at < back_at)
    {
        let when = since_banner(*at);
        assert_eq!(side["ptu"]["available"], false, "{when:.2} s: {side}");
        assert_eq!(side["head"]["available"], false, "{when:.2} s: {side}");
        assert_eq!(
            Some(side["ptu"]["commands_applied"].as_u64()),
            frozen,
            "a command applied {when:.2} s after the banner: {side}"
        );
    }
    assert!(
        back_at > homing_end,
        "available {:.2} s after the banner",
        since_banner(back_at)
    );
    assert_eq!(
        back["ptu"]["link_losses"].as_u64(),
        losses_before.map(|n| n + 1),
        "one link loss for one power cycle: {back}"
    );
    // Back with a position read after the homing, not the one from before.
    let down_t_s = down_t_s.expect("the snapshot's time");
    let read_at_s = back["head"]["read_at_s"].as_f64().unwrap_or(0.0);
    assert!(
        read_at_s > down_t_s + homing_s - 1.0,
        "read at {read_at_s} s, unavailable since {down_t_s} s: {back}"
    );
    // What reached the unit while it homed: no position or speed (the barrier
    // that waits for it is all), once the driver has had time to read the
    // banner (an exchange in flight when it came may still carry one).
    let grace = Duration::from_millis(500);
    let homing_window = banner_at + grace..homing_end - Duration::from_millis(200);
    let sent = commands_sent(&relay.sent_timed());
    let while_homing: Vec<&Sent> = sent
        .iter()
        .filter(|s| homing_window.contains(&s.at))
        .collect();
    let texts: Vec<&str> = while_homing.iter().map(|s| s.text.as_str()).collect();
    println!(
        "sent while homing ({:.1}-{:.1} s after the banner): {} commands {texts:?}",
        grace.as_secs_f64(),
        homing_s - 0.2,
        while_homing.len()
    );
    assert!(
        while_homing.iter().all(|s| !s.motion),
        "a position or speed sent to the homing unit: {texts:?}"
    );
    // Back: the unit is driven again (scan or track), and commands are applied.
    let applied_back = back["ptu"]["commands_applied"].as_u64().unwrap_or(0);
    let again_at = Instant::now();
    let driven = loop {
        let s = status(&socket).map(|s| right(&s));
        if let Some(side) = s.filter(|side| {
            side["ptu"]["available"] == true
                && side["ptu"]["commands_applied"].as_u64().unwrap_or(0) > applied_back
        }) {
            break side;
        }
        assert!(
            again_at.elapsed() < Duration::from_secs(15),
            "no command applied 15 s after the unit was back"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let mode = driven["mode"].as_str().unwrap_or_default().to_string();
    let motion_after = commands_sent(&relay.sent_timed())
        .iter()
        .filter(|s| s.at > homing_end && s.motion)
        .count();
    println!(
        "back: mode {mode:?}, {} commands applied after {:.2} s, {motion_after} positions \
         or speeds sent since the homing",
        driven["ptu"]["commands_applied"],
        again_at.elapsed().as_secs_f64()
    );
    assert!(!mode.is_empty(), "{driven}");
    assert!(motion_after > 0, "nothing driven after the homing");
    signal(&child, "TERM");
    let output = child.wait_with_output().expect("the binary ends");
    let _ = events.kill();
    let events = events.wait_with_output().expect("the events client ends");
    let events = String::from_utf8_lossy(&events.stdout);
    let right_events: Vec<&str> = events
        .lines()
        .filter(|l| l.contains("\"right\"") && l.contains("\"ptu_"))
        .collect();
    let position = |kind: &str| right_events.iter().position(|l| l.contains(kind));
    let lost = position("\"ptu_link_lost\"")
        .unwrap_or_else(|| panic!("no ptu_link_lost event for right: {events}"));
    let connected = right_events
        .iter()
        .skip(lost)
        .position(|l| l.contains("\"ptu_connected\""));
    assert!(
        connected.is_some(),
        "no ptu_connected event for right after its link loss: {events}"
    );
    assert_eq!(
        right_events
            .iter()
            .filter(|l| l.contains("\"ptu_link_lost\""))
            .count(),
        1,
        "{events}"
    );
    let (_, stderr) = text(&output);
    let right_lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("side=right") && l.contains("PTU"))
        .collect();
    for line in &right_lines {
        println!("daemon: {line}");
    }
    // Seen as the reboot it is (the banner), not as a silent unit whose link
    // is reconnected.
    assert!(
        right_lines.iter().any(|l| l.contains("PTU rebooted")),
        "{stderr}"
    );
    assert!(
        !right_lines.iter().any(|l| l.contains("PTU link lost")),
        "{stderr}"
    );
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    drop(unit);
}
