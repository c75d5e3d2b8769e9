//! `chameleon sim --scenario FILE [--set KEY=VALUE]... [--record FILE] [--plot FILE.svg] [--json]`:
//! a tracking scenario through the whole pipeline (rendered frames, vision,
//! the tracking controller, the PTU model or emulator) in virtual time, then
//! its figures from the recording and the simulator's truth.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use serde::Serialize;

use super::metrics::{TrackingMetrics, samples_from_recording, tracking_metrics};
use super::plot::draw_tracking;
use super::scenario::TrackingScenario;
use crate::daemon::{self, RunOptions};

#[derive(Debug, Clone, clap::Args)]
pub struct SimArgs {
    /// The tracking scenario (TOML; see the README).
    #[arg(long, value_name = "FILE")]
    pub(crate) scenario: PathBuf,
    /// Keep the recording here (JSON lines).
    #[arg(long, value_name = "FILE")]
    pub(crate) record: Option<PathBuf>,
    /// Draw target and camera angle against time, saccades shaded (Fig. 7.5, 7.6).
    #[arg(long, value_name = "FILE.svg")]
    pub(crate) plot: Option<PathBuf>,
    /// Print the figures as JSON.
    #[arg(long)]
    pub(crate) json: bool,
    /// A configuration key over the scenario's own, as TOML: `control.law="pid"`
    /// runs the baseline, `sim.plant.accel_pos_s2=1800` a weaker unit,
    /// `control.pid.kp_per_s=6`. Repeatable; the last of a key wins.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_setting)]
    pub(crate) set: Vec<Setting>,
}

/// One `--set KEY=VALUE`: the key's path and its TOML value.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Setting {
    pub(crate) path: Vec<String>,
    pub(crate) value: toml::Value,
}

/// Parses `a.b.c=VALUE`, VALUE a TOML value (`6`, `0.5`, `"pid"`, `[1, 2]`).
fn parse_setting(text: &str) -> Result<Setting, String> {
    let Some((key, value)) = text.split_once('=') else {
        return Err(format!("`{text}` is not KEY=VALUE"));
    };
    let path: Vec<String> = key
        .trim()
        .split('.')
        .map(|k| k.trim().to_string())
        .collect();
    if path.iter().any(String::is_empty) {
        return Err(format!("`{key}` is not a dotted configuration key"));
    }
    let parsed: toml::Table = format!("value = {value}").parse().map_err(|_| {
        format!("the value of `{key}` is not a TOML value: `{value}` (strings are quoted)")
    })?;
    match parsed.get("value") {
        Some(value) => Ok(Setting {
            path,
            value: value.clone(),
        }),
        None => Err(format!("`{text}` has no value")),
    }
}

/// The settings as one `[config]` table of overrides.
pub(crate) fn settings_table(settings: &[Setting]) -> toml::Table {
    let mut table = toml::Table::new();
    for s in settings {
        let path: Vec<&str> = s.path.iter().map(String::as_str).collect();
        super::scenario::set(&mut table, &path, s.value.clone());
    }
    table
}

/// The figures of one run.
#[derive(Debug, Clone, Serialize)]
pub struct SimReport {
    pub(crate) scenario: String,
    pub(crate) controller: &'static str,
    pub(crate) duration_s: f64,
    pub sides: Vec<SideReport>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SideReport {
    pub(crate) side: String,
    #[serde(flatten)]
    pub metrics: TrackingMetrics,
    /// What the PTU link did (the run's own counts, not the recording's).
    pub link: LinkFigures,
}

/// The PTU link's rates over the run.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct LinkFigures {
    /// Commands the unit accepted per second of run time (speeds, positions,
    /// halts; a combined binary command for both axes counts once): the
    /// control rate.
    pub commands_per_s: f64,
    /// Position polls answered per second.
    pub(crate) polls_per_s: f64,
}

/// Runs a scenario and returns its figures; the recording is written to
/// `record` (or a temporary file, removed afterwards).
pub fn simulate(
    scenario: &TrackingScenario,
    record: Option<&Path>,
    plot: Option<&Path>,
) -> anyhow::Result<SimReport> {
    let temporary = record.is_none();
    let record_path = match record {
        Some(path) => path.to_path_buf(),
        None => {
            // Unique per run: several runs in one process (the test harness'
            // threads) must not share a file.
            static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
            let run = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let name = scenario
                .name
                .replace(|c: char| !c.is_ascii_alphanumeric(), "_");
            std::env::temp_dir().join(format!(
                "chameleon-sim-{}-{run}-{name}.jsonl",
                std::process::id()
            ))
        }
    };
    let options = RunOptions {
        duration: Some(std::time::Duration::from_secs_f64(scenario.duration_s)),
        record: Some(record_path.clone()),
        realtime: false,
        config_origin: scenario.path.display().to_string(),
        config_file: None,
        record_frames: None,
        start_unix_s: None,
    };
    let summary = daemon::run(&scenario.config, &options)
        .with_context(|| format!("running scenario {}", scenario.path.display()))?;
    if !summary.failures.is_empty() {
        anyhow::bail!("the run failed: {}", summary.failures.join("; "));
    }
    let text = std::fs::read_to_string(&record_path)
        .with_context(|| format!("reading the recording {}", record_path.display()))?;
    if temporary {
        // A leftover temporary file is harmless; say so and go on.
        if let Err(e) = std::fs::remove_file(&record_path) {
            tracing::warn!("cannot remove {}: {e}", record_path.display());
        }
    }
    let window_deg = tracking_window_deg(&scenario.config);
    let mut sides = Vec::new();
    for (index, side) in scenario.config.sides.iter().enumerate() {
        let samples = samples_from_recording(&text, &side.name, side.mount_yaw_deg)
            .with_context(|| format!("reading the recording {}", record_path.display()))?;
        if index == 0 {
            if let Some(plot) = plot {
                let title = format!("{} ({})", scenario.name, law_name(&scenario.config));
                draw_tracking(&samples, &title, window_deg, plot)?;
            }
        }
        let per_s = |n: u64| {
            if summary.run_s > 0.0 {
                n as f64 / summary.run_s
            } else {
                0.0
            }
        };
        let link = summary.sides.get(index).map(|s| s.link).unwrap_or_default();
        sides.push(SideReport {
            side: side.name.clone(),
            metrics: tracking_metrics(
                &samples,
                window_deg,
                scenario.config.mpc.saccade.max_horizon,
            ),
            link: LinkFigures {
                commands_per_s: per_s(link.commands_applied),
                polls_per_s: per_s(link.polls),
            },
        });
    }
    Ok(SimReport {
        scenario: scenario.name.clone(),
        controller: law_name(&scenario.config),
        duration_s: scenario.duration_s,
        sides,
    })
}

/// The tracking window in degrees (the first side's unit).
pub(crate) fn tracking_window_deg(config: &crate::config::Config) -> f64 {
    let per_pos = config.sides.first().map_or(0.0514, |s| s.ptu.deg_per_pos());
    config.tracking_window_pos() * per_pos
}

fn law_name(config: &crate::config::Config) -> &'static str {
    match config.control.law {
        crate::config::TrackingLaw::Mpc => "mpc",
        crate::config::TrackingLaw::Pid => "pid",
    }
}

pub fn run(args: &SimArgs) -> anyhow::Result<ExitCode> {
    let scenario = if args.set.is_empty() {
        TrackingScenario::load(&args.scenario)?
    } else {
        TrackingScenario::load_varied(&args.scenario, &settings_table(&args.set))?
    };
    let report = simulate(&scenario, args.record.as_deref(), args.plot.as_deref())?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
    }
    Ok(ExitCode::SUCCESS)
}

fn print_report(report: &SimReport) {
    println!(
        "{} ({}), {:.1} s",
        report.scenario, report.controller, report.duration_s
    );
    for side in &report.sides {
        let m = &side.metrics;
        let acquired = m
            .acquired_after_s
            .map_or("never".to_string(), |t| format!("after {t:.2} s"));
        println!("  side {}: target acquired {acquired}", side.side);
        println!(
            "    in window {:.1} % (+-{:.2} deg), in view {:.1} %",
            100.0 * m.in_window,
            m.window_deg,
            100.0 * m.in_view
        );
        let mean = |v: &[f64]| {
            if v.is_empty() {
                0.0
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        println!(
            "    saccades {} (mean {:.0} ms), losses {}, reacquisitions {} (mean {:.0} ms), handed back {}",
            m.saccades,
            1e3 * mean(&m.saccade_durations_s),
            m.losses,
            m.reacquisition_s.len(),
            1e3 * mean(&m.reacquisition_s),
            m.handed_back
        );
        println!(
            "    RMS pursuit error {:.3} deg, largest error {:.2} deg, tracking at the end: {}",
            m.rms_pursuit_error_deg, m.max_error_deg, m.tracking_at_end
        );
        println!(
            "    PTU link: {:.1} commands/s accepted, {:.1} polls/s",
            side.link.commands_per_s, side.link.polls_per_s
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_are_dotted_keys_with_toml_values() {
        let set = |text: &str| parse_setting(text);
        let kp = set("control.pid.kp_per_s=6");
        assert_eq!(
            kp,
            Ok(Setting {
                path: vec!["control".into(), "pid".into(), "kp_per_s".into()],
                value: toml::Value::Integer(6),
            })
        );
        let law = set("control.law=\"pid\"").map(|s| s.value);
        assert_eq!(law, Ok(toml::Value::String("pid".into())));
        for bad in ["control.law", "control..kd=1", "=3", "control.law=pid"] {
            assert!(set(bad).is_err(), "{bad}");
        }
        let Err(message) = set("control.law=pid") else {
            panic!("unquoted string taken");
        };
        assert!(
            message.contains("control.law") && message.contains("quoted"),
            "{message}"
        );
        let table = settings_table(&[
            set("control.pid.kd=0.1").unwrap_or_else(|e| panic!("{e}")),
            set("control.pid.kp_per_s=6").unwrap_or_else(|e| panic!("{e}")),
            set("control.pid.kd=0.3").unwrap_or_else(|e| panic!("{e}")),
        ]);
        let expected: toml::Table = match "control.pid.kd = 0.3\ncontrol.pid.kp_per_s = 6".parse() {
            Ok(t) => t,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(table, expected);
    }
}
