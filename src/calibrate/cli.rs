//! `chameleon calibrate --config FILE --side NAME`: the shell around the fit.
//!
//! It builds the grid of poses from the side's camera and unit (steps small enough that a
//! patch stays in view over several poses, within the unit's limits), drives the stage
//! through it (the simulated head, or a unit behind the serial driver: `unit`), fits, and
//! prints the residuals, the parameters with their standard errors and the TOML to paste,
//! or the reason the fit is refused (exit 1).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

use super::fit::{Acceptance, Calibration, fit};
use super::patches::PatchSettings;
use super::sim::{SimStage, SpotScene, Stage, collect, grid, steps};
use super::unit::{PolledCamera, RenderedCamera, RenderedPose, StageCamera, UnitStage};
use crate::config::{CameraSource, Config, PtuPort, SideConfig};
use crate::ptu::driver::link::SerialLink;
use crate::ptu::driver::session::SessionSettings;
use crate::ptu::emulator::core::EmulatorSettings;
use crate::ptu::emulator::pty::PtyEmulator;
use crate::vision::geometry::CameraMount;

#[derive(Debug, Clone, clap::Args)]
pub struct CalibrateArgs {
    /// Configuration file (its side's camera gives the starting intrinsics).
    #[arg(long, value_name = "FILE")]
    pub(crate) config: PathBuf,
    /// The side to calibrate.
    #[arg(long, value_name = "NAME")]
    pub(crate) side: String,
    /// Half-range of the pan grid, degrees (clipped to the unit's limits).
    #[arg(long, default_value_t = 30.0)]
    pub(crate) pan_half_deg: f64,
    /// Half-range of the tilt grid, degrees (clipped to the unit's limits).
    #[arg(long, default_value_t = 25.0)]
    pub(crate) tilt_half_deg: f64,
    /// Fit k3 as well (very wide lenses).
    #[arg(long)]
    pub(crate) fit_k3: bool,
    /// Print the result as JSON.
    #[arg(long)]
    pub(crate) json: bool,
}

/// The grid for a camera of this field of view: a step of at most a fifth of the view,
/// so that each patch is tracked over five poses or more.
fn poses_for(side: &SideConfig, args: &CalibrateArgs) -> Vec<super::fit::UnitPose> {
    let c = &side.camera;
    let hfov = 2.0
        * (f64::from(c.lens.width_px) / (2.0 * c.lens.fx_px))
            .atan()
            .to_degrees();
    let vfov = 2.0
        * (f64::from(c.lens.height_px) / (2.0 * c.lens.fy_px))
            .atan()
            .to_degrees();
    let deg = side.ptu.deg_per_pos();
    // A degree inside the soft limits, which the driver enforces.
    let room = |min: i32, max: i32| (f64::from(-min) * deg).min(f64::from(max) * deg) - 1.0;
    let pan_half = args
        .pan_half_deg
        .min(room(side.ptu.pan_min_pos, side.ptu.pan_max_pos))
        .max(0.0);
    let tilt_half = args
        .tilt_half_deg
        .min(room(side.ptu.tilt_min_pos, side.ptu.tilt_max_pos))
        .max(0.0);
    let count = |half: f64, fov: f64| ((2.0 * half / (fov / 5.0)).ceil() as usize + 1).max(2);
    grid(
        &steps(pan_half, count(pan_half, hfov)),
        &steps(tilt_half, count(tilt_half, vfov)),
    )
}

/// The simulated camera of a side (`camera.source = "sim"`): its configured lens, mounted
/// as `sim_*_deg` say, in front of a static scene of spots.
fn sim_camera(config: &Config, side: &SideConfig) -> anyhow::Result<SimStage> {
    let mut truth = crate::vision::setup::camera_model(&side.camera);
    if let Some([roll_deg, pitch_deg, yaw_deg]) = side.camera.sim_mount_deg {
        truth.mount = CameraMount {
            roll_deg,
            pitch_deg,
            yaw_deg,
        };
    }
    // Spots about a fortieth of the view across, a few dozen in any view.
    let fov_deg = 2.0
        * (f64::from(side.camera.lens.width_px) / (2.0 * side.camera.lens.fx_px))
            .atan()
            .to_degrees();
    let sigma = fov_deg / 90.0;
    let scene = SpotScene::random(3000, sigma, 8.0 * sigma, config.sim.seed);
    SimStage::new(
        scene,
        &truth,
        side.camera.lens.width_px,
        side.camera.lens.height_px,
        config.sim.camera.noise_std_grey,
        config.sim.seed,
    )
    .with_context(|| format!("side.{}.camera: the lens cannot be simulated", side.name))
}

/// How long the unit stands still at a pose before its frame is taken: a camera on a
/// stepper rings for a moment after the stop.
const DWELL: Duration = Duration::from_millis(200);

/// No frame from the camera within this after the unit stood still is an error.
const FRAME_WAIT: Duration = Duration::from_secs(3);

/// The stage of a side. The simulated unit (`ptu.port = "sim"`) with the simulated camera
/// is a perfect rotation stage; any other unit is driven through the serial driver
/// session (a device, or `"emulator"`: the emulated unit on a pty, in wall time), and its
/// frames are the side's camera's: V4L2, or the simulated one rendered where the unit
/// stands (the emulator's own angles, or the angles a unit on a device reports).
fn stage_for(config: &Config, side: &SideConfig) -> anyhow::Result<Box<dyn Stage>> {
    let name = &side.name;
    let (port, emulator) = match &side.ptu.port {
        PtuPort::Sim | PtuPort::VirtualEmulator => {
            return match &side.camera.source {
                CameraSource::Sim => Ok(Box::new(sim_camera(config, side)?)),
                _ => bail!(
                    "side.{name}: ptu.port is \"sim\": a real camera on the simulated unit would \
                     not turn; set side.{name}.ptu.port to the unit's serial device"
                ),
            };
        }
        PtuPort::Emulator => {
            if !matches!(side.camera.source, CameraSource::Sim) {
                bail!(
                    "side.{name}: ptu.port is \"emulator\": a real camera on the emulated unit \
                     would not turn; set side.{name}.ptu.port to the unit's serial device"
                );
            }
            let settings = EmulatorSettings {
                baud: side.ptu.baud,
                commands_per_s: side.ptu.command_budget_per_s,
                homing_s: crate::daemon::graph::EMULATOR_HOMING_S,
                ..EmulatorSettings::d46(side.ptu.clone())
            };
            let emulator = PtyEmulator::spawn(settings, None)
                .with_context(|| format!("side.{name}.ptu.port \"emulator\""))?;
            (
                emulator.path().display().to_string(),
                Some(Arc::new(emulator)),
            )
        }
        PtuPort::Serial(path) => (path.clone(), None),
    };
    let camera: Box<dyn StageCamera> = match &side.camera.source {
        CameraSource::Sim => Box::new(RenderedCamera {
            stage: sim_camera(config, side)?,
            pose: match &emulator {
                Some(e) => RenderedPose::Emulator(e.clone()),
                None => RenderedPose::Reported,
            },
        }),
        CameraSource::V4l2(source) => {
            let origin = Instant::now();
            Box::new(PolledCamera {
                camera: crate::vision::setup::v4l2_camera(side, source, origin)?,
                origin,
                frame_period: Duration::from_secs_f64(1.0 / f64::from(source.frame_rate_hz.max(1))),
                name: format!("side.{name}.camera ({:?})", source.device),
                wait: FRAME_WAIT,
            })
        }
        CameraSource::Recorded { .. } => bail!(
            "side.{name}.camera.source is \"recorded\": a recording cannot follow the unit's \
             moves; calibrate with the live camera (source = \"v4l2\")"
        ),
    };
    let link = SerialLink::open(&port, side.ptu.baud)
        .with_context(|| format!("side.{name}.ptu.port {port}"))?;
    let stage = UnitStage::open(
        link,
        &port,
        &side.ptu,
        SessionSettings::default(),
        DWELL,
        camera,
    )?;
    // The emulator lives as long as the stage that renders from it.
    Ok(Box::new(stage))
}

pub fn run(args: &CalibrateArgs) -> anyhow::Result<ExitCode> {
    let config = Config::load(&args.config)?;
    let Some(side) = config.side(&args.side) else {
        let names: Vec<&str> = config.sides.iter().map(|s| s.name.as_str()).collect();
        bail!(
            "--side {}: the configuration has no such side (it has {})",
            args.side,
            names.join(", ")
        );
    };
    let mut stage = stage_for(&config, side)?;
    let poses = poses_for(side, args);
    let initial = crate::vision::setup::camera_model(&side.camera).intrinsics;
    let mut input = collect(
        stage.as_mut(),
        &poses,
        side.camera.lens.width_px,
        side.camera.lens.height_px,
        initial,
        &PatchSettings {
            // The spots' size scales with the view; so does the band-pass.
            ..PatchSettings::default()
        },
    )?;
    input.fit_k3 = args.fit_k3;
    match fit(&input, &Acceptance::default()) {
        Ok(c) => {
            print_calibration(&c, &args.side, args.json);
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            eprintln!(
                "chameleon: calibration of side {} refused: {e} ({} poses, {} observations)",
                args.side,
                input.poses.len(),
                input.observations.len()
            );
            Ok(ExitCode::FAILURE)
        }
    }
}

fn print_calibration(c: &Calibration, side: &str, json: bool) {
    if json {
        let parameters: serde_json::Map<String, serde_json::Value> = c
            .parameters
            .iter()
            .map(|(name, e)| {
                (
                    name.to_string(),
                    serde_json::json!({ "value": e.value, "std": e.std }),
                )
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "side": side,
                "median_px": c.median_px,
                "worst_px": c.worst_px,
                "observations": c.observations,
                "outliers": c.outliers,
                "patches": c.patches,
                "poses": c.poses,
                "parameters": parameters,
                "toml": c.toml(side),
            })
        );
        return;
    }
    println!(
        "side {side}: {} poses, {} patches, {} observations ({} left out as outliers)",
        c.poses, c.patches, c.observations, c.outliers
    );
    println!(
        "residuals: median {:.3} px, worst {:.3} px",
        c.median_px, c.worst_px
    );
    for (name, e) in &c.parameters {
        println!("  {name:<10} {:>12.5} +- {:.5}", e.value, e.std);
    }
    println!("\n# paste into the configuration:\n{}", c.toml(side));
}
