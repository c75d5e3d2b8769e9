//! The PTU-D46 driver session against the byte-level emulator, in virtual time.

use std::time::Duration;

use chameleon::config::{Config, PtuConfig};
use chameleon::messages::Axis;
use chameleon::ptu::ascii::command::{AxisItem, Command, UnitCommand};
use chameleon::ptu::ascii::error::UnitError;
use chameleon::ptu::driver::link::{EmulatorLink, Link};
use chameleon::ptu::driver::session::{DriverError, Session, SessionSettings};
use chameleon::ptu::emulator::core::{EmulatorSettings, Fault};
use proptest::prelude::*;

fn unit() -> PtuConfig {
    Config::embedded_default().expect("valid default").sides[0]
        .ptu
        .clone()
}

fn emulator() -> EmulatorLink {
    EmulatorLink::new(EmulatorSettings::d46(unit()))
}

fn session(link: EmulatorLink, soft: PtuConfig) -> Session<EmulatorLink> {
    Session::new(link, soft, SessionSettings::default())
}

fn ready_session() -> Session<EmulatorLink> {
    let mut s = session(emulator(), unit());
    s.initialise().expect("the emulator initialises");
    s
}

#[test]
fn initialisation_waits_out_the_homing_and_reads_the_unit() {
    let mut s = session(emulator(), unit());
    let info = s.initialise().expect("initialised").clone();
    // The emulator homes for 8 s after power-up: the session waited.
    assert!(s.link().now() > Duration::from_secs(8));
    assert!(info.version.starts_with("Pan-Tilt Controller v2.12"));
    assert_eq!(info.pan.resolution_arcsec, 185.1428);
    assert_eq!((info.pan.min_pos, info.pan.max_pos), (-3090, 3090));
    assert_eq!((info.tilt.min_pos, info.tilt.max_pos), (-907, 604));
    assert_eq!(info.pan.upper_speed_pos_s, 2902);
    assert_eq!(info.tilt.lower_speed_pos_s, 31);
    assert_eq!(info.pan.base_speed_pos_s, 1000);
    // The default configuration's unit (config/default.toml, the manual's) accelerates at 2000.
    assert_eq!(info.tilt.accel_pos_s2, 2000);
    // The modes were set explicitly: no echo, terse.
    assert_eq!(
        s.execute(Command::Unit(UnitCommand::EchoQuery)).ok(),
        Some("NOT ECHOING".into())
    );
    assert_eq!(
        s.execute(Command::Query(Axis::Pan, AxisItem::Position))
            .ok(),
        Some("0".into())
    );
}

#[test]
fn every_command_gets_its_reply() {
    let mut s = ready_session();
    for axis in [Axis::Pan, Axis::Tilt] {
        for item in AxisItem::ALL {
            let reply = s.execute(Command::Query(axis, item));
            assert!(reply.is_ok(), "{axis:?} {item:?}: {reply:?}");
        }
        for (item, value) in [
            (AxisItem::Speed, 1500),
            (AxisItem::Acceleration, 2000),
            (AxisItem::BaseSpeed, 1000),
            (AxisItem::UpperSpeed, 2902),
            (AxisItem::LowerSpeed, 31),
            (AxisItem::Position, 300),
            (AxisItem::Offset, -100),
        ] {
            let reply = s.execute(Command::Set(axis, item, value));
            assert!(reply.is_ok(), "{axis:?} {item:?} {value}: {reply:?}");
        }
    }
    for command in UnitCommand::ALL {
        let reply = s.execute(Command::Unit(command));
        assert!(reply.is_ok(), "{command:?}: {reply:?}");
    }
    // After EE/FV from the loop the unit echoes and is verbose; a new
    // initialisation puts it back and reads the moved positions.
    s.initialise().expect("re-initialised");
    assert_eq!(
        s.query(Axis::Pan, AxisItem::Position).ok(),
        Some(0),
        "R homed the unit"
    );
}

#[test]
fn await_returns_after_the_move() {
    let mut s = ready_session();
    s.move_to(Axis::Pan, 2500).expect("moved");
    let before = s.link().now();
    s.execute(Command::Unit(UnitCommand::Await))
        .expect("awaited");
    assert!(s.link().now() - before > Duration::from_secs(1));
    assert_eq!(s.query(Axis::Pan, AxisItem::Position).ok(), Some(2500));
}

#[test]
fn the_units_refusals_are_typed() {
    let mut s = ready_session();
    match s.execute(Command::Set(Axis::Tilt, AxisItem::Position, 700)) {
        Err(DriverError::Unit { error, .. }) => assert_eq!(
            error,
            UnitError::PositionAboveMax {
                axis: Axis::Tilt,
                limit: 604
            }
        ),
        other => panic!("{other:?}"),
    }
}

#[test]
fn soft_limits_outside_the_unit_are_refused_at_start() {
    let mut soft = unit();
    soft.tilt_max_pos = 700;
    let mut s = session(emulator(), soft);
    match s.initialise() {
        Err(DriverError::LimitsOutsideUnit {
            axis,
            configured,
            unit,
        }) => {
            assert_eq!(
                (axis, configured, unit),
                (Axis::Tilt, (-907, 700), (-907, 604))
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_target_outside_the_soft_limits_is_never_sent() {
    let mut soft = unit();
    soft.pan_max_pos = 1000;
    let mut s = session(emulator(), soft);
    s.initialise().expect("initialised");
    let before = s.link().core().commands_processed();
    assert!(matches!(
        s.move_to(Axis::Pan, 1001),
        Err(DriverError::OutsideSoftLimits { .. })
    ));
    assert_eq!(s.link().core().commands_processed(), before);
}

/// After any fault, the session answers correctly again (re-initialising if
/// the unit rebooted) and nothing panicked: once the motion has ended, the
/// position it reads is the emulator's.
fn recovers(s: &mut Session<EmulatorLink>, what: &str) {
    let mut errors = Vec::new();
    // A long burst of lost bytes costs one failed exchange per reply it eats.
    for _ in 0..10 {
        if s.rebooted() {
            if let Err(e) = s.initialise() {
                errors.push(format!("initialise: {e}"));
                continue;
            }
        }
        let settled = s.execute(Command::Unit(UnitCommand::Await));
        match (settled, s.query(Axis::Tilt, AxisItem::Position)) {
            (Ok(_), Ok(position)) => {
                let truth = s.link().core().ptu().axis(Axis::Tilt).position();
                assert_eq!(position, truth, "{what}");
                return;
            }
            (a, b) => errors.push(format!("{a:?} / {b:?}")),
        }
    }
    panic!("the session did not recover from {what}: {errors:?}");
}

#[test]
fn every_injected_fault_is_recovered_from() {
    for fault in [
        Fault::DropBytes(1),
        Fault::DropBytes(3),
        Fault::DropBytes(40),
        Fault::GarbleNextReply,
        Fault::LimitEvent(Axis::Pan),
        Fault::LimitEvent(Axis::Tilt),
        Fault::DelayNextReply(Duration::from_secs(2)),
        Fault::PowerCycle,
    ] {
        let mut s = ready_session();
        s.move_to(Axis::Tilt, 200).expect("moved");
        let at = s.link().now() + Duration::from_millis(20);
        s.link_mut().schedule(at, fault);
        // The exchange hit by the fault may fail; it must not panic or hang.
        let _ = s.query(Axis::Pan, AxisItem::Position);
        let _ = s.query(Axis::Pan, AxisItem::Position);
        recovers(&mut s, &format!("{fault:?}"));
        if let Fault::LimitEvent(axis) = fault {
            assert!(s.take_events().contains(&axis), "{fault:?} reported");
        }
    }
}

#[test]
fn an_unplugged_cable_is_a_link_error() {
    let mut s = ready_session();
    s.link_mut().set_unplugged(true);
    let error = s
        .query(Axis::Pan, AxisItem::Position)
        .expect_err("unplugged");
    assert!(error.is_link_lost(), "{error}");
    s.link_mut().set_unplugged(false);
    recovers(&mut s, "unplugging");
}

#[derive(Debug, Clone)]
enum Step {
    Move(Axis, i32),
    Fault(Fault),
}

fn step() -> impl Strategy<Value = Step> {
    let axis = prop_oneof![Just(Axis::Pan), Just(Axis::Tilt)];
    let fault = prop_oneof![
        (1usize..20).prop_map(Fault::DropBytes),
        Just(Fault::GarbleNextReply),
        Just(Fault::LimitEvent(Axis::Pan)),
        (0u64..1500).prop_map(|ms| Fault::DelayNextReply(Duration::from_millis(ms))),
        Just(Fault::PowerCycle),
    ];
    prop_oneof![
        4 => (axis, -5000i32..5000).prop_map(|(a, p)| Step::Move(a, p)),
        1 => fault.prop_map(Step::Fault),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn no_fault_sequence_gets_a_command_outside_the_soft_limits_through(steps in proptest::collection::vec(step(), 1..25)) {
        let mut soft = unit();
        soft.pan_min_pos = -2000;
        soft.pan_max_pos = 2500;
        soft.tilt_min_pos = -500;
        soft.tilt_max_pos = 400;
        let mut s = session(emulator(), soft);
        s.initialise().expect("initialised");
        for step in steps {
            match step {
                Step::Move(axis, position) => {
                    if s.rebooted() {
                        let _ = s.initialise();
                    }
                    let _ = s.move_to(axis, position);
                }
                Step::Fault(fault) => {
                    let at = s.link().now() + Duration::from_millis(5);
                    s.link_mut().schedule(at, fault);
                }
            }
            let core = s.link().core();
            for (axis, (lo, hi)) in [(Axis::Pan, (-2000, 2500)), (Axis::Tilt, (-500, 400))] {
                let target = core.ptu().axis(axis).target_position();
                prop_assert!(lo <= target && target <= hi, "{:?} target {} outside", axis, target);
            }
        }
        recovers(&mut s, "a random sequence");
    }
}

mod over_a_pseudo_terminal {
    //! The same driver through the kernel's tty layer, in wall-clock time.
    use super::*;
    use chameleon::ptu::driver::link::SerialLink;
    use chameleon::ptu::emulator::pty::PtyEmulator;

    fn fast_unit() -> EmulatorSettings {
        EmulatorSettings {
            baud: 38400,
            commands_per_s: 50.0,
            homing_s: 0.5,
            ..EmulatorSettings::d46(unit())
        }
    }

    #[test]
    fn the_serial_driver_initialises_moves_and_sees_the_link_vanish() {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let link = dir.path().join("ttyPTU");
        let mut emulator = PtyEmulator::spawn(fast_unit(), Some(&link)).expect("a pty");
        let port =
            SerialLink::open(link.to_str().expect("utf-8 path"), 38400).expect("the pty opens");
        let mut s = Session::new(port, unit(), SessionSettings::default());
        let info = s.initialise().expect("initialised over the pty").clone();
        assert_eq!(info.tilt.max_pos, 604);
        // The homing at power-up ran into both limits of both axes.
        assert_eq!(
            s.take_events(),
            vec![Axis::Tilt, Axis::Tilt, Axis::Pan, Axis::Pan]
        );
        s.move_to(Axis::Pan, -1500).expect("moved");
        s.move_to(Axis::Tilt, 300).expect("moved");
        s.execute(Command::Unit(UnitCommand::Await))
            .expect("awaited");
        assert_eq!(s.query(Axis::Pan, AxisItem::Position).ok(), Some(-1500));
        assert_eq!(
            emulator.with_core(|c| c.ptu().axis(Axis::Tilt).position()),
            300
        );
        // A limit event in the middle of things is an event, not a reply.
        emulator.inject(Fault::LimitEvent(Axis::Tilt));
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(s.query(Axis::Tilt, AxisItem::Position).ok(), Some(300));
        assert_eq!(s.take_events(), vec![Axis::Tilt]);
        emulator.close();
        let gone = s.query(Axis::Pan, AxisItem::Position);
        assert!(gone.is_err(), "{gone:?}");
    }
}

mod driver_task {
    //! The driver task (thread, scheduler, reconnection) against the pty emulator.
    use super::*;
    use chameleon::clock::Clock;
    use chameleon::messages::{PtuCommand, PtuFeedback};
    use chameleon::ptu::driver::task::DriverTask;
    use chameleon::ptu::emulator::pty::PtyEmulator;
    use tokio::sync::{mpsc, watch};
    use tokio_util::sync::CancellationToken;

    fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
        let start = std::time::Instant::now();
        while !done() {
            assert!(start.elapsed() < limit, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    #[test]
    fn a_power_cycle_mid_motion_is_recovered_and_a_vanished_port_reported() {
        let settings = EmulatorSettings {
            baud: 38400,
            commands_per_s: 30.0,
            homing_s: 0.5,
            ..EmulatorSettings::d46(unit())
        };
        let mut emulator = PtyEmulator::spawn(settings, None).expect("a pty");
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .expect("a runtime");
        let (command_tx, command_rx) = mpsc::channel(8);
        let (feedback_tx, feedback_rx) = watch::channel(PtuFeedback::initial(false));
        let cancel = CancellationToken::new();
        let mut unit = unit();
        unit.command_budget_per_s = 30.0;
        let task = runtime.block_on(async { Clock::start() });
        let driver = DriverTask {
            side: 0,
            side_name: "test".into(),
            clock: task,
            port: emulator.path().display().to_string(),
            unit,
            settings: SessionSettings::default(),
            commands: command_rx,
            feedback: feedback_tx,
            health: watch::channel(None).0,
            cancel: cancel.clone(),
        };
        let handle = runtime.spawn(driver.run());
        let pan_target = 1200;
        command_tx
            .blocking_send(PtuCommand::Position {
                axis: Axis::Pan,
                position_pos: pan_target,
            })
            .expect("the driver takes commands");
        // The target goes out once the unit is initialised, mid-motion we cut the power.
        wait_until("the move to start", Duration::from_secs(10), || {
            emulator.with_core(|c| c.ptu().axis(Axis::Pan).position()) > 200
        });
        let cycled_at_s = chameleon::clock::seconds(task.now());
        emulator.inject(Fault::PowerCycle);
        wait_until("the reboot seen", Duration::from_secs(5), || {
            !feedback_rx.borrow().available
        });
        // Available again with what the initialisation read after the
        // homing (near 0), not the reading from before the power cycle
        // (the first state published, looked at every millisecond).
        let start = std::time::Instant::now();
        let back = loop {
            let f = *feedback_rx.borrow();
            if f.available {
                break f;
            }
            assert!(start.elapsed() < Duration::from_secs(15), "not back: {f:?}");
            std::thread::sleep(Duration::from_millis(1));
        };
        assert!(
            back.read_at_s > cycled_at_s + 0.5,
            "{back:?} (cycled at {cycled_at_s} s)"
        );
        assert!(back.pan_pos.abs() < 200, "{back:?}");
        // The unit homes to 0 and forgets its target; the driver sees the
        // reboot, initialises again and sends the wanted target again.
        wait_until(
            "the target reached after the power cycle",
            Duration::from_secs(15),
            || emulator.with_core(|c| c.ptu().axis(Axis::Pan).position()) == pan_target,
        );
        wait_until(
            "feedback of the new position",
            Duration::from_secs(5),
            || {
                let f = *feedback_rx.borrow();
                f.available && f.pan_pos == pan_target
            },
        );
        // Pull the plug: the driver reports the head unavailable and keeps trying.
        emulator.close();
        wait_until(
            "the head reported unavailable",
            Duration::from_secs(5),
            || !feedback_rx.borrow().available,
        );
        // It keeps trying the vanished port (the first attempt at once, then
        // after 250 ms, 500 ms...): let a few fail.
        std::thread::sleep(Duration::from_secs(1));
        assert!(!feedback_rx.borrow().available);
        cancel.cancel();
        let stats = runtime.block_on(handle).expect("the task ends");
        assert!(stats.reconnects >= 1, "{stats:?}");
        assert!(stats.connect_failures >= 1, "{stats:?}");
        assert_eq!(stats.commands_refused, 0, "{stats:?}");
    }
}

#[test]
fn a_configuration_that_does_not_describe_the_unit_is_refused() {
    let mut wrong = unit();
    wrong.resolution_arcsec = 92.5714; // eighth-step figures on a half-step unit
    match session(emulator(), wrong).initialise() {
        Err(DriverError::ResolutionMismatch { configured, unit }) => {
            assert_eq!((configured, unit), (92.5714, 185.1428));
        }
        other => panic!("{other:?}"),
    }
    // The driver sets the unit's upper speed bound to the configured one;
    // the unit refuses a bound above its hardware's: the error names the key.
    let mut fast = unit();
    fast.max_speed_pos_s = 4000;
    let mut refusing = session(emulator(), fast);
    match &refusing.initialise() {
        Err(
            e @ DriverError::SettingRefused {
                key: "max_speed_pos_s",
                value: 4000,
                ..
            },
        ) => {
            assert!(e.is_configuration());
            assert!(e.to_string().contains("side.*.ptu.max_speed_pos_s"), "{e}");
        }
        other => panic!("{other:?}"),
    }
}

/// Issue 15: the unit's acceleration, speed bounds and base speed are set to
/// the configured values at start-up (read back), and the motion uses them.
#[test]
fn the_units_acceleration_and_speeds_are_set_to_the_configured_ones() {
    // A unit whose saved settings are the manual's example (acceleration
    // 2000, base 1000), configured for another acceleration and base speed.
    let mut saved = unit();
    saved.accel_pos_s2 = 2000;
    saved.base_speed_pos_s = 1000;
    saved.max_speed_pos_s = 2902;
    let link = EmulatorLink::new(EmulatorSettings {
        homing_s: 1.0,
        ..EmulatorSettings::d46(saved.clone())
    });
    let mut configured = unit();
    configured.accel_pos_s2 = 2700;
    configured.base_speed_pos_s = 500;
    configured.max_speed_pos_s = 2400;
    configured.min_speed_pos_s = 40;
    let mut s = session(link, configured);
    let info = s.initialise().expect("initialised").clone();
    let initialised = s.exchanges();
    for axis in [info.pan, info.tilt] {
        assert_eq!(
            (
                axis.accel_pos_s2,
                axis.base_speed_pos_s,
                axis.upper_speed_pos_s,
                axis.lower_speed_pos_s
            ),
            (2700, 500, 2400, 40)
        );
    }
    let motion = s.link().core().ptu().axis(Axis::Tilt).limits();
    assert_eq!(
        (motion.accel_pos_s2, motion.base_speed_pos_s),
        (2700.0, 500.0)
    );
    // The unit now refuses a speed above the configured bound itself.
    assert!(matches!(
        s.execute(Command::Set(Axis::Pan, AxisItem::Speed, 2500)),
        Err(DriverError::Unit { .. })
    ));
    // A unit that already has the configured values is not written to:
    // the four differing settings of each axis cost a set and a read back.
    let mut matching = session(
        EmulatorLink::new(EmulatorSettings {
            homing_s: 1.0,
            ..EmulatorSettings::d46(saved.clone())
        }),
        saved,
    );
    matching.initialise().expect("initialised");
    assert_eq!(initialised, matching.exchanges() + 2 * 4 * 2);
    // An acceleration the hardware does not have is refused, naming the key.
    let mut wild = unit();
    wild.accel_pos_s2 = 100_000;
    assert!(matches!(
        session(emulator(), wild).initialise(),
        Err(DriverError::SettingRefused {
            key: "accel_pos_s2",
            ..
        })
    ));
}

mod velocity {
    //! Velocity commands through the scheduler and the session, over the
    //! emulator in virtual time, as the driver thread composes them.
    use super::*;
    use chameleon::config::PtuProtocol;
    use chameleon::messages::{LinkProtocol, PtuCommand, PtuFeedback};
    use chameleon::ptu::LinkStats;
    use chameleon::ptu::budget::CommandBudget;
    use chameleon::ptu::driver::scheduler::{Exchange, Scheduler, SchedulerSettings};
    use chameleon::ptu::driver::task::processed_at;
    use chameleon::ptu::feedback::{Outcome, account};

    pub struct Drive {
        pub session: Session<EmulatorLink>,
        pub scheduler: Scheduler,
        pub state: PtuFeedback,
        pub stats: LinkStats,
        /// Start time, exchange, and how long its reply took.
        pub went: Vec<(Duration, Exchange, Duration)>,
    }

    impl Drive {
        pub fn new(session: Session<EmulatorLink>) -> Drive {
            let binary = session.protocol() == LinkProtocol::Binary;
            let per_s = unit().budget_per_s(binary);
            Drive {
                session,
                scheduler: Scheduler::new(
                    CommandBudget::new(per_s),
                    SchedulerSettings::for_unit(&unit(), binary),
                ),
                state: PtuFeedback::initial(true),
                stats: LinkStats::default(),
                went: Vec::new(),
            }
        }

        /// Runs until `until`, giving the wishes of `frame` at 30 Hz.
        pub fn run(&mut self, until: Duration, mut frame: impl FnMut(u64) -> Vec<PtuCommand>) {
            let start = self.session.link().now();
            let period = Duration::from_secs_f64(1.0 / 30.0);
            let mut k = 0u64;
            let mut next_frame = start;
            while self.session.link().now() < until {
                let now = self.session.link().now();
                if now >= next_frame {
                    for command in frame(k) {
                        self.scheduler.want(command);
                    }
                    k += 1;
                    next_frame = start + period * u32::try_from(k).unwrap_or(u32::MAX);
                }
                let Some((slot, exchange)) = self.scheduler.next(now) else {
                    self.session.link_mut().idle_until(next_frame);
                    continue;
                };
                if slot > now {
                    self.session.link_mut().idle_until(slot.min(next_frame));
                    continue;
                }
                let result = self.session.perform(exchange);
                let at = self.session.link().now();
                let outcome = match &result {
                    Ok(reading) => Outcome::Done(*reading),
                    Err(e) if e.is_refusal() => Outcome::Refused,
                    Err(_) => Outcome::Failed,
                };
                let processed = processed_at(now, at, unit().baud);
                self.scheduler
                    .done(exchange, processed, matches!(outcome, Outcome::Done(_)));
                account(
                    exchange,
                    at.as_secs_f64(),
                    outcome,
                    &mut self.state,
                    &mut self.stats,
                );
                self.state.measured_commands_per_s =
                    self.scheduler.budget().measured_per_s().unwrap_or(0.0);
                self.went.push((now, exchange, at - now));
            }
        }
    }

    pub fn session_speaking(protocol: PtuProtocol) -> Session<EmulatorLink> {
        let mut unit = unit();
        unit.protocol = protocol;
        let mut s = session(emulator(), unit);
        s.initialise().expect("the emulator initialises");
        s
    }

    pub fn speeds(pan: i32, tilt: i32) -> Vec<PtuCommand> {
        vec![
            PtuCommand::Velocity {
                axis: Axis::Pan,
                speed_pos_s: pan,
            },
            PtuCommand::Velocity {
                axis: Axis::Tilt,
                speed_pos_s: tilt,
            },
        ]
    }

    #[test]
    fn ascii_speeds_at_30_hz_go_within_the_budget_and_the_unit_follows() {
        let mut d = Drive::new(session_speaking(PtuProtocol::Ascii));
        let t0 = d.session.link().now();
        // Speeds that change every frame, then hold.
        d.run(t0 + Duration::from_secs(3), |k| {
            let k = i32::try_from(k.min(45)).unwrap_or(45);
            speeds(200 + 30 * k, -100 - 5 * k)
        });
        // Within the budget: commands spaced by 100 ms per command, and the
        // unit (10 commands/s) never made one wait: every reply within 30 ms.
        for pair in d.went.windows(2) {
            let ((t, e, _), (next, _, _)) = (pair[0], pair[1]);
            assert!(
                next - t >= Duration::from_millis(100) * e.cost(),
                "{pair:?}"
            );
        }
        // (The first waited for the unit to finish the initialisation's last command.)
        assert!(
            d.went[1..].iter().all(|w| w.2 < Duration::from_millis(30)),
            "{:?}",
            d.went
        );
        assert_eq!(d.stats.commands_refused, 0, "{:?}", d.stats);
        assert_eq!(d.stats.mode_switches, 1);
        // Coalesced: 90 frames of two wishes, at most 30 exchanges, and
        // what the unit runs is the last speed of each axis, as the
        // feedback says, with the time the unit accepted it.
        assert!(d.went.len() <= 31, "{}", d.went.len());
        assert!(d.scheduler.superseded > 60, "{}", d.scheduler.superseded);
        let core = d.session.link().core();
        for (axis, wanted) in [(Axis::Pan, 200 + 30 * 45), (Axis::Tilt, -100 - 5 * 45)] {
            let (speed, at) = d.state.speed(axis);
            assert_eq!(speed, wanted, "{axis:?}");
            assert!(at.is_some_and(|at| at > t0.as_secs_f64()));
            assert_eq!(
                core.ptu().axis(axis).commanded_velocity(),
                Some(f64::from(wanted))
            );
        }
        // A halt leaves the unit stopped, and the feedback says speed 0.
        d.scheduler.want(PtuCommand::Halt);
        let t1 = d.session.link().now();
        d.run(t1 + Duration::from_secs(3), |_| Vec::new());
        let core = d.session.link().core();
        assert!(!core.ptu().is_moving());
        assert_eq!(d.state.speed(Axis::Pan).0, 0);
        assert_eq!(
            d.state.last_applied.map(|a| a.command),
            Some(PtuCommand::Halt)
        );
    }

    #[test]
    fn a_position_after_speeds_switches_back_to_ci_and_moves_there() {
        let mut d = Drive::new(session_speaking(PtuProtocol::Ascii));
        let t0 = d.session.link().now();
        d.run(t0 + Duration::from_secs(1), |_| speeds(-900, 300));
        d.run(t0 + Duration::from_secs(5), |_| {
            vec![PtuCommand::Position {
                axis: Axis::Pan,
                position_pos: 1000,
            }]
        });
        assert_eq!(d.stats.mode_switches, 2);
        assert_eq!(
            d.session
                .execute(Command::Unit(UnitCommand::ControlQuery))
                .ok(),
            Some("INDEPENDENT".into())
        );
        let core = d.session.link().core();
        assert_eq!(core.ptu().axis(Axis::Pan).position(), 1000);
        // Tilt had a speed when CI came: it halted instead of running on.
        assert!(!core.ptu().is_moving());
        assert_eq!(d.state.speed(Axis::Tilt).0, 0);
        // The move speed was written back: the 2000-position move took the
        // trapezoid's time at the upper speed, not forever.
        assert_eq!(d.stats.commands_refused, 0);
    }

    #[test]
    fn a_speed_beyond_the_upper_bound_is_bounded_not_refused() {
        let mut d = Drive::new(session_speaking(PtuProtocol::Ascii));
        let t0 = d.session.link().now();
        d.run(t0 + Duration::from_secs(1), |_| speeds(9000, -10));
        // Every wish of the 31 frames was bounded (both axes).
        assert_eq!(d.scheduler.bounded, 62);
        assert_eq!(d.state.speed(Axis::Pan).0, 2902);
        assert_eq!(d.state.speed(Axis::Tilt).0, 0);
        assert_eq!(d.stats.commands_refused, 0);
    }
}

mod binary {
    //! The binary protocol through the session, over the emulator in virtual time.
    use super::velocity::{Drive, session_speaking, speeds};
    use super::*;
    use chameleon::config::PtuProtocol;
    use chameleon::messages::LinkProtocol;
    use chameleon::ptu::binary::command::BinaryCommand;
    use chameleon::ptu::binary::reply::Datum;
    use chameleon::ptu::binary::status::Status;
    use chameleon::ptu::driver::scheduler::{Exchange, POLL_EVERY_COMMANDS};

    fn without_binary() -> EmulatorLink {
        EmulatorLink::new(EmulatorSettings {
            binary: false,
            ..EmulatorSettings::d46(unit())
        })
    }

    #[test]
    fn auto_detects_binary_and_falls_back_to_ascii_on_a_unit_without_it() {
        assert_eq!(
            session_speaking(PtuProtocol::Auto).protocol(),
            LinkProtocol::Binary
        );
        let mut old = session(without_binary(), unit());
        old.initialise().expect("falls back");
        assert_eq!(old.protocol(), LinkProtocol::Ascii);
        // The failed probe left the link in step: ASCII answers at once.
        assert_eq!(old.query(Axis::Pan, AxisItem::Position).ok(), Some(0));
        // An old firmware is not even probed.
        let mut v1 = EmulatorSettings::d46(unit());
        v1.version = "Pan-Tilt Controller v1.09, (C)1995 DPerception".into();
        let mut s = session(EmulatorLink::new(v1), unit());
        s.initialise().expect("falls back");
        assert_eq!(s.protocol(), LinkProtocol::Ascii);
        // "binary" on a unit without it is an error that says why.
        let mut forced = unit();
        forced.protocol = PtuProtocol::Binary;
        match session(without_binary(), forced).initialise() {
            Err(DriverError::BinaryUnavailable(reason)) => {
                assert!(reason.contains("probe"), "{reason}")
            }
            other => panic!("{other:?}"),
        }
        // "ascii" does not probe.
        assert_eq!(
            session_speaking(PtuProtocol::Ascii).protocol(),
            LinkProtocol::Ascii
        );
    }

    #[test]
    fn every_opcode_the_driver_uses_is_answered_and_pipelining_reads_both_replies() {
        use BinaryCommand as B;
        let mut s = session_speaking(PtuProtocol::Binary);
        let ok = Datum::Status(Status::Ok);
        assert_eq!(s.binary(&[B::PureVelocity]).ok(), Some(vec![ok]));
        assert_eq!(
            s.binary(&[B::Speeds {
                pan: 500,
                tilt: -250
            }])
            .ok(),
            Some(vec![ok])
        );
        let t = s.link().now() + Duration::from_secs(1);
        s.link_mut().idle_until(t);
        // Two commands back to back, then both replies: a status and four values.
        let both = s
            .binary(&[B::Speed(Axis::Pan, 0), B::QueryPositionsAndSpeeds])
            .expect("pipelined");
        assert_eq!(both.len(), 5);
        assert_eq!(both[0], ok);
        let Datum::Value(pan) = both[1] else {
            panic!("{both:?}")
        };
        assert!((400..=560).contains(&pan), "{pan}");
        assert_eq!(both[4], Datum::Value(-250));
        for command in [
            B::Halt,
            B::Independent,
            B::Speed(Axis::Pan, 2902),
            B::Speed(Axis::Tilt, 2902),
            B::Position(Axis::Pan, -1000),
            B::Position(Axis::Tilt, 200),
            B::PositionsAndSpeeds {
                pan_pos: 100,
                tilt_pos: 100,
                pan_speed: 2000,
                tilt_speed: 2000,
            },
        ] {
            assert_eq!(s.binary(&[command]).ok(), Some(vec![ok]), "{command:?}");
        }
        s.execute(Command::Unit(UnitCommand::Await)).expect("await");
        assert_eq!(
            s.binary(&[B::QueryPosition(Axis::Pan), B::QueryPosition(Axis::Tilt)])
                .ok(),
            Some(vec![Datum::Value(100), Datum::Value(100)])
        );
        // A refusal is typed.
        match s.binary(&[B::Speeds { pan: 1, tilt: 1 }]) {
            Err(DriverError::BinaryRefused { status, .. }) => {
                assert_eq!(status, Status::IllegalParameters)
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn event_bytes_at_every_position_of_a_reply_are_events_never_values() {
        let mut s = session_speaking(PtuProtocol::Binary);
        s.move_to(Axis::Pan, -1234).expect("moved");
        s.move_to(Axis::Tilt, 321).expect("moved");
        s.execute(Command::Unit(UnitCommand::Await)).expect("await");
        let _ = s.take_events();
        for after in 0..=8 {
            for byte in [220u8, 221] {
                let at = s.link().now();
                s.link_mut()
                    .schedule(at, Fault::EventInNextReply { byte, after });
                let reading = s.perform(Exchange::PollAll);
                match reading {
                    Ok(r) => {
                        assert_eq!((r.pan_pos, r.tilt_pos), (Some(-1234), Some(321)));
                        // An event after the last byte is read with the next reply.
                        let next = s.perform(Exchange::Poll(Axis::Tilt));
                        assert_eq!(next.ok().and_then(|r| r.tilt_pos), Some(321));
                        let axis = if byte == 220 { Axis::Pan } else { Axis::Tilt };
                        assert_eq!(s.take_events(), vec![axis], "event after {after}");
                    }
                    // Only when the event could be a value's low byte.
                    Err(DriverError::AmbiguousReply { .. }) => {}
                    Err(e) => panic!("event after {after}: {e}"),
                }
            }
        }
        // An event byte on its own between exchanges is an event too.
        let at = s.link().now();
        s.link_mut().schedule(at, Fault::EventByte(220));
        let t = at + Duration::from_millis(50);
        s.link_mut().idle_until(t);
        assert!(s.perform(Exchange::Poll(Axis::Tilt)).is_ok());
        assert_eq!(s.take_events(), vec![Axis::Pan]);
    }

    #[test]
    fn faults_in_binary_are_recovered_from() {
        for fault in [
            Fault::DropBytes(1),
            Fault::DropBytes(5),
            Fault::GarbleNextReply,
            Fault::DelayNextReply(Duration::from_secs(2)),
            Fault::PowerCycle,
        ] {
            let mut s = session_speaking(PtuProtocol::Binary);
            let at = s.link().now() + Duration::from_millis(2);
            s.link_mut().schedule(at, fault);
            let _ = s.perform(Exchange::PollAll);
            let _ = s.perform(Exchange::PollAll);
            let mut recovered = false;
            for _ in 0..10 {
                if s.rebooted() {
                    let _ = s.initialise();
                    continue;
                }
                if let Ok(r) = s.perform(Exchange::PollAll) {
                    let truth = s.link().core().ptu().axis(Axis::Pan).position();
                    assert_eq!(r.pan_pos, Some(truth), "{fault:?}");
                    recovered = true;
                    break;
                }
            }
            assert!(recovered, "{fault:?}");
        }
    }

    #[test]
    fn binary_speeds_at_30_hz_send_both_axes_in_one_command_within_the_budget() {
        let mut d = Drive::new(session_speaking(PtuProtocol::Binary));
        let t0 = d.session.link().now();
        d.run(t0 + Duration::from_secs(3), |k| {
            let k = i32::try_from(k).unwrap_or(0);
            speeds(200 + 20 * k, -100 - 10 * k)
        });
        // The emulator's 30 binary commands/s never made an exchange wait.
        for pair in d.went.windows(2) {
            let ((t, e, _), (next, _, _)) = (pair[0], pair[1]);
            let interval = Duration::from_secs_f64(1.0 / 30.0);
            assert!(
                next - t >= interval * e.cost() - Duration::from_micros(5),
                "{pair:?}"
            );
        }
        // (A reply whose low byte looks like an event byte waits 20 ms of
        // quiet to be sure no more bytes come.)
        assert!(
            d.went[1..].iter().all(|w| w.2 < Duration::from_millis(40)),
            "{:?}",
            d.went
        );
        let combined = d
            .went
            .iter()
            .filter(|w| matches!(w.1, Exchange::Speeds { .. }))
            .count();
        let polls = d.went.iter().filter(|w| w.1 == Exchange::PollAll).count();
        // 3 s at 30 commands/s, less each command's own wire time at 9600
        // baud (6.25 ms for 234: the unit starts processing when it has
        // arrived) and the quiet waits of ambiguous-looking replies: about
        // 74 exchanges; both axes' speeds in all but one of every
        // POLL_EVERY_COMMANDS + 1, all positions in that one.
        let exchanges = d.went.len();
        assert!((70..=90).contains(&exchanges), "{exchanges}");
        let per = POLL_EVERY_COMMANDS as usize + 1;
        assert!(
            combined * per >= exchanges * (per - 1) - per,
            "{combined} of {exchanges}"
        );
        assert!(polls + 1 >= exchanges / per, "{polls} of {exchanges}");
        // The feedback says the rate the link really sustains.
        let rate = d.state.measured_commands_per_s;
        assert!((20.0..=30.0).contains(&rate), "{rate}");
        println!(
            "binary at 30 Hz: {exchanges} exchanges in 3 s, {combined} with both speeds, {polls} polls of all, {rate:.1} commands/s measured"
        );
        assert_eq!(d.stats.commands_refused, 0);
        let core = d.session.link().core();
        let (pan, _) = d.state.speed(Axis::Pan);
        assert_eq!(
            core.ptu().axis(Axis::Pan).commanded_velocity(),
            Some(f64::from(pan))
        );
        // The feedback's position is the unit's, as of the last poll: at
        // most one poll period of travel at the speed in force behind.
        let read = d.state.pan_pos;
        let poll_period_s = per as f64 / 30.0;
        let behind = f64::from((read - core.ptu().axis(Axis::Pan).position()).abs());
        assert!(
            behind <= f64::from(pan.abs()) * poll_period_s + 10.0,
            "{behind} positions behind at {pan} pos/s"
        );
    }
}
