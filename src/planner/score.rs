//! A detection input richer than yes/no (the seed's chapter 8): the tracker's score s turned
//! into likelihoods for the Bayes update (5.4). Off unless the caller uses it; the DP still
//! plans with the yes/no model of (5.2), (5.3), whose expectation it can compute in closed form.
//!
//! Model: with no target in the inspected region the score is `N(absent_mean, absent_sd)`; with
//! the target there it is detected with probability d and then scores
//! `N(present_mean, present_sd)`, otherwise it scores like an empty region. So
//! `p(s | here) = d N1(s) + (1 - d) N0(s)` and `p(s | elsewhere) = N0(s)`, and the update is
//! [`Belief::observe_likelihood`]. As the two score distributions separate this tends to T_i
//! (low score) and to (5.7) (high score).
//!
//! It is an invariant of [`ScoreModel`] that both standard deviations are finite and > 0.

use super::belief::{Belief, BeliefError};
use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
#[error("score model: {0}")]
pub(crate) struct ScoreModelError(pub &'static str);

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreModel {
    present_mean: f64,
    present_sd: f64,
    absent_mean: f64,
    absent_sd: f64,
}

fn normal(x: f64, mean: f64, sd: f64) -> f64 {
    let z = (x - mean) / sd;
    (-0.5 * z * z).exp() / (sd * (2.0 * std::f64::consts::PI).sqrt())
}

impl ScoreModel {
    pub(crate) fn try_new(
        present_mean: f64,
        present_sd: f64,
        absent_mean: f64,
        absent_sd: f64,
    ) -> Result<Self, ScoreModelError> {
        if !(present_sd.is_finite() && present_sd > 0.0 && absent_sd.is_finite() && absent_sd > 0.0)
        {
            return Err(ScoreModelError(
                "standard deviations must be finite and > 0",
            ));
        }
        if !(present_mean.is_finite() && absent_mean.is_finite()) {
            return Err(ScoreModelError("means must be finite"));
        }
        Ok(ScoreModel {
            present_mean,
            present_sd,
            absent_mean,
            absent_sd,
        })
    }

    /// `(mean, sd)` of the score of a detected target (`true`) or of an empty region.
    pub(crate) fn distribution(&self, detected: bool) -> (f64, f64) {
        if detected {
            (self.present_mean, self.present_sd)
        } else {
            (self.absent_mean, self.absent_sd)
        }
    }

    /// `(p(s | target here), p(s | target elsewhere))` for detection rate `d`.
    pub(crate) fn likelihoods(&self, score: f64, d: f64) -> (f64, f64) {
        let absent = normal(score, self.absent_mean, self.absent_sd);
        let present = normal(score, self.present_mean, self.present_sd);
        (d * present + (1.0 - d) * absent, absent)
    }
}

impl Belief {
    /// Bayes (5.4) with the tracker's score for an inspection of `region`.
    pub(crate) fn observe_score(
        &mut self,
        region: usize,
        score: f64,
        d: f64,
        model: &ScoreModel,
    ) -> Result<(), BeliefError> {
        let (here, elsewhere) = model.likelihoods(score, d);
        self.observe_likelihood(region, here, elsewhere)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prior() -> Belief {
        Belief::try_new(vec![0.2, 0.3, 0.5], 3).unwrap()
    }

    #[test]
    fn well_separated_scores_tend_to_the_yes_no_updates() {
        let m = ScoreModel::try_new(0.9, 0.02, 0.1, 0.02).unwrap();
        let mut low = prior();
        low.observe_score(1, 0.1, 0.8, &m).unwrap();
        let mut t = prior();
        t.observe(1, 0.8, false).unwrap();
        for (a, b) in low.as_slice().iter().zip(t.as_slice()) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        let mut high = prior();
        high.observe_score(1, 0.9, 0.8, &m).unwrap();
        assert!(high.as_slice()[1] > 1.0 - 1e-9);
    }

    #[test]
    fn an_ambiguous_score_moves_the_belief_less_than_a_clear_one() {
        let m = ScoreModel::try_new(0.8, 0.15, 0.2, 0.15).unwrap();
        let mut mid = prior();
        mid.observe_score(1, 0.5, 0.9, &m).unwrap();
        let mut clear = prior();
        clear.observe_score(1, 0.8, 0.9, &m).unwrap();
        assert!(mid.as_slice()[1] < clear.as_slice()[1]);
        assert!((mid.as_slice().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(ScoreModel::try_new(0.8, 0.0, 0.2, 0.1).is_err());
    }
}
