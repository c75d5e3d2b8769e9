//! Where a side's per-axis laws come from: the MPC tables or the PID baseline
//! (`control.law` in the configuration).

use crate::config::{PidConfig, PtuConfig};
use crate::control::law::AxisLaw;
use crate::control::pid::{PidLaw, PidSettings};
use crate::control::side::LawSource;
use crate::messages::Axis;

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
                window_pos,
                sample_time_s,
                accel_pos_s2: f64::from(ptu.accel_pos_s2),
                max_speed_pos_s: f64::from(ptu.max_speed_pos_s),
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
