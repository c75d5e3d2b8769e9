//! The PTU link through the emulator on a pseudo-terminal, ASCII against
//! binary: command-to-reply latency (unit processing unlimited: wire and
//! tty only), and what the D46's own processing limits allow (about 10
//! ASCII and 30 binary commands/s, vendor FAQ):
//! - one position query (`PP` / 145);
//! - both axes' speeds (`PS` + `TS` / one 234), what a 30 Hz pursuit loop
//!   sends per frame;
//! - both positions and both speeds (`PP`, `TP`, `PD`, `TD` / one 223).
//!
//! `cargo bench --bench ptu_link`; the README quotes the medians.

use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

use chameleon::config::{Config, PtuProtocol};
use chameleon::messages::{Axis, LinkProtocol};
use chameleon::ptu::ascii::command::AxisItem;
use chameleon::ptu::driver::link::SerialLink;
use chameleon::ptu::driver::scheduler::{ControlMode, Exchange};
use chameleon::ptu::driver::session::{Session, SessionSettings};
use chameleon::ptu::emulator::core::EmulatorSettings;
use chameleon::ptu::emulator::pty::PtyEmulator;

fn ready(baud: u32, protocol: PtuProtocol, limited: bool) -> (PtyEmulator, Session<SerialLink>) {
    let mut unit = Config::embedded_default().expect("valid default").sides[0]
        .ptu
        .clone();
    unit.protocol = protocol;
    let settings = EmulatorSettings {
        baud,
        homing_s: 0.1,
        ..EmulatorSettings::d46(unit.clone())
    };
    let settings = if limited {
        settings
    } else {
        EmulatorSettings {
            commands_per_s: 1e6,
            binary_commands_per_s: 1e6,
            ..settings
        }
    };
    let emulator = PtyEmulator::spawn(settings, None).expect("a pty");
    let path = emulator.path().display().to_string();
    let link = SerialLink::open(&path, baud).expect("the pty opens");
    let mut session = Session::new(link, unit, SessionSettings::default());
    session.initialise().expect("the emulator initialises");
    (emulator, session)
}

fn name(protocol: PtuProtocol) -> &'static str {
    match protocol {
        PtuProtocol::Binary => "binary",
        _ => "ascii",
    }
}

const PROTOCOLS: [PtuProtocol; 2] = [PtuProtocol::Ascii, PtuProtocol::Binary];

fn link(c: &mut Criterion) {
    let mut group = c.benchmark_group("ptu_link");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(6));
    for baud in [9600u32, 38400] {
        for protocol in PROTOCOLS {
            let (_emulator, mut session) = ready(baud, protocol, false);
            let id = BenchmarkId::new(format!("query_latency_{}", name(protocol)), baud);
            group.bench_with_input(id, &baud, |b, _| {
                b.iter(|| session.perform(Exchange::Poll(Axis::Pan)).expect("a reply"))
            });
        }
    }
    for protocol in PROTOCOLS {
        let (_emulator, mut session) = ready(9600, protocol, true);
        let expected = match protocol {
            PtuProtocol::Binary => LinkProtocol::Binary,
            _ => LinkProtocol::Ascii,
        };
        assert_eq!(session.protocol(), expected);
        let tag = name(protocol);
        group.bench_function(format!("query_at_d46_rate_{tag}"), |b| {
            b.iter(|| session.perform(Exchange::Poll(Axis::Pan)).expect("a reply"))
        });
        group.bench_function(format!("all_positions_and_speeds_at_d46_rate_{tag}"), |b| {
            b.iter(|| {
                match protocol {
                    PtuProtocol::Binary => session.perform(Exchange::PollAll).map(|_| ()),
                    _ => [
                        (Axis::Pan, AxisItem::Position),
                        (Axis::Tilt, AxisItem::Position),
                        (Axis::Pan, AxisItem::CurrentSpeed),
                        (Axis::Tilt, AxisItem::CurrentSpeed),
                    ]
                    .into_iter()
                    .try_for_each(|(axis, item)| session.query(axis, item).map(|_| ())),
                }
                .expect("replies")
            })
        });
        session
            .perform(Exchange::Mode(ControlMode::Velocity))
            .expect("CV");
        let mut k = 0i32;
        group.bench_function(format!("both_speeds_at_d46_rate_{tag}"), |b| {
            b.iter(|| {
                k = (k + 1) % 100;
                // ASCII: PS then TS; binary: one 234.
                session
                    .perform(Exchange::Speeds {
                        pan_pos_s: 100 + k,
                        tilt_pos_s: -100 - k,
                    })
                    .expect("accepted")
            })
        });
        session.halt().expect("halted");
    }
    group.finish();
}

criterion_group!(benches, link);
criterion_main!(benches);
