//! Learning A online from what the scanning observes (the seed's chapter 8). Off unless the
//! caller uses it: the planner keeps the configured A until it is handed a learned one.
//!
//! A Dirichlet prior per column: `counts_ij = strength * a_ij` from the configured A. After
//! every step the expected transition counts are added, with the one-lag smoother
//! `xi_ij = f_k(j) a_ij f_(k+1)(i) / (A f_k)(i)`, where f_k is the belief after the observations
//! of step k (before the prediction) and f_(k+1) the one after step k+1's observations. The
//! learned A is the posterior mean `counts_ij / sum_i counts_ij`: with certain observations
//! (a detection at j, then one at i) `xi` is 1 on (i, j) and this is plain counting.
//!
//! It is an invariant that every column of counts is positive (the prior strength is > 0), so
//! the learned A is always a valid column-stochastic matrix.

use super::transition::{TransitionError, TransitionMatrix};

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TransitionLearner {
    size: usize,
    /// Row-major counts.
    counts: Vec<f64>,
    /// The A the smoother uses (the prior's, until [`TransitionLearner::refresh`]).
    current: TransitionMatrix,
}

impl TransitionLearner {
    /// `strength` > 0 is the weight of the prior, in pseudo-transitions per column.
    pub(crate) fn new(prior: &TransitionMatrix, strength: f64) -> Result<Self, TransitionError> {
        if !(strength.is_finite() && strength > 0.0) {
            return Err(TransitionError::ParameterOutOfRange {
                name: "learning.prior_strength",
                value: strength,
            });
        }
        let size = prior.size();
        let mut counts = vec![0.0; size * size];
        for i in 0..size {
            for j in 0..size {
                counts[i * size + j] = strength * prior.get(i, j);
            }
        }
        Ok(TransitionLearner {
            size,
            counts,
            current: prior.clone(),
        })
    }

    /// Adds the expected transitions between two consecutive filtered beliefs.
    pub(crate) fn observe(&mut self, before: &[f64], after: &[f64]) {
        let n = self.size;
        if before.len() != n || after.len() != n {
            return;
        }
        let mut predicted = vec![0.0; n];
        self.current.predict_into(before, &mut predicted);
        for i in 0..n {
            if predicted[i] <= 0.0 || after[i] <= 0.0 {
                continue;
            }
            let w = after[i] / predicted[i];
            for (j, &b) in before.iter().enumerate() {
                self.counts[i * n + j] += b * self.current.get(i, j) * w;
            }
        }
    }

    /// The posterior-mean A.
    pub(crate) fn learned(&self) -> Result<TransitionMatrix, TransitionError> {
        let n = self.size;
        let mut rows = vec![vec![0.0; n]; n];
        for j in 0..n {
            let total: f64 = (0..n).map(|i| self.counts[i * n + j]).sum();
            for (i, row) in rows.iter_mut().enumerate() {
                row[j] = self.counts[i * n + j] / total;
            }
        }
        TransitionMatrix::try_new(n - 1, rows)
    }

    /// Uses the learned A in the smoother from now on.
    pub(crate) fn refresh(&mut self) -> Result<(), TransitionError> {
        self.current = self.learned()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prior() -> TransitionMatrix {
        TransitionMatrix::try_new(
            2,
            vec![
                vec![0.8, 0.1, 0.1],
                vec![0.1, 0.8, 0.1],
                vec![0.1, 0.1, 0.8],
            ],
        )
        .unwrap()
    }

    #[test]
    fn without_data_the_learned_matrix_is_the_prior() {
        let l = TransitionLearner::new(&prior(), 10.0).unwrap();
        assert_eq!(l.learned().unwrap().rows(), prior().rows());
        assert!(TransitionLearner::new(&prior(), 0.0).is_err());
    }

    #[test]
    fn certain_observations_are_counted() {
        let mut l = TransitionLearner::new(&prior(), 10.0).unwrap();
        // The target is seen in 1 and then in 2, 30 times.
        for _ in 0..30 {
            l.observe(&[0.0, 1.0, 0.0], &[0.0, 0.0, 1.0]);
        }
        let a = l.learned().unwrap();
        // Column 1: prior counts (1, 8, 1) plus 30 on row 2, over 40.
        assert!((a.get(2, 1) - 31.0 / 40.0).abs() < 1e-12);
        assert!((a.get(1, 1) - 8.0 / 40.0).abs() < 1e-12);
        // Other columns untouched.
        assert!((a.get(0, 0) - 0.8).abs() < 1e-12);
    }

    /// Issue 16, the learned A over a virtual day (86,400 one-second steps): the learner is fed
    /// the filtered beliefs of a camera that scans without ever detecting, refreshed at every
    /// step, and the belief is predicted with the learned A. The counts only accumulate and
    /// `learned` divides each column by its actual sum, so no error compounds: every column
    /// sums to 1 within 1e-12 and the belief stays a probability throughout.
    #[test]
    fn a_day_of_learning_keeps_a_stochastic_matrix_and_a_normalised_belief() {
        use crate::planner::Belief;
        let prior = prior();
        let mut learner = TransitionLearner::new(&prior, 20.0).unwrap();
        let mut belief = Belief::try_new(vec![0.2, 0.4, 0.4], 3).unwrap();
        let mut a = prior.clone();
        let mut previous: Option<Vec<f64>> = None;
        for step in 0..86_400usize {
            // Inspect region 1 or 2 in turn, never detect (T_i with d = 0.9).
            let region = 1 + step % 2;
            belief.observe(region, 0.9, false).unwrap();
            let filtered = belief.as_slice().to_vec();
            if let Some(before) = &previous {
                learner.observe(before, &filtered);
                learner.refresh().unwrap();
            }
            previous = Some(filtered);
            a = learner.learned().unwrap();
            for j in 0..3 {
                let s: f64 = (0..3).map(|i| a.get(i, j)).sum();
                assert!(
                    (s - 1.0).abs() < 1e-12,
                    "step {step}: column {j} sums to {s}"
                );
            }
            belief.predict(&a);
            assert!(
                (belief.mass() - 1.0).abs() < 1e-12,
                "step {step}: {}",
                belief.mass()
            );
        }
        // It learned something: A moved away from the prior.
        assert!(
            (a.get(0, 0) - prior.get(0, 0)).abs() > 1e-3,
            "{:?}",
            a.rows()
        );
    }

    #[test]
    fn soft_observations_keep_a_valid_matrix_and_move_towards_the_data() {
        let mut l = TransitionLearner::new(&prior(), 5.0).unwrap();
        for _ in 0..50 {
            l.observe(&[0.2, 0.5, 0.3], &[0.1, 0.1, 0.8]);
            l.refresh().unwrap();
        }
        let a = l.learned().unwrap();
        assert!(a.get(2, 1) > 0.1, "mass moved towards 2: {}", a.get(2, 1));
        for j in 0..3 {
            let s: f64 = (0..3).map(|i| a.get(i, j)).sum();
            assert!((s - 1.0).abs() < 1e-12);
        }
    }
}
