//! Simulated targets: scripted per axis, or a Markov chain over the regions.
//!
//! Directions are head-frame azimuth and elevation in degrees. The Markov
//! target is the planner's model made real: region 0 means "not in the
//! scene"; from region j >= 1 it leaves with `exit_prob`, stays with
//! `stay_prob`, and otherwise moves to one of the two ring neighbours (thesis
//! 7.2, case 1); from region 0 it appears with `appear_prob`, in a region drawn
//! uniformly. Inside a region it sits at a random offset from the centre, so
//! that it is seldom exactly where a camera looks.

use std::time::Duration;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use nalgebra::Vector3;

use crate::config::{AxisScript, MarkovTargetConfig, RangeScript, RingRegions, TargetMotion};
use crate::vision::geometry::{azimuth_elevation, direction};

/// Position of one scripted axis at time `t_s`, degrees.
pub(crate) fn axis_position_deg(script: &AxisScript, t_s: f64) -> f64 {
    match script {
        AxisScript::Constant { deg } => *deg,
        AxisScript::Sinusoid {
            centre_deg,
            amplitude_deg,
            frequency_hz,
        } => centre_deg + amplitude_deg * (std::f64::consts::TAU * frequency_hz * t_s).sin(),
        AxisScript::ConstantAccel {
            start_deg,
            base_speed_deg_s,
            base_duration_s,
            accel_deg_s2,
        } => {
            let accelerating = (t_s - base_duration_s).max(0.0);
            start_deg + base_speed_deg_s * t_s + 0.5 * accel_deg_s2 * accelerating * accelerating
        }
        AxisScript::Waypoints { points_s_deg } => waypoint_position(points_s_deg, t_s),
        AxisScript::BandLimited {
            centre_deg,
            amplitude_deg,
            max_frequency_hz,
            phases_rad,
        } => {
            let k_count = phases_rad.len() as f64;
            let sum: f64 = phases_rad
                .iter()
                .enumerate()
                .map(|(k, phase)| {
                    let f = (k + 1) as f64 * max_frequency_hz / k_count;
                    (std::f64::consts::TAU * f * t_s + phase).sin()
                })
                .sum();
            centre_deg + amplitude_deg * sum
        }
    }
}

/// The target's distance from the head frame's origin at time `t_s`, metres.
pub(crate) fn range_m(script: &RangeScript, t_s: f64) -> f64 {
    match script {
        RangeScript::Constant { m } => *m,
        RangeScript::Waypoints { points_s_m } => waypoint_position(points_s_m, t_s),
    }
}

/// The head-frame (azimuth, elevation), degrees, of a target in direction
/// `(azimuth_deg, elevation_deg)` from the head frame's origin at `range_m`,
/// seen from `from_m`; and the target's position, metres.
pub(crate) fn line_of_sight(
    (azimuth_deg, elevation_deg): (f64, f64),
    range_m: f64,
    from_m: &[f64; 3],
) -> ((f64, f64), [f64; 3]) {
    let point = direction(azimuth_deg, elevation_deg) * range_m;
    let seen = azimuth_elevation(&(point - Vector3::from(*from_m)));
    (seen, [point.x, point.y, point.z])
}

fn waypoint_position(points: &[(f64, f64)], t_s: f64) -> f64 {
    let Some(&(t0, first)) = points.first() else {
        return 0.0;
    };
    if t_s <= t0 {
        return first;
    }
    for pair in points.windows(2) {
        let ((ta, a), (tb, b)) = (pair[0], pair[1]);
        if t_s <= tb {
            return a + (b - a) * (t_s - ta) / (tb - ta);
        }
    }
    points.last().map_or(first, |&(_, last)| last)
}

#[derive(Debug, Clone)]
pub(crate) struct MarkovTarget {
    params: MarkovTargetConfig,
    ring: RingRegions,
    rng: ChaCha8Rng,
    /// 0 = absent.
    region: usize,
    offset_deg: (f64, f64),
    hops: u64,
}

impl MarkovTarget {
    pub(crate) fn new(params: MarkovTargetConfig, ring: RingRegions, seed: u64) -> MarkovTarget {
        // Its own stream, so that adding noise elsewhere never moves the target.
        let rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7a29_6e74_5f6d_6b76);
        MarkovTarget {
            params,
            ring,
            rng,
            region: 0,
            offset_deg: (0.0, 0.0),
            hops: 0,
        }
    }

    /// The region the target is in (0: absent).
    #[cfg(test)]
    pub(crate) fn region(&self) -> usize {
        self.region
    }

    fn advance_to(&mut self, t: Duration) {
        let due = (t.as_secs_f64() / self.params.step_s).floor() as u64;
        while self.hops < due {
            self.hop();
            self.hops += 1;
        }
    }

    fn hop(&mut self) {
        let m = self.ring.count;
        let u: f64 = self.rng.random();
        self.region = if self.region == 0 {
            if u < self.params.appear_prob {
                1 + self.rng.random_range(0..m)
            } else {
                0
            }
        } else if u < self.params.exit_prob {
            0
        } else if u < self.params.exit_prob + self.params.stay_prob {
            self.region
        } else if self.rng.random_bool(0.5) {
            self.region % m + 1
        } else {
            (self.region + m - 2) % m + 1
        };
        let width = 360.0 / m as f64;
        self.offset_deg = (
            self.rng.random_range(-0.3..0.3) * width,
            self.rng.random_range(-3.0..3.0),
        );
    }

    fn direction(&self) -> Option<(f64, f64)> {
        (self.region != 0).then(|| {
            (
                crate::config::wrap_deg(self.ring.azimuth_deg(self.region) + self.offset_deg.0),
                self.ring.elevation_deg + self.offset_deg.1,
            )
        })
    }
}

/// The simulated target.
#[derive(Debug, Clone)]
pub(crate) enum SimTarget {
    Scripted { pan: AxisScript, tilt: AxisScript },
    Markov(Box<MarkovTarget>),
}

impl SimTarget {
    pub(crate) fn new(motion: &TargetMotion, ring: &RingRegions, seed: u64) -> SimTarget {
        match motion {
            TargetMotion::Markov(params) => SimTarget::Markov(Box::new(MarkovTarget::new(
                params.clone(),
                ring.clone(),
                seed,
            ))),
            TargetMotion::Scripted { pan, tilt } => SimTarget::Scripted {
                pan: pan.clone(),
                tilt: tilt.clone(),
            },
        }
    }

    /// Head-frame (azimuth, elevation) at `t`, or `None` when absent. Times
    /// must not go backwards for a Markov target (it is advanced, not replayed).
    pub(crate) fn direction_at(&mut self, t: Duration) -> Option<(f64, f64)> {
        match self {
            SimTarget::Scripted { pan, tilt } => {
                let t_s = t.as_secs_f64();
                Some((axis_position_deg(pan, t_s), axis_position_deg(tilt, t_s)))
            }
            SimTarget::Markov(markov) => {
                markov.advance_to(t);
                markov.direction()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_accel_holds_base_speed_then_accelerates() {
        let script = AxisScript::ConstantAccel {
            start_deg: 30.0,
            base_speed_deg_s: 10.0,
            base_duration_s: 0.25,
            accel_deg_s2: 60.0,
        };
        assert!((axis_position_deg(&script, 0.25) - 32.5).abs() < 1e-12);
        assert!((axis_position_deg(&script, 1.25) - (30.0 + 12.5 + 30.0)).abs() < 1e-12);
    }

    #[test]
    fn band_limited_motion_has_its_rms_and_no_frequency_above_its_band() {
        let phases_rad: Vec<f64> = (0..16).map(|k| 0.37 * f64::from(k * k)).collect();
        let script = AxisScript::BandLimited {
            centre_deg: 44.0,
            amplitude_deg: 3.0 * (2.0_f64 / 16.0).sqrt(),
            max_frequency_hz: 0.8,
            phases_rad,
        };
        // Over the fundamental's period (K / f_max = 20 s) the mean is the
        // centre and the RMS the stated 3 deg.
        let n = 20_000;
        let samples: Vec<f64> = (0..n)
            .map(|i| axis_position_deg(&script, 20.0 * f64::from(i) / f64::from(n)) - 44.0)
            .collect();
        let mean = samples.iter().sum::<f64>() / f64::from(n);
        let rms = (samples.iter().map(|x| x * x).sum::<f64>() / f64::from(n)).sqrt();
        assert!(mean.abs() < 1e-9, "{mean}");
        assert!((rms - 3.0).abs() < 1e-9, "{rms}");
        // Band-limited: the peak acceleration is at most the sum of the
        // components' a (2 pi f_k)^2, checked by second differences.
        let a = 3.0 * (2.0_f64 / 16.0).sqrt();
        let bound: f64 = (1..=16)
            .map(|k| a * (std::f64::consts::TAU * 0.05 * f64::from(k)).powi(2))
            .sum();
        let h = 1e-3;
        let worst = (1..2000)
            .map(|i| {
                let t = 0.01 * f64::from(i);
                (axis_position_deg(&script, t + h) - 2.0 * axis_position_deg(&script, t)
                    + axis_position_deg(&script, t - h))
                    / (h * h)
            })
            .fold(0.0_f64, |m, x| m.max(x.abs()));
        assert!(
            worst <= bound * 1.001 && worst > 0.1 * bound,
            "{worst} {bound}"
        );
    }

    #[test]
    fn waypoints_interpolate_and_hold() {
        let points = vec![(0.0, 10.0), (1.0, 20.0), (3.0, 0.0)];
        assert_eq!(waypoint_position(&points, 0.5), 15.0);
        assert_eq!(waypoint_position(&points, 2.0), 10.0);
        assert_eq!(waypoint_position(&points, 9.0), 0.0);
    }

    #[test]
    fn markov_target_visits_regions_with_the_model_frequencies() {
        let params = MarkovTargetConfig {
            step_s: 1.0,
            appear_prob: 0.3,
            stay_prob: 0.63,
            exit_prob: 0.3,
        };
        let ring = RingRegions {
            count: 10,
            elevation_deg: 0.0,
        };
        let mut target = MarkovTarget::new(params, ring, 42);
        let mut absent = 0;
        let n = 20_000;
        for k in 1..=n {
            target.advance_to(Duration::from_secs(k));
            absent += usize::from(target.region() == 0);
        }
        // Stationary probability of region 0: p0 = 0.7 p0 + 0.3 (1 - p0), so 1/2.
        let fraction = absent as f64 / n as f64;
        assert!((fraction - 0.5).abs() < 0.03, "{fraction}");
    }

    #[test]
    fn same_seed_same_path() {
        let params = MarkovTargetConfig {
            step_s: 0.5,
            appear_prob: 0.3,
            stay_prob: 0.63,
            exit_prob: 0.3,
        };
        let ring = RingRegions {
            count: 10,
            elevation_deg: 5.0,
        };
        let mut a = SimTarget::Markov(Box::new(MarkovTarget::new(params.clone(), ring.clone(), 7)));
        let mut b = SimTarget::Markov(Box::new(MarkovTarget::new(params, ring, 7)));
        for k in 0..200 {
            let t = Duration::from_millis(k * 97);
            assert_eq!(a.direction_at(t), b.direction_at(t));
        }
    }
}
