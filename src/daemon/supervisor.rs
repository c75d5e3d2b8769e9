//! The supervisor: runs the graph until it should stop, then stops it in order.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, TimeMode, seconds};
use crate::config::Config;
use crate::daemon::graph::{Graph, needs_wall_clock, spawn_sim};
use crate::daemon::summary::{RecordingSummary, SideSummary, StopReason, Summary};
use crate::recorder::format::{End, FORMAT, Header, Record, VERSION};
use crate::recorder::task::{RecordSink, RecorderStats, recorder};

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
    // Open the recording before anything moves: a bad path is refused up front.
    let record_file = match &options.record {
        Some(path) => Some(File::create(path).map_err(|source| RunError::Record {
            path: path.clone(),
            source,
        })?),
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
    let mut summary = runtime.block_on(supervise(config, options, mode, record_file))?;
    summary.wall_s = wall_start.elapsed().as_secs_f64();
    Ok(summary)
}

async fn supervise(
    config: &Config,
    options: &RunOptions,
    mode: TimeMode,
    record_file: Option<File>,
) -> Result<Summary, RunError> {
    let clock = Clock::start(mode);
    let cancel = CancellationToken::new();
    let (records, recorder_task) = match record_file {
        Some(file) => {
            let (sink, task) = recorder(BufWriter::new(file), config.record.flush_every_lines);
            (sink, Some(tokio::spawn(task.run())))
        }
        None => (RecordSink::disabled(), None),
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
    let graph = spawn_sim(config, clock, &records, &cancel, &ended_tx)?;
    drop(ended_tx);
    tracing::info!(sides = config.sides.len(), ?mode, "head running");

    let stop = tokio::select! {
        _ = sleep_for(clock, options.duration) => StopReason::Duration,
        name = shutdown_signal() => StopReason::Signal(name),
        Some(task) = ended_rx.recv() => StopReason::TaskEnded(task),
    };
    match &stop {
        StopReason::TaskEnded(task) => {
            tracing::error!(%task, "a task ended on its own; stopping the head")
        }
        other => tracing::info!("stopping: {other}"),
    }
    cancel.cancel();
    let run_s = seconds(clock.now());
    let (sides, planner, failures) = collect(graph).await;
    records.record(Record::End(End {
        t_s: run_s,
        reason: stop.to_string(),
        records_lost: records.lost(),
    }));
    let lost = records.lost();
    drop(records);
    let recording = match (recorder_task, &options.record) {
        (Some(task), Some(path)) => Some(RecordingSummary {
            path: path.clone(),
            stats: task.await.unwrap_or_else(|e| RecorderStats {
                lines: 0,
                error: Some(format!("the recorder failed: {e}")),
            }),
            lost,
        }),
        _ => None,
    };
    Ok(Summary {
        stop,
        run_s,
        wall_s: 0.0,
        sides,
        planner,
        recording,
        failures,
    })
}

async fn sleep_for(clock: Clock, duration: Option<Duration>) {
    match duration {
        Some(duration) => clock.sleep_until(duration).await,
        None => std::future::pending().await,
    }
}

/// Resolves with the name of the first of SIGTERM and SIGINT (Ctrl-C).
async fn shutdown_signal() -> &'static str {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => tokio::select! {
                _ = term.recv() => "SIGTERM",
                _ = ctrl_c() => "SIGINT",
            },
            Err(e) => {
                tracing::warn!("cannot listen for SIGTERM: {e}");
                ctrl_c().await
            }
        }
    }
    #[cfg(not(unix))]
    {
        ctrl_c().await
    }
}

async fn ctrl_c() -> &'static str {
    if let Err(e) = tokio::signal::ctrl_c().await {
        tracing::warn!("cannot listen for Ctrl-C: {e}");
        std::future::pending::<()>().await;
    }
    "SIGINT"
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
