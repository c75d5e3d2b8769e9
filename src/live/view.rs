//! The shell of the live view and the MCAP recording: a Foxglove context
//! with a WebSocket server and an MCAP writer as its sinks, and the task
//! that turns records and frames into messages on its channels.
//!
//! Channel policy: the control loop never waits on a client or the disk.
//! Records reach the live task through [`LiveTap`] (`try_send` on a bounded
//! queue; a full queue counts the record as lost), frames through one small
//! forwarder per camera doing the same. The WebSocket server runs on its own
//! one-thread runtime and gives each client a bounded queue that drops its
//! oldest message when the client is slow (the SDK's lossy data plane), so a
//! stalled client costs the head nothing but the encoding.

use std::fs::File;
use std::io::BufWriter;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use foxglove::messages::{CameraCalibration, FrameTransforms, ImageAnnotations, RawImage};
use foxglove::{Channel, Context, McapCompression, McapWriteOptions, McapWriterHandle};
use tokio::sync::{mpsc, watch};

use crate::config::Config;
use crate::live::topics::{
    self, BELIEF_TOPIC, END_TOPIC, HEADER_TOPIC, PLAN_TOPIC, PlannerBelief, PlannerStep,
    RECORD_TOPIC, RunEnd, RunHeader, SideGeometry, SideNumbers, SideStatus, SideTopics,
    TRANSFORMS_TOPIC,
};
use crate::messages::Frame;
use crate::planner::task::BeliefReport;
use crate::recorder::format::Record;
use crate::recorder::task::{RecordTap, Truths};

/// Room for a second or so of both sides' records and frames.
pub(crate) const EVENT_QUEUE: usize = 256;
/// Messages queued per WebSocket client before its oldest are dropped. Small:
/// a frame is tens of kilobytes.
pub(crate) const CLIENT_BACKLOG: usize = 64;

/// What the live task is fed.
#[derive(Debug)]
pub(crate) enum LiveEvent {
    Record(Box<Record>),
    Frame(usize, Frame),
    Belief(BeliefReport),
}

#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("cannot create the MCAP recording {}: {source}", .path.display())]
    Mcap {
        path: PathBuf,
        source: foxglove::FoxgloveError,
    },
    #[error("cannot start the live view on {addr}: {source}")]
    Listen {
        addr: SocketAddr,
        source: foxglove::FoxgloveError,
    },
    #[error("cannot make the channel {RECORD_TOPIC}: {0}")]
    Channel(foxglove::FoxgloveError),
    #[error("cannot start the live view's runtime: {0}")]
    Runtime(std::io::Error),
}

/// The producers' end: sees every record on the producer's task.
pub(crate) struct LiveTap {
    events: mpsc::Sender<LiveEvent>,
    lost: Arc<AtomicU64>,
}

impl RecordTap for LiveTap {
    fn observe(&self, record: &Record) {
        if self
            .events
            .try_send(LiveEvent::Record(Box::new(record.clone())))
            .is_err()
        {
            self.lost.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// The WebSocket server and the runtime it runs on.
struct Server {
    ip: std::net::IpAddr,
    handle: foxglove::WebSocketServerHandle,
    runtime: tokio::runtime::Runtime,
}

/// The live view and/or MCAP recording of one run.
pub struct LiveView {
    context: Arc<Context>,
    server: Option<Server>,
    channels: Option<Channels>,
    mcap: Option<Mcap>,
    events: Option<(mpsc::Sender<LiveEvent>, mpsc::Receiver<LiveEvent>)>,
    lost: Arc<AtomicU64>,
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView")
            .field("server", &self.local_addr())
            .field("mcap", &self.mcap.is_some())
            .finish_non_exhaustive()
    }
}

/// The MCAP writer and the file it writes.
struct Mcap {
    writer: McapWriterHandle<BufWriter<File>>,
    path: PathBuf,
}

impl Mcap {
    /// Closes the file and puts its summary in a fixed order
    /// (`summary_order`): the same run, the same bytes.
    fn close(self) -> Result<(), String> {
        self.writer
            .close()
            .map_err(|e| format!("cannot close the MCAP recording: {e}"))?;
        super::summary_order::sort_summary_of_file(&self.path)
    }
}

/// What the live task did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct LiveStats {
    /// Messages logged (to every sink).
    pub(crate) messages: u64,
    /// Records and frames that found the queue full.
    pub(crate) lost: u64,
    /// Why the MCAP file could not be closed, if it could not.
    pub(crate) error: Option<String>,
}

impl LiveView {
    /// Opens the MCAP file (`mcap`) and starts the WebSocket server
    /// (`listen`); either may be absent. Must not be called from inside an
    /// async runtime: the server gets its own.
    pub fn open(
        config: &Config,
        listen: Option<SocketAddr>,
        mcap: Option<&Path>,
        start_unix_s: f64,
    ) -> Result<LiveView, LiveError> {
        let context = Context::new();
        let mcap = match mcap {
            Some(path) => Some(Mcap {
                writer: open_mcap(&context, path)?,
                path: path.to_path_buf(),
            }),
            None => None,
        };
        let channels = Channels::new(&context, config, start_unix_s)?;
        let server = match listen {
            Some(addr) => Some(start_server(&context, config, addr)?),
            None => None,
        };
        Ok(LiveView {
            context,
            server,
            channels: Some(channels),
            mcap,
            events: Some(mpsc::channel(EVENT_QUEUE)),
            lost: Arc::new(AtomicU64::new(0)),
        })
    }

    /// Where the server listens (the port chosen, if `:0` was asked).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.server
            .as_ref()
            .map(|s| SocketAddr::new(s.ip, s.handle.port()))
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.handle.client_count())
    }

    /// The tap for the record sink; `None` once the task is spawned.
    pub(crate) fn tap(&self) -> Option<Arc<LiveTap>> {
        self.events.as_ref().map(|(sender, _)| {
            Arc::new(LiveTap {
                events: sender.clone(),
                lost: self.lost.clone(),
            })
        })
    }

    /// Spawns the task and one forwarder per camera, on the current runtime.
    /// The task ends when every tap, camera and the planner have gone.
    pub(crate) fn spawn(
        &mut self,
        frames: Vec<watch::Receiver<Option<Frame>>>,
        mut belief: watch::Receiver<Option<BeliefReport>>,
    ) -> Option<tokio::task::JoinHandle<LiveStats>> {
        let (sender, receiver) = self.events.take()?;
        let channels = self.channels.take()?;
        for (side, mut frames) in frames.into_iter().enumerate() {
            let sender = sender.clone();
            let lost = self.lost.clone();
            tokio::spawn(async move {
                while frames.changed().await.is_ok() {
                    let frame = frames.borrow_and_update().clone();
                    if let Some(frame) = frame {
                        if sender.try_send(LiveEvent::Frame(side, frame)).is_err() {
                            lost.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            });
        }
        {
            let sender = sender.clone();
            let lost = self.lost.clone();
            tokio::spawn(async move {
                while belief.changed().await.is_ok() {
                    let report = belief.borrow_and_update().clone();
                    if let Some(report) = report {
                        if sender.try_send(LiveEvent::Belief(report)).is_err() {
                            lost.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            });
        }
        drop(sender);
        let task = LiveTask {
            channels,
            events: receiver,
            lost: self.lost.clone(),
            mcap: self.mcap.take(),
            truths: Truths::default(),
        };
        Some(tokio::spawn(task.run()))
    }

    /// Stops the server (its clients are told by the socket closing).
    pub fn stop(mut self) {
        if let Some(server) = self.server.take() {
            let shutdown = server.handle.stop();
            server.runtime.block_on(async {
                let _ =
                    tokio::time::timeout(std::time::Duration::from_secs(1), shutdown.wait()).await;
            });
            server
                .runtime
                .shutdown_timeout(std::time::Duration::from_millis(100));
        }
        drop(self.context);
    }
}

fn open_mcap(
    context: &Arc<Context>,
    path: &Path,
) -> Result<McapWriterHandle<BufWriter<File>>, LiveError> {
    // One compression thread: the file is then the same bytes on any machine.
    let options = McapWriteOptions::new()
        .compression(Some(McapCompression::Zstd))
        .compression_threads(0)
        .profile("");
    context
        .mcap_writer_with_options(options)
        .create_new_buffered_file(path)
        .map_err(|source| LiveError::Mcap {
            path: path.to_path_buf(),
            source,
        })
}

fn start_server(
    context: &Arc<Context>,
    config: &Config,
    addr: SocketAddr,
) -> Result<Server, LiveError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("live-view")
        .enable_all()
        .build()
        .map_err(LiveError::Runtime)?;
    let info = [
        ("chameleon_version", env!("CARGO_PKG_VERSION").to_string()),
        ("sides", config.sides.len().to_string()),
        ("frame_rate_hz", config.head.frame_rate_hz.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let handle = context
        .websocket_server()
        .name("chameleon")
        .bind(addr.ip().to_string(), addr.port())
        .server_info(info)
        .message_backlog_size(CLIENT_BACKLOG)
        .tokio_runtime(runtime.handle())
        .start_blocking()
        .map_err(|source| LiveError::Listen { addr, source })?;
    tracing::info!(
        port = handle.port(),
        "live view for Foxglove on ws://{}:{}",
        addr.ip(),
        handle.port()
    );
    Ok(Server {
        ip: addr.ip(),
        handle,
        runtime,
    })
}

struct SideChannels {
    topics: SideTopics,
    geometry: SideGeometry,
    image: Channel<RawImage>,
    calibration: Channel<CameraCalibration>,
    annotations: Channel<ImageAnnotations>,
    status: Channel<SideStatus>,
    numbers: Channel<SideNumbers>,
    last_reason: String,
}

struct Channels {
    start_unix_s: f64,
    sides: Vec<SideChannels>,
    transforms: Channel<FrameTransforms>,
    belief: Channel<PlannerBelief>,
    plan: Channel<PlannerStep>,
    header: Channel<RunHeader>,
    end: Channel<RunEnd>,
    /// Every record as its JSON line (docs/recording.md): what `chameleon
    /// plot` reads, the same text a JSON-lines recording holds.
    records: Arc<foxglove::RawChannel>,
}

impl Channels {
    /// Every channel, in a fixed order (the MCAP file's channel ids).
    fn new(
        context: &Arc<Context>,
        config: &Config,
        start_unix_s: f64,
    ) -> Result<Channels, LiveError> {
        let header = context.channel_builder(HEADER_TOPIC).build();
        let records = context
            .channel_builder(RECORD_TOPIC)
            .message_encoding("json")
            .build_raw()
            .map_err(LiveError::Channel)?;
        let sides = SideGeometry::all(config)
            .into_iter()
            .map(|geometry| {
                let topics = SideTopics::new(&geometry.name);
                SideChannels {
                    image: context.channel_builder(topics.image.as_str()).build(),
                    calibration: context.channel_builder(topics.calibration.as_str()).build(),
                    annotations: context.channel_builder(topics.annotations.as_str()).build(),
                    status: context.channel_builder(topics.status.as_str()).build(),
                    numbers: context.channel_builder(topics.numbers.as_str()).build(),
                    topics,
                    geometry,
                    last_reason: String::new(),
                }
            })
            .collect();
        Ok(Channels {
            start_unix_s,
            records,
            header,
            sides,
            transforms: context.channel_builder(TRANSFORMS_TOPIC).build(),
            belief: context.channel_builder(BELIEF_TOPIC).build(),
            plan: context.channel_builder(PLAN_TOPIC).build(),
            end: context.channel_builder(END_TOPIC).build(),
        })
    }
}

/// The MCAP metadata record `chameleon`: the header's fields as text.
fn write_metadata(
    mcap: &McapWriterHandle<BufWriter<File>>,
    header: &crate::recorder::format::Header,
) {
    let metadata = [
        ("format", topics::MCAP_FORMAT.to_string()),
        ("format_version", topics::MCAP_VERSION.to_string()),
        ("chameleon_version", header.chameleon_version.clone()),
        ("start_unix_s", header.start_unix_s.to_string()),
        ("seed", header.seed.to_string()),
        ("config_origin", header.config.clone()),
        ("config_text", header.config_text.clone()),
        ("config_resolved", header.config_resolved.clone()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    if let Err(e) = mcap.write_metadata("chameleon", metadata) {
        tracing::error!("cannot write the MCAP metadata: {e}");
    }
}

struct LiveTask {
    channels: Channels,
    events: mpsc::Receiver<LiveEvent>,
    lost: Arc<AtomicU64>,
    mcap: Option<Mcap>,
    /// The simulator's truths of frames no cycle has used yet.
    truths: Truths,
}

impl LiveTask {
    async fn run(mut self) -> LiveStats {
        let mut stats = LiveStats::default();
        while let Some(event) = self.events.recv().await {
            stats.messages += self.log(event);
        }
        stats.lost = self.lost.load(Ordering::Relaxed);
        if let Some(mcap) = self.mcap.take() {
            if let Err(e) = mcap.close() {
                stats.error = Some(e);
            }
        }
        stats
    }

    /// Logs one event; returns the messages it made.
    fn log(&mut self, event: LiveEvent) -> u64 {
        let c = &mut self.channels;
        let at = |t_s: f64| topics::unix_nanos(c.start_unix_s, t_s);
        match event {
            LiveEvent::Frame(side, frame) => {
                let Some(s) = c.sides.get(side) else { return 0 };
                let nanos = at(frame.captured.as_secs_f64());
                s.image
                    .log_with_time(&topics::image(&frame, &s.topics, nanos), nanos);
                s.calibration
                    .log_with_time(&topics::calibration(&s.geometry, &s.topics, nanos), nanos);
                2
            }
            LiveEvent::Belief(report) => {
                c.belief
                    .log_with_time(&topics::belief(&report), at(report.t_s));
                1
            }
            // Truth is never a record of its own: it goes into the cycle that
            // used its frame, as in the JSON-lines recording (`recorder::task`).
            LiveEvent::Record(record) if matches!(*record, Record::Truth(_)) => {
                if let Record::Truth(truth) = &*record {
                    self.truths.keep(truth);
                }
                0
            }
            LiveEvent::Record(mut record) => {
                if let Record::Cycle(cycle) = &mut *record {
                    cycle.truth = self.truths.take(&cycle.side, cycle.frame);
                }
                if let (Record::Header(header), Some(mcap)) = (&*record, &self.mcap) {
                    // Before any message: the file starts with what it is.
                    write_metadata(&mcap.writer, header);
                }
                let t_s = match &*record {
                    Record::Header(_) => 0.0,
                    Record::Cycle(c) => c.t_s,
                    Record::Plan(p) => p.t_s,
                    Record::Range(r) => r.t_s,
                    Record::End(e) => e.t_s,
                    Record::Truth(_) => return 0,
                };
                match serde_json::to_vec(&*record) {
                    Ok(line) => c.records.log_with_meta(
                        &line,
                        foxglove::PartialMetadata {
                            log_time: Some(at(t_s)),
                        },
                    ),
                    Err(e) => tracing::error!("cannot encode a record: {e}"),
                }
                1 + self.log_record(*record)
            }
        }
    }

    /// Logs a record on its own topics; returns the messages it made.
    fn log_record(&mut self, record: Record) -> u64 {
        let c = &mut self.channels;
        let at = |t_s: f64| topics::unix_nanos(c.start_unix_s, t_s);
        match record {
            Record::Header(header) => {
                c.header.log_with_time(&topics::header(&header), at(0.0));
                1
            }
            Record::Cycle(cycle) => {
                let nanos = at(cycle.t_s);
                let Some(s) = c.sides.iter_mut().find(|s| s.geometry.name == cycle.side) else {
                    return 0;
                };
                let status = topics::status(&cycle, &s.last_reason);
                s.last_reason.clone_from(&status.last_reason);
                s.status.log_with_time(&status, nanos);
                s.numbers.log_with_time(&topics::numbers(&cycle), nanos);
                s.annotations
                    .log_with_time(&topics::annotations(&s.geometry, &cycle, nanos), nanos);
                let transforms = topics::transforms(
                    &s.geometry,
                    &s.topics,
                    f64::from(cycle.head.pan_pos),
                    f64::from(cycle.head.tilt_pos),
                    nanos,
                );
                c.transforms.log_with_time(&transforms, nanos);
                4
            }
            Record::Plan(plan) => {
                c.plan.log_with_time(&topics::plan(&plan), at(plan.t_s));
                1
            }
            Record::End(end) => {
                let lost = self.lost.load(Ordering::Relaxed);
                c.end.log_with_time(&topics::end(&end, lost), at(end.t_s));
                1
            }
            // On the records topic only (above).
            Record::Range(_) | Record::Truth(_) => 0,
        }
    }
}
