//! `chameleon plan`: runs the scanning loop on a scenario file and prints every step (joint
//! action, value, belief) and the figures of section 7.2, as text or JSON.

use super::scenario::Scenario;
use super::simulate::{self, RunOptions, Trace, planner_scanner};
use super::summary::{Summary, summarise};
use super::{SearchSettings, plot};
use anyhow::Context;
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `chameleon plan`.
#[derive(Debug, Clone, clap::Args)]
pub struct PlanArgs {
    /// Scanning scenario (TOML), e.g. config/scan_1d_two_cameras.toml.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Number of search steps to run.
    #[arg(long, default_value_t = 30)]
    pub steps: usize,
    /// Seed of the target's and the detections' random streams.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Never find a target: the run is a pure function of the scenario.
    #[arg(long)]
    pub no_target: bool,
    /// Print JSON (steps and summary) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Draw camera angle against time to this SVG file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

#[derive(Serialize)]
struct JsonStep<'a> {
    step: usize,
    action: &'a [usize],
    value: Option<f64>,
    target: Option<usize>,
    belief: &'a [f64],
}

#[derive(Serialize)]
struct JsonOutput<'a> {
    seed: u64,
    with_target: bool,
    steps: Vec<JsonStep<'a>>,
    summary: &'a Summary,
}

/// Runs the scenario once, the way the arguments say.
pub fn simulate(args: &PlanArgs) -> anyhow::Result<(Scenario, Trace)> {
    let scenario = Scenario::from_file(&args.scenario)?;
    let mut scanner = planner_scanner(&scenario, None, SearchSettings::default())?;
    let trace = simulate::run(
        &scenario,
        &mut scanner,
        &RunOptions {
            steps: args.steps,
            seed: args.seed,
            with_target: !args.no_target,
        },
    )?;
    Ok((scenario, trace))
}

/// The output, as it is printed.
pub fn render(args: &PlanArgs, scenario: &Scenario, trace: &Trace) -> anyhow::Result<String> {
    let summary = summarise(scenario, trace);
    if args.json {
        let out = JsonOutput {
            seed: args.seed,
            with_target: !args.no_target,
            steps: trace
                .steps
                .iter()
                .map(|s| JsonStep {
                    step: s.step,
                    action: &s.action,
                    value: s.value,
                    target: s.target,
                    belief: &s.belief,
                })
                .collect(),
            summary: &summary,
        };
        return Ok(serde_json::to_string_pretty(&out)? + "\n");
    }
    let mut text = String::new();
    use std::fmt::Write as _;
    writeln!(text, "scenario: {}", scenario.name)?;
    for s in &trace.steps {
        let belief: Vec<String> = s.belief.iter().map(|p| format!("{p:.4}")).collect();
        write!(text, "step {:>4}  action {:?}", s.step, s.action)?;
        if let Some(v) = s.value {
            write!(text, "  value {v:.6}")?;
        }
        if let Some(t) = s.target {
            write!(text, "  target {t}")?;
        }
        writeln!(text, "  belief [{}]", belief.join(" "))?;
    }
    match trace.found {
        Some((step, camera)) => writeln!(
            text,
            "target found at step {step} by camera {}",
            scenario.model.cameras[camera].name
        )?,
        None if args.no_target => writeln!(text, "no target (--no-target)")?,
        None => writeln!(text, "target not found in {} steps", args.steps)?,
    }
    for p in &summary.pairs {
        let corr = p
            .forward_correlation
            .map_or("n/a".to_owned(), |c| format!("{c:.3}"));
        writeln!(
            text,
            "cameras {}-{}: forward correlation {corr}, angle > 90 deg {:.1}% of steps",
            p.cameras[0],
            p.cameras[1],
            100.0 * p.angle_above_90_fraction
        )?;
    }
    if let (Some(f), Some(h)) = (summary.front_fraction, summary.front_handovers) {
        writeln!(
            text,
            "front covered {:.1}% of steps, {h} hand-overs",
            100.0 * f
        )?;
    }
    Ok(text)
}

/// `chameleon plan`: the entry point the binary calls.
pub fn run(args: &PlanArgs) -> anyhow::Result<ExitCode> {
    let (scenario, trace) = simulate(args)?;
    let text = render(args, &scenario, &trace)?;
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .context("writing to stdout")?;
    if let Some(path) = &args.plot {
        plot::draw(&scenario, &trace, path)?;
    }
    Ok(ExitCode::SUCCESS)
}
