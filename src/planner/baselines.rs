//! Baseline scanners for the search-quality comparison: a sweep (each camera goes back and
//! forth over its reachable regions in order) and a random scanner (each camera picks a
//! reachable region uniformly, from a seeded ChaCha8 stream). Neither looks at the belief.

use super::belief::Belief;
use super::joint::{JointAction, PlanError};
use super::model::ScanModel;
use super::simulate::Scanner;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Back-and-forth raster over each camera's reachable list.
pub(crate) struct SweepScanner {
    reachable: Vec<Vec<usize>>,
    /// Per camera: index in its list and direction (+1 or -1).
    state: Vec<(usize, bool)>,
}

impl SweepScanner {
    pub(crate) fn new(model: &ScanModel) -> Self {
        let reachable: Vec<Vec<usize>> =
            model.cameras.iter().map(|c| c.reachable.clone()).collect();
        let state = model
            .cameras
            .iter()
            .zip(&reachable)
            .map(|(c, r)| (r.iter().position(|&j| j == c.start).unwrap_or(0), true))
            .collect();
        SweepScanner { reachable, state }
    }
}

impl Scanner for SweepScanner {
    fn choose(
        &mut self,
        _belief: &Belief,
        _positions: &[usize],
    ) -> Result<(JointAction, Option<f64>), PlanError> {
        let mut action = Vec::with_capacity(self.state.len());
        for ((index, up), list) in self.state.iter_mut().zip(&self.reachable) {
            if list.len() > 1 {
                if *up && *index + 1 == list.len() {
                    *up = false;
                } else if !*up && *index == 0 {
                    *up = true;
                }
                if *up {
                    *index += 1;
                } else {
                    *index -= 1;
                }
            }
            action.push(list[*index]);
        }
        Ok((JointAction(action), None))
    }
}

/// Uniformly random reachable region per camera.
pub(crate) struct RandomScanner {
    reachable: Vec<Vec<usize>>,
    rng: ChaCha8Rng,
}

impl RandomScanner {
    pub(crate) fn new(model: &ScanModel, seed: u64) -> Self {
        RandomScanner {
            reachable: model.cameras.iter().map(|c| c.reachable.clone()).collect(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl Scanner for RandomScanner {
    fn choose(
        &mut self,
        _belief: &Belief,
        _positions: &[usize],
    ) -> Result<(JointAction, Option<f64>), PlanError> {
        let action = self
            .reachable
            .iter()
            .map(|list| list[self.rng.random_range(0..list.len())])
            .collect();
        Ok((JointAction(action), None))
    }
}
