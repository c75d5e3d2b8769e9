//! Scanning scenario files (TOML), in two stages: [`RawScenario`] mirrors the file (serde, unknown
//! fields rejected), [`Scenario`] is the validated model the program uses.
//!
//! ```toml
//! name = "1-D, two cameras"
//! reward = 60.0            # R
//! horizon = 3              # N
//! detection = 1.0          # d_i: one number for all regions, or a list for regions 1..=M
//! initial_belief = "stationary"  # or "outside", "uniform" (over 1..=M), or a list over 0..=M
//!
//! [regions]
//! ring = 10                # or: pan_cells = 12, tilt_cells = 4 (upper hemisphere)
//!
//! [transition]             # either `matrix = [[...]]`, (M+1) x (M+1), region 0 first, column j
//! appearance = 0.3         # the probabilities of leaving j; or these parameters:
//! staying = 0.63
//! exit = 0.3
//! # appearance_weights = [...]   # one per region, default all 1
//! # [[transition.path]]          # a preferred path (four-camera case)
//! # regions = [2, 1, 12, 11, 10]; ends = [2, 10]; staying = 0.5; exit = 0.2; appearance_weight = 4.0
//!
//! [[camera]]
//! name = "right"
//! reachable = [1, 2, 3, 4, 5, 6]   # or reachable_pan_deg = [0, 180] (clockwise from, to)
//! start = 1
//! cost = { kind = "quadratic_steps" }  # "quadratic_index", "angular" (scan, per_degree), "matrix"
//!
//! [summary]
//! front = [10, 1, 2]       # regions counted as "the front" in the summary figures
//!
//! [score]                  # optional, off when absent: belief updated with the tracker's score
//! present_mean = 0.8       # score of a detected target ~ N(0.8, 0.1)
//! present_sd = 0.1
//! absent_mean = 0.2        # score of an empty region (or a missed target) ~ N(0.2, 0.1)
//! absent_sd = 0.1
//! found_above = 0.6        # a score at or above this is a detection
//!
//! [learning]               # optional, off when absent: A learned online
//! prior_strength = 50.0    # pseudo-transitions per column from the configured A
//! refresh_every = 10       # steps between refreshes of the A the planner uses
//! ```

use super::belief::{Belief, BeliefError};
use super::model::{Camera, CostKind, ModelError, ScanModel};
use super::regions::{Regions, RegionsError};
use super::score::ScoreModel;
use super::transition::{PreferredPath, TransitionError, TransitionMatrix, TransitionParams};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// What is wrong with a scenario file.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ScenarioError {
    #[error("cannot read scenario {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("scenario is not valid TOML for this format: {0}")]
    Toml(#[from] toml::de::Error),
    #[error("[regions]: {0}")]
    Regions(#[from] RegionsError),
    #[error("[regions]: give either `ring` or both `pan_cells` and `tilt_cells`")]
    RegionLayout,
    #[error("[transition]: {0}")]
    Transition(#[from] TransitionError),
    #[error("[transition]: give either `matrix` or the parameters ({0})")]
    TransitionForm(&'static str),
    #[error("{0}")]
    Model(#[from] ModelError),
    #[error("camera `{camera}`: {problem}")]
    Camera { camera: String, problem: String },
    #[error("initial_belief: {0}")]
    InitialBelief(String),
    #[error("{0}")]
    Options(String),
    #[error("[summary]: front region {region} is not in 1..={regions}")]
    SummaryRegion { region: usize, regions: usize },
}

/// A number or one number per region.
#[derive(Debug, Deserialize, Clone)]
#[serde(untagged)]
pub(crate) enum RawPerRegion {
    All(f64),
    Each(Vec<f64>),
}

#[derive(Debug, Deserialize, Clone)]
#[serde(untagged)]
pub(crate) enum RawInitialBelief {
    Named(String),
    Vector(Vec<f64>),
}

#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawRegions {
    pub(crate) ring: Option<usize>,
    pub(crate) pan_cells: Option<usize>,
    pub(crate) tilt_cells: Option<usize>,
}

#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawPath {
    pub(crate) regions: Vec<usize>,
    pub(crate) ends: Vec<usize>,
    pub(crate) staying: f64,
    pub(crate) exit: f64,
    #[serde(default = "one")]
    pub(crate) appearance_weight: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawTransition {
    pub(crate) matrix: Option<Vec<Vec<f64>>>,
    pub(crate) appearance: Option<f64>,
    pub(crate) staying: Option<f64>,
    pub(crate) exit: Option<f64>,
    pub(crate) appearance_weights: Option<Vec<f64>>,
    #[serde(default)]
    pub(crate) path: Vec<RawPath>,
}

#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawCost {
    pub(crate) kind: String,
    pub(crate) scan: Option<f64>,
    pub(crate) per_degree: Option<f64>,
    pub(crate) matrix: Option<Vec<Vec<f64>>>,
}

#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawCamera {
    pub(crate) name: String,
    pub(crate) reachable: Option<Vec<usize>>,
    pub(crate) reachable_pan_deg: Option<[f64; 2]>,
    pub(crate) start: usize,
    pub(crate) cost: RawCost,
}

#[derive(Debug, Deserialize, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawSummary {
    #[serde(default)]
    pub(crate) front: Vec<usize>,
}

/// The file as written.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawScenario {
    #[serde(default)]
    pub(crate) name: String,
    pub(crate) reward: f64,
    pub(crate) horizon: usize,
    pub(crate) detection: RawPerRegion,
    pub(crate) initial_belief: Option<RawInitialBelief>,
    pub(crate) regions: RawRegions,
    pub(crate) transition: RawTransition,
    pub(crate) camera: Vec<RawCamera>,
    #[serde(default)]
    pub(crate) summary: RawSummary,
    pub(crate) score: Option<RawScore>,
    pub(crate) learning: Option<RawLearning>,
}

/// `[score]`: update with the tracker's score instead of yes/no (off when absent).
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawScore {
    pub(crate) present_mean: f64,
    pub(crate) present_sd: f64,
    pub(crate) absent_mean: f64,
    pub(crate) absent_sd: f64,
    /// A score at or above this is a detection.
    pub(crate) found_above: f64,
}

/// `[learning]`: learn A online (off when absent).
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawLearning {
    pub(crate) prior_strength: f64,
    /// Steps between two refreshes of the A the planner uses.
    pub(crate) refresh_every: usize,
}

/// Where the belief starts.
#[derive(Debug, Clone, PartialEq)]
pub enum InitialBelief {
    /// The stationary distribution of A (default): the target has been wandering for long.
    Stationary,
    /// All mass in region 0: nothing is in view yet.
    Outside,
    /// Uniform over regions 1..=M.
    Uniform,
    /// Explicit, over 0..=M.
    Vector(Vec<f64>),
}

impl InitialBelief {
    pub fn belief(&self, model: &ScanModel) -> Result<Belief, BeliefError> {
        let size = model.size();
        match self {
            InitialBelief::Stationary => Belief::try_new(model.transition.stationary(), size),
            InitialBelief::Outside => Ok(Belief::certain(0, size)),
            InitialBelief::Uniform => {
                let m = size - 1;
                let p = std::iter::once(0.0)
                    .chain(std::iter::repeat_n(1.0 / m as f64, m))
                    .collect();
                Belief::try_new(p, size)
            }
            InitialBelief::Vector(v) => Belief::try_new(v.clone(), size),
        }
    }
}

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    pub model: ScanModel,
    pub initial_belief: InitialBelief,
    /// Regions counted as "the front" by the summary.
    pub(crate) front: Vec<usize>,
    /// Score likelihood and the detection threshold; None: yes/no (the default).
    pub score: Option<(ScoreModel, f64)>,
    /// Online learning of A: prior strength and refresh period; None: fixed A (the default).
    pub learning: Option<(f64, usize)>,
}

/// Regions whose centre pan lies on the clockwise arc from `from` to `to` (degrees).
fn regions_on_arc(regions: &Regions, from: f64, to: f64) -> Vec<usize> {
    let width = (to - from).rem_euclid(360.0);
    let full = (to - from).abs() >= 360.0;
    (1..=regions.count())
        .filter(|&i| {
            regions.centre(i).is_some_and(|c| {
                full || (c.pan_deg - from).rem_euclid(360.0) <= width + 1e-9
                    || (c.pan_deg - from).rem_euclid(360.0) >= 360.0 - 1e-9
            })
        })
        .collect()
}

impl Scenario {
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text)
    }

    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        let raw: RawScenario = toml::from_str(text)?;
        Self::from_raw(raw)
    }

    pub(crate) fn from_raw(raw: RawScenario) -> Result<Self, ScenarioError> {
        let regions = match (
            raw.regions.ring,
            raw.regions.pan_cells,
            raw.regions.tilt_cells,
        ) {
            (Some(n), None, None) => Regions::ring(n)?,
            (None, Some(p), Some(t)) => Regions::grid(p, t)?,
            _ => return Err(ScenarioError::RegionLayout),
        };
        let m = regions.count();
        let t = raw.transition;
        let transition = match t.matrix {
            Some(rows) => {
                if t.appearance.is_some()
                    || t.staying.is_some()
                    || t.exit.is_some()
                    || t.appearance_weights.is_some()
                    || !t.path.is_empty()
                {
                    return Err(ScenarioError::TransitionForm("both were given"));
                }
                TransitionMatrix::try_new(m, rows)?
            }
            None => {
                let (Some(appearance), Some(staying), Some(exit)) =
                    (t.appearance, t.staying, t.exit)
                else {
                    return Err(ScenarioError::TransitionForm(
                        "parameters need appearance, staying and exit",
                    ));
                };
                TransitionParams {
                    appearance,
                    appearance_weights: t.appearance_weights,
                    staying,
                    exit,
                    paths: t
                        .path
                        .into_iter()
                        .map(|p| PreferredPath {
                            regions: p.regions,
                            ends: p.ends,
                            staying: p.staying,
                            exit: p.exit,
                            appearance_weight: p.appearance_weight,
                        })
                        .collect(),
                }
                .build(&regions)?
            }
        };
        let mut cameras = Vec::with_capacity(raw.camera.len());
        for c in raw.camera {
            let problem = |problem: &str| ScenarioError::Camera {
                camera: c.name.clone(),
                problem: problem.to_owned(),
            };
            let reachable = match (&c.reachable, c.reachable_pan_deg) {
                (Some(r), None) => r.clone(),
                (None, Some([from, to])) => regions_on_arc(&regions, from, to),
                _ => return Err(problem("give either `reachable` or `reachable_pan_deg`")),
            };
            let kind = match c.cost.kind.as_str() {
                "quadratic_index" => CostKind::QuadraticIndex,
                "quadratic_steps" => CostKind::QuadraticSteps,
                "angular" => CostKind::Angular {
                    scan: c.cost.scan.unwrap_or(1.0),
                    per_degree: c
                        .cost
                        .per_degree
                        .ok_or_else(|| problem("angular cost needs `per_degree`"))?,
                },
                "matrix" => CostKind::Matrix(
                    c.cost
                        .matrix
                        .clone()
                        .ok_or_else(|| problem("matrix cost needs `matrix`"))?,
                ),
                other => {
                    return Err(problem(&format!(
                        "unknown cost kind `{other}` (expected quadratic_index, quadratic_steps, \
                         angular or matrix)"
                    )));
                }
            };
            cameras.push(Camera::try_new(
                &c.name, &regions, &reachable, c.start, &kind,
            )?);
        }
        let detection = match raw.detection {
            RawPerRegion::All(d) => vec![d],
            RawPerRegion::Each(v) => v,
        };
        let model = ScanModel::try_new(
            regions,
            transition,
            &detection,
            cameras,
            raw.reward,
            raw.horizon,
        )?;
        let initial_belief = match raw.initial_belief {
            None => InitialBelief::Stationary,
            Some(RawInitialBelief::Named(n)) => match n.as_str() {
                "stationary" => InitialBelief::Stationary,
                "outside" => InitialBelief::Outside,
                "uniform" => InitialBelief::Uniform,
                other => {
                    return Err(ScenarioError::InitialBelief(format!(
                        "unknown `{other}` (expected stationary, outside, uniform or a list)"
                    )));
                }
            },
            Some(RawInitialBelief::Vector(v)) => InitialBelief::Vector(v),
        };
        initial_belief
            .belief(&model)
            .map_err(|e| ScenarioError::InitialBelief(e.to_string()))?;
        for &region in &raw.summary.front {
            if region == 0 || region > m {
                return Err(ScenarioError::SummaryRegion { region, regions: m });
            }
        }
        let score = match raw.score {
            None => None,
            Some(r) => {
                let m =
                    ScoreModel::try_new(r.present_mean, r.present_sd, r.absent_mean, r.absent_sd)
                        .map_err(|e| ScenarioError::Options(format!("[score]: {e}")))?;
                if !r.found_above.is_finite() {
                    return Err(ScenarioError::Options(
                        "[score]: found_above must be finite".into(),
                    ));
                }
                Some((m, r.found_above))
            }
        };
        let learning = match raw.learning {
            None => None,
            Some(l) => {
                if !(l.prior_strength.is_finite() && l.prior_strength > 0.0) || l.refresh_every == 0
                {
                    return Err(ScenarioError::Options(
                        "[learning]: prior_strength must be > 0 and refresh_every >= 1".into(),
                    ));
                }
                Some((l.prior_strength, l.refresh_every))
            }
        };
        Ok(Scenario {
            name: raw.name,
            model,
            initial_belief,
            front: raw.summary.front,
            score,
            learning,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"
reward = 10.0
horizon = 2
detection = 0.9
[regions]
ring = 4
[transition]
appearance = 0.3
staying = 0.6
exit = 0.2
[[camera]]
name = "a"
reachable = [1, 2, 3]
start = 1
cost = { kind = "quadratic_steps" }
"#;

    #[test]
    fn small_scenario_loads() {
        let s = Scenario::from_toml(SMALL).unwrap();
        assert_eq!(s.model.regions.count(), 4);
        assert_eq!(s.model.detection, vec![0.0, 0.9, 0.9, 0.9, 0.9]);
        assert_eq!(s.model.cameras[0].cost(1, 3), 5.0);
        assert!(s.model.cameras[0].cost(1, 4).is_infinite());
        assert!(s.model.cameras[0].cost(0, 1).is_infinite());
    }

    #[test]
    fn unknown_field_is_named() {
        let text = SMALL.replace("horizon = 2", "horizon = 2\nhorizn = 3");
        let err = Scenario::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains("horizn"), "{err}");
    }

    #[test]
    fn bad_column_is_named() {
        let text = SMALL.replace(
            "appearance = 0.3\nstaying = 0.6\nexit = 0.2",
            "matrix = [[1,0,0,0,0],[0,1,0,0,0],[0,0,1,0,0],[0,0,0,0.5,0],[0,0,0,0,1]]",
        );
        let err = Scenario::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains("column 3"), "{err}");
    }

    #[test]
    fn start_must_be_reachable() {
        let text = SMALL.replace("start = 1", "start = 4");
        let err = Scenario::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains("starts on region 4"), "{err}");
    }

    #[test]
    fn pan_arc_selects_a_half_with_front_and_back() {
        let g = Regions::grid(12, 2).unwrap();
        let right = regions_on_arc(&g, 0.0, 180.0);
        let left = regions_on_arc(&g, 180.0, 360.0);
        assert_eq!(right, vec![1, 2, 3, 4, 5, 6, 7, 13, 14, 15, 16, 17, 18, 19]);
        assert_eq!(
            left,
            vec![1, 7, 8, 9, 10, 11, 12, 13, 19, 20, 21, 22, 23, 24]
        );
    }
}
