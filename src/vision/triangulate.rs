//! Range of a target both cameras hold (pure): the chameleon's two eyes on one prey.
//!
//! Each camera gives a line of sight: from its unit's position on the head (`p_i`, metres
//! in the head frame) along the target's direction (`d_i`, unit vector, from the camera's
//! model and the unit's angles). The lines rarely meet exactly; the target is taken at the
//! midpoint of their closest points: with `w = p_1 - p_2`, `a = d_1.d_1`, `b = d_1.d_2`,
//! `c = d_2.d_2`, `d = d_1.w`, `e = d_2.w`, the parameters along the lines are
//! `s = (b e - c d) / (a c - b^2)`, `t = (a e - b d) / (a c - b^2)`.
//!
//! The uncertainty is the angle noise carried through: each direction's error is two
//! small rotations of standard deviation `angle_std_rad` about the axes across it; the
//! range's derivative with respect to each of the four (by central differences of the
//! same closed form) gives `sigma_r^2 = sum (dr/dalpha_k)^2 angle_std^2` to first order.
//! At a few metres and a baseline of a fraction of one, the range is long and thin: most
//! of it comes from the angle between the two lines (the vergence).

use nalgebra::Vector3;

/// A triangulated target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Range {
    /// The target, head frame, metres.
    pub(crate) point_m: Vector3<f64>,
    /// Its distance from the midpoint of the two units, metres.
    pub(crate) range_m: f64,
    /// One standard deviation of `range_m`, from the angle noise.
    pub(crate) range_std_m: f64,
    /// Distance between the two lines at their closest, metres (0 when they meet).
    pub(crate) miss_m: f64,
}

/// Why there is no range.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub(crate) enum TriangulationError {
    #[error("the lines of sight are parallel (vergence {vergence_deg:.4} degrees): no range")]
    Parallel { vergence_deg: f64 },
    #[error("the lines of sight meet behind a camera: the cameras hold different things")]
    Behind,
}

fn closest(
    p1: &Vector3<f64>,
    d1: &Vector3<f64>,
    p2: &Vector3<f64>,
    d2: &Vector3<f64>,
) -> Result<(Vector3<f64>, f64), TriangulationError> {
    let w = p1 - p2;
    let (a, b, c) = (d1.dot(d1), d1.dot(d2), d2.dot(d2));
    let (d, e) = (d1.dot(&w), d2.dot(&w));
    let den = a * c - b * b;
    // Below 1e-12 (vergence of about 1e-4 degrees) the range is beyond any use.
    if den.abs() < 1e-12 {
        let vergence_deg = (b / (a * c).sqrt()).clamp(-1.0, 1.0).acos().to_degrees();
        return Err(TriangulationError::Parallel { vergence_deg });
    }
    let s = (b * e - c * d) / den;
    let t = (a * e - b * d) / den;
    if s <= 0.0 || t <= 0.0 {
        return Err(TriangulationError::Behind);
    }
    let q1 = p1 + d1 * s;
    let q2 = p2 + d2 * t;
    Ok(((q1 + q2) * 0.5, (q1 - q2).norm()))
}

/// Two unit vectors across `d` (for its small rotations).
fn across(d: &Vector3<f64>) -> [Vector3<f64>; 2] {
    let helper = if d.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    let a = d.cross(&helper).normalize();
    [a, d.cross(&a).normalize()]
}

/// The target from two lines of sight (module doc); `angle_std_rad` is one direction's
/// angular noise (the vision's and the unit's together).
pub(crate) fn triangulate(
    p1: &Vector3<f64>,
    d1: &Vector3<f64>,
    p2: &Vector3<f64>,
    d2: &Vector3<f64>,
    angle_std_rad: f64,
) -> Result<Range, TriangulationError> {
    let (d1, d2) = (d1.normalize(), d2.normalize());
    let centre = (p1 + p2) * 0.5;
    let range_of = |d1: &Vector3<f64>, d2: &Vector3<f64>| {
        closest(p1, d1, p2, d2).map(|(q, _)| (q - centre).norm())
    };
    let (point_m, miss_m) = closest(p1, &d1, p2, &d2)?;
    let range_m = (point_m - centre).norm();
    // Central differences over a hundredth of the noise: first order is what is asked.
    let h = (angle_std_rad * 0.01).max(1e-9);
    let mut variance = 0.0;
    for which in 0..2 {
        let d = if which == 0 { d1 } else { d2 };
        for axis in across(&d) {
            let turned = |angle: f64| (d + axis * angle).normalize();
            let (plus, minus) = if which == 0 {
                (range_of(&turned(h), &d2), range_of(&turned(-h), &d2))
            } else {
                (range_of(&d1, &turned(h)), range_of(&d1, &turned(-h)))
            };
            let slope = match (plus, minus) {
                (Ok(a), Ok(b)) => (a - b) / (2.0 * h),
                _ => f64::INFINITY,
            };
            variance += slope * slope * angle_std_rad * angle_std_rad;
        }
    }
    Ok(Range {
        point_m,
        range_m,
        range_std_m: variance.sqrt(),
        miss_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn normal(rng: &mut ChaCha8Rng) -> f64 {
        let u1: f64 = 1.0 - rng.random::<f64>();
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    #[test]
    fn exact_lines_meet_at_the_target() {
        let (p1, p2) = (Vector3::new(0.0, -0.15, 0.0), Vector3::new(0.0, 0.15, 0.0));
        let target = Vector3::new(2.0, 0.3, 0.4);
        let r = triangulate(&p1, &(target - p1), &p2, &(target - p2), 1e-3).unwrap();
        assert!((r.point_m - target).norm() < 1e-9, "{r:?}");
        assert!(r.miss_m < 1e-9);
        assert!((r.range_m - target.norm()).abs() < 1e-9);
    }

    #[test]
    fn parallel_and_diverging_lines_give_no_range() {
        let (p1, p2) = (Vector3::new(0.0, -0.15, 0.0), Vector3::new(0.0, 0.15, 0.0));
        let ahead = Vector3::x();
        assert!(matches!(
            triangulate(&p1, &ahead, &p2, &ahead, 1e-3),
            Err(TriangulationError::Parallel { .. })
        ));
        // Looking apart: the lines' closest points are behind the cameras.
        let out1 = Vector3::new(1.0, -0.2, 0.0);
        let out2 = Vector3::new(1.0, 0.2, 0.0);
        assert_eq!(
            triangulate(&p1, &out1, &p2, &out2, 1e-3),
            Err(TriangulationError::Behind)
        );
    }

    #[test]
    fn the_range_is_within_its_uncertainty_in_95_percent_of_noisy_frames() {
        // Two units 0.3 m apart on the head's Y axis; targets from 0.5 to 5 m in front,
        // each direction off by the vision's noise (0.05 degree: a few tenths of a pixel
        // at 440 px per radian, plus the unit's position step of 0.05 degree).
        let (p1, p2) = (Vector3::new(0.0, -0.15, 0.0), Vector3::new(0.0, 0.15, 0.0));
        let std = 0.05f64.to_radians();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut inside_1sigma = 0usize;
        let mut inside_2sigma = 0usize;
        let frames = 4000;
        for k in 0..frames {
            let range = 0.5 + 4.5 * (k as f64 / (frames - 1) as f64);
            let az = (rng.random::<f64>() - 0.5) * 40f64.to_radians();
            let el = (rng.random::<f64>() - 0.5) * 20f64.to_radians();
            let target = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * range;
            let noisy = |d: Vector3<f64>, rng: &mut ChaCha8Rng| {
                let d = d.normalize();
                let [a, b] = across(&d);
                (d + a * (std * normal(rng)) + b * (std * normal(rng))).normalize()
            };
            let d1 = noisy(target - p1, &mut rng);
            let d2 = noisy(target - p2, &mut rng);
            let r = triangulate(&p1, &d1, &p2, &d2, std).unwrap();
            let error = (r.range_m - target.norm()).abs();
            inside_1sigma += usize::from(error <= r.range_std_m);
            inside_2sigma += usize::from(error <= 2.0 * r.range_std_m);
        }
        // A Gaussian error is within 2 sigma 95.4 % of the time, within 1 sigma 68 %:
        // the reported uncertainty is neither too small nor too large.
        let (f1, f2) = (
            inside_1sigma as f64 / frames as f64,
            inside_2sigma as f64 / frames as f64,
        );
        assert!(f2 >= 0.95, "within 2 sigma {f2}");
        assert!((0.6..0.76).contains(&f1), "within 1 sigma {f1}");
    }
}
