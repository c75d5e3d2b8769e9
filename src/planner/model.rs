//! The validated scanning problem: regions, A, detection rates d_i, one cost c_l(i, j) per
//! camera, the reward R and the horizon N (chapter 5, (5.8) and (5.10)).
//!
//! It is an invariant of [`ScanModel`] that `detection.len() == M + 1` with `d_0 = 0` (region 0
//! is never inspected), every `d_i` in [0, 1], every camera's cost matrix (M+1) x (M+1) with
//! entries non-negative or +infinity, infinite to and from region 0 and to any region the camera
//! cannot reach, each camera starting on a region it reaches, and every reachable region having
//! at least one finite move, so a joint action always exists.

use super::regions::Regions;
use super::transition::TransitionMatrix;
use thiserror::Error;

/// What is wrong with a scanning problem.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ModelError {
    #[error("A is {found} x {found} but there are {regions} regions plus region 0")]
    TransitionSize { regions: usize, found: usize },
    #[error("`detection` has {found} entries, expected 1 or one per region ({expected})")]
    DetectionLength { expected: usize, found: usize },
    #[error("detection rate of region {region} is {value}, outside [0, 1]")]
    DetectionOutOfRange { region: usize, value: f64 },
    #[error("a scenario needs at least one camera")]
    NoCamera,
    #[error("camera `{camera}`: reachable region {region} is not in 1..={regions}")]
    NoSuchRegion {
        camera: String,
        region: usize,
        regions: usize,
    },
    #[error("camera `{camera}` starts on region {start}, which it cannot reach")]
    StartNotReachable { camera: String, start: usize },
    #[error(
        "camera `{camera}`: cost matrix is {rows} x {columns}, expected {expected} x {expected}"
    )]
    CostMatrixSize {
        camera: String,
        expected: usize,
        rows: usize,
        columns: usize,
    },
    #[error("camera `{camera}`: cost[{row}][{column}] = {value} must be >= 0 or inf")]
    CostEntry {
        camera: String,
        row: usize,
        column: usize,
        value: f64,
    },
    #[error("camera `{camera}` has no finite move out of region {region}")]
    Stuck { camera: String, region: usize },
    #[error("camera `{camera}`: angular cost needs finite scan >= 0 and per_degree >= 0")]
    AngularCost { camera: String },
    #[error("reward R = {0} must be finite and >= 0")]
    Reward(f64),
    #[error("horizon N must be at least 1")]
    Horizon,
}

/// How a camera's cost c(i, j) of moving from i to j and scanning j is made.
#[derive(Debug, Clone, PartialEq)]
pub enum CostKind {
    /// The seed's `(i - j)^2 + 1` with i, j the region indices as written.
    QuadraticIndex,
    /// `s^2 + 1` with s the number of region steps between i and j (around the ring, or pan
    /// steps plus tilt steps on the grid): the seed's cost read on the circle, where region 1
    /// and region M are neighbours.
    QuadraticSteps,
    /// `scan + per_degree * angle` between the centres of i and j.
    Angular { scan: f64, per_degree: f64 },
    /// Explicit rows, region 0 first; `inf` where impossible.
    Matrix(Vec<Vec<f64>>),
}

/// One camera: where it can look and what moving costs.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub(crate) name: String,
    /// Regions it can inspect, ascending.
    pub reachable: Vec<usize>,
    pub start: usize,
    size: usize,
    cost: Vec<f64>,
    /// `moves[i]` = finite (j, c(i, j)), ascending j.
    moves: Vec<Vec<(usize, f64)>>,
}

impl Camera {
    pub fn try_new(
        name: &str,
        regions: &Regions,
        reachable: &[usize],
        start: usize,
        kind: &CostKind,
    ) -> Result<Self, ModelError> {
        let m = regions.count();
        let size = m + 1;
        let mut reach = reachable.to_vec();
        reach.sort_unstable();
        reach.dedup();
        for &r in &reach {
            if r == 0 || r > m {
                return Err(ModelError::NoSuchRegion {
                    camera: name.to_owned(),
                    region: r,
                    regions: m,
                });
            }
        }
        if !reach.contains(&start) {
            return Err(ModelError::StartNotReachable {
                camera: name.to_owned(),
                start,
            });
        }
        if let CostKind::Matrix(rows) = kind {
            let columns = rows
                .iter()
                .map(Vec::len)
                .find(|&l| l != size)
                .unwrap_or(size);
            if rows.len() != size || columns != size {
                return Err(ModelError::CostMatrixSize {
                    camera: name.to_owned(),
                    expected: size,
                    rows: rows.len(),
                    columns,
                });
            }
        }
        if let CostKind::Angular { scan, per_degree } = *kind {
            if !(scan.is_finite() && scan >= 0.0 && per_degree.is_finite() && per_degree >= 0.0) {
                return Err(ModelError::AngularCost {
                    camera: name.to_owned(),
                });
            }
        }
        let mut cost = vec![f64::INFINITY; size * size];
        for &i in &reach {
            for &j in &reach {
                let c = match kind {
                    CostKind::QuadraticIndex => (i.abs_diff(j) as f64).powi(2) + 1.0,
                    CostKind::QuadraticSteps => (regions.steps_between(i, j) as f64).powi(2) + 1.0,
                    CostKind::Angular { scan, per_degree } => {
                        match (regions.centre(i), regions.centre(j)) {
                            (Some(a), Some(b)) => scan + per_degree * a.angle_to(&b),
                            _ => f64::INFINITY,
                        }
                    }
                    CostKind::Matrix(rows) => {
                        let v = rows[i][j];
                        if v.is_nan() || v < 0.0 {
                            return Err(ModelError::CostEntry {
                                camera: name.to_owned(),
                                row: i,
                                column: j,
                                value: v,
                            });
                        }
                        v
                    }
                };
                cost[i * size + j] = c;
            }
        }
        let moves: Vec<Vec<(usize, f64)>> = (0..size)
            .map(|i| {
                (0..size)
                    .filter_map(|j| {
                        let c = cost[i * size + j];
                        c.is_finite().then_some((j, c))
                    })
                    .collect()
            })
            .collect();
        for &i in &reach {
            if moves[i].is_empty() {
                return Err(ModelError::Stuck {
                    camera: name.to_owned(),
                    region: i,
                });
            }
        }
        Ok(Camera {
            name: name.to_owned(),
            reachable: reach,
            start,
            size,
            cost,
            moves,
        })
    }

    /// c(i, j), infinite where the camera cannot go.
    #[cfg(test)]
    pub(crate) fn cost(&self, i: usize, j: usize) -> f64 {
        if i >= self.size || j >= self.size {
            return f64::INFINITY;
        }
        self.cost[i * self.size + j]
    }

    /// The finite moves out of `i`, ascending target region.
    pub fn moves_from(&self, i: usize) -> &[(usize, f64)] {
        self.moves.get(i).map_or(&[], Vec::as_slice)
    }

    /// Smallest cost of any move out of any region: a per-step lower bound.
    pub fn cheapest_move(&self) -> f64 {
        self.moves
            .iter()
            .flatten()
            .map(|&(_, c)| c)
            .fold(f64::INFINITY, f64::min)
    }

    /// Two cameras are interchangeable when they reach the same regions at the same costs.
    pub(crate) fn same_abilities(&self, other: &Camera) -> bool {
        self.reachable == other.reachable && self.cost == other.cost
    }
}

/// The whole scanning problem, ready to solve.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanModel {
    pub(crate) regions: Regions,
    pub transition: TransitionMatrix,
    /// d_i, region 0 first (always 0).
    pub detection: Vec<f64>,
    pub cameras: Vec<Camera>,
    /// R, the penalty paid for every step the target is not found.
    pub reward: f64,
    /// N.
    pub horizon: usize,
}

impl ScanModel {
    /// `detection` has one entry per region 1..=M, or a single entry for all.
    pub fn try_new(
        regions: Regions,
        transition: TransitionMatrix,
        detection: &[f64],
        cameras: Vec<Camera>,
        reward: f64,
        horizon: usize,
    ) -> Result<Self, ModelError> {
        let m = regions.count();
        if transition.size() != m + 1 {
            return Err(ModelError::TransitionSize {
                regions: m,
                found: transition.size(),
            });
        }
        let d: Vec<f64> = match detection.len() {
            1 => std::iter::once(0.0)
                .chain(std::iter::repeat_n(detection[0], m))
                .collect(),
            n if n == m => std::iter::once(0.0)
                .chain(detection.iter().copied())
                .collect(),
            found => {
                return Err(ModelError::DetectionLength { expected: m, found });
            }
        };
        for (region, &value) in d.iter().enumerate() {
            if !(0.0..=1.0).contains(&value) {
                return Err(ModelError::DetectionOutOfRange { region, value });
            }
        }
        if cameras.is_empty() {
            return Err(ModelError::NoCamera);
        }
        if !reward.is_finite() || reward < 0.0 {
            return Err(ModelError::Reward(reward));
        }
        if horizon == 0 {
            return Err(ModelError::Horizon);
        }
        Ok(ScanModel {
            regions,
            transition,
            detection: d,
            cameras,
            reward,
            horizon,
        })
    }

    /// M + 1.
    pub fn size(&self) -> usize {
        self.transition.size()
    }

    /// The cameras' start regions.
    pub fn start_positions(&self) -> Vec<usize> {
        self.cameras.iter().map(|c| c.start).collect()
    }

    /// Same model with only the cameras `keep` (indices, in that order): the planner of the
    /// cameras still scanning while another tracks. `None` if an index is out of range or
    /// `keep` is empty.
    pub fn with_cameras(&self, keep: &[usize]) -> Option<Self> {
        if keep.is_empty() || keep.iter().any(|&l| l >= self.cameras.len()) {
            return None;
        }
        Some(ScanModel {
            cameras: keep.iter().map(|&l| self.cameras[l].clone()).collect(),
            ..self.clone()
        })
    }

    /// Same model, another horizon (for the search-quality comparison).
    pub fn with_horizon(&self, horizon: usize) -> Result<Self, ModelError> {
        if horizon == 0 {
            return Err(ModelError::Horizon);
        }
        Ok(ScanModel {
            horizon,
            ..self.clone()
        })
    }
}
