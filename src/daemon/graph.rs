//! Building the task graph of the head: one graph, whatever drives it.
//!
//! ```text
//!                   +-------------------- planner --------------------+
//!                   | requests (watch)          ^ reports (mpsc)      |
//!                   v                           |                     v
//!  camera --frames (watch)--> vision --measurements (mpsc)--> control --commands (mpsc)--> PTU link
//!    ^                                                          ^   feedback (watch)        |
//!    |                                                          +---------------------------+
//!    +---- simulated world (pose, target) <------------------------ applied to the unit ----+
//!    |                                                                  (simulation only)
//!    +---- truth by side and frame (simulation only) ----> recorder <-- records (mpsc, try_send)
//!  (one such chain per side)
//! ```
//!
//! The graph is the same on the simulated and on the real head; what differs
//! is the [`Backends`] it is given, chosen from the configuration
//! ([`Backends::from_config`]): which PTU link each side has (the model, the
//! emulator in virtual time, or the serial driver on a port or a pty), which
//! camera (rendered, recorded or V4L2), the clock, and where the simulator's
//! truth goes. `head.backend = "hardware"` builds no simulated world at all:
//! the simulated camera and links take the world as an argument, so without
//! one they cannot be built.
//!
//! Every task is spawned on the current runtime and returns its statistics;
//! the supervisor (`daemon::supervisor`) owns the handles.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::clock::Clock;
use crate::config::{Backend, CameraSource, Config, PlannerKind, PtuPort, SideConfig, TrackingLaw};
use crate::control::law_source::{MpcSource, PidSource};
use crate::control::scan::ScanController;
use crate::control::side::{LawSource, SideController};
use crate::control::task::{ControlStats, ControlTask};
use crate::control::tracking::TrackingSettings;
use crate::daemon::fault;
use crate::daemon::operations::SideTap;
use crate::messages::{CameraStats, Liveness, PtuFeedback, SideIndex, SideReport};
use crate::mpc::head::HeadTables;
use crate::planner::dp_scan::{DpScan, DpScanError};
use crate::planner::region_sweep::RegionSweep;
use crate::planner::task::{BeliefReport, PlannerStats, PlannerTask, ScanPolicy};
use crate::ptu::LinkStats;
use crate::ptu::driver::session::SessionSettings;
use crate::ptu::driver::task::DriverTask;
use crate::ptu::emulator::core::EmulatorSettings;
use crate::ptu::emulator::pty::{PtyEmulator, PtyError};
use crate::range::pairing::{SideGeometry, StereoRange};
use crate::range::task::{RangeStats, RangeTask};
use crate::recorder::task::RecordSink;
use crate::sim::camera_task::{SimCameraInputs, SimCameraTask};
use crate::sim::link::SimLinkTask;
use crate::sim::ptu_emulated::{EmulatedLinkTask, EmulatedUnit};
use crate::sim::scene::{SharedScene, SimScene};
use crate::vision::setup::{
    CameraInputs, SetupError, camera_model, camera_task, frame_recording, frame_vision,
};
use crate::vision::task::{VisionStats, VisionTask};

/// Capacities of the bounded channels. Small: a queue that grows hides a
/// task that cannot keep up.
const MEASUREMENT_QUEUE: usize = 4;
const COMMAND_QUEUE: usize = 8;
const REPORT_QUEUE: usize = 16;
/// Room for a few frames of every side's sightings.
const SIGHTING_QUEUE: usize = 16;

/// The handles of one side's tasks.
pub(crate) struct SideTasks {
    pub(crate) name: String,
    pub(crate) camera: JoinHandle<CameraStats>,
    pub(crate) vision: JoinHandle<VisionStats>,
    pub(crate) control: JoinHandle<ControlStats>,
    pub(crate) link: JoinHandle<LinkStats>,
    /// What the live status reads of this side (`daemon::operations`).
    pub(crate) tap: SideTap,
}

pub(crate) struct Graph {
    pub(crate) sides: Vec<SideTasks>,
    pub(crate) planner: JoinHandle<PlannerStats>,
    /// The range of a target two sides hold (`range::task`).
    pub(crate) range: JoinHandle<RangeStats>,
    /// The planner's belief, for the live status.
    pub(crate) planner_belief: watch::Receiver<Option<BeliefReport>>,
    /// Emulated units (sides with `port = "emulator"`), alive until the graph is dropped.
    pub(crate) emulators: Vec<Arc<PtyEmulator>>,
    /// Whether the graph holds a simulated world (`head.backend = "sim"`).
    pub(crate) simulated_world: bool,
}

/// Whether any side is driven through the serial driver, which runs on the
/// wall clock (real bytes on a real tty), or has a real camera, so the whole
/// run must too.
pub(crate) fn needs_wall_clock(config: &Config) -> bool {
    config
        .sides
        .iter()
        .any(|s| !matches!(s.ptu.port, PtuPort::Sim | PtuPort::VirtualEmulator))
        || crate::vision::setup::needs_wall_clock(config)
}

/// How long the daemon's emulated units home at power-up (a real D46 takes
/// several seconds; this keeps test runs short while still exercising the wait).
pub(crate) const EMULATOR_HOMING_S: f64 = 2.0;

/// The tracking laws of a side, from `control.law`.
fn law_source(
    config: &Config,
    side: &SideConfig,
    tables: Option<&HeadTables>,
) -> Result<Arc<dyn LawSource>, GraphError> {
    let sample_time_s = 1.0 / config.head.frame_rate_hz;
    match (config.control.law, tables) {
        (TrackingLaw::Pid, _) => Ok(Arc::new(PidSource::new(
            &config.control.pid,
            &side.ptu,
            config.tracking_window_pos(),
            sample_time_s,
        ))),
        (TrackingLaw::Mpc, Some(tables)) => Ok(Arc::new(
            MpcSource::new(tables, &side.name).map_err(GraphError::Laws)?,
        )),
        (TrackingLaw::Mpc, None) => Err(GraphError::Laws(
            "control.law = \"mpc\" but no MPC tables were loaded".into(),
        )),
    }
}

/// The MPC tables the configuration needs (none for the PID baseline).
pub(crate) fn load_tables(config: &Config) -> Result<Option<HeadTables>, GraphError> {
    match config.control.law {
        TrackingLaw::Pid => Ok(None),
        TrackingLaw::Mpc => HeadTables::load(config)
            .map(Some)
            .map_err(GraphError::Tables),
    }
}

fn tracking_settings(config: &Config) -> TrackingSettings {
    TrackingSettings::from_config(&config.control)
}

/// Why the graph could not be built.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    #[error("cannot set up vision: {0}")]
    Vision(String),
    #[error(transparent)]
    Camera(#[from] SetupError),
    #[error(transparent)]
    Emulator(PtyError),
    #[error("cannot prepare the emulated PTU of side {side} (ptu.link = \"emulator\"): {source}")]
    EmulatedUnit {
        side: String,
        source: crate::ptu::driver::session::DriverError,
    },
    #[error(transparent)]
    Planner(#[from] DpScanError),
    #[error("cannot set up tracking: {0}")]
    Laws(String),
    #[error(transparent)]
    Tables(crate::mpc::table::TableError),
    #[error(
        "side {side}: its PTU link is simulated (`ptu.port = \"sim\"`), but head.backend is \"hardware\""
    )]
    NoWorld { side: String },
}

/// Tells the supervisor that a task has ended, however it ended: it sends
/// on drop, so a panicking task is noticed too.
struct EndGuard {
    name: String,
    ended: mpsc::UnboundedSender<String>,
}

impl Drop for EndGuard {
    fn drop(&mut self) {
        // The supervisor may already be gone at shutdown; nothing to tell then.
        let _ = self.ended.send(std::mem::take(&mut self.name));
    }
}

fn spawn_named<T: Send + 'static>(
    name: String,
    ended: &mpsc::UnboundedSender<String>,
    task: impl Future<Output = T> + Send + 'static,
) -> JoinHandle<T> {
    let guard = EndGuard {
        name,
        ended: ended.clone(),
    };
    tokio::spawn(async move {
        let _guard = guard;
        task.await
    })
}

/// The parts of the head the configuration chooses, built before any task
/// runs: the graph is wired the same way whichever they are.
pub(crate) struct Backends {
    /// The run's clock: virtual (paused tokio time) or the wall clock.
    pub(crate) clock: Clock,
    /// The simulated world, with `head.backend = "sim"` only.
    pub(crate) world: Option<SimWorld>,
    /// Emulated units on ptys (`ptu.port = "emulator"`), by side.
    pub(crate) emulators: Vec<(SideIndex, Arc<PtyEmulator>)>,
    /// Where the simulator's truth of every frame goes (the recorder).
    pub(crate) truth: RecordSink,
    /// A test-only fault to inject (`daemon::fault`); the supervisor reads it
    /// from the environment, the graph only wires it.
    pub(crate) stall: Option<fault::StallControl>,
}

/// What `head.backend = "sim"` adds: the scene (units, target, background)
/// and the emulated units in virtual time (`ptu.link = "emulator"`).
pub(crate) struct SimWorld {
    scene: SimScene,
    emulated: Vec<Option<EmulatedUnit>>,
}

impl Backends {
    /// The backends `config` asks for.
    pub(crate) fn from_config(
        config: &Config,
        clock: Clock,
        truth: &RecordSink,
        stall: Option<fault::StallControl>,
    ) -> Result<Backends, GraphError> {
        let mut scene = match config.head.backend {
            Backend::Sim => Some(SimScene::new(config)),
            Backend::Hardware => None,
        };
        let mut emulators = Vec::new();
        for (index, side) in config.sides.iter().enumerate() {
            if side.ptu.port == PtuPort::Emulator {
                let settings = EmulatorSettings {
                    baud: side.ptu.baud,
                    commands_per_s: side.ptu.command_budget_per_s,
                    homing_s: EMULATOR_HOMING_S,
                    ..EmulatorSettings::d46(side.ptu.clone())
                };
                let emulator =
                    Arc::new(PtyEmulator::spawn(settings, None).map_err(GraphError::Emulator)?);
                tracing::info!(side = %side.name, port = %emulator.path().display(), "emulated PTU-D46");
                if let Some(scene) = scene.as_mut() {
                    scene.emulate(index, emulator.clone());
                }
                emulators.push((index, emulator));
            }
        }
        let world = match scene {
            Some(mut scene) => {
                // Emulated units in virtual time are initialised before the
                // run starts, from where the model would stand
                // (`sim.start_pointing`).
                let mut emulated = Vec::new();
                for (index, side) in config.sides.iter().enumerate() {
                    emulated.push(if side.ptu.port == PtuPort::VirtualEmulator {
                        let start = scene.positions(index, Duration::ZERO);
                        let (unit, track) = EmulatedUnit::prepare(
                            &side.ptu,
                            start,
                            &config.sim.plant,
                            config.sim.seed ^ index as u64,
                        )
                        .map_err(|source| GraphError::EmulatedUnit {
                            side: side.name.clone(),
                            source,
                        })?;
                        scene.track(index, track);
                        Some(unit)
                    } else {
                        None
                    });
                }
                Some(SimWorld { scene, emulated })
            }
            None => None,
        };
        Ok(Backends {
            clock,
            world,
            emulators,
            truth: truth.clone(),
            stall,
        })
    }
}

/// What ties the graph to the run around it.
pub(crate) struct Wiring<'a> {
    /// Every record the tasks make.
    pub(crate) records: &'a RecordSink,
    pub(crate) cancel: &'a CancellationToken,
    /// Every task that ends sends its name here.
    pub(crate) ended: &'a mpsc::UnboundedSender<String>,
    pub(crate) liveness: &'a Liveness,
    /// `--record-frames DIR`: each side's camera frames go to `DIR/NAME/`.
    pub(crate) record_frames: Option<&'a std::path::Path>,
}

/// Spawns the whole graph on `backends`.
/// `tables`: [`load_tables`]' (loaded first: a configuration they do not
/// match is refused before anything moves, and the message says how to
/// regenerate them).
pub(crate) fn spawn(
    config: &Config,
    backends: Backends,
    tables: Option<HeadTables>,
    wiring: Wiring<'_>,
) -> Result<Graph, GraphError> {
    let Wiring {
        records,
        cancel,
        ended,
        liveness,
        record_frames,
    } = wiring;
    let Backends {
        clock,
        world,
        emulators,
        truth,
        stall,
    } = backends;
    let (mut scene, mut emulated) = match world {
        Some(SimWorld { scene, emulated }) => (Some(scene), emulated),
        None => (None, Vec::new()),
    };
    emulated.resize_with(config.sides.len(), || None);
    // Feedback channels first: a side on a serial port is rendered from them.
    let mut feedback_channels: Vec<_> = config
        .sides
        .iter()
        .zip(&emulated)
        .map(|(side, unit)| match unit {
            Some(unit) => watch::channel(unit.feedback()),
            // The model link is there at once; a serial driver says when.
            None => watch::channel(PtuFeedback::initial(side.ptu.port == PtuPort::Sim)),
        })
        .map(Some)
        .collect();
    if let Some(scene) = scene.as_mut() {
        for (index, side) in config.sides.iter().enumerate() {
            if let (PtuPort::Serial(_), Some((_, rx))) = (&side.ptu.port, &feedback_channels[index])
            {
                scene.report(index, rx.clone(), side.ptu.deg_per_pos());
            }
        }
    }
    let scene = scene.map(SharedScene::new);
    let simulated_world = scene.is_some();
    let (report_tx, report_rx) = mpsc::channel::<SideReport>(REPORT_QUEUE);
    // Every side's lines of sight, for the range; one side alone has none.
    let (sighting_tx, sighting_rx) = mpsc::channel(SIGHTING_QUEUE);
    let sighting_tx = (config.sides.len() >= 2).then_some(sighting_tx);
    let mut request_txs = Vec::new();
    let mut sides = Vec::new();
    for (index, side) in config.sides.iter().enumerate() {
        let (frame_tx, frame_rx) = watch::channel(None);
        let (measurement_tx, mut measurement_rx) = mpsc::channel(MEASUREMENT_QUEUE);
        if let Some(stall) = stall.as_ref().filter(|s| s.side == side.name) {
            // The test-only hook (`daemon::fault`): a relay that starves the loop.
            let (relay_tx, relay_rx) = mpsc::channel(MEASUREMENT_QUEUE);
            tokio::spawn(fault::stall_after(
                clock,
                stall.at,
                side.name.clone(),
                std::mem::replace(&mut measurement_rx, relay_rx),
                relay_tx,
                cancel.clone(),
            ));
        }
        let (command_tx, command_rx) = mpsc::channel(COMMAND_QUEUE);
        let (request_tx, request_rx) = watch::channel(None);
        let Some((feedback_tx, feedback_rx)) = feedback_channels[index].take() else {
            continue; // one channel per side, taken once
        };
        request_txs.push(request_tx);
        let (health_tx, health_rx) = watch::channel(None);
        let tap = SideTap {
            frames: frame_rx.clone(),
            feedback: feedback_rx.clone(),
            health: health_rx,
        };
        let recording = frame_recording(&side.name, record_frames)?;
        let camera: std::pin::Pin<Box<dyn Future<Output = CameraStats> + Send>> =
            match (&side.camera.source, &scene) {
                (CameraSource::Sim, Some(scene)) => Box::pin(
                    SimCameraTask::from_config(
                        config,
                        SimCameraInputs {
                            index,
                            clock,
                            scene: scene.clone(),
                            frames: frame_tx,
                            recording,
                            truth: truth.clone(),
                            cancel: cancel.clone(),
                        },
                    )
                    .map_err(|source| SetupError::Distortion {
                        side: side.name.clone(),
                        source,
                    })?
                    .run(),
                ),
                // A real camera, or (refused by the configuration already) a
                // simulated one without a world: `camera_task` says which.
                _ => camera_task(CameraInputs {
                    config,
                    index,
                    clock,
                    feedback: feedback_rx.clone(),
                    frames: frame_tx,
                    recording,
                    cancel: cancel.clone(),
                })?,
            };
        let vision = VisionTask {
            side: index,
            detector: frame_vision(&config.vision, camera_model(&side.camera))?,
            frames: frame_rx,
            measurements: measurement_tx,
            sightings: sighting_tx.clone(),
            cancel: cancel.clone(),
        };
        let control = ControlTask {
            side: index,
            side_name: side.name.clone(),
            clock,
            controller: SideController::new(
                ScanController::new(side.mount_yaw_deg, side.ptu.clone()),
                law_source(config, side, tables.as_ref())?,
                tracking_settings(config),
                &side.ptu,
                side.mount_yaw_deg,
                config.regions.clone(),
            ),
            measurements: measurement_rx,
            requests: request_rx,
            feedback: feedback_rx,
            commands: command_tx,
            reports: report_tx.clone(),
            records: Arc::new(records.clone()),
            liveness: liveness.tick_handle(index),
            cancel: cancel.clone(),
        };
        let serial_port = match &side.ptu.port {
            PtuPort::Sim | PtuPort::VirtualEmulator => None,
            PtuPort::Emulator => emulators
                .iter()
                .find(|(i, _)| *i == index)
                .map(|(_, e)| e.path().display().to_string()),
            PtuPort::Serial(path) => Some(path.clone()),
        };
        let link: std::pin::Pin<Box<dyn Future<Output = LinkStats> + Send>> =
            match (serial_port, emulated[index].take(), &scene) {
                (Some(port), _, _) => Box::pin(
                    DriverTask {
                        side: index,
                        side_name: side.name.clone(),
                        clock,
                        port,
                        unit: side.ptu.clone(),
                        settings: SessionSettings::default(),
                        commands: command_rx,
                        feedback: feedback_tx,
                        health: health_tx,
                        cancel: cancel.clone(),
                    }
                    .run(),
                ),
                (None, Some(unit), Some(scene)) => Box::pin(
                    EmulatedLinkTask {
                        side: index,
                        side_name: side.name.clone(),
                        clock,
                        config: side.ptu.clone(),
                        unit,
                        scene: scene.clone(),
                        commands: command_rx,
                        feedback: feedback_tx,
                        health: health_tx,
                        cancel: cancel.clone(),
                    }
                    .run(),
                ),
                (None, None, Some(scene)) => Box::pin(
                    SimLinkTask {
                        side: index,
                        clock,
                        unit: side.ptu.clone(),
                        scene: scene.clone(),
                        commands: command_rx,
                        feedback: feedback_tx,
                        cancel: cancel.clone(),
                    }
                    .run(),
                ),
                (None, _, None) => {
                    return Err(GraphError::NoWorld {
                        side: side.name.clone(),
                    });
                }
            };
        let name = |task: &str| format!("{task}[{}]", side.name);
        sides.push(SideTasks {
            name: side.name.clone(),
            camera: spawn_named(name("camera"), ended, camera),
            vision: spawn_named(name("vision"), ended, vision.run()),
            control: spawn_named(name("control"), ended, control.run()),
            link: spawn_named(name("ptu-link"), ended, link),
            tap,
        });
    }
    drop(report_tx);
    drop(sighting_tx);
    let range = RangeTask {
        clock,
        stereo: StereoRange::new(
            config
                .sides
                .iter()
                .map(|s| SideGeometry {
                    name: s.name.clone(),
                    mount_yaw_deg: s.mount_yaw_deg,
                    position_m: s.mount_position_m,
                })
                .collect(),
            config.vision.direction_std_deg,
            Duration::from_secs_f64(1.0 / config.head.frame_rate_hz),
        ),
        side_names: config.sides.iter().map(|s| s.name.clone()).collect(),
        sightings: sighting_rx,
        records: records.clone(),
        cancel: cancel.clone(),
    };
    let policy = match &config.planner.kind {
        PlannerKind::Sweep => ScanPolicy::Sweep(RegionSweep::new(config)),
        PlannerKind::MarkovDp(dp) => ScanPolicy::MarkovDp(Box::new(DpScan::new(config, dp)?)),
    };
    let (beliefs, planner_belief) = watch::channel(None);
    let planner = PlannerTask {
        clock,
        policy,
        side_names: config.sides.iter().map(|s| s.name.clone()).collect(),
        requests: request_txs,
        reports: report_rx,
        records: records.clone(),
        beliefs,
        cancel: cancel.clone(),
    };
    Ok(Graph {
        sides,
        planner_belief,
        planner: spawn_named("planner".to_string(), ended, planner.run()),
        range: spawn_named("range".to_string(), ended, range.run()),
        emulators: emulators.into_iter().map(|(_, e)| e).collect(),
        simulated_world,
    })
}
