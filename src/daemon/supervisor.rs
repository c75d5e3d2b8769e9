//! The supervisor: runs the graph until it should stop, then stops it in order.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, TimeMode, seconds};
use crate::config::Config;
use crate::daemon::fault;
use crate::daemon::graph::{self, Backends, Graph, Wiring, needs_wall_clock};
use crate::daemon::operations::{ConfigFile, Operations, SideTap};
use crate::daemon::resources;
use crate::daemon::signals::{SignalRequest, Signals};
use crate::daemon::socket::SocketError;
use crate::daemon::summary::{RecordingSummary, SideSummary, StopReason, Summary};
use crate::recorder::format::{End, FORMAT, Header, Record, VERSION};
use crate::recorder::rotate::RotatingFile;
use crate::recorder::task::{RecordSink, RecorderSettings, RecorderStats, recorder};

/// How to run, beyond the configuration.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOptions {
    /// Stop after this much run time (virtual on the simulated head).
    pub duration: Option<Duration>,
    /// Write the recording here.
    pub record: Option<PathBuf>,
    /// Run the simulated head at wall-clock speed.
    pub realtime: bool,
    /// Where the configuration came from, for the recording's header.
    pub config_origin: String,
    /// The file it was read from, if any: what SIGHUP reads again.
    pub config_file: Option<ConfigFile>,
    /// Write every camera's frames here, one folder per side (`--record-frames`).
    pub record_frames: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("cannot create the recording {path}: {source}")]
    Record {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot start the async runtime: {0}")]
    Runtime(std::io::Error),
    #[error(transparent)]
    Graph(#[from] crate::daemon::graph::GraphError),
    /// Start-up check: resources the configuration names are not there.
    #[error("not starting: {}", .0.join("; "))]
    Missing(Vec<String>),
    #[error(transparent)]
    Socket(#[from] SocketError),
    #[error(transparent)]
    Fault(#[from] fault::FaultError),
}

/// Runs the head described by `config` until it should stop.
pub fn run(config: &Config, options: &RunOptions) -> Result<Summary, RunError> {
    let wall = needs_wall_clock(config);
    if wall && !(options.realtime || config.sim.realtime) {
        tracing::info!("a side uses the serial driver: the run goes at wall-clock speed");
    }
    let mode = if wall || options.realtime || config.sim.realtime {
        TimeMode::Wall
    } else {
        TimeMode::Virtual
    };
    // Never start half-configured: every port, camera and table first.
    let missing = resources::missing(&resources::required(config));
    if !missing.is_empty() {
        return Err(RunError::Missing(missing));
    }
    // Open the recording before anything moves: a bad path is refused up front.
    let settings = RecorderSettings::from_config(&config.record);
    let record_file = match &options.record {
        Some(path) => Some(
            RotatingFile::create(path, settings.rotation).map_err(|source| RunError::Record {
                path: path.clone(),
                source,
            })?,
        ),
        None => None,
    };
    // One thread: the simulated head is deterministic only if task polling
    // order is, which a current-thread runtime guarantees.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(mode == TimeMode::Virtual)
        .build()
        .map_err(RunError::Runtime)?;
    let wall_start = Instant::now();
    let outcome = runtime.block_on(supervise(config, options, mode, record_file));
    // A PTU worker abandoned while it initialised a unit must not hold the
    // exit (dropping the runtime would wait for its thread).
    runtime.shutdown_timeout(Duration::from_millis(10));
    let mut summary = outcome?;
    summary.wall_s = wall_start.elapsed().as_secs_f64();
    Ok(summary)
}

async fn supervise(
    config: &Config,
    options: &RunOptions,
    mode: TimeMode,
    record_file: Option<RotatingFile>,
) -> Result<Summary, RunError> {
    let clock = Clock::start(mode);
    let cancel = CancellationToken::new();
    let mut signals = Signals::install();
    let (settings_tx, settings_rx) = watch::channel(RecorderSettings::from_config(&config.record));
    let mut operations = Operations::new(
        config,
        &options.config_origin,
        options.config_file.clone(),
        settings_tx,
    )?;
    let (records, recorder_task) = match record_file {
        Some(file) => {
            let (sink, task) = recorder(file, settings_rx);
            (sink, Some(tokio::spawn(task.run())))
        }
        None => (RecordSink::disabled(), None),
    };
    let records = match operations.tap() {
        Some(tap) => records.with_tap(tap),
        None => records,
    };
    records.record(Record::Header(Header {
        format: FORMAT,
        version: VERSION,
        seed: config.sim.seed,
        config: options.config_origin.clone(),
        sides: config.sides.iter().map(|s| s.name.clone()).collect(),
        frame_rate_hz: config.head.frame_rate_hz,
        time: match mode {
            TimeMode::Virtual => "virtual",
            TimeMode::Wall => "wall",
        },
    }));
    let (ended_tx, mut ended_rx) = mpsc::unbounded_channel();
    // The test-only fault hook is read here, never by the graph's builder.
    let stall = fault::StallControl::from_env()?;
    let backends = Backends::from_config(config, clock, &records, stall)?;
    let graph = graph::spawn(
        config,
        backends,
        Wiring {
            records: &records,
            cancel: &cancel,
            ended: &ended_tx,
            liveness: operations.liveness(),
            record_frames: options.record_frames.as_deref(),
        },
    )?;
    drop(ended_tx);
    operations.start(
        config,
        clock,
        side_taps(&graph),
        graph.planner_belief.clone(),
    );
    tracing::info!(sides = config.sides.len(), ?mode, "head running");

    let duration = sleep_for(clock, options.duration);
    tokio::pin!(duration);
    let stop = loop {
        tokio::select! {
            _ = &mut duration => break StopReason::Duration,
            request = signals.next() => match request {
                SignalRequest::Stop(name) => break StopReason::Signal(name),
                SignalRequest::Reload => operations.reload(clock),
            },
            Some(task) = ended_rx.recv() => break StopReason::TaskEnded(task),
        }
    };
    let stop_started = Instant::now();
    operations.stopping(clock, &stop.to_string());
    match &stop {
        StopReason::TaskEnded(task) => {
            tracing::error!(%task, "a task ended on its own; stopping the head")
        }
        other => tracing::info!("stopping: {other}"),
    }
    cancel.cancel();
    let run_s = seconds(clock.now());
    let simulated_world = graph.simulated_world;
    let (sides, planner, failures) = collect(graph).await;
    records.record(Record::End(End {
        t_s: run_s,
        reason: stop.to_string(),
        records_lost: records.lost(),
    }));
    let lost = records.lost();
    drop(records);
    operations.shutdown().await;
    let recording = match (recorder_task, &options.record) {
        (Some(task), Some(path)) => Some(RecordingSummary {
            path: path.clone(),
            stats: task.await.unwrap_or_else(|e| RecorderStats {
                lines: 0,
                rotations: 0,
                error: Some(format!("the recorder failed: {e}")),
            }),
            lost,
        }),
        _ => None,
    };
    tracing::info!(
        "stopped in {:.1} ms (units halted, recording closed)",
        stop_started.elapsed().as_secs_f64() * 1e3
    );
    Ok(Summary {
        stop,
        run_s,
        wall_s: 0.0,
        sides,
        planner,
        recording,
        failures,
        simulated_world,
    })
}

async fn sleep_for(clock: Clock, duration: Option<Duration>) {
    match duration {
        Some(duration) => clock.sleep_until(duration).await,
        None => std::future::pending().await,
    }
}

/// What the live status reads of every side.
fn side_taps(graph: &Graph) -> Vec<SideTap> {
    graph
        .sides
        .iter()
        .map(|side| SideTap {
            frames: side.tap.frames.clone(),
            feedback: side.tap.feedback.clone(),
            health: side.tap.health.clone(),
        })
        .collect()
}

/// Waits for every task and gathers its statistics; a task that panicked
/// gives default statistics and a line in `failures`.
async fn collect(
    graph: Graph,
) -> (
    Vec<SideSummary>,
    crate::planner::task::PlannerStats,
    Vec<String>,
) {
    let mut failures = Vec::new();
    let mut sides = Vec::new();
    for side in graph.sides {
        let camera = join(&side.name, "camera", side.camera, &mut failures).await;
        let vision = join(&side.name, "vision", side.vision, &mut failures).await;
        let control = join(&side.name, "control", side.control, &mut failures).await;
        let link = join(&side.name, "ptu-link", side.link, &mut failures).await;
        sides.push(SideSummary {
            name: side.name,
            camera,
            vision,
            control,
            link,
        });
    }
    let planner = join("head", "planner", graph.planner, &mut failures).await;
    drop(graph.emulators);
    (sides, planner, failures)
}

async fn join<T: Default>(
    side: &str,
    task: &str,
    handle: JoinHandle<T>,
    failures: &mut Vec<String>,
) -> T {
    match handle.await {
        Ok(stats) => stats,
        Err(e) => {
            let failure = format!("task {task}[{side}] failed: {e}");
            tracing::error!("{failure}");
            failures.push(failure);
            T::default()
        }
    }
}
