//! The per-axis model of the head and its target (seed thesis 6.1), shared by the table
//! generator (offline) and the tracking controller (online), so both mean the same state.
//!
//! After the IK pre-processing the pan and tilt loops are decoupled; each axis is
//!
//! ```text
//! head:    p+  = p  + T p'  + T²/2 u          p'+  = p'  + T u
//! target:  t+  = t  + T t'  + T²/2 w          t'+  = t'  + T w
//! error:   e   = t - p                        e'   = t' - p'
//!          e+  = e  + T e'  + T²/2 (w - u)    e'+  = e'  + T (w - u)
//! ```
//!
//! i.e. `x+ = A x + B u + E w` with `x = [p, p', e, e']` (6.1). Units are PTU positions
//! (the unit's steps) and seconds.
//!
//! What `u` is, on the real unit: the head's acceleration over one sample. The driver runs
//! the PTU-D46 in pure velocity mode (`CV`) and commands the signed speed
//! `p'_{k+1} = p'_k + T u_k`; the unit ramps to it with its own acceleration, so
//! `|u| <= accel_pos_s2` (the unit's `PA`) is the input bound, and the speed bound is the
//! unit's upper speed (`PU`). `w` is the target's acceleration, unknown to pursuit (bounded,
//! `|w| <= w_max`, the min-max of 6.2) and estimated for a saccade (the known constant
//! `w̄` of 6.3).

/// The state of one axis, `x = [p, p', e, e']` of (6.1), in positions and positions/s.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct AxisState {
    /// Head position p.
    pub p_pos: f64,
    /// Head speed p'.
    pub v_pos_s: f64,
    /// Tracking error e = t - p (target angle minus head angle).
    pub e_pos: f64,
    /// Error rate e' = t' - p'.
    pub e_rate_pos_s: f64,
}

impl AxisState {
    /// As the parameter vector of the tables, in the order `[p, p', e, e']`.
    #[cfg(test)]
    pub(crate) fn to_array(self) -> [f64; 4] {
        [self.p_pos, self.v_pos_s, self.e_pos, self.e_rate_pos_s]
    }

    /// The target's position t = p + e.
    pub(crate) fn target_pos(&self) -> f64 {
        self.p_pos + self.e_pos
    }

    /// The target's speed t' = p' + e'.
    pub(crate) fn target_speed_pos_s(&self) -> f64 {
        self.v_pos_s + self.e_rate_pos_s
    }
}

/// The discrete model (6.1) of one axis at sample time `T`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisModel {
    pub(crate) sample_time_s: f64,
}

impl AxisModel {
    pub fn new(sample_time_s: f64) -> Self {
        AxisModel { sample_time_s }
    }

    /// `x+ = A x + B u + E w` (6.1): head acceleration `u`, target acceleration `w`.
    pub fn step(&self, x: &AxisState, u_pos_s2: f64, w_pos_s2: f64) -> AxisState {
        let t = self.sample_time_s;
        let half_t2 = 0.5 * t * t;
        AxisState {
            p_pos: x.p_pos + t * x.v_pos_s + half_t2 * u_pos_s2,
            v_pos_s: x.v_pos_s + t * u_pos_s2,
            e_pos: x.e_pos + t * x.e_rate_pos_s + half_t2 * (w_pos_s2 - u_pos_s2),
            e_rate_pos_s: x.e_rate_pos_s + t * (w_pos_s2 - u_pos_s2),
        }
    }

    /// The matrices `(A, B, E)` of (6.1), row-major, for the generator.
    #[cfg(test)]
    pub(crate) fn matrices(&self) -> ([[f64; 4]; 4], [f64; 4], [f64; 4]) {
        let t = self.sample_time_s;
        let half_t2 = 0.5 * t * t;
        let a = [
            [1.0, t, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, t],
            [0.0, 0.0, 0.0, 1.0],
        ];
        (a, [half_t2, t, -half_t2, -t], [0.0, 0.0, half_t2, t])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_matrices_are_the_step() {
        let model = AxisModel::new(1.0 / 30.0);
        let x = AxisState {
            p_pos: 100.0,
            v_pos_s: -40.0,
            e_pos: 7.0,
            e_rate_pos_s: 12.0,
        };
        let (a, b, e) = model.matrices();
        let (u, w) = (900.0, -300.0);
        let stepped = model.step(&x, u, w).to_array();
        let xs = x.to_array();
        for i in 0..4 {
            let by_matrix: f64 = (0..4).map(|j| a[i][j] * xs[j]).sum::<f64>() + b[i] * u + e[i] * w;
            assert!((by_matrix - stepped[i]).abs() < 1e-9, "row {i}");
        }
    }

    #[test]
    fn the_error_follows_target_minus_head() {
        // Step head and target separately and compare with the error model.
        let model = AxisModel::new(0.05);
        let x = AxisState {
            p_pos: 10.0,
            v_pos_s: 200.0,
            e_pos: -5.0,
            e_rate_pos_s: 50.0,
        };
        let (u, w) = (-1500.0, 2500.0);
        let next = model.step(&x, u, w);
        let t = 0.05;
        let target = x.target_pos() + t * x.target_speed_pos_s() + 0.5 * t * t * w;
        let target_speed = x.target_speed_pos_s() + t * w;
        assert!((next.target_pos() - target).abs() < 1e-9);
        assert!((next.target_speed_pos_s() - target_speed).abs() < 1e-9);
    }
}
