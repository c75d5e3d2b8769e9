//! The seed head's tables (thesis 6.2-6.3), made from the configuration, and the API the
//! tracking controller uses ([`HeadTables`], [`AxisTables`]).
//!
//! Per side and axis, on the model (6.1) of [`crate::mpc::axis`] at `T = 1 / frame rate`:
//! - **pursuit**: the closed-loop min-max MPC (6.2) on the error state `(e, e')`, window
//!   `|e| <= window`, `|e'| <= error-rate range`, `|u| <= accel_pos_s2`, for every target
//!   acceleration `|w| <= w_max`, with the terminal set `C_∞` (the maximal robust control
//!   invariant set in the window, [`crate::mpc::invariant`]) so that its domain is robustly
//!   invariant: a state in it stays in it under every admissible `w` (the thesis' (6.2)
//!   has no terminal set; without one the N-step feasible set need not be invariant);
//!   with `mpc.pursuit.weight_input_rate > 0` the previous input is a third parameter and
//!   the cost weighs the input's rate of change ([`pursuit_with_rate`]);
//! - **saccades** `f_1..f_Nmax`: the CFTOC (6.3) on `(e, e')` with the known target
//!   acceleration `w̄` as a parameter, terminal set `T_set` = the largest box of half-width
//!   `terminal_window_fraction` of the window inside the pursuit's `C_∞` (so pursuit is
//!   feasible when a saccade ends);
//!
//! Outside every `K_N` the tables give no saccade input: the tracker approaches on the
//! braking curve of [`crate::control::braking`] (thesis 6.3's controller without terminal
//! set, chosen over a one-step table by closed-loop measurement, docs/tracking.md).
//!
//! Reduced states, and why: the head position `p` is in none of the tables (the travel,
//! thousands of positions, is far from a ±30-position window, and the driver never sends a
//! target outside the soft limits); the head speed `p'` is in none either, and every
//! table's output is clamped to the unit's speed bound instead ([`AxisTables::pursuit`],
//! [`AxisTables::saccade`]; where the clamp acts the table's guarantees do not hold, which
//! is only within a frame's acceleration of top speed: never on the shipped scenarios,
//! docs/tracking.md, "The head's speed bound"). A robust invariant set with the
//! speed bound in it would be empty: a target accelerating at `w_max` forever outruns any
//! unit.
//!
//! Units: each table works in normalised units (errors over the window and the error-rate
//! range, accelerations over the unit's acceleration) so that every number the LPs see is
//! of order one (the generator's tolerances and regulariser assume it). The scale of each
//! parameter is in [`Scales`] and [`AxisTables`] converts; `chameleon tables describe`
//! shows it.
//!
//! Table files are `<name>-<fingerprint>.json`: a configuration that changes a table's
//! problem changes its file name, so stale tables are never picked up, and equal problems
//! (the two sides of the default head) share one file.

use std::path::{Path, PathBuf};

use super::axis::AxisState;
use super::error::MpcError;
use super::locate::ExplicitLaw;
use super::problem::MpcProblem;
use super::problem::{Method, Norm, RawDisturbance, RawProblem, RawSet, TerminalKind};
use super::table::{Table, TableError, fingerprint};
use crate::config::{Config, MpcNorm, SideConfig};
use crate::messages::Axis;

/// The command that regenerates the head tables of a configuration.
pub(crate) const REGENERATE: &str =
    "chameleon tables generate --config <FILE> --out <DIR> (and set mpc.tables_dir = \"<DIR>\")";

/// The saccades' parameter box, in windows and error-rate ranges: larger than every `K_N`
/// of the default (N <= 4 steps of 1/30 s cannot close more than a few windows).
const SACCADE_ERROR_BOX: f64 = 10.0;
const SACCADE_RATE_BOX: f64 = 4.0;

/// The problems of one axis, in normalised units (module doc), with their scales.
#[derive(Debug, Clone)]
pub(crate) struct AxisProblems {
    pub(crate) pursuit: RawProblem,
    /// `saccades[k]` has horizon `k + 1`.
    pub(crate) saccades: Vec<RawProblem>,
    pub(crate) scales: Scales,
    /// The pursuit below the unit's base speed ([`base_speed_pursuit`]), with its scales.
    pub(crate) pursuit_base: Option<(RawProblem, Scales)>,
}

impl AxisProblems {
    /// Every problem, in a fixed order: pursuit, saccades by horizon, the base-speed pursuit.
    pub(crate) fn all(&self) -> impl Iterator<Item = &RawProblem> {
        std::iter::once(&self.pursuit)
            .chain(&self.saccades)
            .chain(self.pursuit_base.as_ref().map(|(raw, _)| raw))
    }
}

/// What one unit of each normalised quantity is, in positions and seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Scales {
    pub(crate) sample_time_s: f64,
    /// Window half-width (pursuit and saccade `e`).
    pub(crate) window_pos: f64,
    /// Pursuit and saccade `e'`.
    pub(crate) rate_pos_s: f64,
    /// Inputs and `w̄`: the unit's acceleration.
    pub(crate) accel_pos_s2: f64,
    /// Pursuit disturbance: `w_max`.
    pub(crate) w_max_pos_s2: f64,
    /// The unit's top speed (the clamp of every table's output).
    pub(crate) speed_pos_s: f64,
}

fn norm(n: MpcNorm) -> Norm {
    match n {
        MpcNorm::One => Norm::One,
        MpcNorm::Inf => Norm::Inf,
    }
}

fn boxed(lo: &[f64], hi: &[f64]) -> RawSet {
    RawSet {
        min: Some(lo.to_vec()),
        max: Some(hi.to_vec()),
        A: None,
        b: None,
    }
}

fn column(v: &[f64]) -> Vec<Vec<f64>> {
    v.iter().map(|x| vec![*x]).collect()
}

fn diag(v: &[f64]) -> Vec<Vec<f64>> {
    (0..v.len())
        .map(|i| {
            (0..v.len())
                .map(|j| if i == j { v[i] } else { 0.0 })
                .collect()
        })
        .collect()
}

/// The problems of each axis of one side (module doc). Pan and tilt share them: the model,
/// the window and the unit's acceleration and top speed are the side's.
pub(crate) fn axis_problems(config: &Config, side: &SideConfig) -> Result<AxisProblems, MpcError> {
    let mpc = &config.mpc;
    let (pc, sc) = (&mpc.pursuit, &mpc.saccade);
    let t = 1.0 / config.head.frame_rate_hz;
    let h = 0.5 * t * t;
    let s = Scales {
        sample_time_s: t,
        window_pos: pc.window_pos,
        rate_pos_s: pc.error_rate_range_pos_s,
        accel_pos_s2: f64::from(side.ptu.accel_pos_s2),
        w_max_pos_s2: pc.target_accel_max_pos_s2,
        speed_pos_s: f64::from(side.ptu.max_speed_pos_s),
    };
    let (we, wr, a) = (s.window_pos, s.rate_pos_s, s.accel_pos_s2);
    // (6.1) on (e, e') in units of (window, rate): e+ = e + T e' + T²/2 (w - u).
    let A2 = vec![vec![1.0, t * wr / we], vec![0.0, 1.0]];
    let B2 = column(&[-h * a / we, -t * a / wr]);
    let E_accel = column(&[h * a / we, t * a / wr]);
    let E_wmax = column(&[h * s.w_max_pos_s2 / we, t * s.w_max_pos_s2 / wr]);
    let unit_input = boxed(&[-1.0], &[1.0]);
    let pursuit = pursuit_problem("pursuit", pc, &A2, &B2, &E_wmax);
    let w_range = sc.target_accel_range_pos_s2 / a;
    let f = sc.terminal_window_fraction;
    let r_f = terminal_rate(&pursuit, f)?;
    // The saccades' errors may be anything; their domains K_N are far smaller, this only
    // bounds the parameter set.
    let (e_box, r_box) = (SACCADE_ERROR_BOX, SACCADE_RATE_BOX);
    let saccades = (1..=sc.max_horizon)
        .map(|n| RawProblem {
            name: format!("saccade_n{n}"),
            A: A2.clone(),
            B: B2.clone(),
            horizon: n,
            norm: norm(sc.norm),
            Q: diag(&[sc.weight_error, sc.weight_error_rate]),
            R: vec![vec![sc.weight_input]],
            P: None,
            terminal: TerminalKind::Given,
            x: boxed(&[-e_box, -r_box], &[e_box, r_box]),
            u: unit_input.clone(),
            terminal_set: Some(boxed(&[-f, -r_f], &[f, r_f])),
            regularization: None,
            E: Some(E_accel.clone()),
            w: Some(boxed(&[-w_range], &[w_range])),
            disturbance: None,
            invariant_disturbance: None,
            // By stages: one stage mpLP of 4 variables per step instead of the batch
            // mpLP of 3N, and one sweep's stage n is f_n (README, MPC section).
            method: Some(Method::Dp),
        })
        .collect();
    let pursuit_base = base_speed_pursuit(pc, side, t)?;
    Ok(AxisProblems {
        pursuit,
        saccades,
        scales: s,
        pursuit_base,
    })
}

/// The pursuit (6.2) below the unit's base speed `b`, where the unit takes any speed at once
/// (`ptu::motion::axis::ramp_speed`): the input is a step of the speed per frame, `Δp' = T u`
/// with `|u| <= b / T`, in effect from the frame's start, so (6.1) becomes
///
/// ```text
/// e+ = e + T e' - T² u + T²/2 w,    e'+ = e' - T u + T w
/// ```
///
/// for every `|w| <= mpc.pursuit.base_speed_target_accel_max_pos_s2`. The same window,
/// horizon, weights and rate term as the pursuit; its own `e'` range. The speed bound `b`
/// itself is outside the table, as the top speed is outside the pursuit's: the tracker uses
/// this table only while the head and the target are within it, and clamps its output to it
/// ([`AxisTables::pursuit`]). None when the key is 0.
fn base_speed_pursuit(
    pc: &crate::config::PursuitConfig,
    side: &SideConfig,
    t: f64,
) -> Result<Option<(RawProblem, Scales)>, MpcError> {
    let w = pc.base_speed_target_accel_max_pos_s2;
    if w <= 0.0 {
        return Ok(None);
    }
    let base = f64::from(side.ptu.base_speed_pos_s);
    let s = Scales {
        sample_time_s: t,
        window_pos: pc.window_pos,
        rate_pos_s: pc.base_speed_error_rate_range_pos_s,
        accel_pos_s2: base / t,
        w_max_pos_s2: w,
        speed_pos_s: base,
    };
    if base <= 0.0 || w >= s.accel_pos_s2 {
        return Err(MpcError::Settings {
            keys: format!(
                "side.{}.ptu.base_speed_pos_s = {base}, mpc.pursuit.base_speed_target_accel_max_pos_s2 = {w}",
                side.name
            ),
            why: format!(
                "the base-speed pursuit needs a base speed above 0 and a target acceleration below base speed x frame rate ({} positions/s^2)",
                s.accel_pos_s2
            ),
        });
    }
    let (we, wr, a) = (s.window_pos, s.rate_pos_s, s.accel_pos_s2);
    let h = 0.5 * t * t;
    let A2 = vec![vec![1.0, t * wr / we], vec![0.0, 1.0]];
    // The step in effect from the frame's start: T² u on e, not T²/2 u.
    let B2 = column(&[-t * t * a / we, -t * a / wr]);
    let E_w = column(&[h * w / we, t * w / wr]);
    // Its own weight on the input's rate of change: the step's scale is the base speed per
    // frame, fifteen times the unit's acceleration, and at the pursuit's weight the table
    // answers the estimate's noise with a speed step every frame (docs/tracking.md).
    let with_its_rate = crate::config::PursuitConfig {
        weight_input_rate: pc.base_speed_weight_input_rate,
        ..pc.clone()
    };
    let raw = pursuit_problem("pursuit_base", &with_its_rate, &A2, &B2, &E_w);
    Ok(Some((raw, s)))
}

/// The pursuit (6.2) on `(e, e')` with the dynamics `A2`, `B2` and the disturbance `E2`
/// (normalised units, `|u| <= 1`, `|w| <= 1`): with the configured rate term
/// ([`pursuit_with_rate`]) or without.
fn pursuit_problem(
    name: &str,
    pc: &crate::config::PursuitConfig,
    A2: &[Vec<f64>],
    B2: &[Vec<f64>],
    E2: &[Vec<f64>],
) -> RawProblem {
    let mut raw = if pc.weight_input_rate > 0.0 {
        pursuit_with_rate(pc, A2, B2, E2)
    } else {
        RawProblem {
            name: String::new(),
            A: A2.to_vec(),
            B: B2.to_vec(),
            horizon: pc.horizon,
            norm: norm(pc.norm),
            Q: diag(&[pc.weight_error, pc.weight_error_rate]),
            R: vec![vec![pc.weight_input]],
            P: None,
            terminal: TerminalKind::RobustInvariant,
            x: boxed(&[-1.0, -1.0], &[1.0, 1.0]),
            u: boxed(&[-1.0], &[1.0]),
            terminal_set: None,
            regularization: None,
            E: None,
            w: None,
            disturbance: Some(RawDisturbance {
                E: E2.to_vec(),
                min: vec![-1.0],
                max: vec![1.0],
            }),
            invariant_disturbance: None,
            method: None,
        }
    };
    raw.name = name.into();
    raw
}

/// The pursuit (6.2) with a rate-of-change term: the previous input is a state, the table's
/// input is its change (the usual `Δu` form of MPC), so the cost can weigh `|u_k − u_{k−1}|`:
///
/// ```text
/// z = (e, e', u_{k−1}),   z+ = [A B; 0 1] z + [B; 1] Δu + [E; 0] w,   u_k = u_{k−1} + Δu
/// stage cost  ‖diag(q_e, q_r, r_u) z_{k+1}‖ + r_Δ |Δu_k|,   |u_k| <= 1 as a state bound on z_{k+1}
/// ```
///
/// (normalised units). `u_k` is weighed as the third state of `z_{k+1}`, so every input the
/// 2-state problem weighs is weighed here too. `Δu` is bounded by 2 only, so that every
/// `u_k` is reachable from every `u_{k−1}`: the domain is the 2-state one times
/// `|u_{k−1}| <= 1`, and the robust invariance of the pursuit is unchanged; only the choice
/// inside it is smoother.
fn pursuit_with_rate(
    pc: &crate::config::PursuitConfig,
    A2: &[Vec<f64>],
    B2: &[Vec<f64>],
    E2: &[Vec<f64>],
) -> RawProblem {
    let A = vec![
        vec![A2[0][0], A2[0][1], B2[0][0]],
        vec![A2[1][0], A2[1][1], B2[1][0]],
        vec![0.0, 0.0, 1.0],
    ];
    let B = vec![vec![B2[0][0]], vec![B2[1][0]], vec![1.0]];
    let E = vec![vec![E2[0][0]], vec![E2[1][0]], vec![0.0]];
    RawProblem {
        name: "pursuit".into(),
        A,
        B,
        horizon: pc.horizon,
        norm: norm(pc.norm),
        Q: diag(&[pc.weight_error, pc.weight_error_rate, pc.weight_input]),
        R: vec![vec![pc.weight_input_rate]],
        P: None,
        terminal: TerminalKind::RobustInvariant,
        x: boxed(&[-1.0, -1.0, -1.0], &[1.0, 1.0, 1.0]),
        u: boxed(&[-2.0], &[2.0]),
        terminal_set: None,
        regularization: None,
        E: None,
        w: None,
        disturbance: Some(RawDisturbance {
            E,
            min: vec![-1.0],
            max: vec![1.0],
        }),
        invariant_disturbance: None,
        method: None,
    }
}

/// How far inside `C_∞` `T_set`'s corners lie: its half-height is this fraction of the
/// largest that fits. On the boundary itself (the largest box, margin 6e-7) a saccade that
/// arrives with the smallest estimation error lands outside the pursuit's domain, and the
/// next frame starts another saccade; 0.8 leaves a fifth of the error-rate room.
const TERMINAL_RATE_MARGIN: f64 = 0.8;

/// The half-height `r` of `T_set = { |e| <= f, |e'| <= r }` (normalised units):
/// [`TERMINAL_RATE_MARGIN`] of the largest with the box inside the pursuit's robust control
/// invariant set `C_∞`, so that pursuit is feasible, with room, and stays so, when a saccade
/// ends there. A box rather than `C_∞` itself: its 4 rows instead of `C_∞`'s 20 keep the
/// saccade partitions small. Rounded down to 1e-6 so the problem (and the tables'
/// fingerprints) do not depend on the last bits of the LPs.
fn terminal_rate(pursuit: &RawProblem, f: f64) -> Result<f64, MpcError> {
    let p = MpcProblem::from_raw(pursuit)?;
    let c = p.X_f.ok_or(MpcError::Empty {
        what: "pursuit terminal set",
    })?;
    // With the rate term `C_∞` is in `(e, e', u_{k−1})`: the box must lie inside it for
    // every previous input, i.e. at `u_{k−1} = ±1` (convexity).
    let extra: &[f64] = if c.dim() == 3 { &[-1.0, 1.0] } else { &[0.0] };
    let inside = |r: f64| {
        [(f, r), (f, -r), (-f, r), (-f, -r)].iter().all(|&(e, q)| {
            extra.iter().all(|&u| {
                let point: Vec<f64> = if c.dim() == 3 {
                    vec![e, q, u]
                } else {
                    vec![e, q]
                };
                c.max_violation(&nalgebra::DVector::from_vec(point)) <= 0.0
            })
        })
    };
    if !inside(0.0) {
        return Err(MpcError::Empty {
            what: "terminal box (the pursuit's invariant set does not reach this window fraction)",
        });
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if inside(mid) { lo = mid } else { hi = mid }
    }
    Ok((TERMINAL_RATE_MARGIN * lo * 1e6).floor() / 1e6)
}

/// The file name of a problem's table: `<name>-<fingerprint>.json`.
pub fn file_name(raw: &RawProblem) -> String {
    format!("{}-{}.json", raw.name, fingerprint(raw))
}

/// Every distinct table problem of a configuration, in a fixed order (sides in file order,
/// pursuit, saccades by horizon), each once.
pub fn distinct_problems(config: &Config) -> Result<Vec<RawProblem>, MpcError> {
    let mut out: Vec<RawProblem> = Vec::new();
    for side in &config.sides {
        let p = axis_problems(config, side)?;
        for raw in p.all() {
            if !out.iter().any(|q| file_name(q) == file_name(raw)) {
                out.push(raw.clone());
            }
        }
    }
    Ok(out)
}

/// The tables of the default configuration, compiled in (see `mpc_tables/`).
fn embedded(name: &str) -> Option<&'static [u8]> {
    super::head_embedded::TABLES
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, b)| *b)
}

/// The tables of every side and axis.
#[derive(Debug, Clone)]
pub struct HeadTables {
    axes: Vec<(String, Axis, AxisTables)>,
}

/// The pursuit and saccade laws of one axis, and what they need to be applied.
#[derive(Debug, Clone)]
pub struct AxisTables {
    scales: Scales,
    pursuit: ExplicitLaw,
    /// `saccades[k]`: `f_{k+1}`.
    saccades: Vec<ExplicitLaw>,
    /// `T_set` in the saccades' normalised `(e, e')`: rows `a` (2 per row) and `b`.
    terminal_a: Vec<f64>,
    terminal_b: Vec<f64>,
    /// The pursuit below the unit's base speed, if configured ([`base_speed_pursuit`]).
    pursuit_base: Option<(Scales, ExplicitLaw)>,
}

/// The share of the base speed below which the base-speed pursuit is used, for the head and
/// the target: a fifth of it (200 positions/s on the manual's unit) is left for a frame of
/// target acceleration and the estimate's error before the unit's ramp applies again.
const BASE_SPEED_SHARE: f64 = 0.8;

/// The pursuit parameters `(e, e')` in `scales`' normalised units.
fn error_params(scales: &Scales, x: &AxisState) -> [f64; 2] {
    [
        x.e_pos / scales.window_pos,
        x.e_rate_pos_s / scales.rate_pos_s,
    ]
}

/// `u` limited so that the next speed stays within `scales`' speed (module doc).
fn clamp_to_speed(scales: &Scales, x: &AxisState, u: f64) -> f64 {
    let (t, v) = (scales.sample_time_s, scales.speed_pos_s);
    let a = scales.accel_pos_s2;
    let lo = ((-v - x.v_pos_s) / t).max(-a);
    let hi = ((v - x.v_pos_s) / t).min(a);
    if lo > hi {
        u.clamp(-a, a)
    } else {
        u.clamp(lo, hi)
    }
}

/// A pursuit table's input at `x` (positions/s^2), None outside its domain. With a rate
/// term ([`pursuit_with_rate`]) the table answers `Δu` from `u_{k−1}`.
fn evaluate_pursuit(
    law: &ExplicitLaw,
    scales: &Scales,
    x: &AxisState,
    previous_input_pos_s2: f64,
) -> Option<f64> {
    let a = scales.accel_pos_s2;
    let [e, r] = error_params(scales, x);
    let mut u = [0.0];
    if law.n_theta() == 3 {
        let before = (previous_input_pos_s2 / a).clamp(-1.0, 1.0);
        law.evaluate(&[e, r, before], &mut u)?;
        Some(((before + u[0]) * a).clamp(-a, a))
    } else {
        law.evaluate(&[e, r], &mut u)?;
        Some(u[0] * a)
    }
}

/// One saccade step of `f_N` (minimum time, 6.3): the head acceleration and `N`, the steps
/// left to `T_set`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SaccadeStep {
    pub u_pos_s2: f64,
    pub steps_to_go: usize,
}

fn load_table(raw: &RawProblem, dir: Option<&Path>) -> Result<Table, TableError> {
    let name = file_name(raw);
    let path = match dir {
        Some(d) => d.join(&name),
        None => PathBuf::from(format!("<embedded mpc_tables/{name}>")),
    };
    let missing = |why: String| TableError::Invalid {
        path: path.clone(),
        reason: why,
        regenerate: REGENERATE.to_string(),
    };
    let bytes: std::borrow::Cow<'static, [u8]> = match dir {
        Some(_) => std::fs::read(&path)
            .map_err(|e| {
                missing(format!(
                    "no table for this configuration's {} problem ({e})",
                    raw.name
                ))
            })?
            .into(),
        None => embedded(&name)
            .ok_or_else(|| {
                missing(format!(
                    "the compiled-in tables are those of config/default.toml; this configuration's {} problem differs",
                    raw.name
                ))
            })?
            .into(),
    };
    Table::from_bytes(&bytes, &path, Some(raw)).map_err(|e| match e {
        TableError::Invalid { path, reason, .. } => TableError::Invalid {
            path,
            reason,
            regenerate: REGENERATE.to_string(),
        },
        other => other,
    })
}

impl HeadTables {
    /// Loads the tables for `config` (fingerprint-checked), from `config.mpc.tables_dir` if
    /// set, else from the default tables compiled into the binary; refused with the
    /// regenerate command if they do not match the configuration.
    pub fn load(config: &Config) -> Result<HeadTables, TableError> {
        let dir = config.mpc.tables_dir.as_deref();
        let mut axes = Vec::new();
        for side in &config.sides {
            for axis in [Axis::Pan, Axis::Tilt] {
                let p = axis_problems(config, side)?;
                let pursuit = load_table(&p.pursuit, dir)?;
                let saccades = p
                    .saccades
                    .iter()
                    .map(|r| load_table(r, dir))
                    .collect::<Result<Vec<_>, _>>()?;
                let mut tables = AxisTables::from_tables(p.scales, &pursuit, &saccades)?;
                if let Some((raw, scales)) = &p.pursuit_base {
                    tables.pursuit_base = Some((*scales, load_table(raw, dir)?.law().clone()));
                }
                axes.push((side.name.clone(), axis, tables));
            }
        }
        Ok(HeadTables { axes })
    }

    pub fn axis(&self, side: &str, axis: Axis) -> Option<&AxisTables> {
        self.axes
            .iter()
            .find(|(s, a, _)| s == side && *a == axis)
            .map(|(_, _, t)| t)
    }
}

impl AxisTables {
    /// From loaded tables (checked against the problems of `scales`' axis by the caller).
    pub(crate) fn from_tables(
        scales: Scales,
        pursuit: &Table,
        saccades: &[Table],
    ) -> Result<AxisTables, TableError> {
        let bad = |t: &Table, reason: &str| TableError::Invalid {
            path: PathBuf::from(format!("<table {}>", t.header.problem.name)),
            reason: reason.to_string(),
            regenerate: REGENERATE.to_string(),
        };
        let first = saccades
            .first()
            .ok_or_else(|| bad(pursuit, "no saccade table (max_horizon >= 1)"))?;
        let ts = first
            .body
            .terminal_set
            .as_ref()
            .ok_or_else(|| bad(first, "a saccade table without its terminal set"))?;
        if ts.A.iter().any(|r| r.len() != 2) || ts.A.len() != ts.b.len() {
            return Err(bad(first, "the terminal set is not in (e, e')"));
        }
        if !matches!(pursuit.law().n_theta(), 2 | 3) || pursuit.law().n_out() != 1 {
            return Err(bad(
                pursuit,
                "the pursuit is not in (e, e') or (e, e', u_prev)",
            ));
        }
        for t in saccades {
            if t.law().n_theta() != 3 || t.law().n_out() != 1 {
                return Err(bad(t, "unexpected parameter or output dimension"));
            }
        }
        Ok(AxisTables {
            scales,
            pursuit: pursuit.law().clone(),
            saccades: saccades.iter().map(|t| t.law().clone()).collect(),
            terminal_a: ts.A.iter().flatten().copied().collect(),
            terminal_b: ts.b.clone(),
            pursuit_base: None,
        })
    }

    pub fn sample_time_s(&self) -> f64 {
        self.scales.sample_time_s
    }

    pub fn window_pos(&self) -> f64 {
        self.scales.window_pos
    }

    pub(crate) fn scales(&self) -> &Scales {
        &self.scales
    }

    /// N_max.
    pub fn max_horizon(&self) -> usize {
        self.saccades.len()
    }

    /// Whether the base-speed pursuit is the one for `x`: the head and the target within
    /// [`BASE_SPEED_SHARE`] of the base speed.
    fn below_base_speed(&self, x: &AxisState) -> Option<&(Scales, ExplicitLaw)> {
        self.pursuit_base.as_ref().filter(|(s, _)| {
            let b = BASE_SPEED_SHARE * s.speed_pos_s;
            x.v_pos_s.abs() <= b && x.target_speed_pos_s().abs() <= b
        })
    }

    /// Pursuit (6.2): the head acceleration u (positions/s^2), or None when x is outside the
    /// pursuit table's domain (infeasible: that is what triggers a saccade, 6.4). Uses `e`
    /// and `e'`; `p'` only for the speed clamp (module doc). No allocation.
    ///
    /// `previous_input_pos_s2` is the input applied in the last cycle, `u_{k−1}`: the table
    /// with a rate term ([`pursuit_with_rate`]) answers `Δu`, and `u = u_{k−1} + Δu`; a table
    /// without one ignores it.
    ///
    /// Below the base speed (head and target within [`BASE_SPEED_SHARE`] of it) the
    /// base-speed pursuit answers if configured and its domain holds the state, its output
    /// kept within the base speed; else the pursuit of (6.2).
    pub fn pursuit(&self, x: &AxisState, previous_input_pos_s2: f64) -> Option<f64> {
        if let Some((scales, law)) = self.below_base_speed(x) {
            if let Some(u) = evaluate_pursuit(law, scales, x, previous_input_pos_s2) {
                return Some(clamp_to_speed(scales, x, u));
            }
        }
        let u = evaluate_pursuit(&self.pursuit, &self.scales, x, previous_input_pos_s2)?;
        Some(clamp_to_speed(&self.scales, x, u))
    }

    /// Saccade (6.3): u and the number of steps `N` to T_set from `f_N` with the smallest `N`
    /// whose domain `K_N` holds (x, w̄); None outside every `K_N` (the tracker's braking
    /// approach then, module doc). No allocation.
    pub fn saccade(&self, x: &AxisState, target_accel_pos_s2: f64) -> Option<SaccadeStep> {
        let s = &self.scales;
        let [e, r] = error_params(s, x);
        let w = target_accel_pos_s2 / s.accel_pos_s2;
        let mut u = [0.0];
        for (k, law) in self.saccades.iter().enumerate() {
            if law.evaluate(&[e, r, w], &mut u).is_some() {
                return Some(SaccadeStep {
                    u_pos_s2: clamp_to_speed(s, x, u[0] * s.accel_pos_s2),
                    steps_to_go: k + 1,
                });
            }
        }
        None
    }

    /// Whether (x, w̄) is in T_set (the saccade is done). `T_set` does not depend on `w̄`:
    /// it is a robust invariant set of the pursuit, for every `|w| <= w_max`.
    pub fn in_terminal_set(&self, x: &AxisState, _target_accel_pos_s2: f64) -> bool {
        let [e, r] = error_params(&self.scales, x);
        self.terminal_b.iter().enumerate().all(|(i, b)| {
            self.terminal_a[2 * i] * e + self.terminal_a[2 * i + 1] * r
                <= b + super::locate::CONTAINS_TOL
        })
    }
}
