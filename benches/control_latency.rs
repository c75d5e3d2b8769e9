//! Frame arrival to command (issue 7): what one side spends between a frame
//! reaching vision and the velocity commands handed to the driver's channel,
//! on the default configuration (320x240 camera, the committed MPC tables),
//! while it tracks the 0.9 Hz sinusoid of thesis 7.3 (Fig. 7.5).
//!
//! One cycle is: the frame as an image, vision (windowed NCC while tracking,
//! coarse-to-fine detection before), the IK, the target estimator, the mode
//! logic, the table lookup, the speed commands. Frames and the unit's feedback
//! come from a closed-loop run made once before timing (rendering is the
//! camera's work, not the loop's); the timed replay feeds the same frames to
//! a fresh vision and controller, which decide the same commands.
//!
//! Baselines in the same run: the PID law on the same path (the cheapest law)
//! and vision alone. After criterion's medians the bench prints the median and
//! the 99th percentile over 20 passes of the whole run, cycle by cycle.
//!
//! `cargo bench --bench control_latency`

use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use chameleon::config::{Config, SideConfig, TrackingLaw};
use chameleon::control::law_source::{MpcSource, PidSource};
use chameleon::control::scan::ScanController;
use chameleon::control::side::{LawSource, SideController};
use chameleon::control::tracking::TrackingSettings;
use chameleon::messages::{Measurement, PtuCommand, PtuFeedback};
use chameleon::mpc::head::HeadTables;
use chameleon::ptu::motion::axis::{AxisLimits, SimAxis};
use chameleon::sim::camera::Renderer;
use chameleon::sim::world::Background;
use chameleon::vision::geometry::{CameraModel, CameraPose, Distortion, Intrinsics, direction};
use chameleon::vision::image::GreyImage;
use chameleon::vision::target::{TargetVision, TargetVisionSettings, VisionMode};

/// Frames in the recorded run: 4 s at 30 Hz, acquisition and pursuit.
const FRAMES: usize = 120;

fn config() -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/default.toml");
    match Config::load(&path) {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    }
}

fn intrinsics(side: &SideConfig) -> Intrinsics {
    Intrinsics {
        fx_px: side.camera.lens.fx_px,
        fy_px: side.camera.lens.fy_px,
        cx_px: side.camera.lens.cx_px,
        cy_px: side.camera.lens.cy_px,
    }
}

fn vision(config: &Config) -> TargetVision {
    let model = CameraModel {
        intrinsics: intrinsics(&config.sides[0]),
        distortion: Distortion::default(),
        mount: chameleon::vision::geometry::CameraMount::default(),
    };
    match TargetVision::new(model, TargetVisionSettings::default()) {
        Ok(v) => v,
        Err(e) => panic!("{e}"),
    }
}

fn controller(config: &Config, law: TrackingLaw, tables: &HeadTables) -> SideController {
    let side = &config.sides[0];
    let laws: Arc<dyn LawSource> = match law {
        TrackingLaw::Mpc => match MpcSource::new(tables, &side.name) {
            Ok(s) => Arc::new(s),
            Err(e) => panic!("{e}"),
        },
        TrackingLaw::Pid => Arc::new(PidSource::new(
            &config.control.pid,
            &side.ptu,
            config.mpc.pursuit.window_pos,
            1.0 / config.head.frame_rate_hz,
        )),
    };
    SideController::new(
        ScanController::new(side.mount_yaw_deg, side.ptu.clone()),
        laws,
        TrackingSettings::from_config(&config.control),
        &side.ptu,
        side.mount_yaw_deg,
        config.regions.clone(),
    )
}

/// One cycle's inputs as the control task gets them.
struct Cycle {
    now_s: f64,
    pixels: Vec<u8>,
    captured_s: f64,
    frame_index: u64,
    feedback: PtuFeedback,
}

/// The closed-loop run: the simulated unit follows the commands, the camera
/// renders what the head sees, each frame arrives one frame after exposure.
fn record(config: &Config, tables: &HeadTables) -> Vec<Cycle> {
    let side = &config.sides[0];
    let ptu = &side.ptu;
    let limits = |axis| {
        let (min_pos, max_pos) = ptu.limits_pos(axis);
        AxisLimits {
            min_pos,
            max_pos,
            max_speed_pos_s: f64::from(ptu.max_speed_pos_s),
            base_speed_pos_s: f64::from(ptu.base_speed_pos_s),
            accel_pos_s2: f64::from(ptu.accel_pos_s2),
        }
    };
    let deg_per_pos = ptu.deg_per_pos();
    let start = (44.0 / deg_per_pos).round() as i32;
    let mut pan = SimAxis::new("pan", limits(chameleon::messages::Axis::Pan), start);
    let mut tilt = SimAxis::new("tilt", limits(chameleon::messages::Axis::Tilt), 0);
    let (w, h) = (side.camera.lens.width_px, side.camera.lens.height_px);
    let mut renderer = Renderer::new(w, h, intrinsics(side), 1.5, 15, 3.0, 1);
    let background = Background::new(1, config.sim.world.texture_cell_deg, &config.regions);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut vision = vision(config);
    let mut control = controller(config, TrackingLaw::Mpc, tables);
    let period = 1.0 / config.head.frame_rate_hz;
    let target_pan_deg = |t: f64| 44.0 + 4.0 * (std::f64::consts::TAU * 0.9 * t).sin();
    let render = |renderer: &mut Renderer, rng: &mut ChaCha8Rng, t: f64, pan: f64, tilt: f64| {
        let pose = CameraPose {
            mount_yaw_deg: side.mount_yaw_deg,
            pan_deg: pan * deg_per_pos,
            tilt_deg: tilt * deg_per_pos,
        };
        let target = direction(side.mount_yaw_deg + target_pan_deg(t), 0.0);
        let mut pixels = Vec::new();
        renderer.render(&pose, Some(target), &background, rng, &mut pixels);
        pixels
    };
    let mut exposed = (
        0.0,
        render(&mut renderer, &mut rng, 0.0, pan.exact_position(), 0.0),
    );
    let mut speeds: [(i32, Option<f64>); 2] = [(0, None); 2];
    let mut cycles = Vec::with_capacity(FRAMES);
    for k in 1..=FRAMES {
        let now_s = k as f64 * period;
        pan.advance((period * 1000.0).round() as u64);
        tilt.advance((period * 1000.0).round() as u64);
        let feedback = PtuFeedback {
            pan_pos: pan.position(),
            tilt_pos: tilt.position(),
            read_at_s: now_s,
            pan_speed_pos_s: speeds[0].0,
            pan_speed_at_s: speeds[0].1,
            tilt_speed_pos_s: speeds[1].0,
            tilt_speed_at_s: speeds[1].1,
            ..PtuFeedback::initial(true)
        };
        let (captured_s, pixels) = std::mem::take(&mut exposed);
        let cycle = Cycle {
            now_s,
            pixels,
            captured_s,
            frame_index: k as u64 - 1,
            feedback,
        };
        for command in run_cycle(&mut vision, &mut control, &cycle, w, h).0 {
            if let PtuCommand::Velocity { axis, speed_pos_s } = command {
                let (unit, slot) = match axis {
                    chameleon::messages::Axis::Pan => (&mut pan, 0),
                    chameleon::messages::Axis::Tilt => (&mut tilt, 1),
                };
                unit.set_velocity(f64::from(speed_pos_s));
                speeds[slot] = (speed_pos_s, Some(now_s));
            }
        }
        let frame = render(
            &mut renderer,
            &mut rng,
            now_s,
            pan.exact_position(),
            tilt.exact_position(),
        );
        exposed = (now_s, frame);
        cycles.push(cycle);
    }
    cycles
}

/// Frame arrival to commands: the timed path.
fn run_cycle(
    vision: &mut TargetVision,
    control: &mut SideController,
    cycle: &Cycle,
    w: u32,
    h: u32,
) -> (Vec<PtuCommand>, VisionMode) {
    let detection = match GreyImage::new(w as usize, h as usize, &cycle.pixels) {
        Ok(image) => vision.step(image),
        Err(e) => panic!("{e}"),
    };
    let measurement = Measurement {
        side: 0,
        frame_index: cycle.frame_index,
        captured: Duration::from_secs_f64(cycle.captured_s),
        detection: detection.detection,
        searched: detection.mode != VisionMode::NotSearched,
        best_score: detection.best.map(|m| m.score),
        frames_dropped: 0,
    };
    let commands = control
        .step(cycle.now_s, None, &cycle.feedback, &measurement)
        .commands;
    (commands, detection.mode)
}

/// Replays the run from its start, over and over, with a fresh vision and
/// controller each time round.
struct Replay<'a> {
    config: &'a Config,
    tables: &'a HeadTables,
    law: TrackingLaw,
    cycles: &'a [Cycle],
    vision_only: bool,
    vision: TargetVision,
    control: SideController,
    next: usize,
}

impl<'a> Replay<'a> {
    fn new(
        config: &'a Config,
        tables: &'a HeadTables,
        law: TrackingLaw,
        cycles: &'a [Cycle],
        vision_only: bool,
    ) -> Self {
        Replay {
            config,
            tables,
            law,
            cycles,
            vision_only,
            vision: vision(config),
            control: controller(config, law, tables),
            next: 0,
        }
    }

    /// Runs the next cycle: its duration, and whether vision was tracking
    /// (windowed NCC) rather than scanning the whole frame.
    fn cycle(&mut self) -> (Duration, bool) {
        if self.next == self.cycles.len() {
            self.vision = vision(self.config);
            self.control = controller(self.config, self.law, self.tables);
            self.next = 0;
        }
        let cycle = &self.cycles[self.next];
        self.next += 1;
        let side = &self.config.sides[0];
        let (w, h) = (side.camera.lens.width_px, side.camera.lens.height_px);
        let start = Instant::now();
        let mode = if self.vision_only {
            match GreyImage::new(w as usize, h as usize, &cycle.pixels) {
                Ok(image) => black_box(self.vision.step(image)).mode,
                Err(e) => panic!("{e}"),
            }
        } else {
            black_box(run_cycle(&mut self.vision, &mut self.control, cycle, w, h)).1
        };
        (start.elapsed(), mode == VisionMode::Tracking)
    }

    /// The duration of the next tracking cycle (scanning cycles run untimed).
    fn tracking_cycle(&mut self) -> Duration {
        loop {
            let (took, tracking) = self.cycle();
            if tracking {
                return took;
            }
        }
    }
}

fn percentile(sorted: &[u64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i] as f64
}

fn latency(c: &mut Criterion) {
    let config = config();
    let tables = match HeadTables::load(&config) {
        Ok(t) => t,
        Err(e) => panic!("{e}"),
    };
    let cycles = record(&config, &tables);
    let variants = [
        ("frame_to_command_mpc", TrackingLaw::Mpc, false),
        ("frame_to_command_pid", TrackingLaw::Pid, false),
        ("vision_only", TrackingLaw::Mpc, true),
    ];
    // One iteration is one tracking cycle.
    let mut group = c.benchmark_group("control_latency_320x240_tracking");
    for (name, law, vision_only) in variants {
        let mut replay = Replay::new(&config, &tables, law, &cycles, vision_only);
        group.bench_function(name, |b| {
            b.iter_custom(|iters| (0..iters).map(|_| replay.tracking_cycle()).sum())
        });
    }
    group.finish();
    for (name, law, vision_only) in variants {
        let mut replay = Replay::new(&config, &tables, law, &cycles, vision_only);
        let (mut tracking, mut scanning) = (Vec::new(), Vec::new());
        for _ in 0..20 * cycles.len() {
            let (took, is_tracking) = replay.cycle();
            let ns = took.as_nanos() as u64;
            if is_tracking {
                tracking.push(ns);
            } else {
                scanning.push(ns);
            }
        }
        for (what, samples) in [("tracking", &mut tracking), ("scanning", &mut scanning)] {
            samples.sort_unstable();
            println!(
                "{name} {what}: per cycle median {:.1} us, p99 {:.1} us, max {:.1} us over {} cycles",
                percentile(samples, 0.5) / 1e3,
                percentile(samples, 0.99) / 1e3,
                percentile(samples, 1.0) / 1e3,
                samples.len()
            );
        }
    }
}

criterion_group!(benches, latency);
criterion_main!(benches);
