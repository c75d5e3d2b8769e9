//! The fast exact solver of (5.8) / (5.10). Same answer as [`super::exhaustive`] (property
//! tests, `tests/planner_oracle.rs`), far fewer nodes than the plain recursion's
//! `(moves per camera)^(C N)`.
//! What it exploits, and why each is exact:
//!
//! - **Commuting updates.** The T's of one step commute (conditionings on observations
//!   independent given x), so the posterior of a joint action depends only on the multiset of
//!   inspected regions: with `delta_j = (1 - (1 - d_j)^k_j) P_j` for a region inspected by k_j
//!   cameras, `P_f = 1 - sum_j delta_j` and `A T(P) = (A P - sum_j delta_j a_(:,j)) / P_f`.
//!   A P is computed once per node; each joint action then costs O(C * column) instead of
//!   O(M^2); joint actions that are permutations of one multiset (two cameras swapping
//!   regions) get the same posterior and P_f, and differ only by their costs.
//! - **Separable last step.** With one step left, `c(j) + P_f R` is
//!   `R + sum_l [c_l(i_l, j_l) - R d_(j_l) P_(j_l)]` when the j_l are distinct, and at least that
//!   otherwise (a region looked at twice yields less than twice its mass). A depth-first search
//!   over cameras, each list sorted by its own term, stops as soon as the separable sum exceeds
//!   the best joint value found: the exact minimum in far fewer than `prod_l |moves_l|` leaves.
//! - **Branch and bound.** Each joint action gets the admissible bound
//!   `c + P_f (R + R' + sum_l min_j [c_l(j_l, j) - R' d_j P'_j])` with `R' = R + L` and L a
//!   state-free lower bound of the value beyond the next step (the cheapest moves), because
//!   `V_s >= min_b [c(b) + P_f'(b) (R + V_(s-1))] >= min_b [c(b) + P_f'(b) R']`; with two or
//!   more steps left after the action it adds `R sum_(t>=2) max(0, 1 - m_1 - ... - m_t)`, the
//!   failures no policy can avoid: step t catches at most m_t, the C largest `d_j (A^(t-1) P')_j`.
//!   Actions are expanded by increasing bound and the scan stops when the bound exceeds the best
//!   value.
//! - **Rough bounds first.** Below the root nearly every node ends at its cutoff without
//!   expanding an action, so what costs is bounding its joint actions. Each first gets a bound
//!   that needs no posterior (`P_f A T(P) <= A P` entrywise, and the catch bounds are monotone
//!   and homogeneous, so what any posterior lets later steps catch is bounded from `A P` once
//!   per node); only the actions it leaves below the cutoff get the posterior-based bound, and
//!   only those below the cutoff are kept and sorted ([`bound_actions`]). The rough bound is
//!   `c(b) + F(P_f(b))` with F convex and non-decreasing, so its tangent, with
//!   `P_f >= 1 - sum_l d_(b_l) P_(b_l)`, is separable over cameras: a depth-first search on it
//!   ([`BoundDfs`]) does not even enumerate the actions it puts at or above the cutoff.
//! - **Cutoffs.** A node only has to be exact when its value could change its parent's choice:
//!   the parent, scanning with limit `lambda` (its best so far, or its own cutoff), searches the
//!   child of action b with the cutoff `(lambda - c(b) - P_f R) / P_f`, and the child stops as
//!   soon as its smallest bound reaches it, answering "at least this" instead of its value.
//!   Below its cutoff a node's answer is exact, so the root's is (the root's limit is the best
//!   value plus [`TIE_TOLERANCE`], so every tie is still valued exactly).
//! - **Interchangeable cameras** ([`super::symmetry`]): on one region, only the joint actions
//!   whose moves are ordered over those cameras (the swaps have the same value and the ordered
//!   one is the lexicographically smallest); the memo keys their positions sorted.
//! - **Memoisation** of interior values (or lower bounds at a cutoff) by (steps left, positions,
//!   bits of the belief). Within one pass it finds little (equal states come only from equal
//!   histories on the seed's cases, see [`SearchStats::memo_hits`]); its use is the next pass.
//! - **Deepening passes share their values** ([`plan_anytime`]): pass N reaches the nodes of
//!   pass N - 1 by the same histories, with one step more to go, and `V_s >= V_(s-1) + L
//!   Pr(not found in s - 1 steps) + R Pr(not found in s steps)` (the last step's cost, with the
//!   failure bounds above), so the previous pass's value settles a node against its cutoff
//!   before any of its joint actions is bounded ([`SearchStats::floored`]).
//! - **Both cores.** The first action (best bound) is solved serially to seed the incumbent,
//!   then the others are handed out in bound order to worker threads sharing it; pruning is
//!   exact, so the answer does not depend on the schedule. The stage after the first is usually
//!   small, so the gain is small (`benches/planner_step.rs`, 1 against 2 threads).
//!
//! Ties: the root keeps every action whose bound is within [`TIE_TOLERANCE`] of the incumbent
//! and applies [`choose`], the same rule as the oracle.

use super::joint::{
    JointAction, Plan, PlanError, TIE_TOLERANCE, check_inputs, choose, for_each_joint_action,
};
use super::model::ScanModel;
use super::symmetry::CameraClasses;
use smallvec::SmallVec;
use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

/// Failure probabilities below this count as a certain capture (changes values by < 1e-12 R).
const CERTAIN_CAPTURE: f64 = 1e-12;

/// Settings of the fast solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SearchSettings {
    /// Worker threads for the first level (1 = no threads). Default: 2, the machine's cores.
    pub threads: usize,
    /// Memoise interior values. Default: true.
    pub memoise: bool,
    /// Stay on one thread below this many first actions. Default: 128 (spawning costs more
    /// than it saves on small roots: the 36 first actions of the 1-D case plan in ~50 us).
    pub parallel_min_actions: usize,
    /// Stay on one thread when fewer first actions than this are still open after the first
    /// one is evaluated. Default: 8.
    pub parallel_min_open: usize,
    /// Search only one of the joint actions that swap interchangeable cameras standing on one
    /// region ([`super::symmetry`]). Default: true; false searches every joint action (the
    /// reference the symmetry tests compare against).
    pub symmetry: bool,
}

impl Default for SearchSettings {
    fn default() -> Self {
        SearchSettings {
            threads: 2,
            memoise: true,
            parallel_min_actions: 128,
            parallel_min_open: 8,
            symmetry: true,
        }
    }
}

impl SearchSettings {
    /// One thread, memoisation on.
    pub fn serial() -> Self {
        SearchSettings {
            threads: 1,
            ..SearchSettings::default()
        }
    }
}

/// What a search did. With more than one thread the counts depend on the schedule (the answer
/// does not).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SearchStats {
    /// Interior nodes expanded (bounds computed for all their joint actions).
    pub(crate) interior_nodes: u64,
    /// Joint actions bounded.
    pub bounds: u64,
    /// Joint actions whose subtree was searched (the rest were pruned).
    pub(crate) expanded: u64,
    /// Last-step searches (each exact over all joint actions).
    pub last_steps: u64,
    /// Interior values found in the memo.
    pub(crate) memo_hits: u64,
    /// Nodes answered with a lower bound at their cutoff instead of their exact value.
    pub(crate) cut_off: u64,
    /// Interior nodes settled, before any bound, by the previous deepening pass's value.
    pub(crate) floored: u64,
    /// Interior nodes by steps left (index s, 2..=7; deeper horizons count at 7).
    pub(crate) interior_by_steps_left: [u64; 8],
    /// Of those, answered at their cutoff.
    pub(crate) cut_off_by_steps_left: [u64; 8],
}

impl SearchStats {
    fn add(&mut self, o: &SearchStats) {
        self.interior_nodes += o.interior_nodes;
        self.bounds += o.bounds;
        self.expanded += o.expanded;
        self.last_steps += o.last_steps;
        self.memo_hits += o.memo_hits;
        self.cut_off += o.cut_off;
        self.floored += o.floored;
        for s in 0..8 {
            self.interior_by_steps_left[s] += o.interior_by_steps_left[s];
            self.cut_off_by_steps_left[s] += o.cut_off_by_steps_left[s];
        }
    }
}

/// Whether the time for this step is up. The search never reads a clock: it asks this between
/// pieces of work (every [`CHECK_EVERY`] nodes), so the daemon's shell passes its clock and tests
/// pass a node budget and stay deterministic.
pub trait Deadline: Sync {
    fn expired(&self) -> bool;
}

/// Any `Fn() -> bool` (true: time is up) is a deadline.
impl<F: Fn() -> bool + Sync> Deadline for F {
    fn expired(&self) -> bool {
        self()
    }
}

/// No deadline: every pass runs to the end.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoDeadline;

impl Deadline for NoDeadline {
    fn expired(&self) -> bool {
        false
    }
}

/// Expires after a fixed number of checks: a deterministic stand-in for the clock (with one
/// thread the checks come in a fixed order).
#[derive(Debug)]
pub struct CheckBudget {
    left: AtomicU64,
}

impl CheckBudget {
    pub fn new(checks: u64) -> Self {
        CheckBudget {
            left: AtomicU64::new(checks),
        }
    }
}

impl Deadline for CheckBudget {
    fn expired(&self) -> bool {
        // Saturates at 0: once expired, stays expired.
        self.left
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1))
            .is_err()
    }
}

/// Interior nodes and last steps between two deadline checks (a last step takes microseconds,
/// so a check every 16 keeps the overshoot far below a millisecond).
pub(crate) const CHECK_EVERY: u64 = 16;

/// The answer of the anytime search: the plan of the deepest horizon whose pass finished.
#[derive(Debug, Clone, PartialEq)]
pub struct AnytimePlan {
    pub plan: Plan,
    /// The horizon that plan looked ahead: the model's N when `complete`, else less (>= 1).
    pub horizon: usize,
    /// Whether the pass over the model's full horizon finished before the deadline.
    pub complete: bool,
    /// What the finished passes did, summed.
    pub(crate) stats: SearchStats,
}

/// The inspected multiset of a joint action: distinct regions with `delta_j` (the mass caught).
struct Caught {
    /// Inline for up to 8 cameras: this is built for every joint action bounded.
    regions: SmallVec<[(usize, f64); 8]>,
    pf: f64,
}

fn caught(model: &ScanModel, p: &[f64], action: &[usize]) -> Caught {
    let mut sorted: SmallVec<[usize; 8]> = SmallVec::from_slice(action);
    sorted.sort_unstable();
    let mut regions: SmallVec<[(usize, f64); 8]> = SmallVec::new();
    let mut k = 0;
    while k < sorted.len() {
        let j = sorted[k];
        let mut times = 0;
        while k < sorted.len() && sorted[k] == j {
            times += 1;
            k += 1;
        }
        let survive = (1.0 - model.detection[j]).powi(times);
        regions.push((j, (1.0 - survive) * p[j]));
    }
    let pf = 1.0 - regions.iter().map(|&(_, d)| d).sum::<f64>();
    // Below this a capture is certain up to rounding: the posterior `(A P - ...) / P_f` would
    // be rounding noise blown up by 1 / P_f, and its weight in the value is P_f anyway.
    let pf = if pf < CERTAIN_CAPTURE { 0.0 } else { pf };
    Caught { regions, pf }
}

/// `(A T(P))_j` from `q = A P`, without building the vector.
fn posterior_at(model: &ScanModel, q: &[f64], c: &Caught, j: usize) -> f64 {
    let mut v = q[j];
    for &(i, delta) in &c.regions {
        v -= delta * model.transition.get(j, i);
    }
    (v / c.pf).max(0.0)
}

/// `A T(P)` (5.9) into `out`, from `q = A P`.
fn posterior_into(model: &ScanModel, q: &[f64], c: &Caught, out: &mut Vec<f64>) {
    out.clear();
    out.extend_from_slice(q);
    for &(i, delta) in &c.regions {
        for &(j, a) in model.transition.column(i) {
            out[j] -= delta * a;
        }
    }
    let inv = 1.0 / c.pf;
    out.iter_mut().for_each(|x| *x = (*x * inv).max(0.0));
}

/// A child's cutoff is raised by this much (relative) over the exact quotient, so that a child
/// answering "at least its cutoff" puts its action at or above the parent's limit despite the
/// rounding of `(limit - c - P_f R) / P_f`.
const CUT_MARGIN: f64 = 1e-12;

/// What a node's search answers: its value V, or, when V reaches the cutoff the caller gave, a
/// lower bound of V that reaches it too (all the caller needs to discard the action).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Outcome {
    value: f64,
    exact: bool,
}

impl Outcome {
    fn exact(value: f64) -> Self {
        Outcome { value, exact: true }
    }

    fn at_least(value: f64) -> Self {
        Outcome {
            value,
            exact: false,
        }
    }
}

/// Values of interior nodes by `[steps left, positions (canonical), bits of the belief]`.
type Memo = HashMap<Box<[u64]>, Outcome>;

/// Puts `o` under `key`, keeping an exact value or the larger lower bound.
fn remember(memo: &mut Memo, key: Box<[u64]>, o: Outcome) {
    match memo.get_mut(&key) {
        Some(old) if old.exact => {}
        Some(old) if !o.exact && old.value >= o.value => {}
        Some(old) => *old = o,
        None => {
            memo.insert(key, o);
        }
    }
}

/// A joint action's admissible bound, its immediate cost and where it starts in the flat list
/// of actions (C regions each): no allocation per action.
type BoundedAt = (f64, f64, usize);

/// The buffers of one node (one per steps-left level, reused by every node of that level).
#[derive(Debug, Default)]
struct NodeScratch {
    /// A P.
    q: Vec<f64>,
    /// The joint actions with their bounds, sorted by bound.
    actions: Vec<BoundedAt>,
    /// The actions' regions, C per action.
    flat: Vec<usize>,
    /// The posterior of the action being bounded, and of the child being searched.
    post: Vec<f64>,
    next: Vec<f64>,
    /// Pairs of interchangeable cameras on one region (ordered moves only).
    pairs: Vec<(usize, usize)>,
    /// The smallest bound of the actions at or above the cutoff (not in `actions`).
    above_cut: f64,
    /// Joint actions bounded, kept or not.
    bounded: u64,
}

/// Bounds of every (ordered) joint action from `(p, positions)` with `s >= 2` steps left, into
/// `sc` (q, actions, flat); `sc.actions` unsorted, and only the actions below `cut` (the rest
/// give `sc.above_cut`, their smallest bound).
///
/// Below the root (finite `cut`) each action first gets a rough bound that needs no posterior:
/// the next step's separable bound is at least `R' + sum_l [cheapest move of l from b_l] - R'
/// sum_l max_j d_j P'_j`, and `P_f max_j d_j P'_j <= max_j d_j (A P)_j` over camera l's reach;
/// three or more steps from the end, the later failures from `A P` as below are added.
///
/// With `s >= 3`, an action still below `cut` then gets the next step's separable bound (read
/// through [`posterior_at`], no whole posterior) plus `sum_t (R + L) max(0, P_f - M_t(A P))`, where `M_t(A P)` bounds what
/// steps 1..t after the action can catch from any posterior (see [`Worker::later_failures`]:
/// `P_f A T(P) <= A P` entrywise and the catch bound is monotone and homogeneous). Only the
/// actions whose cheap bound is below `cut` (nothing above it is ever expanded) get the full
/// bound with the posterior's own later failures.
fn bound_actions(
    worker: &mut Worker<'_>,
    p: &[f64],
    positions: &[usize],
    s: usize,
    cut: f64,
    sc: &mut NodeScratch,
) {
    let model = worker.model;
    sc.q.resize(p.len(), 0.0);
    model.transition.predict_into(p, &mut sc.q);
    let reward_next = model.reward + worker.beyond(s - 2);
    worker.classes.ordered_pairs(positions, &mut sc.pairs);
    sc.actions.clear();
    sc.flat.clear();
    let NodeScratch {
        q,
        actions,
        flat,
        post,
        pairs,
        ..
    } = sc;
    let mut failures = std::mem::take(&mut worker.failures);
    let mut sums = std::mem::take(&mut worker.sums);
    if s >= 3 {
        worker.catch_sums(q, s - 1, &mut failures, &mut sums);
    }
    // The next step's separable bound `R' + sum_l min_j [c_l(b_l, j) - R' d_j P'_j]` is at
    // least `R' + sum_l [cheapest move of l from b_l] - R' sum_l max_j d_j P'_j`, and
    // `P_f max_j d_j P'_j <= max_j d_j (A P)_j` over camera l's reach (`P_f P' <= A P`).
    let catch_anywhere: f64 = model
        .cameras
        .iter()
        .map(|cam| {
            cam.reachable
                .iter()
                .map(|&j| model.detection[j] * q[j])
                .fold(0.0, f64::max)
        })
        .sum();
    let mut above_cut = f64::INFINITY;
    let mut bounded = 0u64;
    let mut lists = std::mem::take(&mut worker.lists);
    let mut rest = std::mem::take(&mut worker.rest);
    let mut chosen = std::mem::take(&mut worker.chosen);
    let pruned = if cut.is_finite() {
        // Every action's rough bound below is `cost + F(P_f)` with F convex and non-decreasing
        // in P_f, at least `F_lb(P_f)` with the cheapest moves of all cameras; `F_lb` lies
        // above its tangent at x0, and `P_f >= 1 - sum_l d_(b_l) P_(b_l)` (a region seen twice
        // yields less than twice its mass), so `cost + tangent(1 - sum_l ...)` is a separable
        // lower bound: a depth-first search over cameras skips every subtree it puts at or
        // above the cutoff.
        let cheapest_all: f64 = worker
            .cheapest_from
            .iter()
            .map(|row| row.iter().copied().fold(f64::INFINITY, f64::min))
            .sum();
        let f_lb = |x: f64| -> (f64, f64) {
            let mut v = model.reward * x;
            let mut slope = model.reward;
            let k = reward_next + cheapest_all;
            if x * k - reward_next * catch_anywhere > 0.0 {
                v += x * k - reward_next * catch_anywhere;
                slope += k;
            }
            if s >= 3 {
                for t in 2..s {
                    let Some(&m) = sums.get(t - 1) else { break };
                    let w = model.reward + if t < s - 1 { worker.cheapest_step } else { 0.0 };
                    if x > m {
                        v += w * (x - m);
                        slope += w;
                    }
                }
            }
            (v, slope)
        };
        let x0 = (1.0 - worker.best_catch(p)).clamp(0.0, 1.0);
        let (f0, kappa) = f_lb(x0);
        // Rounding, and P_f = 0 below CERTAIN_CAPTURE: the bound is lowered a little.
        let constant = f0 + kappa * (1.0 - x0);
        let constant = constant - 1e-9 * (1.0 + constant.abs());
        for (l, (cam, &i)) in model.cameras.iter().zip(positions).enumerate() {
            let list = &mut lists[l];
            list.clear();
            for &(j, c) in cam.moves_from(i) {
                list.push((c - kappa * model.detection[j] * p[j], j, c));
            }
            list.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        }
        let cameras = model.cameras.len();
        rest.resize(cameras + 1, 0.0);
        rest[cameras] = 0.0;
        for l in (0..cameras).rev() {
            rest[l] = rest[l + 1] + lists[l].first().map_or(f64::INFINITY, |e| e.0);
        }
        chosen.resize(cameras, 0);
        Some(constant)
    } else {
        None
    };
    let mut visit = |action: &[usize], cost: f64| {
        if !CameraClasses::is_ordered(pairs, action) {
            return;
        }
        bounded += 1;
        let c = caught(model, p, action);
        let bound = 'bound: {
            if c.pf == 0.0 {
                break 'bound cost;
            }
            if cut.is_finite() {
                let moves: f64 = action
                    .iter()
                    .enumerate()
                    .map(|(l, &b)| worker.cheapest_from[l][b])
                    .sum();
                let next = c.pf * (reward_next + moves) - reward_next * catch_anywhere;
                let mut rough = cost + c.pf * model.reward + next.max(0.0);
                if s >= 3 {
                    rough += worker.later_failures_from_sums(c.pf, &sums, s - 1);
                }
                if rough >= cut {
                    break 'bound rough;
                }
            }
            let next =
                worker.separable_bound(action, reward_next, |j| posterior_at(model, q, &c, j));
            let head = cost + c.pf * (model.reward + next.max(0.0));
            if s < 3 {
                break 'bound head;
            }
            let cheap = head + worker.later_failures_from_sums(c.pf, &sums, s - 1);
            if cheap >= cut {
                break 'bound cheap;
            }
            // The posterior is needed whole for its own later failures.
            posterior_into(model, q, &c, post);
            let later = worker.later_failures(post, s - 1, &mut failures);
            (head + c.pf * later).max(cheap)
        };
        // Nothing at or above the cutoff is ever expanded: only its smallest bound is kept.
        if bound >= cut {
            above_cut = above_cut.min(bound);
        } else {
            actions.push((bound, cost, flat.len()));
            flat.extend_from_slice(action);
        }
    };
    match pruned {
        None => for_each_joint_action(model, positions, &mut visit),
        Some(constant) => {
            let dfs = BoundDfs {
                lists: &lists,
                rest: &rest,
                pairs,
                constant,
                cut,
            };
            let skipped = dfs.search(0, 0.0, 0.0, &mut chosen, &mut visit);
            above_cut = above_cut.min(skipped);
        }
    }
    worker.lists = lists;
    worker.rest = rest;
    worker.chosen = chosen;
    sc.above_cut = above_cut;
    sc.bounded = bounded;
    worker.failures = failures;
    worker.sums = sums;
}

/// The joint actions of a node below its cutoff, by a depth-first search over cameras on the
/// separable lower bound `constant + sum_l [c_l(i_l, j_l) - kappa d_j P_j]` (lists sorted by
/// that term, `rest[l]` the smallest terms of cameras l.. summed).
struct BoundDfs<'a> {
    lists: &'a [Vec<(f64, usize, f64)>],
    rest: &'a [f64],
    pairs: &'a [(usize, usize)],
    constant: f64,
    cut: f64,
}

impl BoundDfs<'_> {
    /// Visits every ordered action the bound leaves below the cutoff, with its cost summed in
    /// camera order (as [`for_each_joint_action`] does); returns the smallest bound of the
    /// subtrees skipped (infinite if none).
    fn search(
        &self,
        l: usize,
        terms: f64,
        cost: f64,
        chosen: &mut [usize],
        visit: &mut impl FnMut(&[usize], f64),
    ) -> f64 {
        if l == self.lists.len() {
            visit(chosen, cost);
            return f64::INFINITY;
        }
        let floor = self
            .pairs
            .iter()
            .find(|&&(_, m)| m == l)
            .map_or(0, |&(k, _)| chosen[k]);
        let mut skipped = f64::INFINITY;
        for &(term, j, c) in &self.lists[l] {
            let bound = self.constant + terms + term + self.rest[l + 1];
            if bound >= self.cut {
                skipped = skipped.min(bound);
                break;
            }
            if j < floor {
                continue;
            }
            chosen[l] = j;
            let below = self.search(l + 1, terms + term, cost + c, chosen, visit);
            skipped = skipped.min(below);
        }
        skipped
    }
}

struct Worker<'m> {
    model: &'m ScanModel,
    classes: &'m CameraClasses,
    /// L: lower bound of V_s for s >= 1, the cheapest move of every camera.
    cheapest_step: f64,
    /// `[camera][region]`: the cheapest move of that camera out of that region.
    cheapest_from: Vec<Vec<f64>>,
    memo: Option<Memo>,
    /// The previous deepening pass's memo: its `V_(s-1)` bound this pass's `V_s` from below.
    previous: Option<&'m Memo>,
    /// Regions some camera can inspect, ascending.
    inspectable: Vec<usize>,
    /// Node buffers by steps left.
    scratch: Vec<NodeScratch>,
    /// Scratch for the later-failure predictions and the catch sums.
    failures: [Vec<f64>; 2],
    sums: Vec<f64>,
    /// Scratch for the last-step search: per camera (term, region, cost), sorted by term; the
    /// separable remainders; the regions chosen so far; the ordered pairs.
    lists: Vec<Vec<(f64, usize, f64)>>,
    rest: Vec<f64>,
    chosen: Vec<usize>,
    pairs: Vec<(usize, usize)>,
    canon: Vec<usize>,
    stats: SearchStats,
    deadline: &'m dyn Deadline,
    /// Nodes visited since the start, for the check every [`CHECK_EVERY`].
    work: u64,
    /// The deadline passed: every value computed since is garbage and nothing is memoised.
    expired: bool,
}

impl<'m> Worker<'m> {
    fn new(
        model: &'m ScanModel,
        classes: &'m CameraClasses,
        settings: &SearchSettings,
        deadline: &'m dyn Deadline,
        previous: Option<&'m Memo>,
    ) -> Self {
        Worker {
            deadline,
            work: 0,
            expired: false,
            model,
            classes,
            cheapest_step: model.cameras.iter().map(|c| c.cheapest_move()).sum(),
            cheapest_from: model
                .cameras
                .iter()
                .map(|c| {
                    (0..model.size())
                        .map(|i| {
                            c.moves_from(i)
                                .iter()
                                .map(|&(_, cost)| cost)
                                .fold(f64::INFINITY, f64::min)
                        })
                        .collect()
                })
                .collect(),
            memo: settings.memoise.then(HashMap::new),
            previous: previous.filter(|_| settings.memoise),
            inspectable: {
                let mut all: Vec<usize> = model
                    .cameras
                    .iter()
                    .flat_map(|c| c.reachable.iter().copied())
                    .collect();
                all.sort_unstable();
                all.dedup();
                all
            },
            scratch: (0..=model.horizon)
                .map(|_| NodeScratch::default())
                .collect(),
            failures: [Vec::new(), Vec::new()],
            sums: Vec::new(),
            lists: vec![Vec::new(); model.cameras.len()],
            rest: vec![0.0; model.cameras.len() + 1],
            chosen: vec![0; model.cameras.len()],
            pairs: Vec::new(),
            canon: Vec::new(),
            stats: SearchStats::default(),
        }
    }

    /// Lower bound of the value beyond the next step when `s` steps are left after it.
    fn beyond(&self, s: usize) -> f64 {
        if s == 0 { 0.0 } else { self.cheapest_step }
    }

    /// Separable lower bound of `min_b [c(b) + P_f'(b) reward]` from `positions`, reading the
    /// belief through `at`.
    fn separable_bound(&self, positions: &[usize], reward: f64, at: impl Fn(usize) -> f64) -> f64 {
        let mut total = reward;
        for (cam, &i) in self.model.cameras.iter().zip(positions) {
            let mut best = f64::INFINITY;
            for &(j, c) in cam.moves_from(i) {
                best = best.min(c - reward * self.model.detection[j] * at(j));
            }
            total += best;
        }
        total
    }

    /// `m_1 + ... + m_t` for t = 1..=s from belief `p`, into `out[t - 1]`: step t can catch at
    /// most `m_t`, the C largest `d_j` times the unconditional prediction `(A^(t-1) p)_j` over
    /// the inspectable regions, so `Pr(not found by t) >= 1 - m_1 - ... - m_t` whatever the
    /// policy. Stops early (shorter `out`) once the sum reaches 1.
    fn catch_sums(&self, p: &[f64], s: usize, scratch: &mut [Vec<f64>; 2], out: &mut Vec<f64>) {
        let model = self.model;
        let [current, next] = scratch;
        current.clear();
        current.extend_from_slice(p);
        next.resize(p.len(), 0.0);
        out.clear();
        let mut caught_so_far = 0.0;
        for t in 1..=s {
            if t > 1 {
                model.transition.predict_into(current, next);
                std::mem::swap(current, next);
            }
            caught_so_far += self.best_catch(current);
            out.push(caught_so_far);
            if caught_so_far >= 1.0 {
                break;
            }
        }
    }

    /// Lower bound of `sum_(t=2..s) [R Pr(not found by step t) + L Pr(not found by step t, t < s)]`
    /// from belief `p` with `s` steps left, whatever the policy (see [`Worker::catch_sums`]): the
    /// penalties of steps 2..s and the cheapest moves of steps 3..s (the first step's costs and
    /// the second step's move are in the separable bound of the caller).
    fn later_failures(&self, p: &[f64], s: usize, scratch: &mut [Vec<f64>; 2]) -> f64 {
        let model = self.model;
        let [current, next] = scratch;
        current.clear();
        current.extend_from_slice(p);
        next.resize(p.len(), 0.0);
        let mut caught_so_far = 0.0;
        let mut total = 0.0;
        for t in 1..=s {
            if t > 1 {
                model.transition.predict_into(current, next);
                std::mem::swap(current, next);
            }
            caught_so_far += self.best_catch(current);
            if t >= 2 {
                let survive = 1.0 - caught_so_far;
                if survive <= 0.0 {
                    break;
                }
                total += model.reward * survive;
                if t < s {
                    total += self.cheapest_step * survive;
                }
            }
        }
        total
    }

    /// `P_f` times a lower bound of [`Worker::later_failures`] of every posterior `A T(P)` of
    /// failure probability `P_f`, from `sums` = the catch sums of `A P` ([`Worker::catch_sums`]
    /// with `s` steps): `P_f (1 - M_t(A T(P))) = P_f - M_t(P_f A T(P)) >= P_f - M_t(A P)`.
    fn later_failures_from_sums(&self, pf: f64, sums: &[f64], s: usize) -> f64 {
        let mut total = 0.0;
        for t in 2..=s {
            // A missing sum reached 1 already: nothing survives.
            let Some(&m) = sums.get(t - 1) else {
                break;
            };
            let survive = pf - m;
            if survive <= 0.0 {
                break;
            }
            total += self.model.reward * survive;
            if t < s {
                total += self.cheapest_step * survive;
            }
        }
        total
    }

    /// Lower bound of `V_s(p) - V_(s-1)(p)`, the expected cost of the last of s steps:
    /// `V_s = min_pi [cost of steps 1..s-1 + cost of step s] >= V_(s-1) + min_pi E[step s]`, and
    /// step s costs at least L if the target is not found before it, plus R if not at it.
    fn last_step_floor(&mut self, p: &[f64], s: usize) -> f64 {
        let mut scratch = std::mem::take(&mut self.failures);
        let mut sums = std::mem::take(&mut self.sums);
        self.catch_sums(p, s, &mut scratch, &mut sums);
        let survive = |t: usize| {
            if t == 0 {
                1.0
            } else {
                sums.get(t - 1).map_or(0.0, |&m| (1.0 - m).max(0.0))
            }
        };
        let floor = self.cheapest_step * survive(s - 1) + self.model.reward * survive(s);
        self.failures = scratch;
        self.sums = sums;
        floor
    }

    /// An upper bound of what one step of C cameras can catch: the smaller of the C largest
    /// marginal gains over the regions some camera can inspect, where the k-th camera on region
    /// j adds `d_j (1 - d_j)^(k-1) p_j` (5.9 with repeats: two cameras on one region catch
    /// `(1 - (1 - d_j)^2) p_j`, more than `d_j p_j`; the gains fall with k, so the C largest
    /// bound every multiset of C regions, whichever cameras reach them), and the sum over the
    /// cameras of the largest `d_j p_j` each reaches.
    fn best_catch(&self, p: &[f64]) -> f64 {
        let mut top = [0.0f64; 8];
        let c = self.model.cameras.len().min(top.len());
        let top = &mut top[..c];
        for &j in &self.inspectable {
            let d = self.model.detection[j];
            let mut v = d * p[j];
            for _ in 0..c {
                if v <= top[c - 1] {
                    break; // later cameras on j add less still
                }
                let mut k = c - 1;
                while k > 0 && top[k - 1] < v {
                    top[k] = top[k - 1];
                    k -= 1;
                }
                top[k] = v;
                v *= 1.0 - d;
            }
        }
        // More than 8 cameras: the 8 largest, scaled up, still bound the catch from above.
        let anywhere = top.iter().sum::<f64>() * (self.model.cameras.len() as f64 / c as f64);
        // Each camera catches at most the most it could in one region it reaches (two on one
        // region catch less than twice what one does): tighter when the mass sits in the reach
        // of few cameras.
        let per_camera: f64 = self
            .model
            .cameras
            .iter()
            .map(|cam| {
                cam.reachable
                    .iter()
                    .map(|&j| self.model.detection[j] * p[j])
                    .fold(0.0, f64::max)
            })
            .sum();
        anywhere.min(per_camera)
    }

    /// `min_b [sum_l c_l(i_l, b_l) + P_f(b) reward]` (the last step of the horizon): exact when
    /// below `cut`, else a lower bound at `cut`.
    fn last_step(&mut self, p: &[f64], positions: &[usize], reward: f64, cut: f64) -> Outcome {
        self.stats.last_steps += 1;
        let cameras = self.model.cameras.len();
        let mut lists = std::mem::take(&mut self.lists);
        for (l, (cam, &i)) in self.model.cameras.iter().zip(positions).enumerate() {
            let list = &mut lists[l];
            list.clear();
            for &(j, c) in cam.moves_from(i) {
                list.push((c - reward * self.model.detection[j] * p[j], j, c));
            }
            list.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        }
        let mut rest = std::mem::take(&mut self.rest);
        let mut chosen = std::mem::take(&mut self.chosen);
        let mut pairs = std::mem::take(&mut self.pairs);
        self.classes.ordered_pairs(positions, &mut pairs);
        rest.resize(cameras + 1, 0.0);
        rest[cameras] = 0.0;
        for l in (0..cameras).rev() {
            rest[l] = rest[l + 1] + lists[l][0].0;
        }
        let mut best = cut;
        let dfs = LastStepDfs {
            model: self.model,
            lists: &lists,
            rest: &rest,
            pairs: &pairs,
            p,
            reward,
        };
        dfs.search(0, 0.0, 0.0, &mut chosen, &mut best);
        self.lists = lists;
        self.rest = rest;
        self.chosen = chosen;
        self.pairs = pairs;
        if best < cut {
            Outcome::exact(best)
        } else {
            self.stats.cut_off += 1;
            Outcome::at_least(cut)
        }
    }

    /// Counts one node and, every [`CHECK_EVERY`], asks the deadline.
    fn out_of_time(&mut self) -> bool {
        if !self.expired {
            // The first node asks too: an expired deadline stops the pass at once.
            if self.work % CHECK_EVERY == 0 && self.deadline.expired() {
                self.expired = true;
            }
            self.work += 1;
        }
        self.expired
    }

    /// V with `s` steps left, exact when below `cut` (garbage once [`Worker::expired`]).
    fn value(&mut self, p: &[f64], positions: &[usize], s: usize, cut: f64) -> Outcome {
        if s == 0 {
            return Outcome::exact(0.0);
        }
        if cut <= 0.0 {
            // Every value is >= 0.
            return Outcome::at_least(0.0);
        }
        if self.out_of_time() {
            return Outcome::exact(0.0);
        }
        match s {
            1 => self.last_step(p, positions, self.model.reward, cut),
            _ => self.interior(p, positions, s, cut),
        }
    }

    /// The bracket of (5.10) for one action: exact when below `limit`, else a lower bound at it.
    /// `next` receives the posterior.
    #[allow(clippy::too_many_arguments)]
    fn action_value(
        &mut self,
        p: &[f64],
        q: &[f64],
        action: &[usize],
        cost: f64,
        s: usize,
        limit: f64,
        next: &mut Vec<f64>,
    ) -> Outcome {
        let model = self.model;
        let c = caught(model, p, action);
        if c.pf == 0.0 {
            return Outcome::exact(cost);
        }
        let base = cost + c.pf * model.reward;
        let cut = if limit.is_finite() {
            let raw = (limit - base) / c.pf;
            raw + CUT_MARGIN * (1.0 + raw.abs())
        } else {
            f64::INFINITY
        };
        posterior_into(model, q, &c, next);
        let child = self.value(next, action, s - 1, cut);
        Outcome {
            value: base + c.pf * child.value,
            exact: child.exact,
        }
    }

    /// The memo key of a node.
    fn key(&mut self, p: &[f64], positions: &[usize], s: usize) -> Box<[u64]> {
        self.classes.canonical(positions, &mut self.canon);
        std::iter::once(s as u64)
            .chain(self.canon.iter().map(|&i| i as u64))
            .chain(p.iter().map(|x| x.to_bits()))
            .collect()
    }

    fn interior(&mut self, p: &[f64], positions: &[usize], s: usize, cut: f64) -> Outcome {
        let mut key = self.memo.is_some().then(|| self.key(p, positions, s));
        let mut floor = 0.0;
        if let (Some(memo), Some(k)) = (&self.memo, &key) {
            if let Some(&o) = memo.get(k) {
                if o.exact || o.value >= cut {
                    self.stats.memo_hits += 1;
                    return o;
                }
                floor = o.value;
            }
        }
        if let (Some(previous), Some(k)) = (self.previous, &mut key) {
            k[0] = (s - 1) as u64;
            if let Some(o) = previous.get(&**k) {
                floor = floor.max(o.value + self.last_step_floor(p, s));
            }
            k[0] = s as u64;
        }
        if floor >= cut {
            self.stats.floored += 1;
            let o = Outcome::at_least(floor);
            if let (Some(memo), Some(k)) = (&mut self.memo, key) {
                remember(memo, k, o);
            }
            return o;
        }
        let mut sc = std::mem::take(&mut self.scratch[s]);
        bound_actions(self, p, positions, s, cut, &mut sc);
        self.stats.interior_nodes += 1;
        self.stats.interior_by_steps_left[s.min(7)] += 1;
        self.stats.bounds += sc.bounded;
        sc.actions.sort_by(|a, b| a.0.total_cmp(&b.0));
        let cameras = positions.len();
        let mut best = f64::INFINITY;
        // The actions left out by `bound_actions` are at or above the cutoff.
        let mut lower = sc.above_cut;
        let NodeScratch {
            q,
            actions,
            flat,
            next,
            ..
        } = &mut sc;
        for &(bound, cost, at) in actions.iter() {
            let limit = best.min(cut);
            if bound >= limit {
                lower = lower.min(bound);
                break;
            }
            self.stats.expanded += 1;
            let o = self.action_value(p, q, &flat[at..at + cameras], cost, s, limit, next);
            if self.expired {
                break;
            }
            if o.exact {
                best = best.min(o.value);
            } else {
                lower = lower.min(o.value);
            }
        }
        self.scratch[s] = sc;
        if self.expired {
            return Outcome::exact(0.0);
        }
        // An action answered "at least" reached the limit of its time, min(best then, cut),
        // which is >= the final best: when best < cut it is the exact minimum.
        let o = if best < cut {
            Outcome::exact(best)
        } else {
            self.stats.cut_off += 1;
            self.stats.cut_off_by_steps_left[s.min(7)] += 1;
            Outcome::at_least(best.min(lower).max(floor))
        };
        if let (Some(memo), Some(k)) = (&mut self.memo, key) {
            remember(memo, k, o);
        }
        o
    }
}

/// The exact last step's depth-first search over cameras, each list sorted by its separable
/// term `c_l(i_l, j) - R d_j P_j`.
struct LastStepDfs<'a> {
    model: &'a ScanModel,
    lists: &'a [Vec<(f64, usize, f64)>],
    /// `rest[l]`: the smallest terms of cameras l.. summed.
    rest: &'a [f64],
    pairs: &'a [(usize, usize)],
    p: &'a [f64],
    reward: f64,
}

impl LastStepDfs<'_> {
    fn search(&self, l: usize, terms: f64, cost: f64, chosen: &mut [usize], best: &mut f64) {
        if l == self.lists.len() {
            let c = caught(self.model, self.p, chosen);
            *best = best.min(cost + c.pf * self.reward);
            return;
        }
        // A camera ordered after an interchangeable one on the same region moves to no region
        // below that one's (its swap has the same value).
        let floor = self
            .pairs
            .iter()
            .find(|&&(_, m)| m == l)
            .map_or(0, |&(k, _)| chosen[k]);
        for &(term, j, c) in &self.lists[l] {
            if self.reward + terms + term + self.rest[l + 1] >= *best {
                break;
            }
            if j < floor {
                continue;
            }
            chosen[l] = j;
            self.search(l + 1, terms + term, cost + c, chosen, best);
        }
    }
}

/// One receding-horizon step with the fast solver.
pub fn plan(
    model: &ScanModel,
    p: &[f64],
    positions: &[usize],
    settings: &SearchSettings,
) -> Result<Plan, PlanError> {
    plan_with_stats(model, p, positions, settings).map(|(plan, _)| plan)
}

/// [`plan`], with what the search did.
pub fn plan_with_stats(
    model: &ScanModel,
    p: &[f64],
    positions: &[usize],
    settings: &SearchSettings,
) -> Result<(Plan, SearchStats), PlanError> {
    check_inputs(model, p, positions)?;
    let classes = CameraClasses::for_search(model, settings.symmetry);
    let pass = Pass {
        model,
        classes: &classes,
        p,
        positions,
        settings,
        deadline: &NoDeadline,
        hint: None,
        previous: None,
    };
    let (answer, _) = pass.solve()?;
    answer.ok_or_else(|| no_move(positions))
}

/// The anytime step: solves N = 1 exactly, then N = 2, ... up to the model's horizon, each pass
/// trying the previous pass's answer first (its value is the first incumbent, so the pass
/// prunes from its first action on) and bounding its nodes from below by the previous pass's
/// values (`V_s >= V_(s-1)` plus what the last step must cost), and returns the answer of the
/// deepest pass that finished before `deadline` expired. A pass the deadline interrupts is
/// thrown away whole, so whenever the full horizon finishes the answer is exactly [`plan`]'s.
pub fn plan_anytime(
    model: &ScanModel,
    p: &[f64],
    positions: &[usize],
    settings: &SearchSettings,
    deadline: &dyn Deadline,
) -> Result<AnytimePlan, PlanError> {
    check_inputs(model, p, positions)?;
    let classes = CameraClasses::for_search(model, settings.symmetry);
    let mut best: Option<AnytimePlan> = None;
    let mut previous: Option<Memo> = None;
    for horizon in 1..=model.horizon {
        let shorter;
        let pass_model = if horizon == model.horizon {
            model
        } else {
            shorter = model
                .with_horizon(horizon)
                .map_err(|_| no_move(positions))?;
            &shorter
        };
        let pass = Pass {
            model: pass_model,
            classes: &classes,
            p,
            positions,
            settings,
            // N = 1 always finishes: there is always an answer.
            deadline: if horizon == 1 { &NoDeadline } else { deadline },
            hint: best.as_ref().map(|b| &b.plan.action),
            previous: previous.as_ref(),
        };
        let (answer, memo) = pass.solve()?;
        let Some((plan, stats)) = answer else {
            break;
        };
        previous = memo;
        let mut total = best.as_ref().map(|b| b.stats).unwrap_or_default();
        total.add(&stats);
        best = Some(AnytimePlan {
            plan,
            horizon,
            complete: horizon == model.horizon,
            stats: total,
        });
    }
    best.ok_or_else(|| no_move(positions))
}

fn no_move(positions: &[usize]) -> PlanError {
    PlanError::NoMove {
        camera: 0,
        region: positions.first().copied().unwrap_or(0),
    }
}

/// One pass of the search over the model's horizon.
struct Pass<'a> {
    model: &'a ScanModel,
    classes: &'a CameraClasses,
    p: &'a [f64],
    positions: &'a [usize],
    settings: &'a SearchSettings,
    deadline: &'a dyn Deadline,
    /// Tried first (a shorter horizon's answer): a good first incumbent.
    hint: Option<&'a JointAction>,
    /// The memo of the pass one step shorter.
    previous: Option<&'a Memo>,
}

/// A pass's answer (`None` when the deadline expired first) and its memo.
type PassResult = (Option<(Plan, SearchStats)>, Option<Memo>);

impl Pass<'_> {
    /// The plan, or `None` when the deadline expired first. Inputs are checked.
    fn solve(&self) -> Result<PassResult, PlanError> {
        let Pass {
            model,
            classes,
            p,
            positions,
            settings,
            deadline,
            hint,
            previous,
        } = *self;
        let n = model.horizon;
        if n == 1 {
            let mut pairs = Vec::new();
            classes.ordered_pairs(positions, &mut pairs);
            let mut candidates = Vec::new();
            for_each_joint_action(model, positions, |action, cost| {
                if CameraClasses::is_ordered(&pairs, action) {
                    let c = caught(model, p, action);
                    candidates.push((JointAction(action.to_vec()), cost + c.pf * model.reward));
                }
            });
            let stats = SearchStats {
                bounds: candidates.len() as u64,
                ..SearchStats::default()
            };
            return choose(&candidates)
                .map(|p| (Some((p, stats)), None))
                .ok_or_else(|| no_move(positions));
        }
        let mut first = Worker::new(model, classes, settings, deadline, previous);
        let mut root = NodeScratch::default();
        bound_actions(&mut first, p, positions, n, f64::INFINITY, &mut root);
        let cameras = positions.len();
        let NodeScratch {
            q, actions, flat, ..
        } = &mut root;
        let flat: &[usize] = flat;
        let action_at = move |at: usize| &flat[at..at + cameras];
        // Bound order, then lexicographic, so the serial schedule is fixed.
        actions.sort_by(|a, b| a.0.total_cmp(&b.0).then(action_at(a.2).cmp(action_at(b.2))));
        // The hint goes first; the rest stay in bound order, which is all the scan below needs.
        if let Some(hint) = hint {
            if let Some(k) = actions.iter().position(|a| action_at(a.2) == hint.0) {
                actions[..=k].rotate_right(1);
            }
        }
        let (actions, q) = (&*actions, &*q);
        // The first action (the hint, or the best bound) serially: its value is the incumbent
        // every worker starts from, so no thread wastes time on actions it would prune.
        let Some(&(_, cost0, at0)) = actions.first() else {
            return Err(no_move(positions));
        };
        let mut next = Vec::new();
        let v0 = first
            .action_value(p, q, action_at(at0), cost0, n, f64::INFINITY, &mut next)
            .value
            .max(0.0);
        if first.expired {
            return Ok((None, None));
        }
        // Values are >= 0, so their bit patterns order like the values: fetch_min on the bits.
        let incumbent = AtomicU64::new(v0.to_bits());
        let next_action = AtomicUsize::new(1);
        let expired = AtomicBool::new(false);
        let mut root_stats = SearchStats {
            bounds: actions.len() as u64,
            expanded: 1,
            ..SearchStats::default()
        };
        type Shared = (Vec<(JointAction, f64)>, SearchStats, Vec<Memo>);
        let results: Mutex<Shared> = Mutex::new((
            vec![(JointAction(action_at(at0).to_vec()), v0)],
            SearchStats::default(),
            Vec::new(),
        ));
        let work = |mut worker: Worker| {
            let mut mine = Vec::new();
            let mut next = Vec::new();
            let mut tried = 0;
            loop {
                if expired.load(Ordering::Relaxed) {
                    break;
                }
                let k = next_action.fetch_add(1, Ordering::Relaxed);
                let Some(&(bound, cost, at)) = actions.get(k) else {
                    break;
                };
                // The root keeps every action within the tie tolerance of the best.
                let limit = f64::from_bits(incumbent.load(Ordering::Relaxed)) + TIE_TOLERANCE;
                if bound > limit {
                    break;
                }
                tried += 1;
                let o = worker.action_value(p, q, action_at(at), cost, n, limit, &mut next);
                if worker.expired {
                    expired.store(true, Ordering::Relaxed);
                    break;
                }
                if o.exact {
                    let v = o.value.max(0.0);
                    incumbent.fetch_min(v.to_bits(), Ordering::Relaxed);
                    mine.push((JointAction(action_at(at).to_vec()), v));
                }
            }
            if let Ok(mut all) = results.lock() {
                all.1.expanded += tried;
                all.0.extend(mine);
                all.1.add(&worker.stats);
                if let Some(memo) = worker.memo.take() {
                    all.2.push(memo);
                }
            }
        };
        // Threads only when the root is big and enough first actions are still open.
        let open = actions[1..].partition_point(|a| a.0 <= v0 + TIE_TOLERANCE);
        let threads =
            if actions.len() < settings.parallel_min_actions || open < settings.parallel_min_open {
                1
            } else {
                settings.threads.max(1)
            };
        if threads == 1 {
            work(first);
        } else {
            std::thread::scope(|scope| {
                scope.spawn(|| work(first));
                for _ in 1..threads {
                    scope.spawn(|| work(Worker::new(model, classes, settings, deadline, previous)));
                }
            });
        }
        if expired.load(Ordering::Relaxed) {
            return Ok((None, None));
        }
        let (candidates, stats, memos) = results
            .into_inner()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        root_stats.add(&stats);
        let mut memos = memos.into_iter();
        let memo = memos.next().map(|mut all| {
            for other in memos {
                for (k, o) in other {
                    remember(&mut all, k, o);
                }
            }
            all
        });
        Ok((choose(&candidates).map(|p| (p, root_stats)), memo))
    }
}
