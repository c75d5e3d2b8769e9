//! The figures section 7.2 reads off its plots, computed from a trace:
//! - the Pearson correlation of two cameras' forward components (the first component of the
//!   line of sight, cos tilt cos pan): negative when one looks forward while the other looks
//!   back (Fig. 7.2a);
//! - the fraction of steps with the angle between two lines of sight above 90 degrees
//!   (Fig. 7.4c);
//! - for a scenario with `front` regions: the fraction of steps with at least one camera on
//!   the front, each camera's share of the steps on the front, and the number of hand-overs of
//!   the front between cameras (Fig. 7.2b);
//! - every camera's visit fraction per region (Fig. 7.3: who guards what).

use super::regions::Direction;
use super::scenario::Scenario;
use super::simulate::Trace;
use serde::Serialize;

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PairFigures {
    pub(crate) cameras: [usize; 2],
    /// None when a camera never moves (no variance).
    pub forward_correlation: Option<f64>,
    pub angle_above_90_fraction: f64,
    pub(crate) mean_angle_deg: f64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CameraFigures {
    pub name: String,
    /// Over regions 0..=M.
    pub visit_fraction: Vec<f64>,
    /// Fraction of steps on a front region.
    pub front_share: f64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    pub(crate) scenario: String,
    pub(crate) steps: usize,
    pub(crate) found_at_step: Option<usize>,
    pub(crate) found_by_camera: Option<usize>,
    pub pairs: Vec<PairFigures>,
    pub cameras: Vec<CameraFigures>,
    /// Fraction of steps with at least one camera on a front region (None without `front`).
    pub front_fraction: Option<f64>,
    /// How often the camera holding the front changed.
    pub front_handovers: Option<usize>,
}

fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len() as f64;
    if x.len() < 2 {
        return None;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx <= 1e-12 || syy <= 1e-12 {
        return None;
    }
    Some(sxy / (sxx * syy).sqrt())
}

/// The direction camera `l` looks at in every step.
pub(crate) fn directions(scenario: &Scenario, trace: &Trace, l: usize) -> Vec<Direction> {
    trace
        .steps
        .iter()
        .map(|s| {
            scenario
                .model
                .regions
                .centre(s.action[l])
                .unwrap_or(Direction {
                    pan_deg: 0.0,
                    tilt_deg: 0.0,
                })
        })
        .collect()
}

pub fn summarise(scenario: &Scenario, trace: &Trace) -> Summary {
    let model = &scenario.model;
    let cams = model.cameras.len();
    let steps = trace.steps.len();
    let dirs: Vec<Vec<Direction>> = (0..cams).map(|l| directions(scenario, trace, l)).collect();
    let mut pairs = Vec::new();
    for a in 0..cams {
        for b in a + 1..cams {
            let fa: Vec<f64> = dirs[a].iter().map(|d| d.unit()[0]).collect();
            let fb: Vec<f64> = dirs[b].iter().map(|d| d.unit()[0]).collect();
            let angles: Vec<f64> = dirs[a]
                .iter()
                .zip(&dirs[b])
                .map(|(x, y)| x.angle_to(y))
                .collect();
            let above = angles.iter().filter(|&&g| g > 90.0).count();
            pairs.push(PairFigures {
                cameras: [a, b],
                forward_correlation: pearson(&fa, &fb),
                angle_above_90_fraction: above as f64 / steps.max(1) as f64,
                mean_angle_deg: angles.iter().sum::<f64>() / steps.max(1) as f64,
            });
        }
    }
    let on_front = |r: usize| scenario.front.contains(&r);
    let cameras = model
        .cameras
        .iter()
        .enumerate()
        .map(|(l, c)| {
            let mut visit = vec![0.0; model.size()];
            let mut front = 0usize;
            for s in &trace.steps {
                visit[s.action[l]] += 1.0 / steps.max(1) as f64;
                front += usize::from(on_front(s.action[l]));
            }
            CameraFigures {
                name: c.name.clone(),
                visit_fraction: visit,
                front_share: front as f64 / steps.max(1) as f64,
            }
        })
        .collect();
    let (front_fraction, front_handovers) = if scenario.front.is_empty() {
        (None, None)
    } else {
        let mut covered = 0usize;
        let mut holder: Option<usize> = None;
        let mut handovers = 0usize;
        for s in &trace.steps {
            let there: Vec<usize> = (0..cams).filter(|&l| on_front(s.action[l])).collect();
            if !there.is_empty() {
                covered += 1;
                let keep = holder.is_some_and(|h| there.contains(&h));
                if !keep {
                    if holder.is_some() {
                        handovers += 1;
                    }
                    holder = Some(there[0]);
                }
            }
        }
        (Some(covered as f64 / steps.max(1) as f64), Some(handovers))
    };
    Summary {
        scenario: scenario.name.clone(),
        steps,
        found_at_step: trace.found.map(|f| f.0),
        found_by_camera: trace.found.map(|f| f.1),
        pairs,
        cameras,
        front_fraction,
        front_handovers,
    }
}
