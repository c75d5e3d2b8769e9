//! `chameleon ptu ...` and `chameleon ptu-emulator`: the bench tools for a unit.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;

use crate::config::{Config, PtuConfig};
use crate::messages::Axis;
use crate::ptu::ascii::command::{AxisItem, Command, UnitCommand};
use crate::ptu::driver::link::SerialLink;
use crate::ptu::driver::session::{DriverError, Session, SessionSettings, UnitInfo};
use crate::ptu::emulator::core::EmulatorSettings;
use crate::ptu::emulator::pty::PtyEmulator;

#[derive(Debug, Clone, clap::Args)]
pub struct PtuArgs {
    /// Serial device of the unit, e.g. /dev/ttyUSB0.
    #[arg(long, value_name = "PATH")]
    pub port: String,
    #[arg(long, default_value_t = 9600)]
    pub baud: u32,
    #[command(subcommand)]
    pub command: PtuCommandArg,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum PtuCommandArg {
    /// Version, resolution, limits, speed bounds, acceleration, voltage and temperature.
    Info,
    /// Move to absolute angles (degrees) and wait for the end of the motion.
    Move {
        #[arg(long, allow_hyphen_values = true)]
        pan: f64,
        #[arg(long, allow_hyphen_values = true)]
        tilt: f64,
    },
    /// Halt both axes.
    Halt,
    /// Reset and recalibrate (homing; takes several seconds).
    Reset,
    /// Print positions and limit events until Ctrl-C.
    Monitor,
}

#[derive(Debug, Clone, clap::Args)]
pub struct EmulatorArgs {
    /// Create this symlink to the pseudo-terminal (like socat's link=).
    #[arg(long, value_name = "PATH")]
    pub link: Option<PathBuf>,
    #[arg(long, default_value_t = 9600)]
    pub baud: u32,
    /// Homing time at power-up and reset, seconds.
    #[arg(long, default_value_t = 8.0)]
    pub homing_s: f64,
    /// ASCII commands the emulated unit processes per second.
    #[arg(long, default_value_t = 10.0)]
    pub commands_per_s: f64,
    /// Binary commands the emulated unit processes per second.
    #[arg(long, default_value_t = 30.0)]
    pub binary_commands_per_s: f64,
    /// Emulate a firmware without the binary protocol.
    #[arg(long)]
    pub no_binary: bool,
}

/// A session whose soft limits are the unit's own: the bench tool may go
/// wherever the unit allows, and nowhere else.
fn open(args: &PtuArgs) -> anyhow::Result<(Session<SerialLink>, UnitInfo)> {
    let link = SerialLink::open(&args.port, args.baud)?;
    // Until the unit has said what it is, nothing may move: soft limits 0..0
    // and the lowest speed pass any unit's check; resolution is taken from
    // a first reading.
    let mut inside = PtuConfig {
        pan_min_pos: 0,
        pan_max_pos: 0,
        tilt_min_pos: 0,
        tilt_max_pos: 0,
        max_speed_pos_s: 1,
        ..default_unit()?
    };
    let mut session = Session::new(link, inside.clone(), SessionSettings::default());
    let info = match session.initialise() {
        Err(DriverError::ResolutionMismatch { unit, .. }) => {
            inside.resolution_arcsec = unit;
            session.set_soft_limits(inside.clone());
            session.initialise()
        }
        other => other,
    }
    .with_context(|| format!("initialising the unit on {}", args.port))?
    .clone();
    inside.pan_min_pos = info.pan.min_pos;
    inside.pan_max_pos = info.pan.max_pos;
    inside.tilt_min_pos = info.tilt.min_pos;
    inside.tilt_max_pos = info.tilt.max_pos;
    session.set_soft_limits(inside);
    Ok((session, info))
}

fn default_unit() -> anyhow::Result<PtuConfig> {
    let config = Config::embedded_default().map_err(|e| anyhow::anyhow!("{e}"))?;
    config
        .sides
        .first()
        .map(|s| s.ptu.clone())
        .context("the embedded default has no side")
}

pub fn run(args: &PtuArgs) -> anyhow::Result<ExitCode> {
    let (mut session, info) = open(args)?;
    match &args.command {
        PtuCommandArg::Info => {
            let health = session.execute(Command::Unit(UnitCommand::Health))?;
            println!("version: {}", info.version);
            println!("protocol: {:?}", session.protocol());
            for (name, axis) in [("pan", &info.pan), ("tilt", &info.tilt)] {
                let deg = axis.resolution_arcsec / 3600.0;
                println!(
                    "{name}: resolution {} arcsec/pos ({deg:.5} deg), limits {}..{} pos ({:.2}..{:.2} deg), \
                     speed {}..{} pos/s (base {}), acceleration {} pos/s^2",
                    axis.resolution_arcsec,
                    axis.min_pos,
                    axis.max_pos,
                    f64::from(axis.min_pos) * deg,
                    f64::from(axis.max_pos) * deg,
                    axis.lower_speed_pos_s,
                    axis.upper_speed_pos_s,
                    axis.base_speed_pos_s,
                    axis.accel_pos_s2,
                );
            }
            println!("health: {health}");
        }
        PtuCommandArg::Move { pan, tilt } => {
            for (axis, deg, resolution) in [
                (Axis::Pan, *pan, info.pan.resolution_arcsec),
                (Axis::Tilt, *tilt, info.tilt.resolution_arcsec),
            ] {
                let position = (deg * 3600.0 / resolution).round();
                let position = if position.abs() < f64::from(i32::MAX) {
                    position as i32
                } else {
                    i32::MAX
                };
                session.move_to(axis, position)?;
            }
            session.execute(Command::Unit(UnitCommand::Await))?;
            let pan = session.query(Axis::Pan, AxisItem::Position)?;
            let tilt = session.query(Axis::Tilt, AxisItem::Position)?;
            println!("pan {pan} pos, tilt {tilt} pos");
        }
        PtuCommandArg::Halt => {
            session.halt()?;
            println!("halted");
        }
        PtuCommandArg::Reset => {
            session.execute(Command::Unit(UnitCommand::Reset))?;
            println!("reset done");
        }
        PtuCommandArg::Monitor => loop {
            let pan = session.query(Axis::Pan, AxisItem::Position)?;
            let tilt = session.query(Axis::Tilt, AxisItem::Position)?;
            let events = session.take_events();
            println!(
                "pan {pan:6} tilt {tilt:6}{}",
                if events.is_empty() {
                    String::new()
                } else {
                    format!("  limit hit: {events:?}")
                }
            );
            std::thread::sleep(Duration::from_millis(200));
        },
    }
    Ok(ExitCode::SUCCESS)
}

/// Serves an emulated unit until Ctrl-C (or SIGTERM).
pub fn run_emulator(args: &EmulatorArgs) -> anyhow::Result<ExitCode> {
    let settings = EmulatorSettings {
        baud: args.baud,
        homing_s: args.homing_s,
        commands_per_s: args.commands_per_s,
        binary_commands_per_s: args.binary_commands_per_s,
        binary: !args.no_binary,
        ..EmulatorSettings::d46(default_unit()?)
    };
    let emulator = PtyEmulator::spawn(settings, args.link.as_deref())?;
    println!("PTU-D46 emulator on {}", emulator.path().display());
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let _ = tokio::signal::ctrl_c().await;
    });
    drop(emulator);
    Ok(ExitCode::SUCCESS)
}
