//! Pairing two sides' lines of sight of one instant into a range (pure).
//!
//! Each side's vision sends a [`Sighting`] per frame: the unit's angles at
//! exposure and, if it saw the target, the target's measured errors in the
//! unit frame. Its line of sight starts at the unit's position on the head
//! (`mount_position_m`) and runs along the head-frame direction
//! `Rz(mount_yaw + pan) Ry(-tilt) d(delta_psi, delta_theta)` (geometry.rs, thesis
//! Fig. 6.1). Two sides' sightings of frames exposed within half a frame period
//! of each other are triangulated (`vision::triangulate`: the midpoint of the
//! lines' closest points, the uncertainty carried from `direction_std_deg`).
//!
//! "Both cameras hold the same target" is checked, not assumed: the lines must
//! meet in front of both units (`Behind` otherwise), not be parallel, and pass
//! within [`MISS_GATE_SIGMA`] standard deviations of each other. It is an
//! invariant that one pair of frames gives at most one range.

use std::collections::VecDeque;
use std::time::Duration;

use nalgebra::Vector3;

use crate::messages::{SideIndex, Sighting};
use crate::vision::geometry::{CameraPose, direction};
use crate::vision::triangulate::{Range, TriangulationError, triangulate};

/// Sightings of each side kept for pairing: a side's vision may run a few
/// frames ahead of the other's.
const KEPT_PER_SIDE: usize = 8;

/// Two lines that miss each other by more than this many standard deviations
/// of their miss distance look at different things.
pub(crate) const MISS_GATE_SIGMA: f64 = 5.0;

/// Where one side's unit sits on the head.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SideGeometry {
    pub(crate) name: String,
    pub(crate) mount_yaw_deg: f64,
    pub(crate) position_m: [f64; 3],
}

/// One range: the two frames it comes from and the triangulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RangeFix {
    pub(crate) sides: [SideIndex; 2],
    pub(crate) frames: [u64; 2],
    /// The later of the two frames' exposures.
    pub(crate) captured: Duration,
    pub(crate) range: Range,
    /// The angle between the two lines of sight, degrees.
    pub(crate) vergence_deg: f64,
}

/// Why a pair of sightings of the target gave no range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Refusal {
    Triangulation(TriangulationError),
    /// The lines miss each other by `miss_m`, `sigmas` standard deviations.
    NotTheSameTarget {
        miss_m: f64,
        sigmas: f64,
    },
}

/// What one sighting led to.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Outcome {
    pub(crate) fixes: Vec<RangeFix>,
    pub(crate) refused: Vec<Refusal>,
}

/// The pairing state of a head's sides.
#[derive(Debug, Clone)]
pub(crate) struct StereoRange {
    sides: Vec<SideGeometry>,
    angle_std_rad: f64,
    /// Frames exposed closer than this are of one instant.
    same_instant: Duration,
    recent: Vec<VecDeque<Sighting>>,
}

impl StereoRange {
    /// `frame_period` is the cameras' (half of it pairs frames);
    /// `direction_std_deg` one line of sight's noise per axis.
    pub(crate) fn new(
        sides: Vec<SideGeometry>,
        direction_std_deg: f64,
        frame_period: Duration,
    ) -> StereoRange {
        let recent = vec![VecDeque::with_capacity(KEPT_PER_SIDE); sides.len()];
        StereoRange {
            sides,
            angle_std_rad: direction_std_deg.to_radians(),
            same_instant: frame_period / 2,
            recent,
        }
    }

    /// The head-frame direction of a sighting's target, if it saw one.
    pub(crate) fn line_of_sight(&self, sighting: &Sighting) -> Option<Vector3<f64>> {
        let side = self.sides.get(sighting.side)?;
        let ([pan_deg, tilt_deg], [psi, theta]) = (sighting.head_pose_deg?, sighting.measured_deg?);
        let pose = CameraPose {
            mount_yaw_deg: side.mount_yaw_deg,
            pan_deg,
            tilt_deg,
        };
        Some(pose.to_head(&direction(psi, theta)))
    }

    /// Takes one side's sighting; returns the ranges it completes (one per
    /// other side holding the target at the same instant) and the refusals.
    pub(crate) fn step(&mut self, sighting: Sighting) -> Outcome {
        let mut outcome = Outcome::default();
        let Some(kept) = self.recent.get_mut(sighting.side) else {
            return outcome;
        };
        if kept.len() == KEPT_PER_SIDE {
            kept.pop_front();
        }
        kept.push_back(sighting);
        let Some(mine) = self.line_of_sight(&sighting) else {
            return outcome;
        };
        for other in 0..self.sides.len() {
            if other == sighting.side {
                continue;
            }
            let partner = self.recent[other]
                .iter()
                .find(|s| s.captured.abs_diff(sighting.captured) < self.same_instant)
                .copied();
            let Some(partner) = partner else { continue };
            let Some(theirs) = self.line_of_sight(&partner) else {
                continue;
            };
            // Lower side index first: the pair reads the same whichever came last.
            let (a, b) = if sighting.side < other {
                ((sighting, mine), (partner, theirs))
            } else {
                ((partner, theirs), (sighting, mine))
            };
            match self.fix(a, b) {
                Ok(fix) => outcome.fixes.push(fix),
                Err(refusal) => outcome.refused.push(refusal),
            }
        }
        outcome
    }

    fn fix(
        &self,
        (a, da): (Sighting, Vector3<f64>),
        (b, db): (Sighting, Vector3<f64>),
    ) -> Result<RangeFix, Refusal> {
        let pa = Vector3::from(self.sides[a.side].position_m);
        let pb = Vector3::from(self.sides[b.side].position_m);
        let range =
            triangulate(&pa, &da, &pb, &db, self.angle_std_rad).map_err(Refusal::Triangulation)?;
        // Across both lines, each direction's noise moves its line by its
        // distance times the angle: the miss has about this deviation.
        let miss_std_m = self.angle_std_rad
            * ((range.point_m - pa).norm_squared() + (range.point_m - pb).norm_squared()).sqrt();
        let sigmas = range.miss_m / miss_std_m.max(1e-12);
        if sigmas > MISS_GATE_SIGMA {
            return Err(Refusal::NotTheSameTarget {
                miss_m: range.miss_m,
                sigmas,
            });
        }
        let cos = da.normalize().dot(&db.normalize()).clamp(-1.0, 1.0);
        Ok(RangeFix {
            sides: [a.side, b.side],
            frames: [a.frame_index, b.frame_index],
            captured: a.captured.max(b.captured),
            range,
            vergence_deg: cos.acos().to_degrees(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::geometry::{azimuth_elevation, measured_errors};

    const PERIOD: Duration = Duration::from_nanos(33_333_333);

    fn head() -> StereoRange {
        StereoRange::new(
            vec![
                SideGeometry {
                    name: "right".into(),
                    mount_yaw_deg: -90.0,
                    position_m: [0.0, -0.15, 0.0],
                },
                SideGeometry {
                    name: "left".into(),
                    mount_yaw_deg: 90.0,
                    position_m: [0.0, 0.15, 0.0],
                },
            ],
            0.03,
            PERIOD,
        )
    }

    /// What side `side` reports of a target at `point` with its unit at
    /// (pan, tilt): the measured errors of the target's ray in the unit frame.
    fn sighting(
        head: &StereoRange,
        side: SideIndex,
        frame: u64,
        pose: [f64; 2],
        point: Option<Vector3<f64>>,
    ) -> Sighting {
        let geometry = &head.sides[side];
        let camera = CameraPose {
            mount_yaw_deg: geometry.mount_yaw_deg,
            pan_deg: pose[0],
            tilt_deg: pose[1],
        };
        let measured_deg = point.map(|p| {
            let ray = camera.to_camera(&(p - Vector3::from(geometry.position_m)));
            let (psi, theta) = measured_errors(&ray);
            [psi, theta]
        });
        Sighting {
            side,
            frame_index: frame,
            captured: PERIOD * frame as u32,
            head_pose_deg: Some(pose),
            measured_deg,
        }
    }

    #[test]
    fn two_sides_on_one_target_give_its_range_once() {
        let mut stereo = head();
        // 2 m ahead, a little left and up; the units not quite on it.
        let target = Vector3::new(1.9, 0.4, 0.3);
        let (az_r, el_r) = azimuth_elevation(&(target - Vector3::new(0.0, -0.15, 0.0)));
        let right = sighting(&stereo, 0, 7, [az_r + 90.0 + 1.2, el_r - 0.7], Some(target));
        let left = sighting(&stereo, 1, 7, [-80.0, 9.0], Some(target));
        assert_eq!(stereo.step(right), Outcome::default());
        let outcome = stereo.step(left);
        assert!(outcome.refused.is_empty(), "{outcome:?}");
        let [fix] = outcome.fixes[..] else {
            panic!("one range: {outcome:?}")
        };
        assert_eq!((fix.sides, fix.frames), ([0, 1], [7, 7]));
        assert!((fix.range.point_m - target).norm() < 1e-9, "{fix:?}");
        assert!((fix.range.range_m - target.norm()).abs() < 1e-9);
        // Vergence by hand: the angle between the two rays to the target.
        let (ra, rb) = (
            target - Vector3::new(0.0, -0.15, 0.0),
            target - Vector3::new(0.0, 0.15, 0.0),
        );
        let expected = ra.angle(&rb).to_degrees();
        assert!((fix.vergence_deg - expected).abs() < 1e-9);
        // The same frame again from the right pairs with the kept left one:
        // a second range only because a second right sighting came.
        assert_eq!(stereo.step(right).fixes.len(), 1);
    }

    #[test]
    fn frames_of_other_instants_and_misses_give_no_range() {
        let mut stereo = head();
        let target = Vector3::new(3.0, 0.0, 0.0);
        let (az, el) = azimuth_elevation(&(target - Vector3::new(0.0, -0.15, 0.0)));
        stereo.step(sighting(&stereo, 0, 3, [az + 90.0, el], Some(target)));
        // Two frames later on the other side: not the same instant.
        let late = sighting(&stereo, 1, 5, [-90.0, 0.0], Some(target));
        assert_eq!(stereo.step(late), Outcome::default());
        // The same instant, but nothing seen on one side.
        let blind = sighting(&stereo, 0, 5, [az + 90.0, el], None);
        assert_eq!(stereo.step(blind), Outcome::default());
        // Both see something, 0.4 m apart vertically: not one target.
        let other = target + Vector3::new(0.0, 0.0, 0.4);
        stereo.step(sighting(&stereo, 0, 9, [az + 90.0, el], Some(other)));
        let outcome = stereo.step(sighting(&stereo, 1, 9, [-90.0, 0.0], Some(target)));
        assert!(outcome.fixes.is_empty());
        assert!(
            matches!(outcome.refused[..], [Refusal::NotTheSameTarget { sigmas, .. }] if sigmas > 5.0),
            "{outcome:?}"
        );
    }
}
