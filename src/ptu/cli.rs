//! `chameleon ptu ...` and `chameleon ptu-emulator`: the bench tools for a unit.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;

use crate::config::{Config, PtuConfig};
use crate::ptu::bench::{Bench, check_angles, unit_toml};
use crate::ptu::driver::link::SerialLink;
use crate::ptu::emulator::core::{EmulatorSettings, Fault};
use crate::ptu::emulator::pty::PtyEmulator;

#[derive(Debug, Clone, clap::Args)]
pub struct PtuArgs {
    /// Serial device of the unit, e.g. /dev/ttyUSB0.
    #[arg(long, value_name = "PATH")]
    pub(crate) port: String,
    #[arg(long, default_value_t = 9600)]
    pub(crate) baud: u32,
    #[command(subcommand)]
    pub(crate) command: PtuCommandArg,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub(crate) enum PtuCommandArg {
    /// Version, resolution, limits, speed bounds, acceleration, voltage and temperature.
    Info {
        /// Print the unit's `[side.NAME.ptu]` keys as read from it, ready to
        /// paste into the configuration.
        #[arg(long)]
        toml: bool,
    },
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
    /// Print positions and limit events, each line stamped with the seconds
    /// since the start, until Ctrl-C; glitches and power cycles are lines too.
    Monitor {
        /// Stop after this many seconds.
        #[arg(long = "duration", value_name = "SECONDS", value_parser = positive_seconds)]
        duration_s: Option<f64>,
    },
}

fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 && s <= 1e9 => Ok(s),
        _ => Err(format!(
            "expected a positive number of seconds, found {text:?}"
        )),
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct EmulatorArgs {
    /// Create this symlink to the pseudo-terminal (like socat's link=).
    #[arg(long, value_name = "PATH")]
    pub(crate) link: Option<PathBuf>,
    #[arg(long, default_value_t = 9600)]
    pub(crate) baud: u32,
    /// Homing time at power-up and reset, seconds.
    #[arg(long, default_value_t = 8.0)]
    pub(crate) homing_s: f64,
    /// ASCII commands the emulated unit processes per second.
    #[arg(long, default_value_t = 10.0)]
    pub(crate) commands_per_s: f64,
    /// Binary commands the emulated unit processes per second.
    #[arg(long, default_value_t = 30.0)]
    pub(crate) binary_commands_per_s: f64,
    /// Emulate a firmware without the binary protocol.
    #[arg(long)]
    pub(crate) no_binary: bool,
}

pub fn run(args: &PtuArgs) -> anyhow::Result<ExitCode> {
    // Bad input is refused before the port is even opened.
    if let PtuCommandArg::Move { pan, tilt } = &args.command {
        check_angles(*pan, *tilt)?;
    }
    let link = SerialLink::open(&args.port, args.baud)?;
    let template = PtuConfig {
        baud: args.baud,
        ..default_unit()?
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut notes = std::io::stderr();
    let mut bench = Bench::open(link, template, &mut notes)
        .with_context(|| format!("initialising the unit on {}", args.port))?;
    match &args.command {
        PtuCommandArg::Info { toml: true } => {
            write!(out, "{}", unit_toml(&bench.info, args.baud))?;
        }
        PtuCommandArg::Info { toml: false } => bench.info(&mut out, &mut notes)?,
        PtuCommandArg::Move { pan, tilt } => {
            bench.move_to(*pan, *tilt, &mut out, &mut notes)?;
        }
        PtuCommandArg::Halt => {
            bench.halt(&mut notes)?;
            writeln!(out, "halted")?;
        }
        PtuCommandArg::Reset => {
            bench.reset(&mut notes)?;
            writeln!(out, "reset done")?;
        }
        PtuCommandArg::Monitor { duration_s } => {
            let duration = duration_s.map(Duration::from_secs_f64);
            bench.monitor(duration, &mut out)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn default_unit() -> anyhow::Result<PtuConfig> {
    Ok(Config::embedded_default()?
        .sides
        .first()
        .context("the embedded default has no side")?
        .ptu
        .clone())
}

/// Serves an emulated unit until Ctrl-C (or SIGTERM). SIGUSR1 power-cycles
/// it (`Fault::PowerCycle`): the banner, then a homing of `--homing-s`
/// during which it ignores input, as after a real power cycle.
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
        use tokio::signal::unix::{SignalKind, signal};
        let mut power_cycles = signal(SignalKind::user_defined1())
            .context("cannot listen for SIGUSR1 (the power-cycle trigger)")?;
        loop {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => break,
                Some(()) = power_cycles.recv() => {
                    emulator.inject(Fault::PowerCycle);
                    println!("power cycle (SIGUSR1): homing for {} s", args.homing_s);
                }
            }
        }
        anyhow::Ok(())
    })?;
    drop(emulator);
    Ok(ExitCode::SUCCESS)
}
