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
    use chameleon::clock::{Clock, TimeMode};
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
        let task = runtime.block_on(async { Clock::start(TimeMode::Wall) });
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
        emulator.inject(Fault::PowerCycle);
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
    let mut fast = unit();
    fast.max_speed_pos_s = 4000;
    assert!(matches!(
        session(emulator(), fast).initialise(),
        Err(DriverError::SpeedAboveUnit { unit: 2902, .. })
    ));
}
