//! The belief P_k = p(x_k | y_[1..k-1]) over regions 0..=M and its updates (5.1)-(5.7), (5.9).
//!
//! - Prediction (5.1): `P <- A P`.
//! - No detection in region i (after (5.5)): `T_i(P)_j = P_j / (1 - d_i P_i)` for j != i and
//!   `T_i(P)_i = (1 - d_i) P_i / (1 - d_i P_i)`; the normaliser `1 - d_i P_i` is the probability
//!   of that no-detection.
//! - Detection in region i (5.7): P collapses onto i (false negatives only, (5.2), (5.3)).
//! - Several cameras (5.9): `P <- A T_j1(T_j2(... T_jC(P)))`; the probability P_f that every
//!   camera fails is the product of the successive normalisers. The T's are conditionings on
//!   observations that are independent given x, so they commute: this code applies them in
//!   ascending region order, which fixes the floating-point result whatever the cameras' order.
//!
//! It is an invariant of [`Belief`] that its entries are finite, non-negative and sum to 1
//! (within 1e-9).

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

/// No-detection update T_i in place; returns the normaliser `1 - d_i P_i`. When it is 0 the
/// observation is impossible and `p` is left as it is.
pub fn no_detection_in_place(p: &mut [f64], i: usize, d: f64) -> f64 {
    let k = 1.0 - d * p[i];
    if k <= 0.0 {
        return 0.0;
    }
    let inv = 1.0 / k;
    p.iter_mut().for_each(|x| *x *= inv);
    p[i] *= 1.0 - d;
    k
}

/// (5.9) without the prediction: applies T for every region of `inspected` (any order, with
/// repeats) in ascending region order and returns P_f, the product of the normalisers.
pub fn joint_no_detection_in_place(p: &mut [f64], inspected: &[usize], detection: &[f64]) -> f64 {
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
    pub fn certain(i: usize, size: usize) -> Self {
        let mut p = vec![0.0; size];
        p[i.min(size - 1)] = 1.0;
        Belief { p }
    }

    pub fn as_slice(&self) -> &[f64] {
        &self.p
    }

    pub fn len(&self) -> usize {
        self.p.len()
    }

    pub fn is_empty(&self) -> bool {
        self.p.is_empty()
    }

    /// (5.1): `P <- A P`.
    pub fn predict(&mut self, a: &TransitionMatrix) {
        let mut next = vec![0.0; self.p.len()];
        a.predict_into(&self.p, &mut next);
        self.p = next;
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
    pub fn observe(&mut self, region: usize, d: f64, detected: bool) -> Result<(), BeliefError> {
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
    pub fn observe_likelihood(
        &mut self,
        region: usize,
        here: f64,
        elsewhere: f64,
    ) -> Result<(), BeliefError> {
        self.check_region(region)?;
        if !(here.is_finite() && elsewhere.is_finite() && here >= 0.0 && elsewhere >= 0.0) {
            return Err(BeliefError::BadLikelihood { here, elsewhere });
        }
        let k = here * self.p[region] + elsewhere * (1.0 - self.p[region]);
        if k <= 0.0 {
            return Err(BeliefError::BadLikelihood { here, elsewhere });
        }
        for (j, x) in self.p.iter_mut().enumerate() {
            *x *= if j == region { here } else { elsewhere } / k;
        }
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
}
