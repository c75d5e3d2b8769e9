//! The supervisor: runs the graph until it should stop, then stops it in order.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, TimeMode, seconds};
use crate::config::Config;
use crate::daemon::fault;
use crate::daemon::graph::{self, Backends, Graph, GraphError, Wiring, needs_wall_clock};
use crate::daemon::operations::{ConfigFile, Operations, SideTap};
use crate::daemon::resources;
use crate::daemon::signals::{SignalRequest, Signals};
use crate::daemon::socket::SocketError;
use crate::daemon::summary::{RecordingSummary, SideSummary, StopReason, Summary};
use crate::mpc::head::HeadTables;
use crate::planner::task::PlannerStats;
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
    /// When the run starts, seconds since the Unix epoch, for the recording's
    /// header and message times; `None`: the wall clock now. A fixed start
    /// makes two runs of one configuration and seed the same bytes.
    pub start_unix_s: Option<f64>,
}

/// Whether `--record` asks for MCAP (`.mcap`) rather than JSON lines.
pub(crate) fn is_mcap(path: &std::path::Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

fn now_unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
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
    #[error(transparent)]
    Live(#[from] crate::live::LiveError),
}

/// Runs the head described by `config` until it should stop.
pub fn run(config: &Config, options: &RunOptions) -> Result<Summary, RunError> {
    let wall = needs_wall_clock(config);
    if wall && !(options.realtime || config.sim.realtime) {
        tracing::info!("a side uses the serial driver: the run goes at wall-clock speed");
    }
    let live_view = config.service.live_view;
    if live_view.is_some() && !(wall || options.realtime || config.sim.realtime) {
        tracing::info!("the live view is on: the run goes at wall-clock speed");
    }
    let mode = if wall || options.realtime || config.sim.realtime || live_view.is_some() {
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
    let start_unix_s = options.start_unix_s.unwrap_or_else(now_unix_s);
    let mcap = options.record.as_deref().filter(|p| is_mcap(p));
    let live = match (live_view, mcap) {
        (None, None) => None,
        (listen, mcap) => Some(crate::live::LiveView::open(
            config,
            listen,
            mcap,
            start_unix_s,
        )?),
    };
    let record_file = match options.record.as_ref().filter(|p| !is_mcap(p)) {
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
    let mut live = live;
    let outcome = runtime.block_on(supervise(
        config,
        options,
        mode,
        record_file,
        live.as_mut(),
        start_unix_s,
    ));
    // A PTU worker abandoned while it initialised a unit must not hold the
    // exit (dropping the runtime would wait for its thread).
    runtime.shutdown_timeout(Duration::from_millis(10));
    if let Some(live) = live {
        live.stop();
    }
    let mut summary = outcome?;
    summary.wall_s = wall_start.elapsed().as_secs_f64();
    Ok(summary)
}

async fn supervise(
    config: &Config,
    options: &RunOptions,
    mode: TimeMode,
    record_file: Option<RotatingFile>,
    mut live: Option<&mut crate::live::LiveView>,
    start_unix_s: f64,
) -> Result<Summary, RunError> {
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
    // The live view and MCAP recording see what the JSON recorder sees.
    let records = match live.as_ref().and_then(|l| l.tap()) {
        Some(tap) => records.with_tap(tap),
        None => records,
    };
    records.record(Record::Header(Header {
        format: FORMAT,
        version: VERSION,
        chameleon_version: env!("CARGO_PKG_VERSION").to_string(),
        start_unix_s,
        seed: config.sim.seed,
        config: options.config_origin.clone(),
        config_text: match &options.config_file {
            Some(file) => file.text.clone(),
            None if options.config_origin == crate::config::DEFAULT_ORIGIN => {
                crate::config::DEFAULT_TOML.to_string()
            }
            None => String::new(),
        },
        config_resolved: format!("{config:#?}"),
        sides: config.sides.iter().map(|s| s.name.clone()).collect(),
        mount_yaw_deg: config.sides.iter().map(|s| s.mount_yaw_deg).collect(),
        frame_rate_hz: config.head.frame_rate_hz,
        time: match mode {
            TimeMode::Virtual => "virtual",
            TimeMode::Wall => "wall",
        },
    }));
    let (ended_tx, mut ended_rx) = mpsc::unbounded_channel();
    // The test-only fault hook is read here, never by the graph's builder.
    let stall = fault::StallControl::from_env()?;
    // Loading and checking the MPC tables takes hundreds of milliseconds: a
    // stop asked meanwhile is served at once (nothing is commanded yet).
    let loading = tables_unless_stopped(config, &mut signals).await;
    // The run's time starts once the tables are there: `--duration` and the
    // recording's times count the head's run, not its start-up.
    let clock = Clock::start();
    let (graph, live_task, stopped) = match loading {
        Loading::Stopped(name) => (None, None, Some(StopReason::Signal(name))),
        Loading::Loaded(tables) => {
            let tables = tables?;
            let backends = Backends::from_config(config, clock, &records, stall)?;
            let graph = graph::spawn(
                config,
                backends,
                tables,
                Wiring {
                    records: &records,
                    cancel: &cancel,
                    ended: &ended_tx,
                    liveness: operations.liveness(),
                    record_frames: options.record_frames.as_deref(),
                },
            )?;
            let live_task = live.as_mut().and_then(|l| {
                l.spawn(
                    graph.sides.iter().map(|s| s.tap.frames.clone()).collect(),
                    graph.planner_belief.clone(),
                )
            });
            operations.start(
                config,
                clock,
                side_taps(&graph),
                graph.planner_belief.clone(),
            );
            tracing::info!(sides = config.sides.len(), ?mode, "head running");
            (Some(graph), live_task, None)
        }
    };
    drop(ended_tx);

    let duration = sleep_for(clock, options.duration);
    tokio::pin!(duration);
    let stop = match stopped {
        Some(stop) => stop,
        None => loop {
            tokio::select! {
                _ = &mut duration => break StopReason::Duration,
                request = signals.next() => match request {
                    SignalRequest::Stop(name) => break StopReason::Signal(name),
                    SignalRequest::Reload => operations.reload(clock),
                },
                Some(task) = ended_rx.recv() => break StopReason::TaskEnded(task),
            }
        },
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
    let simulated_world = graph.as_ref().is_some_and(|g| g.simulated_world);
    let (sides, planner, range, failures) = match graph {
        Some(graph) => collect(graph).await,
        None => (
            Vec::new(),
            PlannerStats::default(),
            crate::range::task::RangeStats::default(),
            Vec::new(),
        ),
    };
    records.record(Record::End(End {
        t_s: run_s,
        reason: stop.to_string(),
        records_lost: records.lost(),
    }));
    let lost = records.lost();
    drop(records);
    operations.shutdown().await;
    let live_stats = match live_task {
        Some(task) => Some(task.await.unwrap_or_else(|e| crate::live::LiveStats {
            error: Some(format!("the live view failed: {e}")),
            ..Default::default()
        })),
        None => None,
    };
    let recording = match (recorder_task, &options.record) {
        (None, Some(path)) if is_mcap(path) => live_stats.map(|live| RecordingSummary {
            path: path.clone(),
            stats: RecorderStats {
                lines: live.messages,
                rotations: 0,
                error: live.error,
            },
            lost: lost + live.lost,
        }),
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
        range,
        recording,
        failures,
        simulated_world,
    })
}

/// How the start-up's table loading ended.
enum Loading {
    Loaded(Result<Option<HeadTables>, GraphError>),
    /// A stop signal came first.
    Stopped(&'static str),
}

/// Loads the MPC tables on a blocking thread, ending early for a stop
/// signal (the thread is abandoned; the runtime's shutdown does not wait
/// for it). A SIGHUP meanwhile changes nothing: the head is not running yet.
async fn tables_unless_stopped(config: &Config, signals: &mut Signals) -> Loading {
    let owned = config.clone();
    let mut loading = tokio::task::spawn_blocking(move || graph::load_tables(&owned));
    loop {
        tokio::select! {
            loaded = &mut loading => {
                return Loading::Loaded(loaded.unwrap_or_else(|e| {
                    Err(GraphError::Laws(format!("loading the MPC tables failed: {e}")))
                }));
            }
            request = signals.next() => match request {
                SignalRequest::Stop(name) => return Loading::Stopped(name),
                SignalRequest::Reload => {
                    tracing::info!("SIGHUP while starting: ignored (the head is not running yet)");
                }
            },
        }
    }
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
    crate::range::task::RangeStats,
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
    let range = join("head", "range", graph.range, &mut failures).await;
    drop(graph.emulators);
    (sides, planner, range, failures)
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
