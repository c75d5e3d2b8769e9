//! Interchangeable cameras: two cameras that reach the same regions at the same costs
//! ([`Camera::same_abilities`]) can swap roles without changing anything in (5.10).
//!
//! - **Same position, ordered actions.** When interchangeable cameras stand on the same region,
//!   a joint action and the one with their moves swapped have the same summed cost, inspect the
//!   same multiset (so the same `P_f` and `A T(P)`, 5.9) and lead to positions that differ only
//!   by swapping those cameras: the same value. Only the joint actions whose moves are
//!   non-decreasing over the cameras of such a class need to be searched; that one is also the
//!   lexicographically smallest of its swaps, so the tie rule picks the same action.
//! - **Canonical positions.** `V_n(P, i)` is unchanged when the positions of interchangeable
//!   cameras are permuted, so the memo keys positions sorted within each group.
//!
//! [`Camera::same_abilities`]: super::model::Camera::same_abilities

use super::model::ScanModel;

/// The cameras grouped by their abilities.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct CameraClasses {
    /// For each camera, the first camera with the same abilities (itself if none before it).
    group: Vec<usize>,
    /// Whether any two cameras are interchangeable at all.
    any: bool,
}

impl CameraClasses {
    pub(crate) fn of(model: &ScanModel) -> Self {
        let cameras = &model.cameras;
        let group: Vec<usize> = (0..cameras.len())
            .map(|l| {
                (0..l)
                    .find(|&k| cameras[k].same_abilities(&cameras[l]))
                    .unwrap_or(l)
            })
            .collect();
        let any = group.iter().enumerate().any(|(l, &g)| g != l);
        CameraClasses { group, any }
    }

    /// [`CameraClasses::of`] when `symmetry`, else every camera on its own (no reduction).
    pub(crate) fn for_search(model: &ScanModel, symmetry: bool) -> Self {
        if symmetry {
            Self::of(model)
        } else {
            CameraClasses {
                group: (0..model.cameras.len()).collect(),
                any: false,
            }
        }
    }

    /// Whether some cameras are interchangeable.
    #[cfg(test)]
    pub(crate) fn any(&self) -> bool {
        self.any
    }

    /// The pairs `(k, l)`, `k < l`, of interchangeable cameras on the same region with no camera
    /// of that class between them: a joint action is searched only if `j_k <= j_l` for each.
    pub(crate) fn ordered_pairs(&self, positions: &[usize], out: &mut Vec<(usize, usize)>) {
        out.clear();
        if !self.any {
            return;
        }
        for l in 0..self.group.len() {
            let before = (0..l)
                .rev()
                .find(|&k| self.group[k] == self.group[l] && positions[k] == positions[l]);
            if let Some(k) = before {
                out.push((k, l));
            }
        }
    }

    /// Whether `action` is the representative of its swaps under `pairs`.
    pub(crate) fn is_ordered(pairs: &[(usize, usize)], action: &[usize]) -> bool {
        pairs.iter().all(|&(k, l)| action[k] <= action[l])
    }

    /// `positions` with the positions of each group sorted, in the group's camera slots: the
    /// same for every permutation of interchangeable cameras.
    pub(crate) fn canonical(&self, positions: &[usize], out: &mut Vec<usize>) {
        out.clear();
        out.extend_from_slice(positions);
        if !self.any {
            return;
        }
        // Few cameras: an insertion sort within each group, in place.
        for l in 1..out.len() {
            let mut m = l;
            while let Some(k) = (0..m).rev().find(|&k| self.group[k] == self.group[l]) {
                if out[k] <= out[m] {
                    break;
                }
                out.swap(k, m);
                m = k;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::{Camera, CostKind, Regions, TransitionParams};

    fn model(reaches: &[&[usize]]) -> ScanModel {
        let regions = Regions::ring(6).unwrap();
        let a = TransitionParams {
            appearance: 0.3,
            appearance_weights: None,
            staying: 0.6,
            exit: 0.1,
            paths: vec![],
        }
        .build(&regions)
        .unwrap();
        let cams = reaches
            .iter()
            .enumerate()
            .map(|(l, r)| {
                Camera::try_new(
                    &format!("c{l}"),
                    &regions,
                    r,
                    r[0],
                    &CostKind::QuadraticSteps,
                )
                .unwrap()
            })
            .collect();
        ScanModel::try_new(regions, a, &[1.0], cams, 50.0, 2).unwrap()
    }

    #[test]
    fn only_cameras_with_the_same_abilities_on_the_same_region_are_ordered() {
        let m = model(&[&[1, 2, 3], &[4, 5], &[1, 2, 3], &[1, 2, 3]]);
        let classes = CameraClasses::of(&m);
        assert!(classes.any());
        let mut pairs = Vec::new();
        classes.ordered_pairs(&[2, 4, 2, 2], &mut pairs);
        assert_eq!(pairs, vec![(0, 2), (2, 3)]);
        classes.ordered_pairs(&[2, 4, 3, 2], &mut pairs);
        assert_eq!(pairs, vec![(0, 3)]);
        assert!(CameraClasses::is_ordered(&pairs, &[1, 5, 3, 2]));
        assert!(!CameraClasses::is_ordered(&pairs, &[3, 5, 1, 2]));
        let mut canon = Vec::new();
        classes.canonical(&[3, 5, 1, 2], &mut canon);
        assert_eq!(canon, vec![1, 5, 2, 3]);
    }

    #[test]
    fn different_reach_is_not_interchangeable() {
        let m = model(&[&[1, 2, 3], &[2, 3, 4]]);
        let classes = CameraClasses::of(&m);
        assert!(!classes.any());
        let mut pairs = vec![(0, 1)];
        classes.ordered_pairs(&[2, 2], &mut pairs);
        assert!(pairs.is_empty());
        let mut canon = Vec::new();
        classes.canonical(&[3, 2], &mut canon);
        assert_eq!(canon, vec![3, 2]);
    }
}
