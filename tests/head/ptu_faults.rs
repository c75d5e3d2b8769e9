//! Issue 19: the driver's faults, each injected into the byte-level emulator
//! in virtual time, and a seeded campaign of all of them at random moments.

use std::sync::Arc;
use std::time::Duration;

use chameleon::config::{Config, PtuConfig, PtuProtocol};
use chameleon::messages::{Axis, LinkProtocol};
use chameleon::ptu::driver::link::{EmulatorLink, Link, LinkError};
use chameleon::ptu::driver::plausible::{MARGIN_POS, TIMING_S};
use chameleon::ptu::driver::scheduler::{ControlMode, Exchange};
use chameleon::ptu::driver::session::{DriverError, Session, SessionSettings};
use chameleon::ptu::driver::task::{HALT_BOUND, silence_bound};
use chameleon::ptu::emulator::core::{EmulatorSettings, Fault};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng as StdRng;

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

fn unit(protocol: PtuProtocol) -> PtuConfig {
    let mut unit = Config::embedded_default().expect("valid default").sides[0]
        .ptu
        .clone();
    unit.protocol = protocol;
    unit
}

fn emulator(unit: &PtuConfig) -> EmulatorLink {
    EmulatorLink::new(EmulatorSettings {
        homing_s: 1.0,
        ..EmulatorSettings::d46(unit.clone())
    })
}

/// A USB serial adapter: what has arrived is delivered in chunks, so a
/// reply and what follows it come in the same read.
struct Chunky(EmulatorLink);

impl Link for Chunky {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.0.send(bytes)
    }

    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, LinkError> {
        let n = self.0.receive(buf, timeout)?;
        if n == 0 {
            return Ok(0);
        }
        let until = self.0.now() + ms(16);
        self.0.idle_until(until);
        let more = self.0.receive(&mut buf[n..], Duration::ZERO)?;
        Ok(n + more)
    }

    fn now(&self) -> Duration {
        self.0.now()
    }
}

fn ready(protocol: PtuProtocol) -> Session<EmulatorLink> {
    let unit = unit(protocol);
    let mut s = Session::new(emulator(&unit), unit, SessionSettings::default());
    s.initialise().expect("initialised");
    s
}

/// Moves both axes to `(pan, tilt)` and waits until the unit is still.
fn park(s: &mut Session<EmulatorLink>, pan: i32, tilt: i32) {
    s.perform(Exchange::Move(Axis::Pan, pan)).expect("pan");
    s.perform(Exchange::Move(Axis::Tilt, tilt)).expect("tilt");
    let until = s.link().now() + Duration::from_secs(3);
    s.link_mut().idle_until(until);
    assert!(!s.link().core().ptu().is_moving());
    let reading = s.perform(Exchange::PollAll).expect("polled");
    assert_eq!((reading.pan_pos, reading.tilt_pos), (Some(pan), Some(tilt)));
}

fn fault_now(s: &mut Session<EmulatorLink>, fault: Fault) {
    let now = s.link().now();
    s.link_mut().schedule(now, fault);
}

/// Point 1: pan at -1050 is `FB E6`; a noise byte after it, or before the
/// reply, never reaches the controller as a position.
#[test]
fn a_noise_byte_in_a_binary_reply_is_asked_again_never_taken() {
    let mut s = ready(PtuProtocol::Binary);
    assert_eq!(s.protocol(), LinkProtocol::Binary);
    park(&mut s, -1050, 63);
    for after in [2, 0, 3, 5, 8] {
        let rejected = s.rejected_readings();
        fault_now(
            &mut s,
            Fault::InsertInNextReply {
                bytes: &[0x00],
                after,
            },
        );
        let reading = s.perform(Exchange::PollAll).expect("asked again");
        assert_eq!(
            (reading.pan_pos, reading.tilt_pos),
            (Some(-1050), Some(63)),
            "noise after {after}"
        );
        // Noise before the values, or after a low byte that looks like an
        // event, fits a reading: asked again. Noise after a whole value may
        // arrive after the reply was complete, and spoils the next one.
        if after <= 2 {
            assert!(s.rejected_readings() > rejected, "noise after {after}");
        }
    }
}

/// Point 8: ASCII has no checksum; `-350` with a digit lost reads `-30`.
#[test]
fn a_digit_lost_from_an_ascii_reply_is_asked_again() {
    let mut s = ready(PtuProtocol::Ascii);
    park(&mut s, -350, 0);
    // "* -350\r\n": the '5' is at offset 4.
    fault_now(&mut s, Fault::DropInNextReply { at: 4, n: 1 });
    let reading = s.perform(Exchange::Poll(Axis::Pan)).expect("asked again");
    assert_eq!(reading.pan_pos, Some(-350));
    assert_eq!(s.rejected_readings(), 1);
}

/// Point 2: a unit switched off behind its adapter is a lost link after
/// the silence bound, not `available` for seconds.
#[test]
fn a_silent_unit_is_a_lost_link_within_the_bound() {
    for protocol in [PtuProtocol::Binary, PtuProtocol::Ascii] {
        let mut s = ready(protocol);
        let unit = unit(protocol);
        let bound = silence_bound(
            unit.budget_per_s(s.protocol() == LinkProtocol::Binary),
            SessionSettings::default().command_timeout,
        );
        s.set_silence_bound(bound);
        s.perform(Exchange::PollAll).expect("polled");
        let off = s.link().now();
        fault_now(
            &mut s,
            Fault::PowerOff {
                off: Duration::from_secs(20),
                homing: Duration::from_secs(8),
            },
        );
        let error = loop {
            match s.perform(Exchange::PollAll) {
                Err(e) if e.is_link_lost() => break e,
                other => assert!(s.link().now() - off < bound * 2, "{other:?}"),
            }
        };
        assert!(matches!(error, DriverError::Silent { .. }), "{error}");
        let took = s.link().now() - off;
        assert!(took <= bound + ms(20), "{protocol:?}: {took:?} > {bound:?}");
    }
}

/// A stop asked at `stop_at` on the link's clock.
fn stop_at(s: &mut Session<EmulatorLink>, stop_at: Duration) {
    s.set_interrupt(Arc::new(move |now| now >= stop_at));
}

/// Runs exchanges until the stop, then stops; returns whether the halt was
/// acknowledged and how long after the stop the session was done.
fn run_until_stopped(s: &mut Session<EmulatorLink>, at: Duration) -> (bool, Duration) {
    stop_at(s, at);
    for _ in 0..10_000 {
        match s.perform(Exchange::PollAll) {
            Err(DriverError::Interrupted) => break,
            _ if s.link().now() >= at => break,
            _ => {}
        }
    }
    let report = s.stop(HALT_BOUND);
    (report.acknowledged, s.link().now().saturating_sub(at))
}

/// Point 3: the stop does not wait on the link: a dropped byte, a late
/// reply, a re-homing; the halt goes at once and the session is done
/// within 200 ms of the stop, saying whether the halt was acknowledged.
#[test]
fn the_stop_halts_at_once_whatever_the_link_does() {
    // Acknowledged within the bound in binary when the link only lost or
    // garbled a byte. In ASCII at 10 commands/s the halt waits in the unit
    // behind the abandoned command (up to 200 ms): it may come after the bound,
    // and the stop then says so.
    let faults: [(Fault, bool); 5] = [
        (Fault::DropBytes(1), true),
        (Fault::GarbleNextReply, true),
        (Fault::DelayNextReply(Duration::from_secs(2)), false),
        (
            Fault::PowerOff {
                off: Duration::ZERO,
                homing: Duration::from_secs(8),
            },
            false,
        ),
        (
            Fault::PowerOff {
                off: Duration::ZERO,
                homing: Duration::from_secs(30),
            },
            false,
        ),
    ];
    for protocol in [PtuProtocol::Binary, PtuProtocol::Ascii] {
        for (fault, acknowledged) in faults {
            let mut s = ready(protocol);
            s.perform(Exchange::Mode(ControlMode::Velocity))
                .expect("CV");
            let speeds = match s.protocol() {
                LinkProtocol::Binary => Exchange::Speeds {
                    pan_pos_s: 1500,
                    tilt_pos_s: -200,
                },
                _ => Exchange::Speed(Axis::Pan, 1500),
            };
            s.perform(speeds).expect("moving");
            assert!(s.link().core().ptu().is_moving());
            let at = s.link().now() + ms(3);
            let fault_at = s.link().now() + ms(1);
            s.link_mut().schedule(fault_at, fault);
            let (acked, took) = run_until_stopped(&mut s, at);
            assert!(took <= ms(200), "{protocol:?} {fault:?}: {took:?}");
            if protocol == PtuProtocol::Binary {
                assert_eq!(acked, acknowledged, "{protocol:?} {fault:?}");
            } else if !acknowledged {
                assert!(!acked, "{protocol:?} {fault:?}");
            }
            // Acknowledged or not, a unit that hears the halt stops.
            let later = s.link().now() + Duration::from_secs(2);
            s.link_mut().idle_until(later);
            assert!(
                !s.link().core().ptu().is_moving(),
                "{protocol:?} {fault:?}: still moving"
            );
        }
    }
}

/// Point 4: one noise hit on the `PP` before the binary probe, or on the
/// probe itself, does not make `auto` fall back to ASCII.
#[test]
fn one_noise_hit_on_the_probe_does_not_decide_the_protocol() {
    /// Garbles the reply to the send that starts with `trigger` after
    /// `skip` such sends.
    struct GarbleFirst {
        link: EmulatorLink,
        trigger: &'static [u8],
        skip: usize,
        done: bool,
    }
    impl Link for GarbleFirst {
        fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
            if !self.done && bytes.starts_with(self.trigger) {
                if self.skip == 0 {
                    self.done = true;
                    let now = self.link.now();
                    self.link.schedule(now, Fault::GarbleNextReply);
                } else {
                    self.skip -= 1;
                }
            }
            self.link.send(bytes)
        }
        fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, LinkError> {
            self.link.receive(buf, timeout)
        }
        fn now(&self) -> Duration {
            self.link.now()
        }
    }
    // `PP ` goes twice for the first reading (read twice at
    // initialisation), then in the probe; 145 is the probe's opcode.
    for (trigger, skip) in [(&b"PP "[..], 2), (&[145u8][..], 0)] {
        let unit = unit(PtuProtocol::Auto);
        let link = GarbleFirst {
            link: emulator(&unit),
            trigger,
            skip,
            done: false,
        };
        let mut s = Session::new(link, unit, SessionSettings::default());
        s.initialise().expect("initialised");
        assert_eq!(s.protocol(), LinkProtocol::Binary, "{trigger:?}");
        assert!(s.link().done, "the fault was injected");
    }
    // `binary` on a unit without it: a configuration error (exit 2), after
    // the probe was repeated.
    let forced = unit(PtuProtocol::Binary);
    let link = EmulatorLink::new(EmulatorSettings {
        homing_s: 1.0,
        binary: false,
        ..EmulatorSettings::d46(forced.clone())
    });
    let mut s = Session::new(link, forced, SessionSettings::default());
    let error = s.initialise().expect_err("refused");
    assert!(error.is_configuration(), "{error}");
    assert!(error.to_string().contains("3 times"), "{error}");
}

/// Point 6: a `!T` in the same read right after a reply, and a `!P` inside
/// a reply, both reach the events; the reply is read.
#[test]
fn events_after_and_inside_a_reply_are_kept() {
    let unit = unit(PtuProtocol::Ascii);
    let mut s = Session::new(
        Chunky(emulator(&unit)),
        unit.clone(),
        SessionSettings::default(),
    );
    s.initialise().expect("initialised");
    s.take_events();
    let inject = |s: &mut Session<Chunky>, fault| {
        let now = s.link().now();
        s.link_mut().0.schedule(now, fault);
    };
    // "* 0\r\n" then "!T\r\n" in the same read.
    inject(
        &mut s,
        Fault::InsertInNextReply {
            bytes: b"!T\r\n",
            after: 100,
        },
    );
    let reading = s.perform(Exchange::Poll(Axis::Pan)).expect("read");
    assert_eq!(reading.pan_pos, Some(0));
    // The next exchange reads the rest.
    s.perform(Exchange::Poll(Axis::Tilt)).expect("read");
    assert_eq!(s.take_events(), vec![Axis::Tilt]);
    // "* !P0\r\n": the event inside the reply.
    inject(
        &mut s,
        Fault::InsertInNextReply {
            bytes: b"!P",
            after: 2,
        },
    );
    let reading = s.perform(Exchange::Poll(Axis::Pan)).expect("read");
    assert_eq!(reading.pan_pos, Some(0));
    assert_eq!(s.take_events(), vec![Axis::Pan]);
}

/// What one campaign run found.
#[derive(Debug, Default)]
struct RunReport {
    readings: u64,
    /// Readings off the unit's true position by more than the readings'
    /// timing allows, yet inside the plausibility bound (a corruption that
    /// the unit's motion since the last reading could explain).
    within_bound: u64,
    faults: u64,
    stop_took: Duration,
}

/// One run of the campaign: a few seconds of random commands and random
/// faults of every kind, then a stop at a random moment.
fn campaign_run(seed: u64) -> RunReport {
    let mut rng = StdRng::seed_from_u64(seed);
    let protocol = if rng.random_bool(0.5) {
        PtuProtocol::Binary
    } else {
        PtuProtocol::Ascii
    };
    let unit = unit(protocol);
    let mut s = Session::new(emulator(&unit), unit.clone(), SessionSettings::default());
    s.initialise().expect("initialised");
    let binary = s.protocol() == LinkProtocol::Binary;
    s.set_silence_bound(silence_bound(
        unit.budget_per_s(binary),
        SessionSettings::default().command_timeout,
    ));
    let start = s.link().now();
    let run = Duration::from_secs_f64(rng.random_range(2.0..4.0));
    let mut report = RunReport::default();
    let kinds = 10;
    let mut scheduled = Vec::new();
    for _ in 0..rng.random_range(1..=4) {
        let at = start + Duration::from_secs_f64(rng.random_range(0.0..run.as_secs_f64()));
        let fault = match rng.random_range(0..kinds) {
            0 => Fault::DropBytes(rng.random_range(1..=3)),
            1 => Fault::GarbleNextReply,
            2 => Fault::LimitEvent(if rng.random_bool(0.5) {
                Axis::Pan
            } else {
                Axis::Tilt
            }),
            3 => Fault::DelayNextReply(ms(rng.random_range(50..2000))),
            4 => Fault::PowerOff {
                off: ms(rng.random_range(0..1500)),
                homing: ms(rng.random_range(300..2000)),
            },
            5 => Fault::EventByte(rng.random_range(220..=239)),
            6 => Fault::EventInNextReply {
                byte: rng.random_range(220..=239),
                after: rng.random_range(0..9),
            },
            7 => Fault::InsertInNextReply {
                bytes: [&[0x00u8][..], &[0xFF], &[0x35], b"!P", &[0xE6]][rng.random_range(0..5)],
                after: rng.random_range(0..9),
            },
            8 => Fault::DropInNextReply {
                at: rng.random_range(0..8),
                n: 1,
            },
            _ => Fault::PowerCycle,
        };
        s.link_mut().schedule(at, fault);
        scheduled.push((at, fault));
        report.faults += 1;
    }
    let stop = start + run;
    s.link_mut().core_mut().record_motion();
    let mut history = Vec::new();
    s.set_interrupt(Arc::new(move |now| now >= stop));
    let (pan_limits, tilt_limits) = (unit.limits_pos(Axis::Pan), unit.limits_pos(Axis::Tilt));
    let max = i32::try_from(unit.max_speed_pos_s).unwrap_or(i32::MAX);
    let mut velocity = false;
    // A reading's time is estimated from its reply's arrival: TIMING_S at
    // the upper speed, and rounding.
    // Per axis: the last reading passed on, when the unit took it, its
    // error (the initialisation's, read twice and agreeing: up to the slack).
    let slack = f64::from(max) * TIMING_S + MARGIN_POS;
    let anchored = |s: &Session<EmulatorLink>| {
        [Axis::Pan, Axis::Tilt].map(|axis| s.last_accepted(axis).map(|(_, at)| (at, slack)))
    };
    let mut last_accepted = anchored(&s);
    while s.link().now() < stop {
        if s.rebooted() {
            match reinitialise(&mut s, seed) {
                Some(()) => {
                    velocity = false;
                    last_accepted = anchored(&s);
                }
                None => break,
            }
        }
        let exchange = match rng.random_range(0..6) {
            0 => {
                velocity = !velocity;
                Exchange::Mode(if velocity {
                    ControlMode::Velocity
                } else {
                    ControlMode::Independent
                })
            }
            1 if velocity && binary => Exchange::Speeds {
                pan_pos_s: rng.random_range(-max..=max),
                tilt_pos_s: rng.random_range(-max / 2..=max / 2),
            },
            1 if velocity => Exchange::Speed(Axis::Pan, rng.random_range(-max..=max)),
            1 => Exchange::Move(Axis::Pan, rng.random_range(pan_limits.0..=pan_limits.1)),
            2 if !velocity => {
                Exchange::Move(Axis::Tilt, rng.random_range(tilt_limits.0..=tilt_limits.1))
            }
            _ => Exchange::PollAll,
        };
        let began = s.link().now();
        let result = s.perform(exchange);
        match result {
            Ok(_) if matches!(exchange, Exchange::PollAll) => {
                // The oracle: the unit's own motion at the time it took
                // each reading (the emulator keeps a copy of its motion
                // model after every change).
                let motion = s.link_mut().core_mut().take_motion();
                history.extend(motion);
                for &(axis, read, at) in s.accepted_readings() {
                    report.readings += 1;
                    // The unit took the reading between the exchange's
                    // start and the time the driver gives it (a late
                    // reply is a true reading of an earlier moment): its
                    // error is the least distance to the unit's position
                    // over that interval, sampled every millisecond.
                    let true_at = |t: Duration| {
                        let model = history.iter().rev().find(|m| m.time() <= t)?;
                        let mut model = model.clone();
                        model.advance_to(t);
                        Some(model.axis(axis).position())
                    };
                    let Some(true_pos) = true_at(at) else {
                        continue;
                    };
                    let steps = at.saturating_sub(began).as_millis();
                    let error = (0..=steps)
                        .filter_map(|k| true_at(began + ms(u64::try_from(k).unwrap_or(0))))
                        .chain([true_pos])
                        .map(|p| f64::from(read.abs_diff(p)))
                        .fold(f64::INFINITY, f64::min);
                    let i = usize::from(axis == Axis::Tilt);
                    if error > slack {
                        // Only a reading the plausibility check cannot
                        // exclude: the check holds the reading within the
                        // unit's speed times the time since the last one of
                        // the axis, and the unit itself moved as far at most:
                        // twice that, and the last reading's own error.
                        let bound = last_accepted[i].map_or(0.0, |(last_at, last_error)| {
                            let dt = at.saturating_sub(last_at).as_secs_f64();
                            2.0 * (f64::from(max) * (dt + TIMING_S) + MARGIN_POS) + last_error
                        });
                        assert!(
                            error <= bound,
                            "seed {seed}: {axis:?} read {read} at {at:?}, the unit was at {true_pos} (slack {slack:.0}, plausibility bound {bound:.0}); faults {scheduled:?}"
                        );
                        report.within_bound += 1;
                    }
                    last_accepted[i] = Some((at, error));
                }
            }
            Ok(_) => {}
            Err(DriverError::Interrupted) => break,
            Err(e) if e.is_link_lost() => {
                // Reported; the daemon reconnects: so does the run.
                match reinitialise(&mut s, seed) {
                    Some(()) => {
                        velocity = false;
                        last_accepted = anchored(&s);
                    }
                    None => break,
                }
            }
            Err(e) if e.is_configuration() => panic!("seed {seed}: {e}"),
            Err(_) => {} // reported to the caller, recovered at the next exchange
        }
    }
    s.stop(HALT_BOUND);
    report.stop_took = s.link().now().saturating_sub(stop);
    assert!(
        report.stop_took <= ms(200),
        "seed {seed}: the stop took {:?}",
        report.stop_took
    );
    report
}

/// Initialises the unit again as the daemon's reconnection does (a fault
/// during it fails that attempt, the next one starts over); `None` when
/// the stop came first. Five failed attempts in a row fail the run.
fn reinitialise(s: &mut Session<EmulatorLink>, seed: u64) -> Option<()> {
    let mut errors = Vec::new();
    for _ in 0..5 {
        match s.initialise() {
            Ok(_) => return Some(()),
            Err(DriverError::Interrupted) => return None,
            Err(e) => errors.push(e.to_string()),
        }
    }
    panic!("seed {seed}: the unit was not initialised again: {errors:?}");
}

/// The campaign: 1,000 seeded runs of a few seconds of virtual time, every
/// fault kind at random moments. No reading outside what the unit can be at
/// reaches the caller, every run recovers (re-initialisations succeed, the
/// runs go on) and every stop is done within 200 ms of virtual time.
#[test]
fn a_thousand_runs_of_random_faults() {
    let mut readings = 0;
    let mut within_bound = 0;
    let mut faults = 0;
    let mut worst_stop = Duration::ZERO;
    for seed in 0..1000 {
        let report = campaign_run(seed);
        readings += report.readings;
        within_bound += report.within_bound;
        faults += report.faults;
        worst_stop = worst_stop.max(report.stop_took);
    }
    assert!(readings > 10_000, "{readings} readings");
    assert!(faults >= 1000);
    eprintln!(
        "campaign: {faults} faults, {readings} readings checked, {within_bound} wrong within the plausibility bound, worst stop {worst_stop:?}"
    );
    // A corruption the motion can explain is rare: at most one in a thousand.
    assert!(
        within_bound * 1000 <= readings,
        "{within_bound} of {readings}"
    );
}

/// A link that keeps what was sent through it, with the time.
struct Sends<L> {
    link: L,
    sent: Vec<(Duration, Vec<u8>)>,
}

impl<L: Link> Link for Sends<L> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.sent.push((self.link.now(), bytes.to_vec()));
        self.link.send(bytes)
    }

    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, LinkError> {
        self.link.receive(buf, timeout)
    }

    fn now(&self) -> Duration {
        self.link.now()
    }
}

/// Exchanges as the control loop makes them (polls and speeds in `CV`),
/// with a power cycle `offset` after the third: every exchange is answered
/// until the one the banner interrupts, which ends with `Rebooted`; returns
/// how long after the power cycle, and whether anything was sent after it.
fn power_cycle_in_the_loop<L: Link>(
    mut s: Session<Sends<L>>,
    offset: Duration,
    schedule: impl Fn(&mut L, Duration),
) -> (Duration, bool) {
    s.initialise().expect("initialised");
    let binary = s.protocol() == LinkProtocol::Binary;
    let unit = unit(if binary {
        PtuProtocol::Binary
    } else {
        PtuProtocol::Ascii
    });
    s.set_silence_bound(silence_bound(
        unit.budget_per_s(binary),
        SessionSettings::default().command_timeout,
    ));
    s.perform(Exchange::Mode(ControlMode::Velocity))
        .expect("CV");
    let speeds = if binary {
        Exchange::Speeds {
            pan_pos_s: 300,
            tilt_pos_s: 100,
        }
    } else {
        Exchange::Speed(Axis::Pan, 300)
    };
    let mut cycled_at = None;
    for k in 0..20 {
        if k == 3 {
            let at = s.link().now() + offset;
            schedule(&mut s.link_mut().link, at);
            cycled_at = Some(at);
        }
        let exchange = if k % 2 == 0 {
            Exchange::PollAll
        } else {
            speeds
        };
        match s.perform(exchange) {
            Ok(_) => assert!(!s.rebooted(), "{exchange:?} answered after the banner"),
            Err(DriverError::Rebooted { .. }) => {
                assert!(s.rebooted());
                let cycled = cycled_at.expect("the error comes after the power cycle");
                let took = s.link().now().saturating_sub(cycled);
                // Nothing more goes to the homing unit before the owner
                // initialises it again (binary: the exchanges refuse;
                // ASCII: the owner checks `rebooted()`, as the task does).
                let sent = s.link().sent.len();
                if binary {
                    assert!(matches!(
                        s.perform(speeds),
                        Err(DriverError::Rebooted { .. })
                    ));
                    assert_eq!(s.link().sent.len(), sent);
                }
                return (
                    took,
                    s.link().sent.iter().any(|(t, _)| *t > cycled + ms(150)),
                );
            }
            Err(e) => panic!("{exchange:?} after a power cycle {offset:?} in: {e}"),
        }
    }
    panic!("the power cycle {offset:?} in went unnoticed");
}

/// Point 2, the power cycle: the banner ends the exchange it interrupts
/// with `Rebooted` in either protocol, whatever byte of a binary reply or
/// command it falls on, read as it comes or in a USB adapter's chunks: not
/// a silence beyond the bound (a lost link, reconnected), nor a refusal (the
/// banner's CR is status 13), and nothing more is sent to the homing unit.
#[test]
fn a_power_cycle_is_seen_at_its_banner_in_either_protocol() {
    for protocol in [PtuProtocol::Binary, PtuProtocol::Ascii] {
        let unit = unit(protocol);
        let mut worst = Duration::ZERO;
        for offset in (0..40).map(ms) {
            let plain = Sends {
                link: emulator(&unit),
                sent: Vec::new(),
            };
            let chunky = Sends {
                link: Chunky(emulator(&unit)),
                sent: Vec::new(),
            };
            let settings = SessionSettings::default();
            let runs = [
                power_cycle_in_the_loop(
                    Session::new(plain, unit.clone(), settings.clone()),
                    offset,
                    |l, at| l.schedule(at, Fault::PowerCycle),
                ),
                power_cycle_in_the_loop(
                    Session::new(chunky, unit.clone(), settings),
                    offset,
                    |l, at| l.0.schedule(at, Fault::PowerCycle),
                ),
            ];
            for (took, sent_later) in runs {
                worst = worst.max(took);
                assert!(
                    !sent_later,
                    "{protocol:?}: sent to the homing unit ({offset:?})"
                );
            }
        }
        println!("{protocol:?}: Rebooted at most {worst:?} after the power cycle");
        // The banner (85 bytes, 89 ms at 9600 baud), the pause after a
        // reply that fits nothing (60 ms), a command's wire time.
        assert!(worst <= ms(250), "{protocol:?}: {worst:?}");
    }
}

/// The wait for a homing unit (at start-up, after a reboot) repeats the
/// barrier every command timeout: a homing unit drops what it is sent, so the
/// wait ends within one timeout and the `V` reply of the homing's end,
/// whatever the homing's length (with the resynchronisation's four timeouts
/// it could end up to 2.4 s late).
#[test]
fn the_wait_for_a_homing_unit_ends_within_a_command_timeout_of_the_homing() {
    let settings = SessionSettings::default();
    let mut worst = Duration::ZERO;
    for homing_ms in [500, 1000, 2300, 3000, 4700, 8000] {
        let unit = unit(PtuProtocol::Auto);
        let link = EmulatorLink::new(EmulatorSettings {
            homing_s: homing_ms as f64 / 1000.0,
            ..EmulatorSettings::d46(unit.clone())
        });
        let mut s = Session::new(link, unit, settings.clone());
        s.wait_answering(Duration::from_secs(60))
            .expect("the unit answers after its homing");
        let late = s.link().now().saturating_sub(ms(homing_ms));
        worst = worst.max(late);
        // The V reply: about 90 bytes at 9600 baud, and the unit's command interval.
        assert!(
            late <= settings.command_timeout + ms(250),
            "answered {late:?} after a {homing_ms} ms homing"
        );
    }
    println!("the wait ended at most {worst:?} after the homing");
}
