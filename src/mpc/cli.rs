//! `chameleon tables ...`: generate, evaluate, describe, benchmark and plot table files.
//!
//! The binary wires its `tables` subcommand to [`TablesCommand`] and calls [`run`]. Every
//! command takes `--json` for machine-readable output on stdout.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use serde_json::json;

use super::online::OnlineMpc;
use super::problem::MpcProblem;
use super::table::Table;

/// The `tables` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum TablesCommand {
    /// Solve an MPC problem file explicitly and write its table to `<out>/<name>.json`, or
    /// every head table of a configuration to `<out>/<name>-<fingerprint>.json`.
    Generate {
        /// Problem file (TOML; see `config/problems/`).
        #[arg(long, conflicts_with = "config", required_unless_present = "config")]
        problem: Option<PathBuf>,
        /// Configuration file: the pursuit and saccade tables of every side and axis.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "mpc_tables")]
        out: PathBuf,
        /// With --config: only the tables whose problem name starts with this
        /// (`--only pursuit`); the others are left as they are.
        #[arg(long, requires = "config")]
        only: Option<String>,
        #[arg(long)]
        json: bool,
    },
    /// Evaluate a table at one state: feasible, u, region, horizon.
    Eval {
        #[arg(long)]
        table: PathBuf,
        /// The state, comma separated: `--state 1.5,-0.2`.
        #[arg(
            long,
            value_delimiter = ',',
            allow_hyphen_values = true,
            required = true
        )]
        state: Vec<f64>,
        #[arg(long)]
        json: bool,
    },
    /// Print the problem a table solves, as data.
    Describe {
        #[arg(long)]
        table: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Time table evaluation against clarabel solving the same problem online.
    Bench {
        #[arg(long)]
        table: PathBuf,
        /// Random states in the domain.
        #[arg(long, default_value_t = 2000)]
        samples: usize,
        #[arg(long)]
        json: bool,
    },
    /// Draw a 2-D cut of the partition as SVG (Fig. 6.3), regions coloured by law, in
    /// physical units for the head tables.
    Plot {
        #[arg(long)]
        table: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Fix the other parameters: `--fix 2=0 --fix 3=0` (index into the
        /// parameters; values in the table's own, normalised, units).
        #[arg(long)]
        fix: Vec<String>,
        /// The configuration whose head tables give the physical units (positions,
        /// positions/s); without it the embedded default's.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
}

/// Runs one command.
pub fn run(cmd: &TablesCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        TablesCommand::Generate {
            problem,
            config,
            out,
            only,
            json,
        } => match (problem, config) {
            (Some(problem), _) => generate(problem, out, *json),
            (None, Some(config)) => generate_head(config, out, only.as_deref(), *json),
            (None, None) => bail!("give --problem FILE or --config FILE"),
        },
        TablesCommand::Eval { table, state, json } => eval(table, state, *json),
        TablesCommand::Describe { table, json } => describe(table, *json),
        TablesCommand::Bench {
            table,
            samples,
            json,
        } => bench(table, *samples, *json),
        TablesCommand::Plot {
            table,
            out,
            fix,
            config,
            json,
        } => plot(table, out, fix, config.as_deref(), *json),
    }
}

fn generate(problem: &Path, out: &Path, as_json: bool) -> anyhow::Result<ExitCode> {
    let p = MpcProblem::from_file(problem)?;
    let text = std::fs::read_to_string(problem)
        .with_context(|| format!("reading {}", problem.display()))?;
    let raw: super::problem::RawProblem =
        toml::from_str(&text).with_context(|| format!("parsing {}", problem.display()))?;
    if !as_json {
        eprintln!("generating {} (N = {}) ...", p.name, p.N);
    }
    let g = Table::generate(&raw)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let file = out.join(format!("{}.json", raw.name));
    g.table.write(&file)?;
    let summary = json!({
        "table": file.display().to_string(),
        "problem": raw.name,
        "regions": g.table.header.regions,
        "laws": g.table.header.laws,
        "tree_depth": g.table.law().depth(),
        "seconds": g.seconds,
    });
    if as_json {
        println!("{summary}");
    } else {
        println!(
            "{}: {} regions, {} laws, tree depth {}, {:.2} s -> {}",
            raw.name,
            g.table.header.regions,
            g.table.header.laws,
            g.table.law().depth(),
            g.seconds,
            file.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn generate_head(
    config_path: &Path,
    out: &Path,
    only: Option<&str>,
    as_json: bool,
) -> anyhow::Result<ExitCode> {
    use std::io::IsTerminal;
    let config = crate::config::Config::load(config_path)?;
    let mut problems = super::head::distinct_problems(&config)?;
    if let Some(prefix) = only {
        problems.retain(|p| p.name.starts_with(prefix));
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // A bar on stderr only when a person watches it; never in --json or a pipe.
    let bar = (!as_json && std::io::stderr().is_terminal()).then(|| {
        let bar = indicatif::ProgressBar::new(problems.len() as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "[{elapsed_precise}] {bar:30} {pos}/{len} tables, now {msg}",
        ) {
            bar.set_style(style);
        }
        bar.enable_steady_tick(std::time::Duration::from_millis(200));
        bar
    });
    let t0 = Instant::now();
    let mut rows = Vec::new();
    for raw in &problems {
        if let Some(bar) = &bar {
            bar.set_message(format!("{} (N = {})", raw.name, raw.horizon));
        }
        let g = Table::generate(raw)?;
        let file = out.join(super::head::file_name(raw));
        g.table.write(&file)?;
        rows.push(json!({
            "table": file.display().to_string(),
            "problem": raw.name,
            "horizon": raw.horizon,
            "regions": g.table.header.regions,
            "laws": g.table.header.laws,
            "tree_depth": g.table.law().depth(),
            "seconds": g.seconds,
        }));
        if !as_json {
            let line = format!(
                "{}: {} regions, {} laws, tree depth {}, {:.2} s -> {}",
                raw.name,
                g.table.header.regions,
                g.table.header.laws,
                g.table.law().depth(),
                g.seconds,
                file.display()
            );
            match &bar {
                // Printed above the bar, not through it.
                Some(bar) => bar.suspend(|| println!("{line}")),
                None => println!("{line}"),
            }
        }
        if let Some(bar) = &bar {
            bar.inc(1);
        }
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    // What the tables were made from, so that `check-config` can name the keys that
    // change later (mpc/inputs.rs).
    let manifest = super::inputs::Manifest::of(
        &config,
        &std::path::absolute(config_path).unwrap_or_else(|_| config_path.to_path_buf()),
    );
    let manifest_path = out.join(super::inputs::MANIFEST_FILE);
    let text = serde_json::to_string_pretty(&manifest).context("formatting the manifest")?;
    std::fs::write(&manifest_path, text + "\n")
        .with_context(|| format!("writing {}", manifest_path.display()))?;
    let total = t0.elapsed().as_secs_f64();
    if as_json {
        println!("{}", json!({ "tables": rows, "seconds": total }));
    } else {
        println!("{} tables in {total:.2} s", rows.len());
    }
    Ok(ExitCode::SUCCESS)
}

fn eval(table: &Path, state: &[f64], as_json: bool) -> anyhow::Result<ExitCode> {
    let t = Table::load(table, None)?;
    let law = t.law();
    if state.len() != law.n_theta() {
        bail!(
            "--state has {} entries, the table's parameters are {} ({})",
            state.len(),
            law.n_theta(),
            t.body.parameters.join(", ")
        );
    }
    let mut u = vec![0.0; law.n_out()];
    let region = law.evaluate(state, &mut u);
    let horizon = t.header.problem.horizon;
    if as_json {
        println!(
            "{}",
            json!({
                "feasible": region.is_some(),
                "u": region.map(|_| u.clone()),
                "region": region,
                "horizon": horizon,
            })
        );
    } else {
        match region {
            Some(r) => println!("feasible: u = {u:?} (region {r}, horizon {horizon})"),
            None => println!("infeasible: the state is outside the table's domain"),
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn describe(table: &Path, as_json: bool) -> anyhow::Result<ExitCode> {
    let t = Table::load(table, None)?;
    let p = &t.header.problem;
    let d = json!({
        "name": p.name,
        "dynamics": { "A": p.A, "B": p.B, "model": "x+ = A x + B u (+ E w)" },
        "constraints": { "x": p.x, "u": p.u },
        "cost": { "norm": p.norm, "Q": p.Q, "R": p.R, "P": t.body.P },
        "horizon": p.horizon,
        "terminal": p.terminal,
        "terminal_set": t.body.terminal_set,
        "known_disturbance": { "E": p.E, "w": p.w, "model": "x+ = A x + B u + E w, w constant over the horizon and a parameter" },
        "unknown_disturbance": { "bound": p.disturbance, "model": "x+ = A x + B u + E d, d unknown in [min, max]: closed-loop min-max (6.2), constraints for every d, worst-case cost" },
        "parameters": t.body.parameters,
        "output": "u_0 (first input of the optimal sequence)",
        "regions": t.header.regions,
        "laws": t.header.laws,
        "generator": t.header.generator,
        "fingerprint": t.header.fingerprint,
    });
    if as_json {
        println!("{d}");
    } else {
        println!(
            "{}",
            serde_json::to_string_pretty(&d).context("formatting the description")?
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[k]
}

fn bench(table: &Path, samples: usize, as_json: bool) -> anyhow::Result<ExitCode> {
    let t = Table::load(table, None)?;
    let problem = MpcProblem::from_raw(&t.header.problem)?;
    let (lo, hi) = problem.parameter_set()?.bounding_box()?;
    let law = t.law();
    let states = crate::mpc::online::domain_states(law, &lo, &hi, samples.max(1), 1);
    if states.is_empty() {
        bail!("no state of the constraint box lies in the table's domain");
    }
    // Each state is evaluated in a batch and the batch time divided: one evaluation is
    // shorter than the clock's own overhead.
    const BATCH: u32 = 64;
    let mut u = vec![0.0; law.n_out()];
    let mut explicit: Vec<f64> = states
        .iter()
        .map(|x| {
            let t0 = Instant::now();
            for _ in 0..BATCH {
                std::hint::black_box(law.evaluate(std::hint::black_box(x), &mut u));
            }
            t0.elapsed().as_nanos() as f64 / f64::from(BATCH)
        })
        .collect();
    // The fair baseline (online.rs): the same problem, clarabel's defaults, set up once.
    let mut solver = OnlineMpc::new(&problem)?;
    let mut online: Vec<f64> = Vec::new();
    let (mut u_on, mut agree) = (vec![0.0; law.n_out()], 0usize);
    for x in states.iter().take(500) {
        let t0 = Instant::now();
        let feasible = std::hint::black_box(solver.solve(x, &mut u_on)?);
        online.push(t0.elapsed().as_nanos() as f64);
        law.evaluate(x, &mut u);
        // Degenerate LPs may have other optimal inputs; counted, not required.
        if feasible && u.iter().zip(&u_on).all(|(a, b)| (a - b).abs() <= 1e-6) {
            agree += 1;
        }
    }
    explicit.sort_by(f64::total_cmp);
    online.sort_by(f64::total_cmp);
    let (em, ep) = (percentile(&explicit, 0.5), percentile(&explicit, 0.99));
    let (om, op) = (percentile(&online, 0.5), percentile(&online, 0.99));
    let stats = law.stats();
    let bytes = std::fs::metadata(table).map(|m| m.len()).unwrap_or(0);
    if as_json {
        println!(
            "{}",
            json!({
                "table": table.display().to_string(),
                "file_bytes": bytes,
                "tree": stats,
                "states": states.len(),
                "explicit_ns": { "median": em, "p99": ep },
                "online_ns": { "median": om, "p99": op, "states": online.len(), "same_u": agree },
                "ratio_median": om / em,
            })
        );
    } else {
        println!(
            "{}: {} regions, {} laws, {} bytes; tree: {} splits, {} leaves, depth {} max {:.1} mean; primary regions per leaf {} max {:.2} mean, their rows {} max {:.2} mean; fallback regions {} max {:.1} mean",
            table.display(),
            stats.regions,
            stats.laws,
            bytes,
            stats.splits,
            stats.leaves,
            stats.depth_max,
            stats.depth_mean,
            stats.primary_max,
            stats.primary_mean,
            stats.primary_rows_max,
            stats.primary_rows_mean,
            stats.fallback_max,
            stats.fallback_mean
        );
        println!(
            "{} states: explicit {em:.0} ns median, {ep:.0} ns p99; clarabel online {:.1} us median, {:.1} us p99 (same u_0 at {agree} of {}); {:.0}x",
            states.len(),
            om / 1e3,
            op / 1e3,
            online.len(),
            om / em
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Vertices of `{ y in R^2 : A y <= b }` (bounded), in counter-clockwise order.
fn polygon(A: &[[f64; 2]], b: &[f64]) -> Vec<[f64; 2]> {
    let mut v: Vec<[f64; 2]> = Vec::new();
    for i in 0..A.len() {
        for j in i + 1..A.len() {
            let det = A[i][0] * A[j][1] - A[i][1] * A[j][0];
            if det.abs() < 1e-12 {
                continue;
            }
            let y = [
                (b[i] * A[j][1] - A[i][1] * b[j]) / det,
                (A[i][0] * b[j] - b[i] * A[j][0]) / det,
            ];
            let inside = A
                .iter()
                .zip(b)
                .all(|(a, c)| a[0] * y[0] + a[1] * y[1] <= c + 1e-7);
            if inside
                && !v
                    .iter()
                    .any(|w| (w[0] - y[0]).abs() + (w[1] - y[1]).abs() < 1e-9)
            {
                v.push(y);
            }
        }
    }
    if v.is_empty() {
        return v;
    }
    let c = [
        v.iter().map(|p| p[0]).sum::<f64>() / v.len() as f64,
        v.iter().map(|p| p[1]).sum::<f64>() / v.len() as f64,
    ];
    v.sort_by(|p, q| {
        let a = (p[1] - c[1]).atan2(p[0] - c[0]);
        let b = (q[1] - c[1]).atan2(q[0] - c[0]);
        a.total_cmp(&b)
    });
    v
}

fn plot(
    table: &Path,
    out: &Path,
    fix: &[String],
    config: Option<&Path>,
    as_json: bool,
) -> anyhow::Result<ExitCode> {
    let t = Table::load(table, None)?;
    let law = t.law();
    let n = law.n_theta();
    let mut fixed: Vec<Option<f64>> = vec![None; n];
    for f in fix {
        let (k, v) = f
            .split_once('=')
            .with_context(|| format!("--fix {f}: expected index=value"))?;
        let k: usize = k
            .trim()
            .parse()
            .with_context(|| format!("--fix {f}: index"))?;
        let v: f64 = v
            .trim()
            .parse()
            .with_context(|| format!("--fix {f}: value"))?;
        if k >= n {
            bail!("--fix {f}: the table has {n} parameters");
        }
        fixed[k] = Some(v);
    }
    let free: Vec<usize> = (0..n).filter(|&k| fixed[k].is_none()).collect();
    if free.len() != 2 {
        bail!(
            "a plot needs exactly two free parameters; fix the others with --fix k=v ({} free of {})",
            free.len(),
            n
        );
    }
    let mut polys: Vec<(usize, Vec<[f64; 2]>)> = Vec::new();
    for i in 0..law.n_regions() {
        let (a, b) = law.region_rows(i);
        let mut A2 = Vec::new();
        let mut b2 = Vec::new();
        for r in 0..b.len() {
            let row = &a[r * n..(r + 1) * n];
            let shift: f64 = (0..n).filter_map(|k| fixed[k].map(|v| row[k] * v)).sum();
            A2.push([row[free[0]], row[free[1]]]);
            b2.push(b[r] - shift);
        }
        let p = polygon(&A2, &b2);
        if p.len() >= 3 {
            polys.push((law.region_law(i), p));
        }
    }
    if polys.is_empty() {
        bail!("the cut meets no region");
    }
    let names = &t.body.parameters;
    let config = match config {
        Some(path) => crate::config::Config::load(path)?,
        None => crate::config::Config::embedded_default()?,
    };
    let physical = super::plot::physical_parameters(&config, &t.header);
    let axis = |k: usize| match &physical {
        Some(axes) if k < axes.len() => axes[k].clone(),
        _ => super::plot::ParameterAxis {
            label: names
                .get(k)
                .cloned()
                .unwrap_or_else(|| format!("parameter {k}")),
            scale: 1.0,
        },
    };
    let problem = MpcProblem::from_raw(&t.header.problem)?;
    let (lo, hi) = problem.parameter_set()?.bounding_box()?;
    let fixed_text: Vec<String> = fix.iter().map(|f| format!("--fix {f}")).collect();
    let cut = super::plot::PartitionCut {
        title: format!(
            "{} ({} laws{}{})",
            t.header.problem.name,
            law.n_laws(),
            if fixed_text.is_empty() { "" } else { "; " },
            fixed_text.join(", ")
        ),
        regions: polys.clone(),
        laws: law.n_laws(),
        axes: [axis(free[0]), axis(free[1])],
        domain: [[lo[free[0]], hi[free[0]]], [lo[free[1]], hi[free[1]]]],
    };
    super::plot::draw(&cut, out)?;
    if as_json {
        println!(
            "{}",
            json!({"svg": out.display().to_string(), "regions_drawn": polys.len()})
        );
    } else {
        println!("{} regions drawn -> {}", polys.len(), out.display());
    }
    Ok(ExitCode::SUCCESS)
}
