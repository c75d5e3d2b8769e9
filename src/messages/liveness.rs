//! The liveness of the control loops: one counter per side, ticked once per
//! cycle by the control task and read by the service's watchdog
//! (`daemon::service`). A shared message type, so that control does not
//! depend on the daemon.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// The control loops' cycle counters, one per side.
#[derive(Debug, Clone)]
pub(crate) struct Liveness {
    ticks: Arc<Vec<AtomicU64>>,
}

/// What one control task ticks once per cycle.
#[derive(Debug, Clone)]
pub(crate) struct LivenessTick {
    ticks: Arc<Vec<AtomicU64>>,
    side: usize,
}

impl Liveness {
    pub(crate) fn new(sides: usize) -> Liveness {
        Liveness {
            ticks: Arc::new((0..sides).map(|_| AtomicU64::new(0)).collect()),
        }
    }

    /// The handle of side `side` (an index of `Config::sides`).
    pub(crate) fn tick_handle(&self, side: usize) -> LivenessTick {
        LivenessTick {
            ticks: self.ticks.clone(),
            side,
        }
    }

    /// Every side's count, in side order.
    pub(crate) fn counts(&self) -> Vec<u64> {
        self.ticks
            .iter()
            .map(|t| t.load(Ordering::Relaxed))
            .collect()
    }
}

impl LivenessTick {
    /// One control cycle done.
    pub(crate) fn tick(&self) {
        if let Some(count) = self.ticks.get(self.side) {
            count.fetch_add(1, Ordering::Relaxed);
        }
    }
}
