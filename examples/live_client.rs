//! A minimal Foxglove WebSocket client: connects to the head's live view,
//! subscribes to every channel it advertises, and prints each channel's
//! message rate over a few seconds. What `scripts/live-view-cost.sh` keeps
//! connected while it measures the daemon's CPU.
//!
//! `cargo run --example live_client -- ws://127.0.0.1:8765 10`

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let url = args.next().unwrap_or_else(|| "ws://127.0.0.1:8765".into());
    let seconds: f64 = match args.next() {
        Some(text) => text.parse().map_err(|_| format!("not seconds: {text:?}"))?,
        None => 10.0,
    };
    let mut request = url.as_str().into_client_request()?;
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse()?);
    // The head may still be starting: try for ten seconds.
    let started = Instant::now();
    let (mut socket, _) = loop {
        match tokio_tungstenite::connect_async(request.clone()).await {
            Ok(connection) => break connection,
            Err(e) if started.elapsed() < Duration::from_secs(10) => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => return Err(format!("cannot connect to {url}: {e}").into()),
        }
    };
    let mut topics: BTreeMap<u32, String> = BTreeMap::new();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut bytes = 0u64;
    let mut window: Option<Instant> = None;
    let until = Duration::from_secs_f64(seconds);
    while window.is_none_or(|w| w.elapsed() < until) {
        let Some(message) = tokio::time::timeout(Duration::from_secs(10), socket.next()).await?
        else {
            break;
        };
        match message? {
            Message::Text(text) => {
                let value: serde_json::Value = serde_json::from_str(&text)?;
                if value["op"] == "advertise" {
                    let mut subscriptions = Vec::new();
                    for channel in value["channels"].as_array().into_iter().flatten() {
                        let (Some(id), Some(topic)) =
                            (channel["id"].as_u64(), channel["topic"].as_str())
                        else {
                            continue;
                        };
                        let id = u32::try_from(id)?;
                        topics.insert(id, topic.to_string());
                        subscriptions.push(serde_json::json!({"id": id, "channelId": id}));
                    }
                    let subscribe =
                        serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
                    socket
                        .send(Message::Text(subscribe.to_string().into()))
                        .await?;
                    window.get_or_insert_with(Instant::now);
                }
            }
            Message::Binary(data) if data.len() >= 13 && data[0] == 1 => {
                let id = u32::from_le_bytes([data[1], data[2], data[3], data[4]]);
                if let Some(topic) = topics.get(&id) {
                    *counts.entry(topic.clone()).or_default() += 1;
                    bytes += data.len() as u64;
                }
            }
            _ => {}
        }
    }
    let elapsed = window.map_or(0.0, |w| w.elapsed().as_secs_f64()).max(1e-9);
    for (topic, n) in &counts {
        println!("{topic:24} {n:6} messages {:7.1} Hz", *n as f64 / elapsed);
    }
    println!(
        "{} channels, {:.1} MB/s over {elapsed:.1} s",
        counts.len(),
        bytes as f64 / elapsed / 1e6
    );
    let _ = socket.close(None).await;
    Ok(())
}
