//! The simulated world shared by the simulated cameras and PTU links.
//!
//! One [`SimScene`] holds both units, the target and the background. Tasks
//! reach it through a [`SharedScene`] (a mutex never held across an await);
//! every access names the time it happens at, and the motion is advanced to
//! that time first, so the state seen at time t does not depend on which task
//! looked first.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use nalgebra::Vector3;
use tokio::sync::watch;

use crate::config::{Config, RangeScript, StartPointing, wrap_deg};
use crate::messages::{PtuCommand, PtuFeedback, SideIndex};
use crate::ptu::emulator::pty::PtyEmulator;
use crate::ptu::motion::axis::{AxisRefusal, TrueMotion};
use crate::ptu::motion::unit::SimPtu;
use crate::sim::ptu_emulated::MotionTrack;
use crate::sim::target::{SimTarget, line_of_sight, range_m};
use crate::sim::world::Background;
use crate::vision::geometry::{CameraPose, direction};

/// Where a side's true pose comes from.
pub(crate) enum ScenePtu {
    /// The model, commanded through the simulated link.
    Model(SimPtu),
    /// An emulated unit on a pty, commanded by the serial driver.
    Emulated(Arc<PtyEmulator>),
    /// An emulated unit in virtual time, commanded by the driver session
    /// (`sim::ptu_emulated`): its pose comes from the emulator's motion.
    Track(MotionTrack),
    /// A unit on a serial port (an external emulator or a real unit): the
    /// only pose there is, is the one the driver last read.
    Reported {
        feedback: watch::Receiver<PtuFeedback>,
        deg_per_pos: f64,
    },
}

pub(crate) struct SimScene {
    ptus: Vec<ScenePtu>,
    mounts_deg: Vec<f64>,
    /// Each unit's position on the head, metres (`mount_position_m`).
    positions_m: Vec<[f64; 3]>,
    target: SimTarget,
    /// The target's distance from the head's origin (`None`: infinitely far).
    range: Option<RangeScript>,
    background: Background,
}

/// A snapshot of what is true at one time for one side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SideTruth {
    pub(crate) pose: CameraPose,
    /// Head-frame (azimuth, elevation) of the target as this side's camera
    /// sees it from its unit's position, degrees.
    pub(crate) target_deg: Option<(f64, f64)>,
    /// The target's position, head frame, metres (`None`: infinitely far).
    pub(crate) target_position_m: Option<[f64; 3]>,
}

impl SideTruth {
    pub(crate) fn target_direction(&self) -> Option<Vector3<f64>> {
        self.target_deg.map(|(az, el)| direction(az, el))
    }
}

impl SimScene {
    /// The scene with model units for every side; [`SimScene::emulate`]
    /// replaces one by an emulator.
    pub(crate) fn new(config: &Config) -> SimScene {
        let mut target =
            SimTarget::new(&config.sim.target.motion, &config.regions, config.sim.seed);
        // Where each unit starts: at 0, or looking at the target's first
        // direction (the seed's tracking experiments start with it in view).
        let range = config.sim.target.range.clone();
        let start = match config.sim.start_pointing {
            StartPointing::Zero => None,
            StartPointing::Target => target.direction_at(Duration::ZERO),
        };
        SimScene {
            ptus: config
                .sides
                .iter()
                .map(|s| {
                    // Each unit looks at the target from where it sits.
                    let start = start.map(|d| match &range {
                        Some(r) => line_of_sight(d, range_m(r, 0.0), &s.mount_position_m).0,
                        None => d,
                    });
                    let (pan, tilt) = start.map_or((0, 0), |(azimuth_deg, elevation_deg)| {
                        let per_pos = s.ptu.deg_per_pos();
                        (
                            (wrap_deg(azimuth_deg - s.mount_yaw_deg) / per_pos).round() as i32,
                            (elevation_deg / per_pos).round() as i32,
                        )
                    });
                    ScenePtu::Model(
                        SimPtu::starting_at(&s.ptu, pan, tilt)
                            .with_true_motion(TrueMotion::of_plant(&config.sim.plant)),
                    )
                })
                .collect(),
            mounts_deg: config.sides.iter().map(|s| s.mount_yaw_deg).collect(),
            positions_m: config.sides.iter().map(|s| s.mount_position_m).collect(),
            target,
            range,
            background: Background::new(
                config.sim.seed,
                config.sim.world.texture_cell_deg,
                &config.regions,
            ),
        }
    }

    pub(crate) fn background(&self) -> &Background {
        &self.background
    }

    /// Makes `side` an emulated unit.
    pub(crate) fn emulate(&mut self, side: SideIndex, emulator: Arc<PtyEmulator>) {
        if let Some(slot) = self.ptus.get_mut(side) {
            *slot = ScenePtu::Emulated(emulator);
        }
    }

    /// Makes `side` an emulated unit in virtual time, seen through its motion track.
    pub(crate) fn track(&mut self, side: SideIndex, track: MotionTrack) {
        if let Some(slot) = self.ptus.get_mut(side) {
            *slot = ScenePtu::Track(track);
        }
    }

    /// Adds the emulator's latest motion copies to `side`'s track (a side
    /// without one ignores them).
    pub(crate) fn extend_track(&mut self, side: SideIndex, copies: Vec<SimPtu>) {
        if let Some(ScenePtu::Track(track)) = self.ptus.get_mut(side) {
            track.extend(copies);
        }
    }

    /// Makes `side` a unit known only by what its driver reports.
    pub(crate) fn report(
        &mut self,
        side: SideIndex,
        feedback: watch::Receiver<PtuFeedback>,
        deg_per_pos: f64,
    ) {
        if let Some(slot) = self.ptus.get_mut(side) {
            *slot = ScenePtu::Reported {
                feedback,
                deg_per_pos,
            };
        }
    }

    /// The pose of a side's camera and the target at time `t`.
    pub(crate) fn truth(&mut self, side: SideIndex, t: Duration) -> SideTruth {
        let (pan_deg, tilt_deg) = match &mut self.ptus[side] {
            ScenePtu::Model(ptu) => {
                ptu.advance_to(t);
                ptu.angles_deg()
            }
            // The emulator runs on the wall clock, as does a run that uses it.
            ScenePtu::Emulated(emulator) => emulator.with_core(|core| core.ptu().angles_deg()),
            ScenePtu::Track(track) => track.at(t).angles_deg(),
            ScenePtu::Reported {
                feedback,
                deg_per_pos,
            } => {
                let f = *feedback.borrow();
                (
                    f64::from(f.pan_pos) * *deg_per_pos,
                    f64::from(f.tilt_pos) * *deg_per_pos,
                )
            }
        };
        let from_origin = self.target.direction_at(t);
        // A target at a range is seen from each unit's own position; one
        // infinitely far is the same direction for all (and costs nothing).
        let (target_deg, target_position_m) = match (&self.range, from_origin) {
            (Some(range), Some(d)) => {
                let (seen, point) =
                    line_of_sight(d, range_m(range, t.as_secs_f64()), &self.positions_m[side]);
                (Some(seen), Some(point))
            }
            _ => (from_origin, None),
        };
        SideTruth {
            pose: CameraPose {
                mount_yaw_deg: self.mounts_deg[side],
                pan_deg,
                tilt_deg,
            },
            target_deg,
            target_position_m,
        }
    }

    pub(crate) fn apply(
        &mut self,
        side: SideIndex,
        t: Duration,
        command: &PtuCommand,
    ) -> Result<(), AxisRefusal> {
        match &mut self.ptus[side] {
            ScenePtu::Model(ptu) => ptu.apply(t, command),
            // Only the serial driver commands these.
            ScenePtu::Emulated(_) | ScenePtu::Track(_) | ScenePtu::Reported { .. } => Ok(()),
        }
    }

    /// The unit's reported (integer) positions at time `t`.
    pub(crate) fn positions(&mut self, side: SideIndex, t: Duration) -> (i32, i32) {
        use crate::messages::Axis;
        let read = |ptu: &SimPtu| {
            (
                ptu.axis(Axis::Pan).position(),
                ptu.axis(Axis::Tilt).position(),
            )
        };
        match &mut self.ptus[side] {
            ScenePtu::Model(ptu) => {
                ptu.advance_to(t);
                read(ptu)
            }
            ScenePtu::Emulated(emulator) => emulator.with_core(|core| read(core.ptu())),
            ScenePtu::Track(track) => read(track.at(t)),
            ScenePtu::Reported { feedback, .. } => {
                let f = *feedback.borrow();
                (f.pan_pos, f.tilt_pos)
            }
        }
    }
}

/// The scene as the tasks share it.
#[derive(Clone)]
pub(crate) struct SharedScene(Arc<Mutex<SimScene>>);

impl SharedScene {
    pub(crate) fn new(scene: SimScene) -> SharedScene {
        SharedScene(Arc::new(Mutex::new(scene)))
    }

    /// Locks the scene. A task that panicked while holding it cannot leave it
    /// half-updated (every update is a plain assignment of finished values),
    /// so a poisoned lock is simply taken over.
    pub(crate) fn lock(&self) -> MutexGuard<'_, SimScene> {
        self.0
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}
