//! The target's angle, speed and acceleration on one axis (pure core).
//!
//! The state of (6.1) needs `e` and `e'`, and the saccade of (6.3) needs the
//! target's acceleration `w̄`, but vision gives only the error `e` seen in a
//! frame exposed about one frame ago (7.3). The estimator works on the target's
//! global angle `t = p(t_exposure) + e_measured`, which does not depend on what
//! the head did since, with the target model of (6.1) (a double integrator
//! driven by its acceleration) made a constant-acceleration Kalman filter: the
//! state `[t, t', t'']`, white jerk of spectral density `q` as process noise
//! (Bar-Shalom, Li, Kirubarajan 2001, 6.2.3, the "Wiener-process acceleration"
//! model). Measurements update it at their exposure times; the controller asks
//! for the prediction at the control instant, which takes the image delay into
//! account.
//!
//! The seed estimates the acceleration for a saccade "from the last and current
//! states" (6.4); the filter's `t''` is that difference, smoothed.

use nalgebra::{Matrix3, Vector3};

/// Innovations beyond this many standard deviations restart the filter.
const GATE_SIGMAS: f64 = 8.0;
/// ... and beyond this many positions (so that a very confident filter is not
/// restarted by ordinary noise).
const GATE_MIN_POS: f64 = 20.0;

/// Tuning of the filter, in positions and seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EstimatorSettings {
    /// Spectral density of the target's jerk, positions^2/s^5.
    pub(crate) jerk_density: f64,
    /// Standard deviation of one angle measurement, positions.
    pub(crate) measurement_std_pos: f64,
    /// Initial standard deviations of speed and acceleration on acquisition.
    pub(crate) initial_speed_std_pos_s: f64,
    pub(crate) initial_accel_std_pos_s2: f64,
}

impl Default for EstimatorSettings {
    fn default() -> Self {
        EstimatorSettings {
            // A 4 deg, 1 Hz sinusoid has a peak jerk of 4 (2 pi)^3 = 992 deg/s^3,
            // about 19,300 positions/s^3; q = jerk^2 x (its time scale, ~0.2 s).
            jerk_density: 7.5e7,
            // A tenth of a pixel at 440 px per 40 deg is 0.009 deg: 0.2 positions;
            // the head's own position error is of the order of one position.
            measurement_std_pos: 1.0,
            initial_speed_std_pos_s: 800.0,
            initial_accel_std_pos_s2: 3000.0,
        }
    }
}

/// The estimate at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TargetEstimate {
    pub(crate) t_s: f64,
    pub(crate) angle_pos: f64,
    pub(crate) speed_pos_s: f64,
    pub(crate) accel_pos_s2: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TargetEstimator {
    settings: EstimatorSettings,
    t_s: f64,
    x: Vector3<f64>,
    cov: Matrix3<f64>,
}

impl TargetEstimator {
    /// Starts from one measured angle at `t_s`, speed and acceleration unknown
    /// (zero with the initial spreads), or a prior speed if known.
    pub(crate) fn acquire(
        settings: EstimatorSettings,
        t_s: f64,
        angle_pos: f64,
        speed_pos_s: f64,
    ) -> Self {
        let r = settings.measurement_std_pos.powi(2);
        TargetEstimator {
            settings,
            t_s,
            x: Vector3::new(angle_pos, speed_pos_s, 0.0),
            cov: Matrix3::from_diagonal(&Vector3::new(
                r,
                settings.initial_speed_std_pos_s.powi(2),
                settings.initial_accel_std_pos_s2.powi(2),
            )),
        }
    }

    /// The estimate at the filter's own time.
    pub(crate) fn estimate(&self) -> TargetEstimate {
        TargetEstimate {
            t_s: self.t_s,
            angle_pos: self.x[0],
            speed_pos_s: self.x[1],
            accel_pos_s2: self.x[2],
        }
    }

    /// The prediction at `t_s` with constant acceleration (ballistic: what a
    /// saccade runs on, 6.4), the filter unchanged.
    pub(crate) fn predict_at(&self, t_s: f64) -> TargetEstimate {
        let x = transition(t_s - self.t_s) * self.x;
        TargetEstimate {
            t_s,
            angle_pos: x[0],
            speed_pos_s: x[1],
            accel_pos_s2: x[2],
        }
    }

    /// Bounds the estimated acceleration to `|a| <= bound` (what a saccade
    /// predicts the target with, 6.4).
    pub(crate) fn limit_accel(&mut self, bound_pos_s2: f64) {
        self.x[2] = self.x[2].clamp(-bound_pos_s2, bound_pos_s2);
    }

    /// Standard deviation of the angle now, positions.
    #[cfg(test)]
    pub(crate) fn angle_std_pos(&self) -> f64 {
        self.cov[(0, 0)].max(0.0).sqrt()
    }

    /// A measured angle at exposure time `t_s`. Measurements older than the
    /// filter's time are used at the filter's time (they arrive in order, so
    /// this only happens for equal times).
    ///
    /// A measurement far outside the prediction (beyond `GATE_SIGMAS` of the
    /// innovation's spread) is not a manoeuvre the model can explain: a
    /// Kalman update would turn it into an absurd speed and acceleration, so
    /// the filter restarts there instead, keeping its speed. Returns false then.
    pub(crate) fn update(&mut self, t_s: f64, angle_pos: f64) -> bool {
        self.propagate(t_s);
        let r = self.settings.measurement_std_pos.powi(2);
        // H = [1 0 0]: the scalar innovation form.
        let innovation = angle_pos - self.x[0];
        let s = self.cov[(0, 0)] + r;
        if s <= 0.0 || !s.is_finite() || !innovation.is_finite() {
            return false;
        }
        if innovation.abs() > GATE_SIGMAS * s.sqrt() && innovation.abs() > GATE_MIN_POS {
            *self = TargetEstimator::acquire(self.settings, t_s, angle_pos, self.x[1]);
            return false;
        }
        let gain = self.cov.column(0) / s;
        self.x += gain * innovation;
        let h_p = self.cov.row(0).into_owned();
        self.cov -= gain * h_p;
        self.cov = (self.cov + self.cov.transpose()) * 0.5;
        true
    }

    /// Moves the filter to `t_s` without a measurement (frames without a
    /// detection).
    pub(crate) fn propagate(&mut self, t_s: f64) {
        let dt = t_s - self.t_s;
        if dt <= 0.0 {
            return;
        }
        let f = transition(dt);
        self.x = f * self.x;
        self.cov = f * self.cov * f.transpose() + process_noise(dt, self.settings.jerk_density);
        self.t_s = t_s;
    }
}

/// The constant-acceleration transition over `dt`.
fn transition(dt: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0)
}

/// The discretised white-jerk process noise (Bar-Shalom et al. (6.2.3-8)).
fn process_noise(dt: f64, q: f64) -> Matrix3<f64> {
    let (d2, d3, d4, d5) = (dt * dt, dt.powi(3), dt.powi(4), dt.powi(5));
    Matrix3::new(
        d5 / 20.0,
        d4 / 8.0,
        d3 / 6.0,
        d4 / 8.0,
        d3 / 3.0,
        d2 / 2.0,
        d3 / 6.0,
        d2 / 2.0,
        dt,
    ) * q
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 1.0 / 30.0;

    #[test]
    fn a_constant_acceleration_is_found_within_a_third_of_a_second() {
        // 150 deg/s^2 = 2916 positions/s^2, from a base speed of 400 positions/s.
        let (a, v0) = (2916.0, 400.0);
        let truth = |t: f64| 800.0 + v0 * t + 0.5 * a * t * t;
        let mut filter =
            TargetEstimator::acquire(EstimatorSettings::default(), 0.0, truth(0.0), 0.0);
        for k in 1..=10 {
            let t = k as f64 * T;
            filter.update(t, truth(t));
        }
        let e = filter.estimate();
        assert!((e.accel_pos_s2 - a).abs() < 0.1 * a, "{e:?}");
        assert!((e.speed_pos_s - (v0 + a * e.t_s)).abs() < 30.0, "{e:?}");
        // One frame ahead (the image delay) the prediction is within a position.
        let ahead = filter.predict_at(e.t_s + T);
        assert!(
            (ahead.angle_pos - truth(e.t_s + T)).abs() < 1.0,
            "{ahead:?}"
        );
    }

    #[test]
    fn a_sinusoid_is_followed_with_small_lag() {
        // 4 deg at 1 Hz around 44 deg (Fig. 7.5), in positions, with noise.
        let deg = 1.0 / 0.051_43;
        let truth = |t: f64| deg * (44.0 + 4.0 * (std::f64::consts::TAU * t).sin());
        let mut filter =
            TargetEstimator::acquire(EstimatorSettings::default(), 0.0, truth(0.0), 0.0);
        let mut worst: f64 = 0.0;
        let mut noise = 0.37_f64;
        for k in 1..=90 {
            let t = k as f64 * T;
            noise = (noise * 3.7 + 0.13).fract(); // deterministic, in [0, 1)
            filter.update(t, truth(t) + (noise - 0.5));
            if k > 30 {
                let ahead = filter.predict_at(t + T);
                worst = worst.max((ahead.angle_pos - truth(t + T)).abs());
            }
        }
        // The one-frame prediction error stays well inside a +-30 position window.
        assert!(worst < 5.0, "worst one-frame prediction error {worst}");
    }

    #[test]
    fn a_jump_restarts_the_filter_instead_of_inventing_an_acceleration() {
        let mut filter = TargetEstimator::acquire(EstimatorSettings::default(), 0.0, 0.0, 0.0);
        for k in 1..=30 {
            assert!(filter.update(k as f64 * T, 0.0));
        }
        assert!(!filter.update(31.0 * T, 200.0));
        let e = filter.estimate();
        assert_eq!(e.angle_pos, 200.0);
        assert!(e.speed_pos_s.abs() < 1.0 && e.accel_pos_s2 == 0.0, "{e:?}");
    }

    #[test]
    fn a_limited_acceleration_is_what_the_prediction_runs_on() {
        let mut filter = TargetEstimator::acquire(EstimatorSettings::default(), 0.0, 0.0, 100.0);
        filter.x[2] = -3000.0;
        filter.limit_accel(2000.0);
        let ahead = filter.predict_at(0.1);
        assert_eq!(ahead.accel_pos_s2, -2000.0);
        assert!((ahead.speed_pos_s - (100.0 - 200.0)).abs() < 1e-9);
        assert!((ahead.angle_pos - (10.0 - 10.0)).abs() < 1e-9);
    }

    #[test]
    fn propagation_without_measurements_grows_the_uncertainty() {
        let mut filter = TargetEstimator::acquire(EstimatorSettings::default(), 0.0, 0.0, 100.0);
        let before = filter.angle_std_pos();
        filter.propagate(0.5);
        assert!(filter.angle_std_pos() > 10.0 * before);
        assert!((filter.estimate().angle_pos - 50.0).abs() < 1e-9);
    }
}
