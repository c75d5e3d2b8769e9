//! What the supervisor runs beside the task graph when the head runs as a
//! service: the live status (snapshot and events), the status socket, the
//! systemd notifications and watchdog, and SIGHUP reloads.
//!
//! None of it runs unless it is wanted (a status socket is configured or
//! `NOTIFY_SOCKET` is set): a plain `chameleon run` polls exactly the tasks it
//! always did, so the simulated head stays byte-for-byte deterministic.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::watch;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, seconds};
use crate::config::{Config, PtuPort, StatusSocket, wrap_deg};
use crate::daemon::reload::{ReloadOutcome, decide};
use crate::daemon::service::{Liveness, Notifier, Verdict, WatchdogCore, check_period};
use crate::daemon::socket::{self, SocketError};
use crate::daemon::status::{
    EventKind, HeadPosition, PlannerStatus, PtuHealth, RateMeter, STATUS_VERSION, SideStatus,
    StatusBoard, StatusSnapshot, TargetEstimate, feedback_events, parse_health, status_line,
    summarise_belief,
};
use crate::messages::{Frame, LinkProtocol, PtuFeedback};
use crate::planner::task::BeliefReport;
use crate::recorder::task::{RecordTap, RecorderSettings};

/// How often the snapshot is rebuilt.
pub(crate) const PUBLISH_PERIOD: Duration = Duration::from_millis(250);

/// Window of the frame and command rates.
const RATE_WINDOW_S: f64 = 2.0;

/// The configuration file a run was started from (what SIGHUP reads again).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ConfigFile {
    pub path: PathBuf,
    /// The text the running configuration was read from.
    pub text: String,
}

/// What the graph lets the status see of one side.
pub(crate) struct SideTap {
    pub(crate) frames: watch::Receiver<Option<Frame>>,
    pub(crate) feedback: watch::Receiver<PtuFeedback>,
    /// The unit's `O` reply, as the driver last read it (never on the model).
    pub(crate) health: watch::Receiver<Option<String>>,
}

/// The resolved socket path: `auto` means systemd's runtime directory.
pub(crate) fn socket_path(setting: &StatusSocket) -> Option<PathBuf> {
    match setting {
        StatusSocket::Off => None,
        StatusSocket::Path(path) => Some(PathBuf::from(path)),
        StatusSocket::Auto => std::env::var_os("RUNTIME_DIRECTORY")
            // systemd may list several directories, colon-separated.
            .and_then(|dirs| {
                dirs.to_string_lossy()
                    .split(':')
                    .next()
                    .map(|d| PathBuf::from(d).join("status.sock"))
            }),
    }
}

struct Meta {
    state: &'static str,
    origin: String,
    reloads: u64,
    file: Option<ConfigFile>,
}

pub(crate) struct Operations {
    board: Arc<StatusBoard>,
    liveness: Liveness,
    notifier: Notifier,
    active: bool,
    listener: Option<(tokio::net::UnixListener, PathBuf)>,
    meta: Arc<Mutex<Meta>>,
    snapshots: watch::Sender<StatusSnapshot>,
    recorder_settings: watch::Sender<RecorderSettings>,
    config: watch::Sender<Arc<Config>>,
    cancel: CancellationToken,
    tasks: Vec<JoinHandle<()>>,
}

impl Operations {
    /// Sets up (binding the status socket, if any); nothing runs yet.
    pub(crate) fn new(
        config: &Config,
        origin: &str,
        file: Option<ConfigFile>,
        recorder_settings: watch::Sender<RecorderSettings>,
    ) -> Result<Operations, SocketError> {
        let names: Vec<String> = config.sides.iter().map(|s| s.name.clone()).collect();
        let notifier = Notifier::from_env();
        let listener = match socket_path(&config.service.status_socket) {
            Some(path) => Some((socket::bind(&path)?, path)),
            None => None,
        };
        let active = listener.is_some() || notifier.enabled();
        let meta = Meta {
            state: "starting",
            origin: origin.to_string(),
            reloads: 0,
            file,
        };
        let (snapshots, _) = watch::channel(empty_snapshot(config, &meta));
        let (config_tx, _) = watch::channel(Arc::new(config.clone()));
        Ok(Operations {
            board: Arc::new(StatusBoard::new(names.clone())),
            liveness: Liveness::new(names.len()),
            notifier,
            active,
            listener,
            meta: Arc::new(Mutex::new(meta)),
            snapshots,
            recorder_settings,
            config: config_tx,
            cancel: CancellationToken::new(),
            tasks: Vec::new(),
        })
    }

    /// The control loops' liveness (a handle per side for the control tasks).
    pub(crate) fn liveness(&self) -> &Liveness {
        &self.liveness
    }

    /// The tap for the record sink, when the status is wanted.
    pub(crate) fn tap(&self) -> Option<Arc<dyn RecordTap>> {
        self.active
            .then(|| self.board.clone() as Arc<dyn RecordTap>)
    }

    /// Starts the publisher, the socket server and the notifications.
    pub(crate) fn start(
        &mut self,
        config: &Config,
        clock: Clock,
        taps: Vec<SideTap>,
        belief: watch::Receiver<Option<BeliefReport>>,
    ) {
        if !self.active {
            return;
        }
        let publisher = Publisher {
            clock,
            board: self.board.clone(),
            taps,
            belief,
            sides: config
                .sides
                .iter()
                .map(|s| SideInfo {
                    name: s.name.clone(),
                    budget: s.ptu.command_budget_per_s,
                    deg_per_pos: s.ptu.deg_per_pos(),
                    mount_yaw_deg: s.mount_yaw_deg,
                    link: match &s.ptu.port {
                        PtuPort::Sim => "model".to_string(),
                        PtuPort::Emulator => "emulator".to_string(),
                        PtuPort::VirtualEmulator => "emulator (virtual time)".to_string(),
                        PtuPort::Serial(path) => path.clone(),
                    },
                })
                .collect(),
            meta: self.meta.clone(),
            snapshots: self.snapshots.clone(),
            liveness: self.liveness.clone(),
            notifier: self.notifier.clone(),
            cancel: self.cancel.clone(),
        };
        self.tasks.push(tokio::spawn(publisher.run()));
        if let Some((listener, path)) = self.listener.take() {
            tracing::info!(socket = %path.display(), "status socket");
            self.tasks.push(tokio::spawn(socket::serve(
                listener,
                path,
                self.snapshots.subscribe(),
                self.board.clone(),
                self.cancel.clone(),
            )));
        }
    }

    /// SIGHUP: read the file again; swap whole or refuse and keep the old.
    pub(crate) fn reload(&self, clock: Clock) {
        let t_s = seconds(clock.now());
        let Ok(mut meta) = self.meta.lock() else {
            return;
        };
        let Some(file) = meta.file.clone() else {
            let why = "SIGHUP: the embedded default configuration is running; nothing to reload";
            tracing::warn!("{why}");
            self.board.emit(
                t_s,
                None,
                EventKind::ConfigReloadRefused {
                    errors: vec![why.to_string()],
                },
            );
            return;
        };
        // RELOADING then READY again, but never READY before start-up did.
        let running = meta.state == "running";
        if running {
            self.notifier.reloading();
        }
        let origin = file.path.display().to_string();
        let outcome = match std::fs::read_to_string(&file.path) {
            Ok(text) => (decide(&file.text, &text, &origin), text),
            Err(e) => (
                ReloadOutcome::Refused {
                    errors: vec![format!("cannot read configuration {origin}: {e}")],
                },
                String::new(),
            ),
        };
        match outcome {
            (ReloadOutcome::Applied { config, changed }, text) => {
                tracing::info!(changed = ?changed, "configuration reloaded from {origin}");
                self.recorder_settings
                    .send_replace(RecorderSettings::from_config(&config.record));
                self.config.send_replace(Arc::from(config));
                meta.reloads += 1;
                meta.file = Some(ConfigFile {
                    path: file.path.clone(),
                    text,
                });
                self.board
                    .emit(t_s, None, EventKind::ConfigReloaded { changed });
            }
            (ReloadOutcome::Unchanged, _) => {
                tracing::info!("configuration reloaded from {origin}: nothing changed");
                self.board
                    .emit(t_s, None, EventKind::ConfigReloaded { changed: vec![] });
            }
            (ReloadOutcome::Refused { errors }, _) => {
                tracing::error!(
                    "configuration reload refused, the running configuration stays:\n  {}",
                    errors.join("\n  ")
                );
                self.board
                    .emit(t_s, None, EventKind::ConfigReloadRefused { errors });
            }
        }
        if running {
            let status = status_line(&self.snapshots.borrow());
            self.notifier.reloaded(&status);
        }
    }

    /// The head is stopping: tell systemd and the event readers.
    pub(crate) fn stopping(&self, clock: Clock, reason: &str) {
        self.notifier.stopping();
        if let Ok(mut meta) = self.meta.lock() {
            meta.state = "stopping";
        }
        self.board.emit(
            seconds(clock.now()),
            None,
            EventKind::Stopping {
                reason: reason.to_string(),
            },
        );
    }

    /// Ends the publisher and the socket (removing its file).
    pub(crate) async fn shutdown(self) {
        self.cancel.cancel();
        for task in self.tasks {
            let _ = task.await;
        }
    }
}

fn empty_snapshot(config: &Config, meta: &Meta) -> StatusSnapshot {
    StatusSnapshot {
        version: STATUS_VERSION,
        t_s: 0.0,
        state: meta.state.to_string(),
        config: meta.origin.clone(),
        config_reloads: meta.reloads,
        sides: Vec::with_capacity(config.sides.len()),
        planner: PlannerStatus::default(),
        range: None,
    }
}

struct SideInfo {
    name: String,
    budget: f64,
    deg_per_pos: f64,
    mount_yaw_deg: f64,
    link: String,
}

struct Publisher {
    clock: Clock,
    board: Arc<StatusBoard>,
    taps: Vec<SideTap>,
    belief: watch::Receiver<Option<BeliefReport>>,
    sides: Vec<SideInfo>,
    meta: Arc<Mutex<Meta>>,
    snapshots: watch::Sender<StatusSnapshot>,
    liveness: Liveness,
    notifier: Notifier,
    cancel: CancellationToken,
}

/// Per-side memory of the publisher.
struct SideMemory {
    feedback: PtuFeedback,
    frame_rate: RateMeter,
    command_rate: RateMeter,
    link_losses: u64,
}

impl Publisher {
    async fn run(self) {
        let mut memory: Vec<SideMemory> = self
            .taps
            .iter()
            .map(|tap| SideMemory {
                feedback: *tap.feedback.borrow(),
                frame_rate: RateMeter::new(RATE_WINDOW_S),
                command_rate: RateMeter::new(RATE_WINDOW_S),
                link_losses: 0,
            })
            .collect();
        let mut ready = false;
        let mut watchdog = WatchdogCore::default();
        let watchdog_period = check_period(self.notifier.watchdog());
        let mut last_check = Instant::now();
        let mut last_status = String::new();
        let mut stalled_reported = false;
        let mut tick = tokio::time::interval(PUBLISH_PERIOD);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                _ = self.cancel.cancelled() => break,
                _ = tick.tick() => {}
            }
            let snapshot = self.snapshot(&mut memory);
            let streaming = snapshot
                .sides
                .iter()
                .all(|s| s.frames > 0 && s.head.available);
            if !ready && streaming {
                ready = true;
                if let Ok(mut meta) = self.meta.lock() {
                    if meta.state == "starting" {
                        meta.state = "running";
                    }
                }
                let snapshot = self.snapshot(&mut memory);
                let line = status_line(&snapshot);
                tracing::info!("ready: {line}");
                self.notifier.ready(&line);
                self.board.emit(snapshot.t_s, None, EventKind::Ready);
                self.snapshots.send_replace(snapshot);
                last_check = Instant::now();
                watchdog.check(&self.liveness.counts());
                continue;
            }
            // Checks run on the publish ticks: one due within half a tick
            // runs on this one, or a 0.5 s period would ping every 0.75 s.
            if ready && last_check.elapsed() + PUBLISH_PERIOD / 2 >= watchdog_period {
                last_check = Instant::now();
                match watchdog.check(&self.liveness.counts()) {
                    Verdict::Alive => {
                        stalled_reported = false;
                        if self.notifier.watchdog().is_some() {
                            self.notifier.watchdog_ping();
                        }
                    }
                    Verdict::Stalled(sides) if !stalled_reported => {
                        stalled_reported = true;
                        let names: Vec<&str> = sides
                            .iter()
                            .filter_map(|&i| self.sides.get(i).map(|s| s.name.as_str()))
                            .collect();
                        tracing::error!(
                            sides = ?names,
                            "control loop stalled: the watchdog is not pinged"
                        );
                    }
                    Verdict::Stalled(_) => {}
                }
                let line = status_line(&snapshot);
                if line != last_status {
                    self.notifier.status(&line);
                    last_status = line;
                }
            }
            self.snapshots.send_replace(snapshot);
        }
    }

    fn snapshot(&self, memory: &mut [SideMemory]) -> StatusSnapshot {
        let t_s = seconds(self.clock.now());
        let (watches, last_requests) = self.board.sides();
        let mut sides = Vec::with_capacity(self.taps.len());
        for (index, ((tap, info), memory)) in self
            .taps
            .iter()
            .zip(&self.sides)
            .zip(memory.iter_mut())
            .enumerate()
        {
            let frames = tap.frames.borrow().as_ref().map_or(0, |f| f.index + 1);
            let feedback = *tap.feedback.borrow();
            let health = tap.health.borrow().as_deref().and_then(parse_health);
            for kind in feedback_events(&memory.feedback, &feedback) {
                if kind == EventKind::PtuLinkLost {
                    memory.link_losses += 1;
                }
                self.board.emit(t_s, Some(&info.name), kind);
            }
            memory.feedback = feedback;
            let watch = watches.get(index).cloned().unwrap_or_default();
            sides.push(SideStatus {
                name: info.name.clone(),
                mode: watch.mode,
                region: watch.region,
                target_estimate: watch.target_pos.map(|[pan, tilt, pan_rate, tilt_rate]| {
                    TargetEstimate {
                        azimuth_deg: wrap_deg(info.mount_yaw_deg + pan * info.deg_per_pos),
                        elevation_deg: tilt * info.deg_per_pos,
                        azimuth_speed_deg_s: pan_rate * info.deg_per_pos,
                        elevation_speed_deg_s: tilt_rate * info.deg_per_pos,
                    }
                }),
                target_seen: watch.target_px.is_some(),
                target_px: watch.target_px,
                head: HeadPosition {
                    available: feedback.available,
                    pan_pos: feedback.pan_pos,
                    tilt_pos: feedback.tilt_pos,
                    pan_deg: f64::from(feedback.pan_pos) * info.deg_per_pos,
                    tilt_deg: f64::from(feedback.tilt_pos) * info.deg_per_pos,
                    read_at_s: feedback.read_at_s,
                },
                frame_rate_hz: memory.frame_rate.sample(t_s, frames),
                frames,
                command_rate_per_s: memory.command_rate.sample(t_s, feedback.commands_applied),
                // The budget of the protocol in force, once the link says it.
                command_budget_per_s: if feedback.commands_per_s > 0.0 {
                    feedback.commands_per_s
                } else {
                    info.budget
                },
                control_cycles: self.liveness.counts().get(index).copied().unwrap_or(0),
                ptu: PtuHealth {
                    link: info.link.clone(),
                    available: feedback.available,
                    commands_applied: feedback.commands_applied,
                    commands_refused: feedback.commands_refused,
                    link_losses: memory.link_losses,
                    protocol: match feedback.protocol {
                        LinkProtocol::Binary => "binary",
                        LinkProtocol::Ascii => "ascii",
                        LinkProtocol::Unknown => "unknown",
                    }
                    .to_string(),
                    measured_commands_per_s: feedback.measured_commands_per_s,
                    limit_events: feedback.limit_events,
                    supply_v: health.map(|h| h.0),
                    temperature_f: health.map(|h| h.1),
                },
            });
        }
        let (state, origin, reloads) = match self.meta.lock() {
            Ok(meta) => (meta.state, meta.origin.clone(), meta.reloads),
            Err(_) => ("unknown", String::new(), 0),
        };
        StatusSnapshot {
            version: STATUS_VERSION,
            t_s,
            state: state.to_string(),
            config: origin,
            config_reloads: reloads,
            sides,
            planner: PlannerStatus {
                last_requests,
                belief: self
                    .belief
                    .borrow()
                    .as_ref()
                    .and_then(|r| summarise_belief(&r.belief, &r.assigned)),
            },
            range: self.board.range(),
        }
    }
}
