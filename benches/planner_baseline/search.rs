//! The fast solver as it was at commit b06f60e (before issue 16's speed work), kept verbatim
//! but for its imports so that `benches/planner_step.rs` measures the baseline and the current
//! solver in the same run.
#![allow(dead_code)]

//! The fast exact solver of (5.8) / (5.10). Same answer as [`super::exhaustive`] (property
//! tests), far fewer nodes: on the four-camera case from its start, 28,160 joint actions bounded
//! and 115 last steps solved, against 16.8 million joint actions for the plain recursion.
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
//! - **Memoisation** of interior values by (steps left, positions, bits of the belief). It is
//!   exact but, on the seed's cases, finds nothing: equal states come only from equal
//!   histories there (see [`SearchStats::memo_hits`]).
//! - **Both cores.** The first action (best bound) is solved serially to seed the incumbent,
//!   then the others are handed out in bound order to worker threads sharing it; pruning is
//!   exact, so the answer does not depend on the schedule. The stage after the first is usually
//!   small, so the gain is small (`benches/planner_step.rs`, 1 against 2 threads).
//!
//! Ties: the root keeps every action whose bound is within [`TIE_TOLERANCE`] of the incumbent
//! and applies [`choose`], the same rule as the oracle.

use chameleon::planner::joint::{
    JointAction, Plan, PlanError, TIE_TOLERANCE, check_inputs, choose, for_each_joint_action,
};
use chameleon::planner::model::ScanModel;
use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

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
}

impl Default for SearchSettings {
    fn default() -> Self {
        SearchSettings {
            threads: 2,
            memoise: true,
            parallel_min_actions: 128,
            parallel_min_open: 8,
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
    pub interior_nodes: u64,
    /// Joint actions bounded.
    pub bounds: u64,
    /// Joint actions whose subtree was searched (the rest were pruned).
    pub expanded: u64,
    /// Last-step searches (each exact over all joint actions).
    pub last_steps: u64,
    /// Interior values found in the memo.
    pub memo_hits: u64,
}

impl SearchStats {
    fn add(&mut self, o: &SearchStats) {
        self.interior_nodes += o.interior_nodes;
        self.bounds += o.bounds;
        self.expanded += o.expanded;
        self.last_steps += o.last_steps;
        self.memo_hits += o.memo_hits;
    }
}

/// The inspected multiset of a joint action: distinct regions with `delta_j` (the mass caught).
struct Caught {
    regions: Vec<(usize, f64)>,
    pf: f64,
}

fn caught(model: &ScanModel, p: &[f64], action: &[usize]) -> Caught {
    let mut sorted = action.to_vec();
    sorted.sort_unstable();
    let mut regions: Vec<(usize, f64)> = Vec::with_capacity(sorted.len());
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

/// The whole `A T(P)`.
fn posterior(model: &ScanModel, q: &[f64], c: &Caught) -> Vec<f64> {
    let mut out = q.to_vec();
    for &(i, delta) in &c.regions {
        for &(j, a) in model.transition.column(i) {
            out[j] -= delta * a;
        }
    }
    let inv = 1.0 / c.pf;
    out.iter_mut().for_each(|x| *x = (*x * inv).max(0.0));
    out
}

/// Memo key: steps left, positions, the belief's bits.
type MemoKey = (usize, Vec<usize>, Vec<u64>);

/// A joint action with its admissible bound and its immediate cost.
type Bounded = (f64, f64, Vec<usize>);

struct Worker<'m> {
    model: &'m ScanModel,
    /// L: lower bound of V_s for s >= 1, the cheapest move of every camera.
    cheapest_step: f64,
    memo: Option<HashMap<MemoKey, f64>>,
    /// Regions some camera can inspect, ascending.
    inspectable: Vec<usize>,
    /// Scratch for the last-step search: per camera (term, region, cost), sorted by term.
    lists: Vec<Vec<(f64, usize, f64)>>,
    stats: SearchStats,
}

impl<'m> Worker<'m> {
    fn new(model: &'m ScanModel, settings: &SearchSettings) -> Self {
        Worker {
            model,
            cheapest_step: model.cameras.iter().map(|c| c.cheapest_move()).sum(),
            memo: settings.memoise.then(HashMap::new),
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
            lists: vec![Vec::new(); model.cameras.len()],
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

    /// Lower bound of `R * sum_(t=2..s) Pr(not found by step t)` from belief `p` with `s` steps
    /// left, whatever the policy: step t can catch at most `m_t`, the C largest `d_j` times the
    /// unconditional prediction `(A^(t-1) p)_j` over the inspectable regions, so
    /// `Pr(not found by t) >= 1 - m_1 - ... - m_t`.
    fn later_failures(&self, p: &[f64], s: usize) -> f64 {
        let model = self.model;
        let mut current = p.to_vec();
        let mut next = vec![0.0; p.len()];
        let mut caught_so_far = 0.0;
        let mut total = 0.0;
        for t in 1..=s {
            if t > 1 {
                model.transition.predict_into(&current, &mut next);
                std::mem::swap(&mut current, &mut next);
            }
            caught_so_far += self.best_catch(&current);
            if t >= 2 {
                let survive = 1.0 - caught_so_far;
                if survive <= 0.0 {
                    break;
                }
                total += model.reward * survive;
            }
        }
        total
    }

    /// An upper bound of what one step of C cameras can catch: the C largest marginal gains
    /// over the regions some camera can inspect, where the k-th camera on region j adds
    /// `d_j (1 - d_j)^(k-1) p_j` (5.9 with repeats: two cameras on one region catch
    /// `(1 - (1 - d_j)^2) p_j`, more than `d_j p_j`). The gains fall with k, so the C largest
    /// bound every multiset of C regions, whichever cameras reach them.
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
        top.iter().sum::<f64>() * (self.model.cameras.len() as f64 / c as f64)
    }

    /// Exact `min_b [sum_l c_l(i_l, b_l) + P_f(b) reward]` (the last step of the horizon).
    fn last_step(&mut self, p: &[f64], positions: &[usize], reward: f64) -> f64 {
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
        let mut rest = vec![0.0; cameras + 1];
        for l in (0..cameras).rev() {
            rest[l] = rest[l + 1] + lists[l][0].0;
        }
        let mut chosen = vec![0usize; cameras];
        let mut best = f64::INFINITY;
        self.last_step_dfs(
            &lists,
            &rest,
            p,
            reward,
            0,
            0.0,
            0.0,
            &mut chosen,
            &mut best,
        );
        self.lists = lists;
        best
    }

    #[allow(clippy::too_many_arguments)]
    fn last_step_dfs(
        &self,
        lists: &[Vec<(f64, usize, f64)>],
        rest: &[f64],
        p: &[f64],
        reward: f64,
        l: usize,
        terms: f64,
        cost: f64,
        chosen: &mut [usize],
        best: &mut f64,
    ) {
        if l == lists.len() {
            let c = caught(self.model, p, chosen);
            *best = best.min(cost + c.pf * reward);
            return;
        }
        for &(term, j, c) in &lists[l] {
            if reward + terms + term + rest[l + 1] >= *best {
                break;
            }
            chosen[l] = j;
            self.last_step_dfs(
                lists,
                rest,
                p,
                reward,
                l + 1,
                terms + term,
                cost + c,
                chosen,
                best,
            );
        }
    }

    /// V with `s` steps left.
    fn value(&mut self, p: &[f64], positions: &[usize], s: usize) -> f64 {
        match s {
            0 => 0.0,
            1 => self.last_step(p, positions, self.model.reward),
            _ => self.interior(p, positions, s),
        }
    }

    /// Bounds of every joint action from `(p, positions)` with `s` steps left: (bound, cost,
    /// action). Also returns A P.
    fn bounded_actions(
        &self,
        p: &[f64],
        positions: &[usize],
        s: usize,
    ) -> (Vec<Bounded>, Vec<f64>) {
        let model = self.model;
        let mut q = vec![0.0; p.len()];
        model.transition.predict_into(p, &mut q);
        let reward_next = model.reward + self.beyond(s - 2);
        let mut out = Vec::new();
        for_each_joint_action(model, positions, |action, cost| {
            let c = caught(model, p, action);
            let bound = if c.pf == 0.0 {
                cost
            } else {
                let next =
                    self.separable_bound(action, reward_next, |j| posterior_at(model, &q, &c, j));
                let later = if s >= 3 {
                    self.later_failures(&posterior(model, &q, &c), s - 1)
                } else {
                    0.0
                };
                cost + c.pf * (model.reward + next.max(0.0) + later)
            };
            out.push((bound, cost, action.to_vec()));
        });
        (out, q)
    }

    /// The exact bracket of (5.10) for one action.
    fn action_value(&mut self, p: &[f64], q: &[f64], action: &[usize], cost: f64, s: usize) -> f64 {
        let c = caught(self.model, p, action);
        if c.pf == 0.0 {
            return cost;
        }
        let next = posterior(self.model, q, &c);
        cost + c.pf * self.model.reward + c.pf * self.value(&next, action, s - 1)
    }

    fn interior(&mut self, p: &[f64], positions: &[usize], s: usize) -> f64 {
        let key = self.memo.as_ref().map(|_| {
            (
                s,
                positions.to_vec(),
                p.iter().map(|x| x.to_bits()).collect::<Vec<u64>>(),
            )
        });
        if let (Some(memo), Some(k)) = (&self.memo, &key) {
            if let Some(&v) = memo.get(k) {
                self.stats.memo_hits += 1;
                return v;
            }
        }
        let (mut actions, q) = self.bounded_actions(p, positions, s);
        self.stats.interior_nodes += 1;
        self.stats.bounds += actions.len() as u64;
        actions.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut best = f64::INFINITY;
        for (bound, cost, action) in &actions {
            if *bound >= best {
                break;
            }
            self.stats.expanded += 1;
            let v = self.action_value(p, &q, action, *cost, s);
            best = best.min(v);
        }
        if let (Some(memo), Some(k)) = (&mut self.memo, key) {
            memo.insert(k, best);
        }
        best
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
    let no_move = PlanError::NoMove {
        camera: 0,
        region: positions.first().copied().unwrap_or(0),
    };
    let n = model.horizon;
    if n == 1 {
        let mut candidates = Vec::new();
        for_each_joint_action(model, positions, |action, cost| {
            let c = caught(model, p, action);
            candidates.push((JointAction(action.to_vec()), cost + c.pf * model.reward));
        });
        let stats = SearchStats {
            bounds: candidates.len() as u64,
            ..SearchStats::default()
        };
        return choose(&candidates).map(|p| (p, stats)).ok_or(no_move);
    }
    let probe = Worker::new(model, settings);
    let (mut actions, q) = probe.bounded_actions(p, positions, n);
    // Bound order, then lexicographic, so the serial schedule is fixed.
    actions.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)));
    // Values are >= 0, so their bit patterns order like the values: fetch_min on the bits.
    // The first action (best bound) serially: its value is the incumbent every worker starts
    // from, so no thread wastes time on actions it would prune.
    let mut first = Worker::new(model, settings);
    let Some((_, cost0, action0)) = actions.first() else {
        return Err(no_move);
    };
    let v0 = first.action_value(p, &q, action0, *cost0, n).max(0.0);
    // Values are >= 0, so their bit patterns order like the values: fetch_min on the bits.
    let incumbent = AtomicU64::new(v0.to_bits());
    let next = AtomicUsize::new(1);
    let mut root_stats = SearchStats {
        bounds: actions.len() as u64,
        expanded: 1,
        ..SearchStats::default()
    };
    let results: Mutex<(Vec<(JointAction, f64)>, SearchStats)> = Mutex::new((
        vec![(JointAction(action0.clone()), v0)],
        SearchStats::default(),
    ));
    let work = |mut worker: Worker| {
        let mut mine = Vec::new();
        loop {
            let k = next.fetch_add(1, Ordering::Relaxed);
            let Some((bound, cost, action)) = actions.get(k) else {
                break;
            };
            if *bound > f64::from_bits(incumbent.load(Ordering::Relaxed)) + TIE_TOLERANCE {
                break;
            }
            let v = worker.action_value(p, &q, action, *cost, n).max(0.0);
            incumbent.fetch_min(v.to_bits(), Ordering::Relaxed);
            mine.push((JointAction(action.clone()), v));
        }
        if let Ok(mut all) = results.lock() {
            all.1.expanded += mine.len() as u64;
            all.0.extend(mine);
            all.1.add(&worker.stats);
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
                scope.spawn(|| work(Worker::new(model, settings)));
            }
        });
    }
    let (candidates, stats) = results
        .into_inner()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    root_stats.add(&stats);
    choose(&candidates).map(|p| (p, root_stats)).ok_or(no_move)
}
