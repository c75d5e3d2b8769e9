//! The stage of a real head: a PTU-D46 behind the serial driver session (the daemon's
//! [`Session`]), and the side's camera.
//!
//! At each pose of the grid the stage
//! 1. sends both position targets (`Exchange::Move`, in the unit's positions, inside the
//!    configured soft limits: the driver refuses any other);
//! 2. reads both positions (`Exchange::PollAll`, checked for plausibility as the
//!    daemon's readings are) until both equal the targets, then again after a dwell for
//!    the mechanics to come to rest: a unit that has not got there within twice the
//!    time its speed and acceleration need is an error;
//! 3. takes the first frame exposed after that ([`StageCamera::frame_after`]).
//!
//! The pose handed to the fit is the one the unit *reported*, in its positions times
//! its resolution, never the angle asked for: the targets are rounded to whole
//! positions (0.05 deg on a D46, the size of the fit's whole error budget).
//!
//! Every failure of the unit (it does not answer, refuses a move, rebooted, does not
//! get there) is a [`UnitStageError`] naming the port. On drop the unit is halted.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::fit::UnitPose;
use super::patches::Frame;
use super::sim::{SimStage, Stage};
use crate::config::PtuConfig;
use crate::messages::Axis;
use crate::ptu::driver::link::Link;
use crate::ptu::driver::scheduler::{ControlMode, Exchange};
use crate::ptu::driver::session::{DriverError, Session, SessionSettings};
use crate::ptu::driver::task::silence_bound;
use crate::ptu::emulator::pty::PtyEmulator;
use crate::vision::camera::{Camera, CameraPoll};

/// Between two position readings while the unit moves.
const POLL_PERIOD: Duration = Duration::from_millis(40);

/// Added to the bound on a move's time: the link's own time for the exchanges.
const MOVE_MARGIN: Duration = Duration::from_secs(1);

/// Why the stage could not take a pose.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub(crate) enum UnitStageError {
    #[error("the unit on {port} could not be initialised: {source}")]
    Initialise { port: String, source: DriverError },
    #[error(
        "the unit on {port} did not take the move to pan {pan_pos}, tilt {tilt_pos} positions: {source}"
    )]
    Move {
        port: String,
        pan_pos: i32,
        tilt_pos: i32,
        source: DriverError,
    },
    #[error("the unit on {port} did not answer a position query: {source}")]
    Read { port: String, source: DriverError },
    #[error(
        "the unit on {port} did not reach pan {pan_pos}, tilt {tilt_pos} positions within \
         {waited:?}: it reports {reported:?}"
    )]
    NotReached {
        port: String,
        pan_pos: i32,
        tilt_pos: i32,
        waited: Duration,
        reported: (Option<i32>, Option<i32>),
    },
    #[error("pose pan {pan_deg} deg, tilt {tilt_deg} deg is not a pose of the unit")]
    BadPose { pan_deg: f64, tilt_deg: f64 },
    #[error(
        "{camera}: no frame exposed after the unit stood still within {waited:?}{}",
        .last_error.as_ref().map(|e| format!(" (the camera: {e})")).unwrap_or_default()
    )]
    NoFrame {
        camera: String,
        waited: Duration,
        last_error: Option<String>,
    },
}

/// Where a stage's frames come from.
pub(crate) trait StageCamera {
    /// The first frame exposed after `settled`, the unit standing at `reported`.
    fn frame_after(
        &mut self,
        settled: Instant,
        reported: UnitPose,
    ) -> Result<Frame, UnitStageError>;
}

/// A PTU-D46 behind the driver session, and a camera on it.
pub(crate) struct UnitStage<L: Link> {
    port: String,
    session: Session<L>,
    /// Degrees per position of each axis (pan, tilt), the unit's own.
    deg_per_pos: [f64; 2],
    /// The move speed and acceleration of each axis, for the bound on a move's time.
    speed_pos_s: [f64; 2],
    accel_pos_s2: [f64; 2],
    /// Where the unit last stood (positions).
    at: [i32; 2],
    dwell: Duration,
    camera: Box<dyn StageCamera>,
}

impl<L: Link> UnitStage<L> {
    /// Initialises the unit on `link` (named `port` in errors) as the daemon does, with
    /// the side's unit configuration `ptu` as its soft limits and motion figures, and
    /// puts it in position control at the configured upper speed.
    pub(crate) fn open(
        link: L,
        port: &str,
        ptu: &PtuConfig,
        settings: SessionSettings,
        dwell: Duration,
        camera: Box<dyn StageCamera>,
    ) -> Result<UnitStage<L>, UnitStageError> {
        let failed = |source| UnitStageError::Initialise {
            port: port.to_string(),
            source,
        };
        let command_timeout = settings.command_timeout;
        let mut session = Session::new(link, ptu.clone(), settings);
        let info = session.initialise().map_err(failed)?.clone();
        let per_s = ptu.budget_per_s(session.protocol() == crate::messages::LinkProtocol::Binary);
        // Once it has answered, a unit that goes quiet is a lost link, not a long wait.
        session.set_silence_bound(silence_bound(per_s, command_timeout));
        session
            .perform(Exchange::Mode(ControlMode::Independent))
            .map_err(failed)?;
        let mut at = [0; 2];
        for (k, axis) in [Axis::Pan, Axis::Tilt].into_iter().enumerate() {
            at[k] = session.last_accepted(axis).map_or(0, |(p, _)| p);
        }
        let speed = f64::from(ptu.max_speed_pos_s);
        Ok(UnitStage {
            port: port.to_string(),
            deg_per_pos: [
                info.pan.resolution_arcsec / 3600.0,
                info.tilt.resolution_arcsec / 3600.0,
            ],
            speed_pos_s: [speed; 2],
            accel_pos_s2: [
                f64::from(info.pan.accel_pos_s2.max(1)),
                f64::from(info.tilt.accel_pos_s2.max(1)),
            ],
            at,
            session,
            dwell,
            camera,
        })
    }

    /// The longest a move from where the unit stands to `goal` may take: twice the
    /// time of a trapezoidal (or triangular) speed profile at the unit's figures.
    fn move_bound(&self, goal: [i32; 2]) -> Duration {
        let mut longest = 0.0f64;
        let axes = goal
            .iter()
            .zip(&self.at)
            .zip(self.speed_pos_s.iter().zip(&self.accel_pos_s2));
        for ((&to, &from), (&v, &a)) in axes {
            let distance = (f64::from(to) - f64::from(from)).abs();
            let time = if distance < v * v / a {
                2.0 * (distance / a).sqrt()
            } else {
                distance / v + v / a
            };
            longest = longest.max(time);
        }
        Duration::from_secs_f64(2.0 * longest) + MOVE_MARGIN
    }

    /// Reads both positions until they equal `goal` (or the bound passes).
    fn wait_for(&mut self, goal: [i32; 2], bound: Duration) -> Result<(), UnitStageError> {
        let start = self.session.link().now();
        loop {
            let reading =
                self.session
                    .perform(Exchange::PollAll)
                    .map_err(|source| UnitStageError::Read {
                        port: self.port.clone(),
                        source,
                    })?;
            if reading.pan_pos == Some(goal[0]) && reading.tilt_pos == Some(goal[1]) {
                return Ok(());
            }
            let waited = self.session.link().now().saturating_sub(start);
            if waited >= bound {
                return Err(UnitStageError::NotReached {
                    port: self.port.clone(),
                    pan_pos: goal[0],
                    tilt_pos: goal[1],
                    waited,
                    reported: (reading.pan_pos, reading.tilt_pos),
                });
            }
            self.session.link_mut().pause(POLL_PERIOD);
        }
    }
}

impl<L: Link> Stage for UnitStage<L> {
    fn capture(&mut self, pose: UnitPose) -> anyhow::Result<(UnitPose, Frame)> {
        let position = |deg: f64, deg_per_pos: f64| {
            let p = (deg / deg_per_pos).round();
            (p.is_finite() && p.abs() < f64::from(i32::MAX)).then_some(p as i32)
        };
        let (Some(pan), Some(tilt)) = (
            position(pose.pan_deg, self.deg_per_pos[0]),
            position(pose.tilt_deg, self.deg_per_pos[1]),
        ) else {
            return Err(UnitStageError::BadPose {
                pan_deg: pose.pan_deg,
                tilt_deg: pose.tilt_deg,
            }
            .into());
        };
        let goal = [pan, tilt];
        for (axis, target) in [(Axis::Pan, pan), (Axis::Tilt, tilt)] {
            self.session
                .perform(Exchange::Move(axis, target))
                .map_err(|source| UnitStageError::Move {
                    port: self.port.clone(),
                    pan_pos: pan,
                    tilt_pos: tilt,
                    source,
                })?;
        }
        let bound = self.move_bound(goal);
        self.wait_for(goal, bound)?;
        // Still there after the dwell: a unit that overshot and creeps back, or was
        // pushed, is waited for again.
        self.session.link_mut().pause(self.dwell);
        self.wait_for(goal, bound)?;
        self.at = goal;
        let settled = Instant::now();
        let reported = UnitPose {
            pan_deg: f64::from(pan) * self.deg_per_pos[0],
            tilt_deg: f64::from(tilt) * self.deg_per_pos[1],
        };
        let frame = self.camera.frame_after(settled, reported)?;
        Ok((reported, frame))
    }
}

impl<L: Link> Drop for UnitStage<L> {
    fn drop(&mut self) {
        // Left standing: nothing may move once the calibration is over or failed.
        if let Err(e) = self.session.perform(Exchange::Halt) {
            tracing::warn!(port = %self.port, "could not halt the unit: {e}");
        }
    }
}

/// Where a rendered camera stands when it takes a frame.
pub(crate) enum RenderedPose {
    /// At the angles the unit reported (a unit this process cannot see into).
    Reported,
    /// At the emulated unit's own angles (`ptu.port = "emulator"`): the frames show
    /// where the unit really is, whatever the driver read.
    Emulator(Arc<PtyEmulator>),
}

/// The simulated camera (`camera.source = "sim"`) on a unit behind the driver.
pub(crate) struct RenderedCamera {
    pub(crate) stage: SimStage,
    pub(crate) pose: RenderedPose,
}

impl StageCamera for RenderedCamera {
    fn frame_after(
        &mut self,
        _settled: Instant,
        reported: UnitPose,
    ) -> Result<Frame, UnitStageError> {
        let pose = match &self.pose {
            RenderedPose::Reported => reported,
            RenderedPose::Emulator(emulator) => {
                let (pan_deg, tilt_deg) = emulator.with_core(|core| core.ptu().angles_deg());
                UnitPose { pan_deg, tilt_deg }
            }
        };
        Ok(self.stage.render(pose))
    }
}

/// A polled camera (a V4L2 device) as the stage's camera.
pub(crate) struct PolledCamera {
    pub(crate) camera: Box<dyn Camera + Send>,
    /// What the camera's frame times count from.
    pub(crate) origin: Instant,
    pub(crate) frame_period: Duration,
    /// The camera's name in errors (`side.NAME.camera ...`).
    pub(crate) name: String,
    /// No frame exposed after the unit stood still within this is an error.
    pub(crate) wait: Duration,
}

/// Frame periods after the unit stood still before a frame counts as exposed after it:
/// a frame is stamped when the driver hands it over, which is a frame period or more
/// after its exposure began, and the driver may hold one more in its queue.
const FRAMES_AFTER_SETTLE: u32 = 3;

/// How often a polled camera is asked for a frame.
const CAMERA_POLL: Duration = Duration::from_millis(5);

impl StageCamera for PolledCamera {
    fn frame_after(
        &mut self,
        settled: Instant,
        _reported: UnitPose,
    ) -> Result<Frame, UnitStageError> {
        let not_before = settled + self.frame_period * FRAMES_AFTER_SETTLE;
        let mut last_error = None;
        loop {
            let now = Instant::now();
            match self.camera.poll(now.saturating_duration_since(self.origin)) {
                CameraPoll::Frame(f) if self.origin + f.captured >= not_before => {
                    let view = f.image.view();
                    return Ok(Frame {
                        width: view.width(),
                        height: view.height(),
                        grey: view.pixels().iter().map(|&g| f64::from(g)).collect(),
                    });
                }
                CameraPoll::Frame(_) | CameraPoll::Pending => {}
                CameraPoll::Ended => last_error = Some("it has no more frames".to_string()),
                CameraPoll::Unavailable { error, .. } => last_error = Some(error.to_string()),
            }
            let waited = now.saturating_duration_since(settled);
            if waited >= self.wait {
                return Err(UnitStageError::NoFrame {
                    camera: self.name.clone(),
                    waited,
                    last_error,
                });
            }
            std::thread::sleep(CAMERA_POLL);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::fit::tests::wide_camera;
    use super::super::fit::{Acceptance, fit};
    use super::super::patches::PatchSettings;
    use super::super::sim::{SpotScene, collect, grid, steps};
    use super::*;
    use crate::config::Config;
    use crate::ptu::driver::link::SerialLink;
    use crate::ptu::emulator::core::{EmulatorSettings, Fault};
    use crate::ptu::motion::axis::TrueMotion;
    use crate::vision::camera::{CameraError, CapturedFrame, FrameStats};
    use crate::vision::geometry::Intrinsics;
    use crate::vision::image::OwnedGreyImage;

    /// The default configuration's unit: the manual's D46 at 9600 baud.
    fn unit() -> PtuConfig {
        let config = Config::embedded_default().expect("the embedded default is valid");
        config.sides[0].ptu.clone()
    }

    /// The emulated unit on a pty, homing for half a second at power-up.
    fn emulator() -> Arc<PtyEmulator> {
        let settings = EmulatorSettings {
            homing_s: 0.5,
            ..EmulatorSettings::d46(unit())
        };
        Arc::new(PtyEmulator::spawn(settings, None).expect("a pty"))
    }

    /// A camera of known truth rendered where the emulated unit really stands.
    fn rendered(emulator: &Arc<PtyEmulator>) -> Box<dyn StageCamera> {
        let scene = SpotScene::random(220, 0.9, 7.0, 3);
        Box::new(RenderedCamera {
            stage: SimStage::new(scene, &wide_camera(), 320, 240, 3.0, 11).unwrap(),
            pose: RenderedPose::Emulator(emulator.clone()),
        })
    }

    fn open(
        emulator: &Arc<PtyEmulator>,
        settings: SessionSettings,
    ) -> Result<UnitStage<SerialLink>, UnitStageError> {
        let port = emulator.path().display().to_string();
        let link = SerialLink::open(&port, 9600).unwrap();
        UnitStage::open(
            link,
            &port,
            &unit(),
            settings,
            Duration::from_millis(50),
            rendered(emulator),
        )
    }

    #[test]
    fn calibrates_a_camera_on_the_emulated_unit_through_the_serial_link() {
        // The whole path of a real head but the hardware: the driver session over the
        // tty layer to the byte-level emulator (binary protocol, 9600 baud), the camera
        // rendered from the emulated unit's own angles, the fit on the unit's reported
        // ones. What `calibrate` must recover is the simulated head's truth.
        let emulator = emulator();
        let mut stage = open(&emulator, SessionSettings::default()).unwrap();
        let poses = grid(&steps(30.0, 7), &steps(30.0, 5));
        let configured = Intrinsics {
            fx_px: 160.0,
            fy_px: 160.0,
            cx_px: 159.5,
            cy_px: 119.5,
        };
        let input = collect(
            &mut stage,
            &poses,
            320,
            240,
            configured,
            &PatchSettings::default(),
        )
        .unwrap();
        // The fit's poses are the unit's, in whole positions: the grid's angles rounded.
        let deg = unit().deg_per_pos();
        for (asked, reported) in poses.iter().zip(&input.poses) {
            for (a, r) in [
                (asked.pan_deg, reported.pan_deg),
                (asked.tilt_deg, reported.tilt_deg),
            ] {
                assert!((a - r).abs() <= deg / 2.0 + 1e-12, "{a} -> {r}");
                assert!(((r / deg) - (r / deg).round()).abs() < 1e-9, "{r}");
            }
        }
        assert!(
            poses.iter().zip(&input.poses).any(|(a, r)| a != r),
            "the grid's angles are not whole positions: reported differ"
        );
        let c = fit(&input, &Acceptance::default()).unwrap();
        let (t, f) = (&wide_camera().intrinsics, &c.model.intrinsics);
        assert!((f.fx_px / t.fx_px - 1.0).abs() < 0.005, "fx {}", f.fx_px);
        assert!((f.fy_px / t.fy_px - 1.0).abs() < 0.005, "fy {}", f.fy_px);
        assert!((f.cx_px - t.cx_px).abs() < 2.0, "cx {}", f.cx_px);
        assert!((f.cy_px - t.cy_px).abs() < 2.0, "cy {}", f.cy_px);
        let (tm, fm) = (&wide_camera().mount, &c.model.mount);
        for (name, truth, found) in [
            ("roll", tm.roll_deg, fm.roll_deg),
            ("pitch", tm.pitch_deg, fm.pitch_deg),
            ("yaw", tm.yaw_deg, fm.yaw_deg),
        ] {
            assert!((truth - found).abs() < 0.05, "{name} {found}");
        }
        assert!(c.median_px < 0.1, "median {} px", c.median_px);
    }

    #[test]
    fn a_move_outside_the_units_limits_is_refused_with_the_port() {
        let emulator = emulator();
        let port = emulator.path().display().to_string();
        let mut stage = open(&emulator, SessionSettings::default()).unwrap();
        let e = stage
            .capture(UnitPose {
                pan_deg: 170.0,
                tilt_deg: 0.0,
            })
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&port) && e.contains("soft limits") && e.contains("not sent"),
            "{e}"
        );
        let e = stage
            .capture(UnitPose {
                pan_deg: f64::NAN,
                tilt_deg: 0.0,
            })
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a pose"), "{e}");
    }

    #[test]
    fn a_unit_that_does_not_get_there_is_an_error_with_the_port_and_where_it_stands() {
        // Motors far slower than the unit's figures say (a jammed axis, a supply too
        // weak): the move takes seconds where the figures give it half of one.
        let settings = EmulatorSettings {
            homing_s: 0.5,
            true_motion: TrueMotion {
                accel_pos_s2: Some(10.0),
                base_speed_pos_s: Some(10.0),
            },
            ..EmulatorSettings::d46(unit())
        };
        let emulator = Arc::new(PtyEmulator::spawn(settings, None).expect("a pty"));
        let port = emulator.path().display().to_string();
        let mut stage = open(&emulator, SessionSettings::default()).unwrap();
        let e = stage
            .capture(UnitPose {
                pan_deg: 5.0,
                tilt_deg: 0.0,
            })
            .unwrap_err();
        let reached = e.downcast_ref::<UnitStageError>();
        assert!(
            matches!(
                reached,
                Some(UnitStageError::NotReached {
                    pan_pos: 97,
                    tilt_pos: 0,
                    reported: (Some(p), Some(0)),
                    ..
                }) if (1..97).contains(p)
            ),
            "{e:?}"
        );
        let e = e.to_string();
        assert!(e.contains(&port) && e.contains("did not reach"), "{e}");
    }

    #[test]
    fn a_unit_that_stops_answering_is_an_error_with_the_port_not_a_hang() {
        let emulator = emulator();
        let port = emulator.path().display().to_string();
        let mut stage = open(&emulator, SessionSettings::default()).unwrap();
        stage
            .capture(UnitPose {
                pan_deg: 5.0,
                tilt_deg: 0.0,
            })
            .unwrap();
        // Powered off for a minute, the USB adapter still there.
        emulator.inject(Fault::PowerOff {
            off: Duration::from_secs(60),
            homing: Duration::from_secs(1),
        });
        let start = Instant::now();
        let e = stage
            .capture(UnitPose {
                pan_deg: 10.0,
                tilt_deg: 0.0,
            })
            .unwrap_err()
            .to_string();
        assert!(e.contains(&port), "{e}");
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "{:?}",
            start.elapsed()
        );
    }

    #[test]
    fn a_unit_that_never_answers_is_an_error_with_the_port_not_a_hang() {
        let emulator = emulator();
        emulator.inject(Fault::PowerOff {
            off: Duration::from_secs(60),
            homing: Duration::from_secs(1),
        });
        let port = emulator.path().display().to_string();
        let settings = SessionSettings {
            ready_timeout: Duration::from_secs(2),
            ..SessionSettings::default()
        };
        let start = Instant::now();
        let e = match open(&emulator, settings) {
            Ok(_) => panic!("a silent unit initialised"),
            Err(e) => e.to_string(),
        };
        assert!(
            e.contains(&port) && e.contains("could not be initialised"),
            "{e}"
        );
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "{:?}",
            start.elapsed()
        );
    }

    /// A camera delivering a frame every `period` from its origin, stamped at its
    /// delivery, each frame's grey its index; or failing.
    struct FakeCamera {
        period: Duration,
        next: u64,
        failing: bool,
    }

    impl Camera for FakeCamera {
        fn poll(&mut self, now: Duration) -> CameraPoll {
            if self.failing {
                return CameraPoll::Unavailable {
                    error: CameraError::Stalled {
                        stall_after_s: 0.5,
                        silent_s: 1.0,
                    },
                    retry_at: now,
                };
            }
            let due = self.period * u32::try_from(self.next).unwrap();
            if now < due {
                return CameraPoll::Pending;
            }
            let index = self.next;
            self.next += 1;
            CameraPoll::Frame(CapturedFrame {
                index,
                captured: due,
                image: OwnedGreyImage::new(4, 2, vec![index as u8; 8]).unwrap(),
                head_pose_deg: None,
            })
        }

        fn stats(&self) -> FrameStats {
            FrameStats::default()
        }
    }

    #[test]
    fn a_polled_camera_gives_the_first_frame_exposed_after_the_unit_stood_still() {
        let origin = Instant::now();
        let period = Duration::from_millis(10);
        let mut camera = PolledCamera {
            camera: Box::new(FakeCamera {
                period,
                next: 0,
                failing: false,
            }),
            origin,
            frame_period: period,
            name: "side.right.camera (Index(0))".into(),
            wait: Duration::from_secs(2),
        };
        // The frames queued while the unit moved (indices 0..) are passed over.
        std::thread::sleep(Duration::from_millis(50));
        let settled = Instant::now();
        let pose = UnitPose {
            pan_deg: 0.0,
            tilt_deg: 0.0,
        };
        let frame = camera.frame_after(settled, pose).unwrap();
        let index = frame.grey[0] as u32;
        let stamped = origin + period * index;
        assert!(
            stamped >= settled + period * FRAMES_AFTER_SETTLE,
            "frame {index}"
        );
        assert!(
            stamped < settled + period * (FRAMES_AFTER_SETTLE + 2),
            "frame {index}"
        );
        assert_eq!((frame.width, frame.height), (4, 2));
        // A camera that delivers nothing: an error naming it and what it said.
        camera.camera = Box::new(FakeCamera {
            period,
            next: 0,
            failing: true,
        });
        camera.wait = Duration::from_millis(100);
        let e = camera
            .frame_after(Instant::now(), pose)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("side.right.camera") && e.contains("no frame") && e.contains("stall after"),
            "{e}"
        );
    }
}
