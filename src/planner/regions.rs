//! The partition of the surroundings into regions (chapter 5): region 0 is "outside the
//! detection range", regions 1..=M are places a camera can inspect.
//!
//! Two layouts, both with a centre direction per region:
//! - a 1-D ring of M regions (the seed's circle, Fig. 7.1, 7.3): region k is centred at pan
//!   `(k - 1) * 360 / M` degrees, region 1 forward, angles growing to the right;
//! - a 2-D grid over the upper hemisphere (Fig. 7.4): `pan_cells` columns by `tilt_cells` rows,
//!   region `1 + row * pan_cells + col` centred at pan `col * 360 / pan_cells` and tilt
//!   `(row + 0.5) * 90 / tilt_cells` degrees (row 0 at the horizon). The seed gives no grid: this
//!   one keeps a column centred on the forward and on the backward direction, so that "front and
//!   back shared" is a set of whole columns.
//!
//! Conventions: pan 0 is forward, positive to the right; tilt 0 is the horizon, 90 the zenith.
//! The unit vector of (pan, tilt) is (cos tilt cos pan, cos tilt sin pan, sin tilt), so its first
//! component is the "forward component" used for the correlation of Fig. 7.2.
//!
//! It is an invariant that `count() >= 1` and that every index in `1..=count()` has a centre.

use thiserror::Error;

/// Problems with a region layout.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum RegionsError {
    #[error("a ring needs at least 1 region, got {0}")]
    EmptyRing(usize),
    #[error("a grid needs at least 1 pan cell and 1 tilt cell, got {pan_cells} x {tilt_cells}")]
    EmptyGrid { pan_cells: usize, tilt_cells: usize },
}

/// Where the regions are.
#[derive(Debug, Clone, PartialEq)]
pub enum Regions {
    Ring { count: usize },
    Grid { pan_cells: usize, tilt_cells: usize },
}

/// A direction of sight, in degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Direction {
    /// Pan in (-180, 180], 0 forward, positive to the right.
    pub(crate) pan_deg: f64,
    /// Tilt in [0, 90], 0 at the horizon.
    pub(crate) tilt_deg: f64,
}

impl Direction {
    /// Unit line-of-sight vector (forward, right, up).
    pub(crate) fn unit(&self) -> [f64; 3] {
        let (pan, tilt) = (self.pan_deg.to_radians(), self.tilt_deg.to_radians());
        [tilt.cos() * pan.cos(), tilt.cos() * pan.sin(), tilt.sin()]
    }

    /// Angle between two lines of sight, in degrees, in [0, 180].
    pub(crate) fn angle_to(&self, other: &Direction) -> f64 {
        let (a, b) = (self.unit(), other.unit());
        let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        dot.clamp(-1.0, 1.0).acos().to_degrees()
    }
}

/// Wraps an angle in degrees to (-180, 180].
pub(crate) fn wrap_deg(angle: f64) -> f64 {
    let mut a = angle % 360.0;
    if a > 180.0 {
        a -= 360.0;
    } else if a <= -180.0 {
        a += 360.0;
    }
    a
}

impl Regions {
    pub fn ring(count: usize) -> Result<Self, RegionsError> {
        if count == 0 {
            return Err(RegionsError::EmptyRing(count));
        }
        Ok(Regions::Ring { count })
    }

    pub(crate) fn grid(pan_cells: usize, tilt_cells: usize) -> Result<Self, RegionsError> {
        if pan_cells == 0 || tilt_cells == 0 {
            return Err(RegionsError::EmptyGrid {
                pan_cells,
                tilt_cells,
            });
        }
        Ok(Regions::Grid {
            pan_cells,
            tilt_cells,
        })
    }

    /// M, the number of inspectable regions (region 0 not counted).
    pub(crate) fn count(&self) -> usize {
        match *self {
            Regions::Ring { count } => count,
            Regions::Grid {
                pan_cells,
                tilt_cells,
            } => pan_cells * tilt_cells,
        }
    }

    /// Centre direction of region `i` in `1..=M`; `None` for region 0 or out of range.
    pub(crate) fn centre(&self, i: usize) -> Option<Direction> {
        if i == 0 || i > self.count() {
            return None;
        }
        match *self {
            Regions::Ring { count } => Some(Direction {
                pan_deg: wrap_deg((i - 1) as f64 * 360.0 / count as f64),
                tilt_deg: 0.0,
            }),
            Regions::Grid {
                pan_cells,
                tilt_cells,
            } => {
                let (row, col) = ((i - 1) / pan_cells, (i - 1) % pan_cells);
                Some(Direction {
                    pan_deg: wrap_deg(col as f64 * 360.0 / pan_cells as f64),
                    tilt_deg: (row as f64 + 0.5) * 90.0 / tilt_cells as f64,
                })
            }
        }
    }

    /// Regions next to `i` (ring: the two sides; grid: 4-connected, pan wrapping around),
    /// ascending and without duplicates.
    pub(crate) fn neighbours(&self, i: usize) -> Vec<usize> {
        if i == 0 || i > self.count() {
            return Vec::new();
        }
        let mut out = match *self {
            Regions::Ring { count } => {
                let k = i - 1;
                vec![(k + count - 1) % count + 1, (k + 1) % count + 1]
            }
            Regions::Grid {
                pan_cells,
                tilt_cells,
            } => {
                let (row, col) = ((i - 1) / pan_cells, (i - 1) % pan_cells);
                let at = |r: usize, c: usize| 1 + r * pan_cells + c;
                let mut v = vec![
                    at(row, (col + pan_cells - 1) % pan_cells),
                    at(row, (col + 1) % pan_cells),
                ];
                if row > 0 {
                    v.push(at(row - 1, col));
                }
                if row + 1 < tilt_cells {
                    v.push(at(row + 1, col));
                }
                v
            }
        };
        out.sort_unstable();
        out.dedup();
        out.retain(|&j| j != i);
        out
    }

    /// Number of region steps between `i` and `j` (ring: around the circle; grid: pan steps
    /// around plus tilt steps). Used by the seed's cost (i - j)^2 + 1 read on the circle.
    pub(crate) fn steps_between(&self, i: usize, j: usize) -> usize {
        match *self {
            Regions::Ring { count } => {
                let d = i.abs_diff(j) % count;
                d.min(count - d)
            }
            Regions::Grid { pan_cells, .. } => {
                let (ri, ci) = ((i - 1) / pan_cells, (i - 1) % pan_cells);
                let (rj, cj) = ((j - 1) / pan_cells, (j - 1) % pan_cells);
                let dc = ci.abs_diff(cj);
                dc.min(pan_cells - dc) + ri.abs_diff(rj)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_centres_start_forward_and_go_right() {
        let r = Regions::ring(10).unwrap();
        assert_eq!(r.centre(1).unwrap().pan_deg, 0.0);
        assert!((r.centre(2).unwrap().pan_deg - 36.0).abs() < 1e-12);
        assert!((r.centre(6).unwrap().pan_deg - 180.0).abs() < 1e-12);
        assert!((r.centre(10).unwrap().pan_deg + 36.0).abs() < 1e-12);
        assert_eq!(r.centre(0), None);
        assert_eq!(r.neighbours(1), vec![2, 10]);
        assert_eq!(r.steps_between(1, 10), 1);
        assert_eq!(r.steps_between(2, 7), 5);
    }

    #[test]
    fn grid_neighbours_wrap_in_pan_only() {
        let g = Regions::grid(4, 2).unwrap();
        assert_eq!(g.count(), 8);
        assert_eq!(g.neighbours(1), vec![2, 4, 5]);
        assert_eq!(g.neighbours(8), vec![4, 5, 7]);
        assert!((g.centre(5).unwrap().tilt_deg - 67.5).abs() < 1e-12);
        assert_eq!(g.steps_between(1, 8), 2);
    }

    #[test]
    fn opposite_directions_are_180_degrees_apart() {
        let a = Direction {
            pan_deg: 90.0,
            tilt_deg: 0.0,
        };
        let b = Direction {
            pan_deg: -90.0,
            tilt_deg: 0.0,
        };
        assert!((a.angle_to(&b) - 180.0).abs() < 1e-9);
        assert!((wrap_deg(270.0) + 90.0).abs() < 1e-12);
    }
}
