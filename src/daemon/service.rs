//! Running under systemd: `sd_notify` (READY, WATCHDOG, STATUS, RELOADING,
//! STOPPING) and the liveness of the control loops behind the watchdog.
//!
//! The watchdog is only pinged while every side's control loop is alive: each
//! control task holds a [`LivenessTick`](crate::messages::LivenessTick) and ticks it once per cycle (a relaxed
//! atomic add, nothing else), and [`WatchdogCore`] lets a ping through only if
//! every side's count moved since the previous check. A stalled loop (a task
//! stuck in a computation, a lost camera that starves the loop of frames)
//! therefore stops the pings, and systemd restarts the service after
//! `WatchdogSec`.
//!
//! Outside systemd (`NOTIFY_SOCKET` unset) every notification is a no-op.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

pub(crate) use crate::messages::Liveness;

/// Whether the watchdog may be pinged.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Verdict {
    /// Every side cycled since the last check.
    Alive,
    /// These sides (indices) did not.
    Stalled(Vec<usize>),
}

/// Decides from successive liveness counts (pure).
#[derive(Debug, Clone, Default)]
pub(crate) struct WatchdogCore {
    last: Option<Vec<u64>>,
}

impl WatchdogCore {
    pub(crate) fn check(&mut self, counts: &[u64]) -> Verdict {
        let verdict = match &self.last {
            // The first check has nothing to compare with: a loop that has
            // cycled at all is alive.
            None => stalled(counts.iter().map(|&c| c > 0)),
            Some(last) if last.len() == counts.len() => {
                stalled(counts.iter().zip(last).map(|(now, then)| now > then))
            }
            Some(_) => Verdict::Stalled((0..counts.len()).collect()),
        };
        self.last = Some(counts.to_vec());
        verdict
    }
}

fn stalled(advanced: impl Iterator<Item = bool>) -> Verdict {
    let stuck: Vec<usize> = advanced
        .enumerate()
        .filter(|(_, moved)| !moved)
        .map(|(i, _)| i)
        .collect();
    if stuck.is_empty() {
        Verdict::Alive
    } else {
        Verdict::Stalled(stuck)
    }
}

/// How often to check the liveness and ping: half the watchdog period, as
/// `sd_watchdog_enabled(3)` advises; without a watchdog, once a second (for
/// the STATUS line).
pub fn check_period(watchdog: Option<Duration>) -> Duration {
    watchdog.map_or(Duration::from_secs(1), |w| {
        (w / 2).max(Duration::from_millis(10))
    })
}

/// The notifications to systemd.
#[derive(Debug, Clone)]
pub(crate) struct Notifier {
    /// `NOTIFY_SOCKET` is set.
    enabled: bool,
    /// `WATCHDOG_USEC` for this process.
    watchdog: Option<Duration>,
    warned: Arc<AtomicBool>,
}

impl Notifier {
    /// From the environment systemd gives the service.
    pub(crate) fn from_env() -> Notifier {
        Notifier {
            enabled: std::env::var_os("NOTIFY_SOCKET").is_some(),
            watchdog: sd_notify::watchdog_enabled(),
            warned: Arc::new(AtomicBool::new(false)),
        }
    }

    pub(crate) fn enabled(&self) -> bool {
        self.enabled
    }

    pub(crate) fn watchdog(&self) -> Option<Duration> {
        self.watchdog
    }

    pub(crate) fn ready(&self, status: &str) {
        self.send(&[
            sd_notify::NotifyState::Ready,
            sd_notify::NotifyState::Status(status),
        ]);
    }

    pub(crate) fn status(&self, status: &str) {
        self.send(&[sd_notify::NotifyState::Status(status)]);
    }

    pub(crate) fn watchdog_ping(&self) {
        self.send(&[sd_notify::NotifyState::Watchdog]);
    }

    /// A configuration reload starts (`Type=notify` wants RELOADING, then READY).
    pub(crate) fn reloading(&self) {
        let now = sd_notify::NotifyState::monotonic_usec_now();
        match now {
            Ok(now) => self.send(&[sd_notify::NotifyState::Reloading, now]),
            Err(_) => self.send(&[sd_notify::NotifyState::Reloading]),
        }
    }

    pub(crate) fn reloaded(&self, status: &str) {
        self.ready(status);
    }

    pub(crate) fn stopping(&self) {
        self.send(&[
            sd_notify::NotifyState::Stopping,
            sd_notify::NotifyState::Status("stopping: halting the units"),
        ]);
    }

    fn send(&self, states: &[sd_notify::NotifyState<'_>]) {
        if !self.enabled {
            return;
        }
        if let Err(e) = sd_notify::notify(states) {
            // Once: a broken notify socket must not flood the journal.
            if !self.warned.swap(true, Ordering::Relaxed) {
                tracing::warn!("cannot notify systemd: {e}");
            }
        }
    }
}

/// Whether `JOURNAL_STREAM` (systemd's `"DEVICE:INODE"` of the stream it connected to
/// stdout and stderr) names the stream stderr is: then stderr is the journal.
pub(crate) fn journal_stream_matches(journal_stream: &str, device: u64, inode: u64) -> bool {
    let mut parts = journal_stream.trim().splitn(2, ':');
    match (
        parts.next().and_then(|d| d.parse::<u64>().ok()),
        parts.next().and_then(|i| i.parse::<u64>().ok()),
    ) {
        (Some(d), Some(i)) => d == device && i == inode,
        _ => false,
    }
}

/// Whether this process' stderr is the journal (started by systemd, not redirected).
pub(crate) fn stderr_is_journal() -> bool {
    use std::os::unix::fs::MetadataExt;
    let Some(var) = std::env::var_os("JOURNAL_STREAM") else {
        return false;
    };
    match std::fs::metadata("/proc/self/fd/2") {
        Ok(meta) => journal_stream_matches(&var.to_string_lossy(), meta.dev(), meta.ino()),
        Err(_) => false,
    }
}

/// Logging, filtered by RUST_LOG (default: info). Under systemd, with stderr the journal,
/// events go to journald natively (tracing-journald): each with its priority (error 3,
/// warn 4, info 6, debug 7: `journalctl -p err` finds the errors) and one entry per event,
/// a multi-line message included. Elsewhere, plain lines on stderr.
pub fn init_logging() {
    use tracing_subscriber::EnvFilter;
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    let filter = || EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    if stderr_is_journal() {
        match tracing_journald::layer() {
            Ok(layer) => {
                let layer = layer.with_syslog_identifier("chameleon".to_string());
                if tracing_subscriber::registry()
                    .with(filter())
                    .with(layer)
                    .try_init()
                    .is_ok()
                {
                    return;
                }
            }
            // No journal socket (a container's systemd): lines on stderr, no timestamp.
            Err(e) => eprintln!("<4>chameleon: journald not reachable ({e}), logging to stderr"),
        }
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter())
            .with_writer(std::io::stderr)
            .with_ansi(false)
            .without_time()
            .try_init();
        return;
    }
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter())
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .try_init();
}

/// An error for the person or the journal: one journal entry at priority err (multi-line
/// text and all) when stderr is the journal, else the text on stderr.
pub fn report_error(text: &str) {
    if stderr_is_journal() {
        tracing::error!("{text}");
    } else {
        eprintln!("{text}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pings_only_while_every_side_cycles() {
        let liveness = Liveness::new(2);
        let (right, left) = (liveness.tick_handle(0), liveness.tick_handle(1));
        let mut core = WatchdogCore::default();
        // Nothing has cycled yet.
        assert_eq!(core.check(&liveness.counts()), Verdict::Stalled(vec![0, 1]));
        right.tick();
        left.tick();
        assert_eq!(core.check(&liveness.counts()), Verdict::Alive);
        // The left loop stalls.
        right.tick();
        right.tick();
        assert_eq!(core.check(&liveness.counts()), Verdict::Stalled(vec![1]));
        // And comes back.
        right.tick();
        left.tick();
        assert_eq!(core.check(&liveness.counts()), Verdict::Alive);
        assert_eq!(liveness.counts(), vec![4, 2]);
    }

    #[test]
    fn a_handle_of_an_unknown_side_ticks_nothing() {
        let liveness = Liveness::new(1);
        liveness.tick_handle(5).tick();
        assert_eq!(liveness.counts(), vec![0]);
    }

    #[test]
    fn the_journal_is_stderr_only_when_the_stream_is_the_same() {
        assert!(journal_stream_matches("8:12345", 8, 12345));
        assert!(!journal_stream_matches("8:12345", 8, 12346));
        assert!(!journal_stream_matches("8:12345", 9, 12345));
        assert!(!journal_stream_matches("garbage", 8, 12345));
        assert!(!journal_stream_matches("8:", 8, 0));
    }

    #[test]
    fn checks_twice_per_watchdog_period() {
        assert_eq!(
            check_period(Some(Duration::from_secs(5))),
            Duration::from_millis(2500)
        );
        assert_eq!(check_period(None), Duration::from_secs(1));
    }
}
