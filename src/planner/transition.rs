//! The Markov target model of chapter 5: `a_ij = p(x_{k+1} = i | x_k = j)`, so column j holds the
//! probabilities of leaving region j, and the belief is predicted by `P <- A P` (5.1).
//!
//! It is an invariant of [`TransitionMatrix`] that A is square, (M+1) x (M+1) with region 0
//! first, every entry finite and non-negative, and every column summing to 1 within
//! [`COLUMN_SUM_TOLERANCE`].
//!
//! A is given explicitly or built by [`TransitionParams::build`] from the seed's parameters
//! (section 7.2): appearance (the mass leaving region 0), staying, exit (to region 0), the rest
//! split evenly between the neighbours; plus preferred paths as in the four-camera case, a
//! corridor the target enters and leaves only at its ends and travels along.

use super::regions::Regions;
use thiserror::Error;

/// How far a column sum may be from 1.
pub(crate) const COLUMN_SUM_TOLERANCE: f64 = 1e-9;

/// What is wrong with a transition matrix or its parameters.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum TransitionError {
    #[error("A must have M + 1 = {expected} rows (region 0 first), found {found}")]
    WrongRowCount { expected: usize, found: usize },
    #[error("row {row} of A has {found} entries, expected {expected} (A must be square)")]
    NotSquare {
        row: usize,
        expected: usize,
        found: usize,
    },
    #[error("A[{row}][{column}] = {value} is negative or not finite")]
    BadEntry {
        row: usize,
        column: usize,
        value: f64,
    },
    #[error("column {column} of A sums to {sum}, not 1 (column j holds p(x_(k+1) = i | x_k = j))")]
    ColumnSum { column: usize, sum: f64 },
    #[error("transition parameter `{name}` = {value} is outside [0, 1]")]
    ParameterOutOfRange { name: &'static str, value: f64 },
    #[error("`{name}` has {found} entries, expected one per region ({expected})")]
    WrongLength {
        name: &'static str,
        expected: usize,
        found: usize,
    },
    #[error("region {region} in `{name}` is not in 1..={regions}")]
    NoSuchRegion {
        name: &'static str,
        region: usize,
        regions: usize,
    },
    #[error("region {region} is on more than one preferred path, or twice on one")]
    PathOverlap { region: usize },
    #[error("preferred-path end {region} is not on its path")]
    EndNotOnPath { region: usize },
    #[error("staying {staying} + exit {exit} exceed 1 for region {region}")]
    NoRoomToMove {
        region: usize,
        staying: f64,
        exit: f64,
    },
    #[error("appearance weights sum to zero: the target could never appear")]
    NoAppearance,
}

/// A validated column-stochastic matrix, stored densely and, for the prediction, by sparse
/// columns.
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionMatrix {
    size: usize,
    /// Row-major: `dense[i * size + j] = a_ij`.
    dense: Vec<f64>,
    /// For each column j, the non-zero `(i, a_ij)`, ascending i.
    columns: Vec<Vec<(usize, f64)>>,
}

impl TransitionMatrix {
    /// Checks and wraps `rows` (row i, column j = a_ij) for `regions` = M inspectable regions.
    pub fn try_new(regions: usize, rows: Vec<Vec<f64>>) -> Result<Self, TransitionError> {
        let size = regions + 1;
        if rows.len() != size {
            return Err(TransitionError::WrongRowCount {
                expected: size,
                found: rows.len(),
            });
        }
        for (row, r) in rows.iter().enumerate() {
            if r.len() != size {
                return Err(TransitionError::NotSquare {
                    row,
                    expected: size,
                    found: r.len(),
                });
            }
            for (column, &value) in r.iter().enumerate() {
                if !value.is_finite() || value < 0.0 {
                    return Err(TransitionError::BadEntry { row, column, value });
                }
            }
        }
        for column in 0..size {
            let sum: f64 = rows.iter().map(|r| r[column]).sum();
            if (sum - 1.0).abs() > COLUMN_SUM_TOLERANCE {
                return Err(TransitionError::ColumnSum { column, sum });
            }
        }
        let dense: Vec<f64> = rows.into_iter().flatten().collect();
        let columns = (0..size)
            .map(|j| {
                (0..size)
                    .filter_map(|i| {
                        let a = dense[i * size + j];
                        (a > 0.0).then_some((i, a))
                    })
                    .collect()
            })
            .collect();
        Ok(TransitionMatrix {
            size,
            dense,
            columns,
        })
    }

    /// M + 1.
    pub(crate) fn size(&self) -> usize {
        self.size
    }

    /// a_ij = p(x_{k+1} = i | x_k = j).
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.dense[i * self.size + j]
    }

    /// Rows, as they would be written in a scenario file.
    #[cfg(test)]
    pub(crate) fn rows(&self) -> Vec<Vec<f64>> {
        self.dense.chunks(self.size).map(<[f64]>::to_vec).collect()
    }

    /// Non-zero entries of column j: where a target in j goes.
    pub fn column(&self, j: usize) -> &[(usize, f64)] {
        &self.columns[j]
    }

    /// `out = A p` (5.1). The accumulation order is fixed (by column, then row) so every solver
    /// gets the same bits.
    pub fn predict_into(&self, p: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|x| *x = 0.0);
        for (j, col) in self.columns.iter().enumerate() {
            let pj = p[j];
            if pj == 0.0 {
                continue;
            }
            for &(i, a) in col {
                out[i] += a * pj;
            }
        }
    }

    /// The stationary distribution, by power iteration from uniform (A is column-stochastic;
    /// for the seed's models, with region 0 reachable from everywhere, it converges).
    pub fn stationary(&self) -> Vec<f64> {
        let mut p = vec![1.0 / self.size as f64; self.size];
        let mut next = vec![0.0; self.size];
        for _ in 0..10_000 {
            self.predict_into(&p, &mut next);
            let change: f64 = p.iter().zip(&next).map(|(a, b)| (a - b).abs()).sum();
            std::mem::swap(&mut p, &mut next);
            if change < 1e-15 {
                break;
            }
        }
        let total: f64 = p.iter().sum();
        p.iter_mut().for_each(|x| *x /= total);
        p
    }
}

/// A corridor for the target (four-camera case, Fig. 7.3): it joins the path only from region 0
/// at an end, moves along it, and leaves it only to region 0 from an end.
#[derive(Debug, Clone, PartialEq)]
pub struct PreferredPath {
    /// The path in order, e.g. `[2, 1, 12, 11, 10]`.
    pub(crate) regions: Vec<usize>,
    /// Entry and exit points, e.g. `[2, 10]`.
    pub(crate) ends: Vec<usize>,
    /// Probability of staying put on the path.
    pub(crate) staying: f64,
    /// Probability of leaving to region 0 from an end.
    pub(crate) exit: f64,
    /// Weight of each end in the split of the appearance mass (other regions weigh their
    /// `appearance_weights`, 1 by default).
    pub(crate) appearance_weight: f64,
}

/// The seed's parametric A (section 7.2).
#[derive(Debug, Clone, PartialEq)]
pub struct TransitionParams {
    /// Mass leaving region 0 each step: a_00 = 1 - appearance.
    pub appearance: f64,
    /// Relative weight of each region 1..=M in the appearance split (default: all 1).
    pub appearance_weights: Option<Vec<f64>>,
    /// a_jj off the paths.
    pub staying: f64,
    /// a_0j off the paths.
    pub exit: f64,
    pub paths: Vec<PreferredPath>,
}

impl TransitionParams {
    /// Builds A. Off-path regions: a_jj = staying, a_0j = exit, the rest split evenly between
    /// the off-path neighbours (kept in j if there are none). Path regions: a_jj = path staying,
    /// a_0j = path exit at the ends and 0 elsewhere, the rest split evenly between the
    /// neighbours along the path. Region 0: a_00 = 1 - appearance, a_i0 proportional to the
    /// weights, zero on the path except at its ends.
    pub fn build(&self, regions: &Regions) -> Result<TransitionMatrix, TransitionError> {
        let m = regions.count();
        let check = |name: &'static str, value: f64| {
            if (0.0..=1.0).contains(&value) {
                Ok(())
            } else {
                Err(TransitionError::ParameterOutOfRange { name, value })
            }
        };
        check("appearance", self.appearance)?;
        check("staying", self.staying)?;
        check("exit", self.exit)?;
        // path_of[j] = (path index, position along it)
        let mut path_of: Vec<Option<(usize, usize)>> = vec![None; m + 1];
        for (p, path) in self.paths.iter().enumerate() {
            check("path.staying", path.staying)?;
            check("path.exit", path.exit)?;
            if !path.appearance_weight.is_finite() || path.appearance_weight < 0.0 {
                return Err(TransitionError::ParameterOutOfRange {
                    name: "path.appearance_weight",
                    value: path.appearance_weight,
                });
            }
            for (k, &r) in path.regions.iter().enumerate() {
                if r == 0 || r > m {
                    return Err(TransitionError::NoSuchRegion {
                        name: "path.regions",
                        region: r,
                        regions: m,
                    });
                }
                if path_of[r].is_some() {
                    return Err(TransitionError::PathOverlap { region: r });
                }
                path_of[r] = Some((p, k));
            }
            for &e in &path.ends {
                if !path.regions.contains(&e) {
                    return Err(TransitionError::EndNotOnPath { region: e });
                }
            }
        }
        let weights = match &self.appearance_weights {
            Some(w) if w.len() != m => {
                return Err(TransitionError::WrongLength {
                    name: "appearance_weights",
                    expected: m,
                    found: w.len(),
                });
            }
            Some(w) => w.clone(),
            None => vec![1.0; m],
        };
        let mut a = vec![vec![0.0; m + 1]; m + 1];
        // Region 0 column: appearance.
        let mut w0 = vec![0.0; m + 1];
        for j in 1..=m {
            let w = weights[j - 1];
            if !w.is_finite() || w < 0.0 {
                return Err(TransitionError::ParameterOutOfRange {
                    name: "appearance_weights",
                    value: w,
                });
            }
            w0[j] = match path_of[j] {
                None => w,
                Some((p, _)) if self.paths[p].ends.contains(&j) => self.paths[p].appearance_weight,
                Some(_) => 0.0,
            };
        }
        let total: f64 = w0.iter().sum();
        if total <= 0.0 && self.appearance > 0.0 {
            return Err(TransitionError::NoAppearance);
        }
        a[0][0] = 1.0 - self.appearance;
        for j in 1..=m {
            if total > 0.0 {
                a[j][0] = self.appearance * w0[j] / total;
            }
        }
        for j in 1..=m {
            let (staying, exit, moves): (f64, f64, Vec<usize>) = match path_of[j] {
                None => (
                    self.staying,
                    self.exit,
                    regions
                        .neighbours(j)
                        .into_iter()
                        .filter(|&n| path_of[n].is_none())
                        .collect(),
                ),
                Some((p, k)) => {
                    let path = &self.paths[p];
                    let mut along = Vec::new();
                    if k > 0 {
                        along.push(path.regions[k - 1]);
                    }
                    if k + 1 < path.regions.len() {
                        along.push(path.regions[k + 1]);
                    }
                    let exit = if path.ends.contains(&j) {
                        path.exit
                    } else {
                        0.0
                    };
                    (path.staying, exit, along)
                }
            };
            if staying + exit > 1.0 + COLUMN_SUM_TOLERANCE {
                return Err(TransitionError::NoRoomToMove {
                    region: j,
                    staying,
                    exit,
                });
            }
            let rest = (1.0 - staying - exit).max(0.0);
            a[0][j] = exit;
            a[j][j] = staying;
            if moves.is_empty() {
                a[j][j] += rest;
            } else {
                for &n in &moves {
                    a[n][j] += rest / moves.len() as f64;
                }
            }
        }
        TransitionMatrix::try_new(m, a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seed_params() -> TransitionParams {
        TransitionParams {
            appearance: 0.3,
            appearance_weights: None,
            staying: 0.63,
            exit: 0.3,
            paths: Vec::new(),
        }
    }

    #[test]
    fn seed_ring_matrix_has_the_seed_numbers() {
        let a = seed_params().build(&Regions::ring(10).unwrap()).unwrap();
        assert!((a.get(0, 0) - 0.7).abs() < 1e-12);
        assert!((a.get(3, 0) - 0.03).abs() < 1e-12);
        assert!((a.get(1, 1) - 0.63).abs() < 1e-12);
        assert!((a.get(0, 1) - 0.3).abs() < 1e-12);
        assert!((a.get(2, 1) - 0.035).abs() < 1e-12);
        assert!((a.get(10, 1) - 0.035).abs() < 1e-12);
        assert_eq!(a.get(5, 1), 0.0);
    }

    #[test]
    fn errors_name_the_row_and_column() {
        let bad = vec![vec![1.0, 0.5], vec![0.0, 0.4]];
        assert_eq!(
            TransitionMatrix::try_new(1, bad),
            Err(TransitionError::ColumnSum {
                column: 1,
                sum: 0.9
            })
        );
        let neg = vec![vec![1.0, 1.5], vec![0.0, -0.5]];
        assert_eq!(
            TransitionMatrix::try_new(1, neg),
            Err(TransitionError::BadEntry {
                row: 1,
                column: 1,
                value: -0.5
            })
        );
        let ragged = vec![vec![1.0, 0.0], vec![0.0]];
        assert_eq!(
            TransitionMatrix::try_new(1, ragged),
            Err(TransitionError::NotSquare {
                row: 1,
                expected: 2,
                found: 1
            })
        );
    }

    #[test]
    fn preferred_path_is_a_closed_corridor() {
        let mut p = seed_params();
        p.paths.push(PreferredPath {
            regions: vec![2, 1, 12, 11, 10],
            ends: vec![2, 10],
            staying: 0.5,
            exit: 0.2,
            appearance_weight: 5.0,
        });
        let a = p.build(&Regions::ring(12).unwrap()).unwrap();
        // Appears on the path only at its ends.
        assert_eq!(a.get(1, 0), 0.0);
        assert_eq!(a.get(12, 0), 0.0);
        assert!(a.get(2, 0) > a.get(5, 0) * 4.9);
        // Cannot leave the scene from the middle of the path, nor step off it.
        assert_eq!(a.get(0, 12), 0.0);
        assert_eq!(a.get(3, 2), 0.0);
        assert_eq!(a.get(2, 3), 0.0);
        assert!((a.get(1, 2) - 0.3).abs() < 1e-12);
        assert!((a.get(0, 2) - 0.2).abs() < 1e-12);
        let s = a.stationary();
        assert!((s.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
