//! Fault injection for the end-to-end tests of the service, and for nothing
//! else: a head never sets it, and without it nothing here runs.
//!
//! `CHAMELEON_TEST_STALL_CONTROL=SIDE@SECONDS` (for example `right@3`): from
//! SECONDS of run time on, side SIDE's measurements stop reaching its control
//! loop, as when its vision hangs in a computation or its camera stops
//! streaming. The loop then waits for a measurement that never comes: it
//! stalls while every other task (the other side, the status, the
//! notifications) goes on, which is what the watchdog must catch
//! (`tests/head/service.rs`). The relay that does it sits between the vision
//! and control tasks of that side only.

use std::time::Duration;

use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

use crate::clock::Clock;
use crate::messages::Measurement;

/// The environment variable of the hook.
pub const STALL_CONTROL: &str = "CHAMELEON_TEST_STALL_CONTROL";

/// A stall to inject: side name and run time.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct StallControl {
    pub(crate) side: String,
    pub(crate) at: Duration,
}

/// The hook's value is not `SIDE@SECONDS`.
#[derive(Debug, thiserror::Error)]
#[error("{STALL_CONTROL}={value:?}: expected SIDE@SECONDS, e.g. right@3 (a test-only hook)")]
pub struct FaultError {
    value: String,
}

impl StallControl {
    /// From the environment; `Ok(None)` when the hook is not set.
    pub(crate) fn from_env() -> Result<Option<StallControl>, FaultError> {
        match std::env::var(STALL_CONTROL) {
            Ok(value) => StallControl::parse(&value).map(Some),
            Err(_) => Ok(None),
        }
    }

    pub(crate) fn parse(value: &str) -> Result<StallControl, FaultError> {
        let error = || FaultError {
            value: value.to_string(),
        };
        let (side, seconds) = value.split_once('@').ok_or_else(error)?;
        let seconds: f64 = seconds.trim().parse().map_err(|_| error())?;
        if side.is_empty() || !(seconds.is_finite() && seconds >= 0.0) {
            return Err(error());
        }
        Ok(StallControl {
            side: side.to_string(),
            at: Duration::from_secs_f64(seconds),
        })
    }
}

/// Forwards measurements until run time `at`, then none: the receiving
/// control loop starves, and vision, once the bounded queue is full, waits
/// on it (the queue's policy: the producer waits).
pub(crate) async fn stall_after(
    clock: Clock,
    at: Duration,
    side: String,
    mut from_vision: mpsc::Receiver<Measurement>,
    to_control: mpsc::Sender<Measurement>,
    cancel: CancellationToken,
) {
    loop {
        tokio::select! {
            biased;
            _ = cancel.cancelled() => return,
            _ = clock.sleep_until(at) => break,
            m = from_vision.recv() => match m {
                Some(m) => {
                    if to_control.send(m).await.is_err() {
                        return;
                    }
                }
                None => return,
            },
        }
    }
    tracing::warn!(%side, "test fault ({STALL_CONTROL}): the control loop gets no more measurements");
    cancel.cancelled().await;
    // Held until the end, so that the control loop sees no closed channel.
    drop(to_control);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hook_reads_side_at_seconds_and_names_a_bad_value() {
        assert_eq!(
            StallControl::parse("right@3").expect("valid"),
            StallControl {
                side: "right".into(),
                at: Duration::from_secs(3)
            }
        );
        assert_eq!(
            StallControl::parse("left@0.5").expect("valid").at,
            Duration::from_millis(500)
        );
        for bad in ["right", "@3", "right@", "right@-1", "right@soon"] {
            let e = StallControl::parse(bad).expect_err(bad).to_string();
            assert!(
                e.contains(STALL_CONTROL) && e.contains("SIDE@SECONDS"),
                "{e}"
            );
        }
    }
}
