//! Scanning planner: regions, the Markov target model, Bayesian updates and the dynamic
//! programming of chapter 5 (environment visual scanning), for any number of cameras.
//!
//! # The model, in the thesis' notation
//! M regions plus region 0, "outside the detection range". The target moves by a Markov chain,
//! `a_ij = p(x_{k+1} = i | x_k = j)` (columns sum to 1), and the belief P_k is predicted by
//! `P <- A P` (5.1). Inspecting region i detects a target there with probability d_i, never one
//! elsewhere (5.2, 5.3). A no-detection applies T_i (after 5.5), a detection collapses P onto i
//! (5.7). With C cameras inspecting (j_1..j_C), `P_{k+1} = A T_j1(...T_jC(P_k))` (5.9), and P_f,
//! the probability that all fail, is the product of the normalisers. Camera l pays
//! `c_l(i, j)` (infinite where it cannot go) to move from i to j and scan j; every failed step
//! costs R. The value over the horizon N is (5.10):
//!
//! `V_n(P, i_1..i_C) = min_{j_1..j_C} [ sum_l c_l(i_l, j_l) + P_f R + P_f V_{n+1}(A T(P), j) ]`,
//! `V_{n+N} = 0`, solved afresh at every step (receding horizon); (5.8) is the case C = 1.
//! Joint actions whose values differ by less than 1e-12 are ties, broken to the
//! lexicographically smallest (j_1, ..., j_C).
//!
//! # Modules
//! - [`regions`]: ring and pan/tilt grid, centre directions.
//! - [`transition`]: A, explicit or from parameters, validated.
//! - [`model`]: detection rates, cameras and their costs, R, N.
//! - [`belief`]: the updates (5.1)-(5.7), (5.9).
//! - [`exhaustive`]: the plain recursion, the oracle; [`search`]: the fast exact solver.
//! - [`scenario`]: TOML scenario files; [`simulate`]: the scanning loop; [`summary`]: the
//!   figures of section 7.2; [`baselines`]: sweep and random scanners; [`plot`]: SVG;
//!   [`cli`]: `chameleon plan`; [`quality`]: mean steps to detection against the baselines.
//! - [`pattern_sweep`]: the seed's patterns against R and N (`docs/planner.md`).
//! - [`dp_scan`]: this planner driving the head's sides; [`region_sweep`]: the raster scan
//!   baseline; [`task`]: the planner's task shell in the daemon.
//! - Off by default (chapter 8): [`score`], a likelihood from the tracker's score instead of
//!   yes/no; [`learning`], A learned online from the filtered beliefs.
//!
//! # For the daemon's planner task
//! ```no_run
//! use chameleon::planner::{Observation, Planner, Scenario};
//! # fn main() -> anyhow::Result<()> {
//! let scenario = Scenario::from_file("config/scan_1d_two_cameras.toml".as_ref())?;
//! let planner = Planner::from_scenario(&scenario);
//! let mut belief = planner.initial_belief(&scenario.initial_belief)?;
//! let mut positions = planner.model().start_positions();
//! let plan = planner.plan(&belief, &positions)?; // send plan.action.0[l] to camera l
//! // Each camera answers detected or not (or a score); apply every answer, then predict:
//! for &region in &plan.action.0 {
//!     planner.observe(&mut belief, region, Observation::NotDetected)?;
//! }
//! planner.predict(&mut belief); // next step's prior (5.1)
//! positions = plan.action.0.clone();
//! // While camera 0 tracks, keep camera 1 scanning: `planner.plan_for(&belief, &positions, &[1])`.
//! // When tracking loses a target last seen in region r, restart from
//! // `Belief::certain(r, planner.model().size())` followed by `planner.predict`.
//! # let _ = positions; Ok(()) }
//! ```

pub(crate) mod baselines;
pub(crate) mod belief;
pub mod cli;
pub(crate) mod dp_scan;
pub mod exhaustive;
pub mod joint;
pub(crate) mod learning;
pub mod model;
pub mod pattern_sweep;
pub(crate) mod plot;
pub mod quality;
pub(crate) mod region_sweep;
pub(crate) mod regions;
pub(crate) mod scenario;
pub(crate) mod score;
pub mod search;
pub mod simulate;
pub mod summary;
pub(crate) mod symmetry;
pub(crate) mod task;
pub(crate) mod transition;

pub use belief::{Belief, BeliefError};
pub(crate) use joint::{JointAction, Plan, PlanError};
pub use model::{Camera, CostKind, ModelError, ScanModel};
pub use regions::{Direction, Regions};
pub use scenario::{InitialBelief, Scenario, ScenarioError};
pub use search::{AnytimePlan, CheckBudget, Deadline, NoDeadline, SearchSettings};
pub use transition::{TransitionError, TransitionMatrix, TransitionParams};

/// What a camera side reports after inspecting its region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Observation {
    Detected,
    NotDetected,
    /// The tracker's score, turned into a likelihood by the planner's [`score::ScoreModel`]
    /// when it has one; without one (as the planner is built) a score counts as not
    /// detected.
    Score(f64),
}

/// The planner the daemon holds: a validated model and the fast solver's settings.
#[derive(Debug, Clone)]
pub struct Planner {
    model: ScanModel,
    settings: SearchSettings,
    score: Option<score::ScoreModel>,
}

impl Planner {
    pub fn new(model: ScanModel) -> Self {
        Self::with_settings(model, SearchSettings::default())
    }

    /// The planner of a loaded scenario.
    pub fn from_scenario(scenario: &Scenario) -> Self {
        Self::new(scenario.model.clone())
    }

    pub fn with_settings(model: ScanModel, settings: SearchSettings) -> Self {
        Planner {
            model,
            settings,
            score: None,
        }
    }

    /// Bayes update for one camera's report on `region`: (5.7), T_i (after 5.5), or the score
    /// likelihood. Apply every camera's report, then [`Planner::predict`].
    pub fn observe(
        &self,
        belief: &mut Belief,
        region: usize,
        observation: Observation,
    ) -> Result<(), BeliefError> {
        let d = self.model.detection.get(region).copied().unwrap_or(0.0);
        match observation {
            Observation::Detected => belief.observe(region, d, true),
            Observation::NotDetected => belief.observe(region, d, false),
            Observation::Score(s) => match &self.score {
                Some(m) => belief.observe_score(region, s, d, m),
                // No score model configured: a score is no information beyond "not detected".
                None => belief.observe(region, d, false),
            },
        }
    }

    /// Plans with another A from now on (online learning); ignored if its size differs.
    pub(crate) fn set_transition(&mut self, transition: &TransitionMatrix) {
        if transition.size() == self.model.transition.size() {
            self.model.transition = transition.clone();
        }
    }

    /// (5.1): the prior of the next step.
    pub fn predict(&self, belief: &mut Belief) {
        belief.predict(&self.model.transition);
    }

    pub fn model(&self) -> &ScanModel {
        &self.model
    }

    /// The belief to start from.
    pub fn initial_belief(&self, initial: &InitialBelief) -> Result<Belief, BeliefError> {
        initial.belief(&self.model)
    }

    /// The best joint action for this step (fast exact solver).
    pub fn plan(&self, belief: &Belief, positions: &[usize]) -> Result<Plan, PlanError> {
        search::plan(&self.model, belief.as_slice(), positions, &self.settings)
    }

    /// Plans for the cameras `active` only (indices into the model's cameras), the others being
    /// busy tracking: `positions` holds every camera's region, the action one region per
    /// active camera, in the order of `active`. The belief update after the step takes only
    /// the active cameras' reports (plus the tracker's, if it reports one).
    pub fn plan_for(
        &self,
        belief: &Belief,
        positions: &[usize],
        active: &[usize],
    ) -> Result<Plan, PlanError> {
        let (model, sub_positions) = self.active_model(positions, active)?;
        search::plan(&model, belief.as_slice(), &sub_positions, &self.settings)
    }

    /// [`Planner::plan_for`] under a deadline: the anytime search, deepening
    /// until `deadline` says stop.
    pub(crate) fn plan_for_within(
        &self,
        belief: &Belief,
        positions: &[usize],
        active: &[usize],
        deadline: &dyn Deadline,
    ) -> Result<AnytimePlan, PlanError> {
        let (model, sub_positions) = self.active_model(positions, active)?;
        search::plan_anytime(
            &model,
            belief.as_slice(),
            &sub_positions,
            &self.settings,
            deadline,
        )
    }

    /// The model of the cameras `active` and their positions.
    fn active_model(
        &self,
        positions: &[usize],
        active: &[usize],
    ) -> Result<(ScanModel, Vec<usize>), PlanError> {
        if positions.len() != self.model.cameras.len() {
            return Err(PlanError::PositionCount {
                expected: self.model.cameras.len(),
                found: positions.len(),
            });
        }
        let mut distinct = active.to_vec();
        distinct.sort_unstable();
        distinct.dedup();
        let model = self
            .model
            .with_cameras(active)
            .filter(|_| distinct.len() == active.len())
            .ok_or_else(|| PlanError::BadActiveCameras {
                active: active.to_vec(),
                cameras: self.model.cameras.len(),
            })?;
        let sub_positions: Vec<usize> = active.iter().map(|&l| positions[l]).collect();
        Ok((model, sub_positions))
    }

    /// The same answer by plain exhaustive recursion (slow; the oracle).
    pub fn plan_exhaustive(&self, belief: &Belief, positions: &[usize]) -> Result<Plan, PlanError> {
        exhaustive::plan(&self.model, belief.as_slice(), positions)
    }

    /// After a step in which no camera detected the target: (5.9) then (5.1).
    pub fn advance_without_detection(
        &self,
        belief: &mut Belief,
        action: &JointAction,
    ) -> Result<(), BeliefError> {
        let mut sorted = action.0.clone();
        sorted.sort_unstable();
        for &region in &sorted {
            belief.observe(region, self.model.detection[region], false)?;
        }
        belief.predict(&self.model.transition);
        Ok(())
    }
}
