//! The simulated surroundings: a textured background fixed in the head frame.
//!
//! The background is a patchwork of cells about `texture_cell_deg` across,
//! each with its own grey level: the cells are those of a cubic grid of that
//! pitch cut by the unit sphere, which needs no trigonometry per pixel (the
//! renderer asks for every pixel of every frame). Its statistics (mean and
//! contrast) change from scanning region to scanning region, so that what a
//! camera sees tells the regions apart. Grey levels stay in 60..=230, clear of
//! the dark target. Every value is a hash of the seed and the cell: nothing is
//! stored, and the same seed gives the same world.

use nalgebra::Vector3;

use crate::config::RingRegions;

#[derive(Debug, Clone)]
pub struct Background {
    seed: u64,
    inv_cell: f64,
    region_count: usize,
    /// Mean and contrast of each region, index 0 unused.
    region_stats: Vec<(f64, f64)>,
}

/// SplitMix64: a fast, well-mixed hash of a 64-bit word.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn unit_interval(h: u64) -> f64 {
    (h >> 11) as f64 / (1u64 << 53) as f64
}

impl Background {
    pub fn new(seed: u64, texture_cell_deg: f64, ring: &RingRegions) -> Background {
        let region_stats = (0..=ring.count)
            .map(|region| {
                let h = mix(seed ^ mix(region as u64 + 1));
                let mean = 100.0 + 90.0 * unit_interval(h);
                let contrast = 15.0 + 25.0 * unit_interval(mix(h));
                (mean, contrast)
            })
            .collect();
        Background {
            seed,
            inv_cell: 1.0 / texture_cell_deg.to_radians(),
            region_count: ring.count,
            region_stats,
        }
    }

    /// Grey level of the background in head-frame unit direction `d`.
    pub(crate) fn grey(&self, d: &Vector3<f64>) -> f64 {
        let (mean, contrast) = self.region_stats[self.region_of(d.y.atan2(d.x))];
        let cell = |c: f64| (floor_i64(c * self.inv_cell) as u64) & 0x1f_ffff;
        let key = cell(d.x) << 42 | cell(d.y) << 21 | cell(d.z);
        let h = mix(self.seed ^ mix(key));
        (mean + contrast * (2.0 * unit_interval(h) - 1.0)).clamp(60.0, 230.0)
    }

    /// The ring region (1-based) whose sector holds an azimuth in radians.
    fn region_of(&self, azimuth: f64) -> usize {
        use std::f64::consts::TAU;
        // Region 1 is centred forward and the numbering runs clockwise.
        // (No rem_euclid: it is a libm fmod call, and this runs per pixel.)
        let sector = TAU / self.region_count as f64;
        let mut clockwise = -azimuth + sector / 2.0;
        if clockwise < 0.0 {
            clockwise += TAU;
        } else if clockwise >= TAU {
            clockwise -= TAU;
        }
        1 + ((clockwise / sector) as usize).min(self.region_count - 1)
    }
}

/// floor as an integer without the libm call (baseline x86-64 has no
/// rounding instruction, and `f64::floor` is not inlined there).
fn floor_i64(v: f64) -> i64 {
    let truncated = v as i64;
    if (truncated as f64) > v {
        truncated - 1
    } else {
        truncated
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::geometry::direction;

    fn ring() -> RingRegions {
        RingRegions {
            count: 10,
            elevation_deg: 0.0,
        }
    }

    #[test]
    fn regions_follow_the_ring_numbering() {
        let bg = Background::new(1, 1.0, &ring());
        assert_eq!(bg.region_of(0.0), 1);
        assert_eq!(bg.region_of((-36.0f64).to_radians()), 2);
        assert_eq!(bg.region_of(std::f64::consts::PI), 6);
        assert_eq!(bg.region_of(36.0f64.to_radians()), 10);
    }

    #[test]
    fn regions_look_different_and_stay_clear_of_the_target() {
        let bg = Background::new(3, 1.5, &ring());
        let mean_of = |az: f64| {
            let samples: Vec<f64> = (0..400)
                .map(|k| {
                    bg.grey(&direction(
                        az - 10.0 + (k % 20) as f64,
                        -10.0 + (k / 20) as f64,
                    ))
                })
                .collect();
            assert!(samples.iter().all(|g| (60.0..=230.0).contains(g)));
            samples.iter().sum::<f64>() / samples.len() as f64
        };
        let means: Vec<f64> = (0..10).map(|r| mean_of(-36.0 * r as f64)).collect();
        let spread = means.iter().cloned().fold(f64::MIN, f64::max)
            - means.iter().cloned().fold(f64::MAX, f64::min);
        assert!(spread > 20.0, "{means:?}");
    }
}
