//! `chameleon calibrate --config FILE --side NAME`: the shell around the fit.
//!
//! It builds the grid of poses from the side's camera and unit (steps small enough that a
//! patch stays in view over several poses, within the unit's tilt limits), drives the
//! stage through it, fits, and prints the residuals, the parameters with their standard
//! errors and the TOML to paste, or the reason the fit is refused (exit 1).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};

use super::fit::{Acceptance, Calibration, fit};
use super::patches::PatchSettings;
use super::sim::{SimStage, SpotScene, Stage, collect, grid, steps};
use crate::config::{CameraSource, Config, PtuPort, SideConfig};
use crate::vision::geometry::CameraMount;

#[derive(Debug, Clone, clap::Args)]
pub struct CalibrateArgs {
    /// Configuration file (its side's camera gives the starting intrinsics).
    #[arg(long, value_name = "FILE")]
    pub(crate) config: PathBuf,
    /// The side to calibrate.
    #[arg(long, value_name = "NAME")]
    pub(crate) side: String,
    /// Half-range of the pan grid, degrees.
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
    let tilt_room =
        (f64::from(-side.ptu.tilt_min_pos) * deg).min(f64::from(side.ptu.tilt_max_pos) * deg) - 1.0;
    let tilt_half = args.tilt_half_deg.min(tilt_room).max(0.0);
    let count = |half: f64, fov: f64| ((2.0 * half / (fov / 5.0)).ceil() as usize + 1).max(2);
    grid(
        &steps(args.pan_half_deg, count(args.pan_half_deg, hfov)),
        &steps(tilt_half, count(tilt_half, vfov)),
    )
}

/// The stage of a side: the simulated camera on the simulated unit. Driving a real unit
/// and camera is not in this build (docs/bring-up.md says how to calibrate one meanwhile).
fn stage_for(config: &Config, side: &SideConfig) -> anyhow::Result<Box<dyn Stage>> {
    match (&side.camera.source, &side.ptu.port) {
        (CameraSource::Sim, PtuPort::Sim | PtuPort::VirtualEmulator) => {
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
            let stage = SimStage::new(
                scene,
                &truth,
                side.camera.lens.width_px,
                side.camera.lens.height_px,
                config.sim.camera.noise_std_grey,
                config.sim.seed,
            )
            .with_context(|| format!("side.{}.camera: the lens cannot be simulated", side.name))?;
            Ok(Box::new(stage))
        }
        _ => bail!(
            "side.{}: calibrate drives the simulated head only in this build (camera source \
             \"sim\", ptu port \"sim\"); for a real camera see docs/bring-up.md",
            side.name
        ),
    }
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
