//! `chameleon`: the command line. It parses arguments, calls the library and
//! maps outcomes to exit codes: 0 success, 1 a run that failed, 2 bad input
//! (arguments, configuration), 3 a port, camera or table the configuration
//! names is missing at start-up.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};

use chameleon::config::{Config, ConfigError, DEFAULT_ORIGIN};
use chameleon::daemon::{self, RunOptions};

#[derive(Parser)]
#[command(
    name = "chameleon",
    version,
    about = "Controller of a chameleon-inspired active-vision head",
    after_help = "Exit codes: 0 success; 1 a run or a tool that failed; 2 bad input \
                  (arguments, configuration, scenario, an unwritable --record path); \
                  3 a serial port, camera or MPC table named in the configuration is \
                  missing at start-up (the head does not start). MPC tables made for \
                  another configuration: exit 2 from `run` and `check-config`, with the \
                  keys that changed and the `tables generate` command.\n\
                  Signals to `run`: SIGTERM or SIGINT stop it (units halted, recording \
                  closed, exit 0); SIGHUP reloads the configuration file."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the head (without --config: the embedded simulated head).
    Run {
        /// Configuration file; without it the embedded default is used.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Stop after this many seconds of run time (virtual on the simulated head).
        #[arg(long, value_name = "SECONDS", value_parser = parse_seconds)]
        duration: Option<Duration>,
        /// Record every control cycle: MCAP (frames included, for Foxglove)
        /// when FILE ends in .mcap, else JSON lines (docs/recording.md).
        #[arg(long, value_name = "FILE")]
        record: Option<PathBuf>,
        /// Run the simulated head at wall-clock speed instead of as fast as possible.
        #[arg(long)]
        realtime: bool,
        /// Write every camera's frames (PGM and timestamps.txt) to DIR/SIDE/,
        /// replayable with `side.SIDE.camera.source = "recorded"`.
        #[arg(long, value_name = "DIR")]
        record_frames: Option<PathBuf>,
    },
    /// Validate a configuration file: exit 0, or 2 with every problem listed.
    CheckConfig {
        #[arg(value_name = "FILE")]
        file: PathBuf,
    },
    /// Self-calibrate a side's camera with its pan-tilt unit as the rotation stage.
    Calibrate(chameleon::calibrate::cli::CalibrateArgs),
    /// Explicit MPC tables: generate, evaluate, describe, benchmark, plot.
    #[command(subcommand)]
    Tables(chameleon::mpc::cli::TablesCommand),
    /// Vision tools: match a template in an image (NCC).
    #[command(subcommand)]
    Vision(chameleon::vision::cli::VisionCommand),
    /// Run the scanning planner of chapter 5 on a scenario file.
    Plan(chameleon::planner::cli::PlanArgs),
    /// Talk to a PTU-D46 on a serial port (the bench tool).
    Ptu(chameleon::ptu::cli::PtuArgs),
    /// Serve an emulated PTU-D46 on a pseudo-terminal until Ctrl-C (SIGUSR1: a power cycle).
    PtuEmulator(chameleon::ptu::cli::EmulatorArgs),
    /// Replay a tracking scenario through the whole pipeline in virtual time.
    Sim(chameleon::replay::cli::SimArgs),
    /// Show what the running head is doing (from its status socket).
    Status(chameleon::daemon::status_cli::StatusArgs),
    /// Draw a recording: per side, angles against time with the modes shaded.
    Plot(chameleon::recorder::plot::PlotArgs),
}

fn parse_seconds(text: &str) -> Result<Duration, String> {
    let seconds: f64 = text
        .parse()
        .map_err(|_| format!("expected a number of seconds, found {text:?}"))?;
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 1e9) {
        return Err(format!(
            "expected a positive number of seconds, found {text:?}"
        ));
    }
    Ok(Duration::from_secs_f64(seconds))
}

fn main() -> ExitCode {
    daemon::service::init_logging();
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Run { .. } | Command::PtuEmulator(_)) {
        quiet_broken_pipe();
    }
    match cli.command {
        Command::Run {
            config,
            duration,
            record,
            realtime,
            record_frames,
        } => run(config, duration, record, realtime, record_frames),
        Command::CheckConfig { file } => check_config(&file),
        Command::Calibrate(args) => report(chameleon::calibrate::cli::run(&args)),
        Command::Tables(command) => report(chameleon::mpc::cli::run(&command)),
        Command::Vision(command) => report(chameleon::vision::cli::run(&command)),
        Command::Plan(args) => report(chameleon::planner::cli::run(&args)),
        Command::Ptu(args) => report(chameleon::ptu::cli::run(&args)),
        Command::PtuEmulator(args) => report(chameleon::ptu::cli::run_emulator(&args)),
        Command::Sim(args) => report(chameleon::replay::cli::run(&args)),
        Command::Status(args) => report(chameleon::daemon::status_cli::run(&args)),
        Command::Plot(args) => report(chameleon::recorder::plot::run(&args)),
    }
}

/// A tool whose reader has gone (`chameleon tables describe | head`) ends as
/// command-line tools do, killed by SIGPIPE (exit status 141 in a shell),
/// instead of panicking in `println!` on the broken pipe: the Rust runtime
/// ignores SIGPIPE, this restores the default. Not for `run` and
/// `ptu-emulator`, which talk to sockets and terminals and handle a peer
/// that has gone themselves; `run` prints its summary with `print_quietly`.
fn quiet_broken_pipe() {
    use nix::sys::signal::{SigHandler, Signal, signal};
    // SAFETY: SIG_DFL installs no handler, so no code runs in signal context;
    // this runs before any other thread is started.
    if let Err(e) = unsafe { signal(Signal::SIGPIPE, SigHandler::SigDfl) } {
        tracing::debug!("cannot restore SIGPIPE: {e}");
    }
}

/// Writes `text` on stdout; a reader that has gone is not an error.
fn print_quietly(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("chameleon: cannot write the summary: {e}");
        }
    }
}

/// Exit code of a tool command; its error, with causes, on stderr. Bad
/// input (a scenario, configuration or table file) exits 2, anything else 1.
fn report(outcome: anyhow::Result<ExitCode>) -> ExitCode {
    match outcome {
        Ok(code) => code,
        Err(e) => {
            let mut message = e.to_string();
            for cause in e.chain().skip(1) {
                let cause = cause.to_string();
                // thiserror messages often embed their source already.
                if !message.contains(&cause) {
                    message = format!("{message}: {cause}");
                }
            }
            eprintln!("chameleon: {message}");
            let bad_input = e.chain().any(|c| {
                c.is::<chameleon::planner::ScenarioError>()
                    || c.is::<chameleon::replay::scenario::TrackingScenarioError>()
                    || c.is::<ConfigError>()
                    || c.is::<chameleon::mpc::table::TableError>()
                    || c.is::<chameleon::vision::image_file::ImageFileError>()
                    || c.is::<chameleon::vision::cli::WindowError>()
                    || c.is::<chameleon::vision::ncc::TemplateError>()
                    || c.is::<chameleon::recorder::plot::PlotInputError>()
                    || c.is::<chameleon::ptu::bench::BadMove>()
            });
            if bad_input {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

type Loaded = (Config, String, Option<daemon::operations::ConfigFile>);

/// The configuration, its origin, and the file and text SIGHUP compares with.
fn load(config: Option<&PathBuf>) -> Result<Loaded, ConfigError> {
    match config {
        Some(path) => {
            let origin = path.display().to_string();
            let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
                path: origin.clone(),
                source,
            })?;
            let config = Config::from_file_text(&text, path)?;
            let file = daemon::operations::ConfigFile {
                path: path.clone(),
                text,
            };
            Ok((config, origin, Some(file)))
        }
        None => Config::embedded_default().map(|c| (c, DEFAULT_ORIGIN.to_string(), None)),
    }
}

fn run(
    config: Option<PathBuf>,
    duration: Option<Duration>,
    record: Option<PathBuf>,
    realtime: bool,
    record_frames: Option<PathBuf>,
) -> ExitCode {
    let config_path = config
        .clone()
        .unwrap_or_else(|| PathBuf::from("config/default.toml"));
    let (config, origin, file) = match load(config.as_ref()) {
        Ok(loaded) => loaded,
        Err(e) => {
            daemon::service::report_error(&format!("chameleon: {e}"));
            return ExitCode::from(2);
        }
    };
    let options = RunOptions {
        duration,
        record,
        realtime,
        config_origin: origin,
        config_file: file,
        record_frames,
        start_unix_s: source_date_epoch(),
    };
    match daemon::run(&config, &options) {
        Ok(summary) => {
            print_quietly(&summary.to_string());
            if summary.is_clean() {
                ExitCode::SUCCESS
            } else if summary.sides.iter().any(|s| s.link.configuration_refused) {
                // The unit does not match the configuration (logged): bad input.
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
        Err(
            e @ (daemon::RunError::Record { .. }
            | daemon::RunError::Live(chameleon::live::LiveError::Mcap { .. })
            | daemon::RunError::Graph(daemon::graph::GraphError::Camera(
                chameleon::vision::setup::SetupError::RecordFrames { .. },
            ))),
        ) => {
            daemon::service::report_error(&format!("chameleon: {e}"));
            ExitCode::from(2)
        }
        // A stale table never reaches the controller: the loader refused it; say which
        // keys changed and how to make the right tables. Exit 2: restarting cannot help.
        Err(daemon::RunError::Graph(daemon::graph::GraphError::Tables(e))) => {
            match chameleon::mpc::inputs::check(&config, &config_path) {
                Err(stale) => {
                    daemon::service::report_error(&format!("chameleon: not starting: {stale}"))
                }
                Ok(()) => daemon::service::report_error(&format!("chameleon: not starting: {e}")),
            }
            ExitCode::from(chameleon::mpc::inputs::EXIT_STALE)
        }
        Err(daemon::RunError::Missing(missing)) => {
            let mut text = "chameleon: not starting, missing at start-up:".to_string();
            for line in &missing {
                text.push_str(&format!("\n  {line}"));
            }
            daemon::service::report_error(&text);
            ExitCode::from(daemon::resources::EXIT_MISSING)
        }
        Err(e) => {
            daemon::service::report_error(&format!("chameleon: {e}"));
            ExitCode::FAILURE
        }
    }
}

/// `SOURCE_DATE_EPOCH` (the reproducible-builds convention), if set: the
/// start time written in the recording, so that a rerun is the same bytes.
fn source_date_epoch() -> Option<f64> {
    let text = std::env::var("SOURCE_DATE_EPOCH").ok()?;
    match text.trim().parse::<u64>() {
        Ok(seconds) => Some(seconds as f64),
        Err(_) => {
            tracing::warn!("SOURCE_DATE_EPOCH={text:?} is not a number of seconds; ignored");
            None
        }
    }
}

/// The configuration, then the MPC tables it needs: exit 2 when either is wrong, the
/// tables with the keys that changed and the command that makes them.
fn check_config(file: &Path) -> ExitCode {
    match Config::load(file) {
        Ok(config) => match chameleon::mpc::inputs::check(&config, file) {
            Ok(()) => {
                println!("{}: ok ({} sides)", file.display(), config.sides.len());
                ExitCode::SUCCESS
            }
            Err(stale) => {
                eprintln!("{}: {stale}", file.display());
                ExitCode::from(chameleon::mpc::inputs::EXIT_STALE)
            }
        },
        Err(e) => {
            eprintln!("{e}");
            ExitCode::from(2)
        }
    }
}
