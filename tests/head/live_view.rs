//! The live view for Foxglove and the MCAP recording (issue 21): a client
//! written against the Foxglove WebSocket protocol (`foxglove.sdk.v1`:
//! `serverInfo` and `advertise` as JSON text, `subscribe` back, then binary
//! message-data frames: opcode 1, subscription id u32 LE, time u64 LE,
//! payload), and the MCAP file read back with the `mcap` crate's reader.

use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

use chameleon::config::Config;
use chameleon::daemon::{RunOptions, run};
use chameleon::live::LiveView;
use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

use crate::support::default_with;

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A port nobody listens on now.
fn free_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("a free port");
    listener.local_addr().expect("its address").port()
}

async fn connect(port: u16) -> Result<Socket, String> {
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .map_err(|e| e.to_string())?;
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.sdk.v1"
            .parse()
            .map_err(|_| "header".to_string())?,
    );
    let (socket, response) = tokio_tungstenite::connect_async(request)
        .await
        .map_err(|e| e.to_string())?;
    assert_eq!(
        response
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok()),
        Some("foxglove.sdk.v1")
    );
    Ok(socket)
}

/// Reads `serverInfo` and the advertisements: topic by channel id.
async fn advertised(socket: &mut Socket, expect: usize) -> BTreeMap<u64, String> {
    let mut channels = BTreeMap::new();
    let mut server_info = false;
    let deadline = Instant::now() + Duration::from_secs(10);
    while !(server_info && channels.len() >= expect) {
        let left = deadline.saturating_duration_since(Instant::now());
        let message = tokio::time::timeout(left, socket.next())
            .await
            .expect("the server advertises in time")
            .expect("the socket stays open")
            .expect("a well-formed frame");
        let Message::Text(text) = message else {
            continue;
        };
        let value: serde_json::Value = serde_json::from_str(&text).expect("JSON control message");
        match value["op"].as_str() {
            Some("serverInfo") => {
                server_info = true;
                assert_eq!(value["name"], "chameleon");
            }
            Some("advertise") => {
                for channel in value["channels"].as_array().expect("channels") {
                    channels.insert(
                        channel["id"].as_u64().expect("an id"),
                        channel["topic"].as_str().expect("a topic").to_string(),
                    );
                }
            }
            _ => {}
        }
    }
    channels
}

async fn subscribe(socket: &mut Socket, channels: &BTreeMap<u64, String>) {
    let subscriptions: Vec<serde_json::Value> = channels
        .keys()
        .map(|&id| serde_json::json!({"id": id, "channelId": id}))
        .collect();
    let request = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
    socket
        .send(Message::Text(request.to_string().into()))
        .await
        .expect("subscribe");
}

/// Per side five topics, then `/tf`, the planner's two, the header, the end
/// and the records.
fn topics(config: &Config) -> Vec<String> {
    let mut topics: Vec<String> = config
        .sides
        .iter()
        .flat_map(|s| {
            ["image", "calibration", "annotations", "status", "numbers"]
                .map(|t| format!("/{}/{t}", s.name))
        })
        .collect();
    for t in [
        "/tf",
        "/planner/belief",
        "/planner/plan",
        "/chameleon/header",
        "/chameleon/end",
        "/chameleon/record",
    ] {
        topics.push(t.to_string());
    }
    topics.sort();
    topics
}

#[test]
fn a_foxglove_client_gets_frames_transforms_and_status_at_the_frame_rate() {
    let port = free_port();
    let text = default_with(
        "live_view = \"off\"",
        &format!("live_view = \"127.0.0.1:{port}\""),
    );
    let config = Config::from_toml(&text, "live.toml").expect("valid");
    let expected = topics(&config);
    let run_config = config.clone();
    let daemon = std::thread::spawn(move || {
        run(
            &run_config,
            &RunOptions {
                duration: Some(Duration::from_secs(8)),
                ..RunOptions::default()
            },
        )
    });
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a runtime");
    let (counts, window_s, image_bytes) = runtime.block_on(async {
        let mut socket = None;
        for _ in 0..100 {
            match connect(port).await {
                Ok(s) => {
                    socket = Some(s);
                    break;
                }
                Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
            }
        }
        let mut socket = socket.expect("the live view accepts a client");
        let channels = advertised(&mut socket, expected.len()).await;
        let mut names: Vec<String> = channels.values().cloned().collect();
        names.sort();
        assert_eq!(names, expected, "every channel is advertised");
        subscribe(&mut socket, &channels).await;
        // Count from the first image on, for three seconds.
        let mut counts: HashMap<String, u64> = HashMap::new();
        let mut started: Option<Instant> = None;
        let mut image_bytes = 0usize;
        let window = Duration::from_secs(3);
        loop {
            if started.is_some_and(|s| s.elapsed() >= window) {
                break;
            }
            let next = tokio::time::timeout(Duration::from_secs(10), socket.next())
                .await
                .expect("messages keep coming")
                .expect("the socket stays open")
                .expect("a well-formed frame");
            let Message::Binary(data) = next else {
                continue;
            };
            assert_eq!(data[0], 1, "message data");
            let id = u64::from(u32::from_le_bytes(data[1..5].try_into().expect("4 bytes")));
            let topic = channels.get(&id).expect("a subscribed channel").clone();
            if started.is_none() && topic.ends_with("/image") {
                started = Some(Instant::now());
            }
            if started.is_some() {
                if topic.ends_with("/image") {
                    image_bytes = image_bytes.max(data.len() - 13);
                }
                *counts.entry(topic).or_default() += 1;
            }
        }
        let window_s = started.map_or(0.0, |s| s.elapsed().as_secs_f64());
        let _ = socket.close(None).await;
        (counts, window_s, image_bytes)
    });
    let summary = daemon
        .join()
        .expect("the daemon thread")
        .expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    let rate = |topic: &str| counts.get(topic).copied().unwrap_or(0) as f64 / window_s;
    eprintln!("live view over {window_s:.2} s: {counts:?}");
    // The client must see every cycle and none twice: over its window, each
    // side's topics come as often as its images (one per cycle), the
    // transforms and the record topic as often as both sides' cycles (the
    // window's edges cut a message or two). The absolute rate is the head's
    // own (30 Hz on a quiet machine; a loaded one renders fewer frames).
    let mut images = 0;
    for (side, figures) in config.sides.iter().zip(&summary.sides) {
        let hz = figures.control.cycles as f64 / summary.run_s;
        assert!(hz > 5.0, "{}: {hz:.1} cycles/s: {summary}", side.name);
        let count = |topic: &str| {
            counts
                .get(&format!("/{}/{topic}", side.name))
                .copied()
                .unwrap_or(0)
        };
        let side_images = count("image");
        assert!(
            side_images as f64 / window_s > 5.0,
            "/{}/image: {side_images} in {window_s:.2} s",
            side.name
        );
        images += side_images;
        for topic in ["calibration", "annotations", "status", "numbers"] {
            let n = count(topic);
            assert!(
                n.abs_diff(side_images) <= 3,
                "/{}/{topic}: {n} messages for {side_images} images",
                side.name
            );
        }
    }
    for topic in ["/tf", "/chameleon/record"] {
        let n = rate(topic) * window_s;
        assert!(
            (n - images as f64).abs() <= 6.0,
            "{topic}: {n} messages for {images} images"
        );
    }
    // A whole 320 x 240 grey frame in every image message.
    let (w, h) = (
        config.sides[0].camera.lens.width_px,
        config.sides[0].camera.lens.height_px,
    );
    assert!(
        image_bytes > (w * h) as usize,
        "image payload {image_bytes} bytes"
    );
}

/// Server-side sockets on `port` that are open (ESTABLISHED) or that the
/// server has not closed (CLOSE_WAIT), from /proc/net/tcp.
fn open_server_sockets(port: u16) -> usize {
    let table = std::fs::read_to_string("/proc/net/tcp").unwrap_or_default();
    table
        .lines()
        .skip(1)
        .filter(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let local_port = fields
                .get(1)
                .and_then(|a| a.rsplit(':').next())
                .and_then(|p| u16::from_str_radix(p, 16).ok());
            let state = fields.get(3).copied().unwrap_or("");
            local_port == Some(port) && (state == "01" || state == "08")
        })
        .count()
}

#[test]
fn a_hundred_clients_come_and_go_and_the_server_refuses_and_keeps_nothing() {
    let text = default_with("live_view = \"off\"", "live_view = \"127.0.0.1:0\"");
    let config = Config::from_toml(&text, "live.toml").expect("valid");
    let view = LiveView::open(&config, config.service.live_view, None, 1.8e9).expect("listens");
    let port = view.local_addr().expect("an address").port();
    assert_ne!(port, 0);
    let expected = topics(&config).len();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a runtime");
    runtime.block_on(async {
        for cycle in 0..100 {
            let mut socket = connect(port)
                .await
                .unwrap_or_else(|e| panic!("connection {cycle} refused: {e}"));
            let channels = advertised(&mut socket, expected).await;
            assert_eq!(channels.len(), expected);
            subscribe(&mut socket, &channels).await;
            socket.close(None).await.expect("a clean close");
            // Read to the end: the server's close reply.
            while let Some(Ok(_)) = socket.next().await {}
        }
    });
    let deadline = Instant::now() + Duration::from_secs(5);
    while (view.client_count() > 0 || open_server_sockets(port) > 0) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(view.client_count(), 0, "every client is forgotten");
    assert_eq!(open_server_sockets(port), 0, "every socket is closed");
    // And it still serves.
    runtime.block_on(async {
        let mut socket = connect(port).await.expect("the 101st connection");
        assert_eq!(advertised(&mut socket, expected).await.len(), expected);
    });
    view.stop();
}

fn run_recording(
    config: &Config,
    path: &std::path::Path,
    seconds: u64,
) -> chameleon::daemon::Summary {
    let summary = run(
        config,
        &RunOptions {
            duration: Some(Duration::from_secs(seconds)),
            record: Some(path.to_path_buf()),
            start_unix_s: Some(1.8e9),
            // As the binary says of the embedded default: the header then holds its text.
            config_origin: chameleon::config::DEFAULT_ORIGIN.to_string(),
            ..RunOptions::default()
        },
    )
    .expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    summary
}

#[test]
fn an_mcap_recording_has_every_channel_and_a_message_per_cycle() {
    let config = Config::embedded_default().expect("valid default");
    let dir = tempfile::tempdir().expect("a temporary directory");
    let mcap_path = dir.path().join("run.mcap");
    let json_path = dir.path().join("run.jsonl");
    let summary = run_recording(&config, &mcap_path, 10);
    run_recording(&config, &json_path, 10);
    let lines = std::fs::read_to_string(&json_path).expect("the JSON lines");
    let bytes = std::fs::read(&mcap_path).expect("the MCAP file");

    let mut counts: HashMap<String, u64> = HashMap::new();
    let mut records: Vec<String> = Vec::new();
    for message in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let message = message.expect("a readable message");
        *counts.entry(message.channel.topic.clone()).or_default() += 1;
        if message.channel.topic == "/chameleon/record" {
            records.push(String::from_utf8(message.data.into_owned()).expect("text"));
        }
    }
    let mut present: Vec<String> = counts.keys().cloned().collect();
    present.sort();
    assert_eq!(present, topics(&config), "every channel has messages");
    // The records are the JSON-lines recording of the same run, line for line.
    let json_lines: Vec<&str> = lines.lines().collect();
    assert_eq!(records.len(), json_lines.len());
    assert_eq!(records, json_lines, "the same records in both formats");
    let cycles = |side: &str| {
        json_lines
            .iter()
            .filter(|l| {
                l.contains("\"kind\":\"cycle\"") && l.contains(&format!("\"side\":\"{side}\""))
            })
            .count() as u64
    };
    let mut all_cycles = 0;
    for (side, figures) in config.sides.iter().zip(&summary.sides) {
        let n = cycles(&side.name);
        assert!(n > 250, "{n} cycles of {} in 10 s", side.name);
        all_cycles += n;
        for topic in ["status", "numbers", "annotations"] {
            assert_eq!(
                counts[&format!("/{}/{topic}", side.name)],
                n,
                "{topic}: one per cycle"
            );
        }
        // One per frame the camera delivered: every cycle's, and at most
        // every frame captured (the last may come as the run stops).
        for topic in ["image", "calibration"] {
            let frames = counts[&format!("/{}/{topic}", side.name)];
            assert!(
                frames >= n && frames <= figures.camera.frames_captured,
                "{topic}: {frames} for {n} cycles, {} frames",
                figures.camera.frames_captured
            );
        }
    }
    assert_eq!(counts["/tf"], all_cycles, "one transform set per cycle");
    assert_eq!(counts["/chameleon/header"], 1);
    assert_eq!(counts["/chameleon/end"], 1);
    let plans = json_lines
        .iter()
        .filter(|l| l.contains("\"kind\":\"plan\""))
        .count() as u64;
    assert_eq!(counts["/planner/plan"], plans);

    // The header: version, start time and the whole configuration.
    let summary_section = mcap::read::Summary::read(&bytes)
        .expect("a summary")
        .expect("present");
    assert!(
        !summary_section.metadata_indexes.is_empty(),
        "the metadata record is indexed"
    );
    let header: serde_json::Value = serde_json::from_str(json_lines[0]).expect("JSON");
    assert_eq!(header["chameleon_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(header["start_unix_s"], 1.8e9);
    assert_eq!(header["config_text"], chameleon::config::DEFAULT_TOML);
    assert!(
        header["config_resolved"]
            .as_str()
            .is_some_and(|c| c.contains("frame_rate_hz"))
    );
    // Frames are compressed: every chunk is zstd and smaller than its
    // records (the rendered frames carry sensor noise, so the ratio is modest).
    assert!(
        !summary_section.chunk_indexes.is_empty(),
        "chunks are indexed"
    );
    let (mut packed, mut unpacked) = (0u64, 0u64);
    for chunk in &summary_section.chunk_indexes {
        assert_eq!(
            chunk.compression, "zstd",
            "chunk at {}",
            chunk.chunk_start_offset
        );
        packed += chunk.compressed_size;
        unpacked += chunk.uncompressed_size;
    }
    assert!(
        packed < unpacked * 9 / 10,
        "{packed} compressed bytes for {unpacked} bytes of records"
    );
}

/// Two processes: channel ids are numbered per process by the SDK, so two
/// runs are the same bytes as two invocations of the binary are.
#[test]
fn the_same_run_gives_the_same_mcap_bytes() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    for path in [&a, &b] {
        let output = crate::support::binary()
            .args(["run", "--duration", "4", "--record"])
            .arg(path)
            .env("SOURCE_DATE_EPOCH", "1800000000")
            .output()
            .expect("the binary runs");
        assert!(
            output.status.success(),
            "{:?}",
            crate::support::text(&output)
        );
    }
    let (a, b) = (std::fs::read(a).expect("a"), std::fs::read(b).expect("b"));
    assert!(a.len() > 100_000, "{} bytes", a.len());
    assert!(a == b, "two runs of the same configuration differ");
}
