//! The signals the daemon answers: SIGTERM and SIGINT (Ctrl-C) stop it,
//! SIGHUP reloads the configuration.
//!
//! The listeners are made once, before the head starts, and kept for the
//! whole run: a listener made later would miss a signal sent in between.

use tokio::signal::unix::{Signal, SignalKind, signal};

/// What a signal asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SignalRequest {
    Stop(&'static str),
    Reload,
}

pub(crate) struct Signals {
    term: Option<Signal>,
    int: Option<Signal>,
    hup: Option<Signal>,
}

fn listen(kind: SignalKind, name: &str) -> Option<Signal> {
    match signal(kind) {
        Ok(listener) => Some(listener),
        Err(e) => {
            tracing::warn!("cannot listen for {name}: {e}");
            None
        }
    }
}

async fn next(listener: &mut Option<Signal>) {
    match listener {
        Some(listener) => {
            if listener.recv().await.is_none() {
                std::future::pending::<()>().await
            }
        }
        None => std::future::pending().await,
    }
}

impl Signals {
    /// Installs the handlers (from then on SIGHUP no longer kills the process).
    pub(crate) fn install() -> Signals {
        Signals {
            term: listen(SignalKind::terminate(), "SIGTERM"),
            int: listen(SignalKind::interrupt(), "SIGINT"),
            hup: listen(SignalKind::hangup(), "SIGHUP"),
        }
    }

    /// The next signal.
    pub(crate) async fn next(&mut self) -> SignalRequest {
        tokio::select! {
            _ = next(&mut self.term) => SignalRequest::Stop("SIGTERM"),
            _ = next(&mut self.int) => SignalRequest::Stop("SIGINT"),
            _ = next(&mut self.hup) => SignalRequest::Reload,
        }
    }
}
