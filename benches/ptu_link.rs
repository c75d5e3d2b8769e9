//! The PTU link through the emulator on a pseudo-terminal: command-to-reply
//! latency (unit processing unlimited: wire and tty only) and the rate the
//! D46's own processing limit allows (10 ASCII commands/s), at 9600 and
//! 38400 baud. One iteration is one `PP` query answered.
//!
//! `cargo bench --bench ptu_link`; the README quotes the medians.

use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

use chameleon::config::Config;
use chameleon::messages::Axis;
use chameleon::ptu::ascii::command::AxisItem;
use chameleon::ptu::driver::link::SerialLink;
use chameleon::ptu::driver::session::{Session, SessionSettings};
use chameleon::ptu::emulator::core::EmulatorSettings;
use chameleon::ptu::emulator::pty::PtyEmulator;

fn ready(baud: u32, commands_per_s: f64) -> (PtyEmulator, Session<SerialLink>) {
    let unit = Config::embedded_default().expect("valid default").sides[0]
        .ptu
        .clone();
    let settings = EmulatorSettings {
        baud,
        commands_per_s,
        homing_s: 0.1,
        ..EmulatorSettings::d46(unit.clone())
    };
    let emulator = PtyEmulator::spawn(settings, None).expect("a pty");
    let path = emulator.path().display().to_string();
    let link = SerialLink::open(&path, baud).expect("the pty opens");
    let mut session = Session::new(link, unit, SessionSettings::default());
    session.initialise().expect("the emulator initialises");
    (emulator, session)
}

fn link(c: &mut Criterion) {
    let mut group = c.benchmark_group("ptu_link");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(6));
    for baud in [9600u32, 38400] {
        let (_emulator, mut session) = ready(baud, 1e6);
        group.bench_with_input(BenchmarkId::new("query_latency", baud), &baud, |b, _| {
            b.iter(|| {
                session
                    .query(Axis::Pan, AxisItem::Position)
                    .expect("a reply")
            })
        });
    }
    for baud in [9600u32, 38400] {
        let (_emulator, mut session) = ready(baud, 10.0);
        group.bench_with_input(
            BenchmarkId::new("query_at_d46_rate", baud),
            &baud,
            |b, _| {
                b.iter(|| {
                    session
                        .query(Axis::Pan, AxisItem::Position)
                        .expect("a reply")
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, link);
criterion_main!(benches);
