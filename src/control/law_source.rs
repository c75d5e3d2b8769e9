//! Where a side's per-axis laws come from: the MPC tables or the PID baseline
//! (`control.law` in the configuration).

use std::sync::Arc;

use crate::config::{PidConfig, PtuConfig};
use crate::control::law::{AxisLaw, SaccadeStep};
use crate::control::pid::{PidLaw, PidSettings};
use crate::control::side::LawSource;
use crate::messages::Axis;
use crate::mpc::AxisState;
use crate::mpc::head::{AxisTables, HeadTables};

/// The PID baseline with the same window and unit figures as the MPC tables.
#[derive(Debug, Clone, PartialEq)]
pub struct PidSource {
    settings: PidSettings,
}

impl PidSource {
    pub fn new(pid: &PidConfig, ptu: &PtuConfig, window_pos: f64, sample_time_s: f64) -> Self {
        PidSource {
            settings: PidSettings {
                kp_per_s: pid.kp_per_s,
                ki_per_s2: pid.ki_per_s2,
                kd: pid.kd,
                feed_forward: pid.feed_forward,
                window_pos,
                sample_time_s,
                accel_pos_s2: f64::from(ptu.accel_pos_s2),
                max_speed_pos_s: f64::from(ptu.max_speed_pos_s),
                base_speed_pos_s: pid
                    .base_speed_jumps
                    .then(|| f64::from(ptu.base_speed_pos_s)),
            },
        }
    }
}

impl LawSource for PidSource {
    fn law(&self, _axis: Axis) -> Box<dyn AxisLaw + Send + Sync> {
        Box::new(PidLaw::new(self.settings))
    }

    fn name(&self) -> &'static str {
        "pid"
    }
}

/// The explicit MPC tables of chapter 6 for one side (pursuit 6.2, saccades 6.3).
#[derive(Debug, Clone)]
pub struct MpcSource {
    pan: Arc<AxisTables>,
    tilt: Arc<AxisTables>,
}

impl MpcSource {
    /// The side's tables, or why they are missing.
    pub fn new(tables: &HeadTables, side: &str) -> Result<Self, String> {
        let axis = |axis: Axis| {
            tables
                .axis(side, axis)
                .cloned()
                .map(Arc::new)
                .ok_or_else(|| format!("the MPC tables have no {axis:?} table for side \"{side}\""))
        };
        Ok(MpcSource {
            pan: axis(Axis::Pan)?,
            tilt: axis(Axis::Tilt)?,
        })
    }
}

impl LawSource for MpcSource {
    fn law(&self, axis: Axis) -> Box<dyn AxisLaw + Send + Sync> {
        let tables = match axis {
            Axis::Pan => self.pan.clone(),
            Axis::Tilt => self.tilt.clone(),
        };
        Box::new(TableLaw {
            tables,
            previous_input_pos_s2: 0.0,
        })
    }

    fn name(&self) -> &'static str {
        "mpc"
    }
}

/// One axis' tables as a law; its only state is the previous input (the pursuit's
/// rate-of-change term, `mpc::head`).
struct TableLaw {
    tables: Arc<AxisTables>,
    previous_input_pos_s2: f64,
}

impl AxisLaw for TableLaw {
    fn sample_time_s(&self) -> f64 {
        self.tables.sample_time_s()
    }

    fn window_pos(&self) -> f64 {
        self.tables.window_pos()
    }

    fn disturbance_bound_pos_s2(&self) -> f64 {
        self.tables.scales().w_max_pos_s2
    }

    fn pursuit(&mut self, x: &AxisState) -> Option<f64> {
        self.tables.pursuit(x, self.previous_input_pos_s2)
    }

    fn input_applied(&mut self, u_pos_s2: f64) {
        self.previous_input_pos_s2 = u_pos_s2;
    }

    /// `f_N` with the smallest `N` whose domain holds the state (minimum
    /// time, 6.3); outside every `K_N` none: the tracker's braking approach
    /// (`control::braking`) is the saccade there.
    fn saccade(&mut self, x: &AxisState, target_accel_pos_s2: f64) -> Option<SaccadeStep> {
        self.tables
            .saccade(x, target_accel_pos_s2)
            .map(|s| SaccadeStep {
                u_pos_s2: s.u_pos_s2,
                steps_to_go: Some(s.steps_to_go),
            })
    }

    fn in_terminal_set(&self, x: &AxisState, target_accel_pos_s2: f64) -> bool {
        self.tables.in_terminal_set(x, target_accel_pos_s2)
    }
}
