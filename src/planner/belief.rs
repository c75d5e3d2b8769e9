//! The belief P_k = p(x_k | y_[1..k-1]) over regions 0..=M and its updates (5.1)-(5.7), (5.9).
//!
//! - Prediction (5.1): `P <- A P`.
//! - No detection in region i (after (5.5)): `T_i(P)_j = K P_j` for j != i and
//!   `T_i(P)_i = K (1 - d_i) P_i`. (5.5)'s K is the factor that makes the result sum to 1; for
//!   an exact P it is `1 / (1 - d_i P_i)`, the inverse of the probability of that
//!   no-detection. The code takes K from the actual sum, never from the closed form: with the
//!   closed form a rounding error e in the mass becomes e / P_f at the next step and grows
//!   geometrically (the belief of a daemon that scans for hours drifts to 0 or past 1).
//! - Detection in region i (5.7): P collapses onto i (false negatives only, (5.2), (5.3)).
//! - Several cameras (5.9): `P <- A T_j1(T_j2(... T_jC(P)))`; the probability P_f that every
//!   camera fails is the product of the successive normalisers. The T's are conditionings on
//!   observations that are independent given x, so they commute: this code applies them in
//!   ascending region order, which fixes the floating-point result whatever the cameras' order.
//!
//! It is an invariant of [`Belief`] that its entries are finite, non-negative and sum to 1
//! (within 1e-9 on entry; every update renormalises by the actual sum, so the mass stays within
//! a few ulps of 1 however many steps are taken).

use super::transition::TransitionMatrix;
use thiserror::Error;

/// Misuse of a belief.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum BeliefError {
    #[error("belief has {found} entries, expected M + 1 = {expected}")]
    WrongLength { expected: usize, found: usize },
    #[error("belief entry {region} = {value} is negative or not finite")]
    BadEntry { region: usize, value: f64 },
    #[error("belief sums to {0}, not 1")]
    NotNormalised(f64),
    #[error("region {region} is not in 1..={regions}")]
    NoSuchRegion { region: usize, regions: usize },
    #[error(
        "no detection in region {region} is impossible under the belief (P_i = {p}, d_i = {d}): \
         the model says the target was certainly there"
    )]
    ImpossibleObservation { region: usize, p: f64, d: f64 },
    #[error("likelihoods must be finite and >= 0, and not both 0 (got {here}, {elsewhere})")]
    BadLikelihood { here: f64, elsewhere: f64 },
}

/// Scales `p` so that it sums to 1 and returns the sum it had; a sum that is not positive and
/// finite leaves `p` as it is and returns 0.
fn normalise_in_place(p: &mut [f64]) -> f64 {
    let sum: f64 = p.iter().sum();
    if !(sum > 0.0 && sum.is_finite()) {
        return 0.0;
    }
    let inv = 1.0 / sum;
    p.iter_mut().for_each(|x| *x *= inv);
    sum
}

/// No-detection update T_i in place; returns the probability of that no-detection, the mass
/// left after removing what region i would have shown (`1 - d_i P_i` for a normalised P).
/// K of (5.5) is the inverse of that actual mass, so the result sums to 1 up to rounding
/// whatever small error the input carried. When the mass is 0 the observation is impossible
/// and `p` is left as it is.
pub(crate) fn no_detection_in_place(p: &mut [f64], i: usize, d: f64) -> f64 {
    if 1.0 - d * p[i] <= 0.0 {
        return 0.0;
    }
    let before = p[i];
    p[i] *= 1.0 - d;
    let mass = normalise_in_place(p);
    if mass == 0.0 {
        p[i] = before;
    }
    mass
}

/// (5.9) without the prediction: applies T for every region of `inspected` (any order, with
/// repeats) in ascending region order and returns P_f, the product of the normalisers.
pub(crate) fn joint_no_detection_in_place(
    p: &mut [f64],
    inspected: &[usize],
    detection: &[f64],
) -> f64 {
    let mut sorted = inspected.to_vec();
    sorted.sort_unstable();
    let mut pf = 1.0;
    for &i in &sorted {
        let k = no_detection_in_place(p, i, detection[i]);
        if k == 0.0 {
            return 0.0;
        }
        pf *= k;
    }
    pf
}

/// The belief over regions 0..=M.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    p: Vec<f64>,
}

impl Belief {
    /// Checks and wraps a distribution over regions 0..=M (`len = M + 1`).
    pub fn try_new(p: Vec<f64>, size: usize) -> Result<Self, BeliefError> {
        if p.len() != size {
            return Err(BeliefError::WrongLength {
                expected: size,
                found: p.len(),
            });
        }
        for (region, &value) in p.iter().enumerate() {
            if !value.is_finite() || value < 0.0 {
                return Err(BeliefError::BadEntry { region, value });
            }
        }
        let sum: f64 = p.iter().sum();
        if (sum - 1.0).abs() > 1e-9 {
            return Err(BeliefError::NotNormalised(sum));
        }
        Ok(Belief { p })
    }

    /// Everything on region `i` (5.7).
    pub(crate) fn certain(i: usize, size: usize) -> Self {
        let mut p = vec![0.0; size];
        p[i.min(size - 1)] = 1.0;
        Belief { p }
    }

    pub fn as_slice(&self) -> &[f64] {
        &self.p
    }

    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.p.len()
    }

    /// (5.1): `P <- A P`, renormalised by the actual sum so that A's rounding (its columns sum
    /// to 1 only up to rounding) cannot accumulate over days of steps.
    pub(crate) fn predict(&mut self, a: &TransitionMatrix) {
        let mut next = vec![0.0; self.p.len()];
        a.predict_into(&self.p, &mut next);
        if normalise_in_place(&mut next) > 0.0 {
            self.p = next;
        }
    }

    /// The sum of the entries (1 up to rounding).
    #[cfg(test)]
    pub(crate) fn mass(&self) -> f64 {
        self.p.iter().sum()
    }

    fn check_region(&self, region: usize) -> Result<(), BeliefError> {
        if region == 0 || region >= self.p.len() {
            return Err(BeliefError::NoSuchRegion {
                region,
                regions: self.p.len().saturating_sub(1),
            });
        }
        Ok(())
    }

    /// A camera inspected `region` with detection rate `d`: (5.7) on a detection, T_i
    /// otherwise. An impossible no-detection is an error and leaves the belief unchanged.
    pub(crate) fn observe(
        &mut self,
        region: usize,
        d: f64,
        detected: bool,
    ) -> Result<(), BeliefError> {
        self.check_region(region)?;
        if detected {
            *self = Belief::certain(region, self.p.len());
            return Ok(());
        }
        let p_i = self.p[region];
        if no_detection_in_place(&mut self.p, region, d) == 0.0 {
            return Err(BeliefError::ImpossibleObservation { region, p: p_i, d });
        }
        Ok(())
    }

    /// Bayes (5.4) with a likelihood instead of yes/no: `here` = p(score | target in region),
    /// `elsewhere` = p(score | target not in region). With `here = 1 - d`, `elsewhere = 1` this
    /// is T_i; with `here = d`, `elsewhere = 0` it is (5.7).
    pub(crate) fn observe_likelihood(
        &mut self,
        region: usize,
        here: f64,
        elsewhere: f64,
    ) -> Result<(), BeliefError> {
        self.check_region(region)?;
        if !(here.is_finite() && elsewhere.is_finite() && here >= 0.0 && elsewhere >= 0.0) {
            return Err(BeliefError::BadLikelihood { here, elsewhere });
        }
        let mut next: Vec<f64> = self
            .p
            .iter()
            .enumerate()
            .map(|(j, &x)| x * if j == region { here } else { elsewhere })
            .collect();
        // The evidence p(score) is the actual sum (not `here P_i + elsewhere (1 - P_i)`, which
        // would let a rounding error in the mass grow from step to step).
        if normalise_in_place(&mut next) == 0.0 {
            return Err(BeliefError::BadLikelihood { here, elsewhere });
        }
        self.p = next;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_detection_matches_the_formula_after_5_5() {
        let mut p = vec![0.1, 0.5, 0.4];
        let k = no_detection_in_place(&mut p, 1, 0.8);
        assert!((k - 0.6).abs() < 1e-15);
        assert!((p[0] - 0.1 / 0.6).abs() < 1e-15);
        assert!((p[1] - 0.2 * 0.5 / 0.6).abs() < 1e-15);
        assert!((p[2] - 0.4 / 0.6).abs() < 1e-15);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn joint_failure_is_the_product_of_normalisers_and_order_free() {
        let d = vec![0.0, 0.9, 0.5, 1.0];
        let p0 = vec![0.1, 0.3, 0.2, 0.4];
        let mut a = p0.clone();
        let mut b = p0.clone();
        let pa = joint_no_detection_in_place(&mut a, &[3, 1, 2], &d);
        let pb = joint_no_detection_in_place(&mut b, &[2, 3, 1], &d);
        assert_eq!(a, b);
        assert_eq!(pa, pb);
        // Distinct regions: P_f = 1 - sum d_j P_j.
        assert!((pa - (1.0 - 0.27 - 0.1 - 0.4)).abs() < 1e-15);
        // The same region twice: (1 - d)^2 of its mass survives.
        let mut c = p0.clone();
        let pc = joint_no_detection_in_place(&mut c, &[2, 2], &d);
        assert!((pc - (1.0 - 0.75 * 0.2)).abs() < 1e-15);
    }

    #[test]
    fn detection_collapses_and_impossible_no_detection_is_an_error() {
        let mut b = Belief::try_new(vec![0.0, 1.0, 0.0], 3).unwrap();
        assert!(matches!(
            b.observe(1, 1.0, false),
            Err(BeliefError::ImpossibleObservation { region: 1, .. })
        ));
        b.observe(2, 1.0, true).unwrap();
        assert_eq!(b.as_slice(), &[0.0, 0.0, 1.0]);
        assert!(b.observe(0, 1.0, false).is_err());
    }

    #[test]
    fn likelihood_update_generalises_both_outcomes() {
        let p0 = vec![0.1, 0.5, 0.4];
        let mut yes_no = Belief::try_new(p0.clone(), 3).unwrap();
        yes_no.observe(1, 0.7, false).unwrap();
        let mut lik = Belief::try_new(p0, 3).unwrap();
        lik.observe_likelihood(1, 0.3, 1.0).unwrap();
        for (a, b) in yes_no.as_slice().iter().zip(lik.as_slice()) {
            assert!((a - b).abs() < 1e-15);
        }
    }

    /// The belief after `steps` no-detection steps of (5.9) then (5.1), each camera moving to a
    /// reachable region drawn from a seeded stream; asserts the mass after every step. A
    /// no-detection the model calls impossible is a detection there (5.7), as on the head.
    fn run_without_detection(
        model: &crate::planner::ScanModel,
        mut belief: Belief,
        steps: usize,
        seed: u64,
    ) -> Belief {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut positions = model.start_positions();
        let mut worst: f64 = 0.0;
        for step in 0..steps {
            for (cam, pos) in model.cameras.iter().zip(positions.iter_mut()) {
                let moves = cam.moves_from(*pos);
                *pos = moves[rng.random_range(0..moves.len())].0;
                if belief.observe(*pos, model.detection[*pos], false).is_err() {
                    belief = Belief::certain(*pos, belief.len());
                }
            }
            belief.predict(&model.transition);
            let error = (belief.mass() - 1.0).abs();
            worst = worst.max(error);
            assert!(
                error < 1e-12,
                "step {step}: the belief sums to {}",
                belief.mass()
            );
        }
        assert!(worst < 1e-12);
        belief
    }

    fn shipped_scenarios() -> Vec<std::path::PathBuf> {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("scan_") && n.ends_with(".toml"))
            })
            .collect();
        files.sort();
        files
    }

    #[test]
    fn a_million_steps_keep_every_shipped_belief_a_probability() {
        let files = shipped_scenarios();
        assert!(files.len() >= 5, "{files:?}");
        for file in files {
            let scenario = crate::planner::Scenario::from_file(&file).unwrap();
            let start = scenario.initial_belief.belief(&scenario.model).unwrap();
            let end = run_without_detection(&scenario.model, start, 1_000_000, 7);
            assert!(end.as_slice().iter().all(|x| x.is_finite() && *x >= 0.0));
        }
    }

    /// The issue's two-region case: with the closed-form normaliser the mass grew until `plan`
    /// refused a no-detection with P_i = 1.73 within 60 steps.
    const GROWING_MASS: &str = r#"
reward = 10.0
horizon = 1
detection = 1.0
initial_belief = "uniform"
[regions]
ring = 2
[transition]
matrix = [[0.5,0.1,0.1],[0.25,0.9,0.0],[0.25,0.0,0.9]]
[[camera]]
name = "only"
reachable = [1,2]
start = 1
cost = { kind = "matrix", matrix = [[inf,inf,inf],[inf,1.0,1.0],[inf,1.0,1.0]] }
"#;

    #[test]
    fn the_planner_keeps_planning_where_the_closed_form_grew_the_mass() {
        let scenario = crate::planner::Scenario::from_toml(GROWING_MASS).unwrap();
        let planner = crate::planner::Planner::from_scenario(&scenario);
        let mut belief = scenario.initial_belief.belief(&scenario.model).unwrap();
        let mut positions = scenario.model.start_positions();
        for step in 0..10_000 {
            let plan = planner.plan(&belief, &positions).unwrap();
            planner
                .advance_without_detection(&mut belief, &plan.action)
                .unwrap_or_else(|e| panic!("step {step}: {e}"));
            positions = plan.action.0.clone();
            assert!((belief.mass() - 1.0).abs() < 1e-12, "step {step}");
        }
    }

    #[test]
    fn a_belief_off_by_rounding_comes_back_to_one() {
        let mut p = vec![0.1, 0.5, 0.4 + 1e-10];
        let mass = no_detection_in_place(&mut p, 1, 0.8);
        assert!((mass - (1.0 + 1e-10 - 0.4)).abs() < 1e-15);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        let mut b = Belief {
            p: vec![0.3, 0.3, 0.4 + 1e-10],
        };
        b.observe_likelihood(2, 0.5, 1.0).unwrap();
        assert!((b.mass() - 1.0).abs() < 1e-15);
    }

    mod random_matrices {
        use super::*;
        use crate::planner::{Camera, CostKind, Regions, ScanModel};
        use proptest::prelude::*;

        /// A random column-stochastic A over a ring of `m` regions, random d_i, one camera
        /// that reaches every region.
        fn model(m: usize, raw: &[f64], detection: &[f64]) -> ScanModel {
            let size = m + 1;
            let mut rows = vec![vec![0.0; size]; size];
            for j in 0..size {
                let column = &raw[j * size..(j + 1) * size];
                let total: f64 = column.iter().sum();
                for i in 0..size {
                    rows[i][j] = column[i] / total;
                }
            }
            let transition = TransitionMatrix::try_new(m, rows).unwrap();
            let regions = Regions::ring(m).unwrap();
            let reachable: Vec<usize> = (1..=m).collect();
            let camera =
                Camera::try_new("any", &regions, &reachable, 1, &CostKind::QuadraticSteps).unwrap();
            ScanModel::try_new(regions, transition, &detection[..m], vec![camera], 10.0, 1).unwrap()
        }

        proptest! {
            #![proptest_config(ProptestConfig { cases: 6, ..ProptestConfig::default() })]
            #[test]
            fn a_million_steps_on_a_random_matrix_keep_the_sum_at_one(
                m in 2usize..7,
                raw in proptest::collection::vec(0.01f64..1.0, 64),
                detection in proptest::collection::vec(0.05f64..1.0, 8),
                seed in any::<u64>(),
            ) {
                let model = model(m, &raw, &detection);
                let uniform = Belief { p: vec![1.0 / (m + 1) as f64; m + 1] };
                run_without_detection(&model, uniform, 1_000_000, seed);
            }
        }
    }
}
