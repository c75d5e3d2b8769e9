//! The status socket: a Unix stream socket, mode 0660 (the service's user and
//! group only; its directory, systemd's `RuntimeDirectory`, is 0750).
//!
//! Protocol: the client sends one line, `status`, `watch` or `events`; the
//! server answers with JSON lines: one [`StatusSnapshot`] and closes
//! (`status`), a snapshot each time it changes, at most every
//! [`WATCH_PERIOD`] (`watch`), or every [`Event`] as it happens (`events`),
//! until the client goes away or the head stops.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{broadcast, watch};
use tokio_util::sync::CancellationToken;

use crate::daemon::status::{Event, StatusBoard, StatusSnapshot};

/// Fastest a `watch` client is sent snapshots.
pub(crate) const WATCH_PERIOD: Duration = Duration::from_millis(500);

/// Longest wait for the client's request line.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(2);

/// The socket's permission bits.
pub(crate) const SOCKET_MODE: u32 = 0o660;

#[derive(Debug, thiserror::Error)]
pub enum SocketError {
    #[error("cannot create the status socket {path}: {source}")]
    Bind {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the status socket {path} exists and is not a socket: refusing to remove it")]
    NotASocket { path: PathBuf },
}

/// Binds the socket at `path` (a stale socket from a crashed run is replaced),
/// with mode 0660.
pub(crate) fn bind(path: &Path) -> Result<UnixListener, SocketError> {
    use std::os::unix::fs::FileTypeExt;
    let bind_error = |source| SocketError::Bind {
        path: path.to_path_buf(),
        source,
    };
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        if !meta.file_type().is_socket() {
            return Err(SocketError::NotASocket {
                path: path.to_path_buf(),
            });
        }
        std::fs::remove_file(path).map_err(bind_error)?;
    }
    let listener = UnixListener::bind(path).map_err(bind_error)?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(SOCKET_MODE))
        .map_err(bind_error)?;
    Ok(listener)
}

/// Serves clients until `cancel`; removes the socket file at the end.
pub(crate) async fn serve(
    listener: UnixListener,
    path: PathBuf,
    snapshots: watch::Receiver<StatusSnapshot>,
    board: Arc<StatusBoard>,
    cancel: CancellationToken,
) {
    loop {
        let accepted = tokio::select! {
            _ = cancel.cancelled() => break,
            accepted = listener.accept() => accepted,
        };
        match accepted {
            Ok((stream, _)) => {
                let snapshots = snapshots.clone();
                let events = board.subscribe();
                let cancel = cancel.clone();
                tokio::spawn(async move {
                    if let Err(e) = client(stream, snapshots, events, cancel).await {
                        tracing::debug!("status client: {e}");
                    }
                });
            }
            Err(e) => {
                tracing::warn!("status socket: cannot accept: {e}");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
    let _ = std::fs::remove_file(&path);
}

async fn client(
    stream: UnixStream,
    mut snapshots: watch::Receiver<StatusSnapshot>,
    mut events: broadcast::Receiver<Event>,
    cancel: CancellationToken,
) -> std::io::Result<()> {
    let (read, mut write) = stream.into_split();
    let mut request = String::new();
    let mut reader = BufReader::new(read);
    match tokio::time::timeout(REQUEST_TIMEOUT, reader.read_line(&mut request)).await {
        Ok(Ok(_)) => {}
        Ok(Err(e)) => return Err(e),
        Err(_) => return Ok(()),
    }
    match request.trim() {
        "status" => {
            let line = json_line(&*snapshots.borrow_and_update());
            write.write_all(line.as_bytes()).await?;
        }
        "watch" => loop {
            let line = json_line(&*snapshots.borrow_and_update());
            write.write_all(line.as_bytes()).await?;
            tokio::select! {
                _ = cancel.cancelled() => break,
                _ = tokio::time::sleep(WATCH_PERIOD) => {}
            }
            tokio::select! {
                _ = cancel.cancelled() => break,
                changed = snapshots.changed() => if changed.is_err() { break },
            }
        },
        "events" => loop {
            let event = tokio::select! {
                _ = cancel.cancelled() => break,
                event = events.recv() => event,
            };
            let line = match event {
                Ok(event) => json_line(&event),
                Err(broadcast::error::RecvError::Lagged(missed)) => {
                    format!("{{\"event\":\"missed\",\"count\":{missed}}}\n")
                }
                Err(broadcast::error::RecvError::Closed) => break,
            };
            write.write_all(line.as_bytes()).await?;
        },
        other => {
            let line = format!(
                "{{\"error\":\"unknown request {:?}: expected status, watch or events\"}}\n",
                other
            );
            write.write_all(line.as_bytes()).await?;
        }
    }
    write.shutdown().await
}

fn json_line<T: serde::Serialize>(value: &T) -> String {
    match serde_json::to_string(value) {
        Ok(mut line) => {
            line.push('\n');
            line
        }
        Err(e) => format!("{{\"error\":\"cannot encode: {e}\"}}\n"),
    }
}
