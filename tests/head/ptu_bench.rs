//! Issue 19 point 5: the bench tool (`chameleon ptu info/move/monitor`)
//! survives glitches and power cycles, through the byte-level emulator in
//! virtual time; bad angles are refused before anything moves.

use std::process::Stdio;
use std::time::Duration;

use chameleon::config::{Config, PtuConfig, PtuProtocol};
use chameleon::messages::Axis;
use chameleon::ptu::bench::{ANSWER_WAIT, BadMove, Bench};
use chameleon::ptu::driver::link::{EmulatorLink, Link, LinkError};
use chameleon::ptu::emulator::core::{EmulatorSettings, Fault};
use chameleon::ptu::emulator::pty::PtyEmulator;

use crate::relay::relay;
use crate::support::{binary, text};

fn unit() -> PtuConfig {
    let mut unit = Config::embedded_default().expect("valid default").sides[0]
        .ptu
        .clone();
    unit.protocol = PtuProtocol::Ascii;
    unit
}

fn emulator() -> EmulatorLink {
    EmulatorLink::new(EmulatorSettings {
        homing_s: 1.0,
        ..EmulatorSettings::d46(unit())
    })
}

/// The emulator, with `fault` injected when the `nth` send that starts
/// with `trigger` goes (0: the first), and every byte sent kept.
struct FaultOn {
    link: EmulatorLink,
    trigger: &'static [u8],
    nth: usize,
    fault: Fault,
    seen: usize,
    injected: bool,
    sent: Vec<u8>,
}

impl FaultOn {
    fn new(trigger: &'static [u8], nth: usize, fault: Fault) -> FaultOn {
        FaultOn {
            link: emulator(),
            trigger,
            nth,
            fault,
            seen: 0,
            injected: false,
            sent: Vec::new(),
        }
    }
}

impl Link for FaultOn {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        if !self.injected && bytes.starts_with(self.trigger) {
            if self.seen == self.nth {
                self.injected = true;
                let now = self.link.now();
                self.link.schedule(now, self.fault);
            }
            self.seen += 1;
        }
        self.sent.extend_from_slice(bytes);
        self.link.send(bytes)
    }

    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, LinkError> {
        self.link.receive(buf, timeout)
    }

    fn now(&self) -> Duration {
        self.link.now()
    }

    fn pause(&mut self, duration: Duration) {
        self.link.pause(duration);
    }
}

/// Opens the unit and moves it, as `chameleon ptu move` does; returns the
/// positions read back, the notes (stderr) and the link.
fn bench_move(
    link: FaultOn,
    pan_deg: f64,
    tilt_deg: f64,
) -> (anyhow::Result<(i32, i32)>, String, FaultOn) {
    let mut notes = Vec::new();
    let mut out = Vec::new();
    let mut bench = match Bench::open(link, unit(), &mut notes) {
        Ok(bench) => bench,
        Err(e) => panic!(
            "not opened: {e}; notes: {}",
            String::from_utf8_lossy(&notes)
        ),
    };
    let result = bench.move_to(pan_deg, tilt_deg, &mut out, &mut notes);
    let notes = String::from_utf8_lossy(&notes).into_owned();
    (result, notes, bench.session.into_link())
}

fn degrees_to_pos(deg: f64) -> i32 {
    (deg * 3600.0 / unit().resolution_arcsec).round() as i32
}

/// A garbled, dropped or late reply, at start-up or during the move: the
/// command is retried after the barrier and the unit ends at the target;
/// each retry is a note saying what happened.
#[test]
fn a_glitch_at_start_up_or_in_the_move_is_retried() {
    let glitches = [
        Fault::GarbleNextReply,
        Fault::DropBytes(1),
        Fault::DropInNextReply { at: 0, n: 1 },
        Fault::DelayNextReply(Duration::from_secs(2)),
    ];
    // The first mode command of the initialisation, the pan target (its
    // bare `*`: the "no reply to `PP194`"), the await, a read-back.
    let triggers: [(&[u8], usize); 4] = [(b"ED", 0), (b"PP194", 0), (b"A ", 0), (b"PP ", 0)];
    for fault in glitches {
        for (trigger, nth) in triggers {
            let link = FaultOn::new(trigger, nth, fault);
            let (result, notes, link) = bench_move(link, 10.0, -5.0);
            assert!(link.injected, "{fault:?} on {trigger:?}: not injected");
            let read =
                result.unwrap_or_else(|e| panic!("{fault:?} on {trigger:?}: {e:#}\n{notes}"));
            let target = (degrees_to_pos(10.0), degrees_to_pos(-5.0));
            assert_eq!(read, target, "{fault:?} on {trigger:?}");
            let ptu = link.link.core().ptu();
            assert_eq!(
                (
                    ptu.axis(Axis::Pan).position(),
                    ptu.axis(Axis::Tilt).position()
                ),
                target,
                "{fault:?} on {trigger:?}"
            );
            // A lost `*` is retried (and said); a late or garbled value may
            // be caught by the query itself, without a retry.
            if trigger == b"PP194" && !matches!(fault, Fault::DelayNextReply(_)) {
                assert!(
                    notes.contains("move: attempt 1 failed"),
                    "{fault:?}: {notes}"
                );
            }
        }
    }
}

/// A power cycle during the move (the unit off 2 s, then homing 5 s): the
/// banner ends the wait at once, the barrier is repeated until the unit
/// answers, the unit is initialised again and the move goes again.
#[test]
fn a_power_cycle_during_the_move_is_waited_out_and_the_move_goes_again() {
    let link = FaultOn::new(
        b"A ",
        0,
        Fault::PowerOff {
            off: Duration::from_secs(2),
            homing: Duration::from_secs(5),
        },
    );
    let (result, notes, link) = bench_move(link, -20.0, 10.0);
    let read = result.unwrap_or_else(|e| panic!("{e:#}\n{notes}"));
    assert_eq!(read, (degrees_to_pos(-20.0), degrees_to_pos(10.0)));
    assert!(notes.contains("the unit rebooted"), "{notes}");
    assert!(notes.contains("initialising it again"), "{notes}");
    // The banner, not the 40 s timeout of `A`, ended the wait: the whole
    // move took the outage and the homing, and a few seconds of motion.
    let took = link.now();
    assert!(took < Duration::from_secs(20), "{took:?}\n{notes}");
}

/// A unit that stays off: the tool gives up after the barrier's bound and
/// says every attempt's error, not only the first.
#[test]
fn a_unit_that_stays_off_is_reported_with_what_happened() {
    let link = FaultOn::new(
        b"A ",
        0,
        Fault::PowerOff {
            off: Duration::from_secs(3600),
            homing: Duration::from_secs(1),
        },
    );
    let (result, notes, link) = bench_move(link, 5.0, 5.0);
    let error = format!("{:#}", result.expect_err("the unit is off"));
    assert!(error.contains("`move` failed after"), "{error}");
    assert!(error.contains("no reply to `A`"), "{error}");
    assert!(error.contains("the unit is silent"), "{error}");
    assert!(error.contains("did not become ready"), "{error}");
    assert!(notes.contains("move: attempt 1 failed"), "{notes}");
    // The `A` timeout (40 s), then the barrier for ANSWER_WAIT.
    assert!(link.now() < Duration::from_secs(40) + ANSWER_WAIT + Duration::from_secs(10));
}

/// `--pan 0 --tilt 31.1`: the tilt is outside the unit (604 pos = 31.06
/// deg); nothing is sent after the initialisation, not even the pan.
#[test]
fn an_angle_outside_the_unit_is_refused_before_anything_is_sent() {
    for (pan, tilt) in [
        (0.0, 31.1),
        (-160.0, 0.0),
        (f64::NAN, 0.0),
        (0.0, f64::INFINITY),
    ] {
        let mut notes = Vec::new();
        let mut out = Vec::new();
        let mut bench = Bench::open(
            FaultOn::new(b"-", 0, Fault::GarbleNextReply),
            unit(),
            &mut notes,
        )
        .expect("opened");
        let sent_before = bench.session.link().sent.len();
        let error = bench
            .move_to(pan, tilt, &mut out, &mut notes)
            .expect_err("refused");
        assert!(error.downcast_ref::<BadMove>().is_some(), "{error}");
        let link = bench.session.into_link();
        assert_eq!(
            link.sent.len(),
            sent_before,
            "{pan} {tilt}: sent {:?}",
            &link.sent[sent_before..]
        );
        assert!(!link.link.core().ptu().is_moving());
    }
}

/// `monitor` over 14 s with a garbled reply, lost bytes, a late reply, a
/// power cycle and a limit event: every line is stamped, in order; the
/// glitches are lines; readings go on after the reboot.
#[test]
fn monitor_survives_glitches_and_a_power_cycle_and_stamps_its_lines() {
    let mut notes = Vec::new();
    let mut bench = Bench::open(emulator(), unit(), &mut notes).expect("opened");
    let t0 = bench.session.link().now();
    let at = |s: f64| t0 + Duration::from_secs_f64(s);
    let link = bench.session.link_mut();
    link.schedule(at(1.0), Fault::GarbleNextReply);
    link.schedule(at(2.0), Fault::DropBytes(2));
    link.schedule(at(3.0), Fault::DelayNextReply(Duration::from_secs(1)));
    link.schedule(
        at(5.0),
        Fault::PowerOff {
            off: Duration::from_secs(1),
            homing: Duration::from_secs(2),
        },
    );
    link.schedule(at(12.0), Fault::LimitEvent(Axis::Tilt));
    let mut out = Vec::new();
    bench
        .monitor(Some(Duration::from_secs(14)), &mut out)
        .expect("monitored");
    let out = String::from_utf8(out).expect("text");
    let mut last = -1.0;
    for line in out.lines() {
        let stamp: f64 = line
            .split_whitespace()
            .next()
            .and_then(|t| t.parse().ok())
            .unwrap_or_else(|| panic!("not stamped: {line:?}\n{out}"));
        assert!(stamp >= last, "out of order: {line:?}\n{out}");
        last = stamp;
    }
    assert!(last >= 13.5, "{out}");
    let reboot = out
        .find("the unit rebooted")
        .unwrap_or_else(|| panic!("{out}"));
    assert!(out.contains("no reading"), "{out}");
    let after = &out[reboot..];
    assert!(after.contains("initialised again"), "{out}");
    let readings_after = after.lines().filter(|l| l.contains(" pan ")).count();
    assert!(
        readings_after >= 10,
        "{readings_after} readings after the reboot\n{out}"
    );
    assert!(out.contains("limit hit: [Tilt]"), "{out}");
}

/// `chameleon ptu move --pan nan`: bad input, exit 2, before the port is
/// opened (there is none here).
#[test]
fn move_to_nan_is_bad_input() {
    let output = binary()
        .args([
            "ptu",
            "--port",
            "/nonexistent/tty",
            "move",
            "--pan",
            "nan",
            "--tilt",
            "0",
        ])
        .output()
        .expect("runs");
    let (stdout, stderr) = text(&output);
    assert_eq!(output.status.code(), Some(2), "{stdout}\n{stderr}");
    assert!(stderr.contains("--pan NaN is not an angle"), "{stderr}");
}

/// `chameleon ptu move --pan 0 --tilt 31.1` on a pty: exit 2, no position
/// sent to the unit.
#[test]
fn move_outside_the_unit_exits_2_and_sends_no_position() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let settings = EmulatorSettings {
        homing_s: 0.3,
        ..EmulatorSettings::d46(unit())
    };
    let unit_link = dir.path().join("unit");
    let _emulator = PtyEmulator::spawn(settings, Some(&unit_link)).expect("a pty");
    let relay = relay(&unit_link, &dir.path().join("tty"));
    let output = binary()
        .arg("ptu")
        .arg("--port")
        .arg(&relay.link)
        .args(["move", "--pan", "0", "--tilt", "31.1"])
        .stdin(Stdio::null())
        .output()
        .expect("runs");
    let (stdout, stderr) = text(&output);
    assert_eq!(output.status.code(), Some(2), "{stdout}\n{stderr}");
    assert!(
        stderr.contains("--tilt 31.1 deg (605 pos) lies outside"),
        "{stderr}"
    );
    let sent = String::from_utf8_lossy(&relay.sent()).into_owned();
    let positions = sent
        .split(' ')
        .filter(|w| (w.starts_with("PP") || w.starts_with("TP")) && w.len() > 2)
        .collect::<Vec<_>>();
    assert!(
        positions.is_empty(),
        "positions sent: {positions:?} in {sent:?}"
    );
    assert!(sent.contains("V "), "the tool talked to the unit: {sent:?}");
}
