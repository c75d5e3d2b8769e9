//! Tracking scenario files: a scripted target replayed through the whole
//! pipeline of one or more sides (thesis 7.3, Fig. 7.5 and 7.6).
//!
//! ```toml
//! name = "sinusoid 0.7 Hz"     # optional, defaults to the file name
//! duration_s = 10.0
//! seed = 1
//! controller = "mpc"           # or "pid" (the baseline)
//! sides = ["right"]            # optional: the sides that run (default: the first)
//! start = "on_target"          # or "scanning": the planner has to find it first
//! base_config = "FILE.toml"    # optional, relative to this file; default: the embedded one
//!
//! # The target per axis, in the first side's pan and tilt angles (degrees),
//! # with the keys of `sim.target.pan` in the configuration: kind = "constant"
//! # (deg), "sinusoid" (centre_deg, amplitude_deg, frequency_hz),
//! # "constant_accel" (start_deg, base_speed_deg_s, base_duration_s,
//! # accel_deg_s2), "waypoints" (points_s_deg), "band_limited" (centre_deg,
//! # rms_deg, max_frequency_hz, optional components and seed).
//! [target.pan]
//! kind = "sinusoid"
//! centre_deg = 44.0
//! amplitude_deg = 4.0
//! frequency_hz = 0.7
//! [target.tilt]
//! kind = "constant"
//! deg = 0.0
//!
//! [config]                     # optional overrides, same keys as the configuration
//! head.frame_rate_hz = 30.0
//! ```
//!
//! The scenario is turned into a configuration document (the base, the
//! overrides, then what the scenario fixes) and that document goes through the
//! configuration reader, so every value is checked as in any configuration.

use std::path::{Path, PathBuf};

use toml::{Table, Value};

/// What is wrong with a scenario.
#[derive(Debug, thiserror::Error)]
pub enum TrackingScenarioError {
    #[error("cannot read tracking scenario {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("tracking scenario {path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("tracking scenario {path}: the configuration it makes is invalid: {source}")]
    Config {
        path: PathBuf,
        source: crate::config::ConfigError,
    },
}

/// How the run starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Start {
    /// The camera looks at the target at t = 0 (the seed's experiments).
    OnTarget,
    /// The planner has to find the target first.
    Scanning,
}

/// A validated scenario with the configuration it runs.
#[derive(Debug, Clone)]
pub struct TrackingScenario {
    pub name: String,
    pub(crate) path: PathBuf,
    pub duration_s: f64,
    pub config: crate::config::Config,
}

const KEYS: &[&str] = &[
    "name",
    "duration_s",
    "seed",
    "controller",
    "sides",
    "start",
    "base_config",
    "target",
    "config",
];

impl TrackingScenario {
    pub fn load(path: &Path) -> Result<TrackingScenario, TrackingScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| TrackingScenarioError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        TrackingScenario::from_toml(&text, path)
    }

    /// The scenario at `path` with `overrides` (configuration keys, as a
    /// `[config]` table) merged over its own: a plant variation of the grid.
    pub fn load_varied(
        path: &Path,
        overrides: &Table,
    ) -> Result<TrackingScenario, TrackingScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| TrackingScenarioError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        TrackingScenario::parse(&text, path, Some(overrides))
    }

    pub(crate) fn from_toml(
        text: &str,
        path: &Path,
    ) -> Result<TrackingScenario, TrackingScenarioError> {
        TrackingScenario::parse(text, path, None)
    }

    fn parse(
        text: &str,
        path: &Path,
        variation: Option<&Table>,
    ) -> Result<TrackingScenario, TrackingScenarioError> {
        let invalid = |message: String| TrackingScenarioError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        let file: Table = text
            .parse()
            .map_err(|e: toml::de::Error| invalid(e.to_string()))?;
        for key in file.keys() {
            if !KEYS.contains(&key.as_str()) {
                return Err(invalid(format!(
                    "unknown key `{key}` (expected one of {})",
                    KEYS.join(", ")
                )));
            }
        }
        let duration_s = number(&file, "duration_s").map_err(invalid)?;
        if !(duration_s > 0.0 && duration_s <= 24.0 * 3600.0) {
            return Err(invalid(format!(
                "`duration_s` must be in (0, 86400] seconds, found {duration_s}"
            )));
        }
        let seed = match file.get("seed") {
            Some(Value::Integer(seed)) if *seed >= 0 => *seed,
            Some(other) => {
                return Err(invalid(format!(
                    "`seed` must be a non-negative integer, found {other}"
                )));
            }
            None => 1,
        };
        let controller = choice(&file, "controller", &["mpc", "pid"], "mpc").map_err(invalid)?;
        let start = match choice(&file, "start", &["on_target", "scanning"], "on_target")
            .map_err(invalid)?
        {
            "scanning" => Start::Scanning,
            _ => Start::OnTarget,
        };
        let base_text = match file.get("base_config") {
            Some(Value::String(base)) => {
                let base_path = path.parent().unwrap_or(Path::new(".")).join(base);
                std::fs::read_to_string(&base_path).map_err(|e| {
                    invalid(format!(
                        "cannot read base_config {}: {e}",
                        base_path.display()
                    ))
                })?
            }
            Some(other) => {
                return Err(invalid(format!(
                    "`base_config` must be a path, found {other}"
                )));
            }
            None => crate::config::DEFAULT_TOML.to_string(),
        };
        let mut document: Table = base_text
            .parse()
            .map_err(|e: toml::de::Error| invalid(format!("base configuration: {e}")))?;
        // Every tracking figure is the driver's: the real session and the
        // byte-level emulator, binary protocol, in virtual time, unless the
        // scenario's own [config] says otherwise.
        through_the_emulator(&mut document);
        if let Some(overrides) = file.get("config") {
            let Value::Table(overrides) = overrides else {
                return Err(invalid(
                    "`config` must be a table of configuration keys".into(),
                ));
            };
            merge(&mut document, overrides);
        }
        if let Some(variation) = variation {
            merge(&mut document, variation);
        }
        let sides = keep_sides(&mut document, file.get("sides")).map_err(invalid)?;
        let mount_yaw_deg = first_mount_yaw(&document, &sides[0]);
        let target = file
            .get("target")
            .and_then(Value::as_table)
            .ok_or_else(|| {
                invalid("missing table `target` with `target.pan` and `target.tilt`".into())
            })?;
        let script = |axis: &str, offset_deg: f64| -> Result<Value, TrackingScenarioError> {
            let Some(Value::Table(t)) = target.get(axis) else {
                return Err(invalid(format!("missing table `target.{axis}`")));
            };
            Ok(Value::Table(shift_script(t, offset_deg)))
        };
        let pan = script("pan", mount_yaw_deg)?;
        let tilt = script("tilt", 0.0)?;
        set(&mut document, &["sim", "seed"], Value::Integer(seed));
        set(
            &mut document,
            &["sim", "target", "motion"],
            Value::String("scripted".into()),
        );
        set(&mut document, &["sim", "target", "pan"], pan);
        set(&mut document, &["sim", "target", "tilt"], tilt);
        if let Some(Value::Table(target_table)) =
            document.get_mut("sim").and_then(|s| s.get_mut("target"))
        {
            target_table.remove("markov");
        }
        // A variation's `control.law` (`chameleon sim --set control.law="pid"`)
        // wins over the scenario's `controller`.
        let law_varied = variation
            .and_then(|v| v.get("control"))
            .and_then(Value::as_table)
            .is_some_and(|c| c.contains_key("law"));
        if !law_varied {
            set(
                &mut document,
                &["control", "law"],
                Value::String(controller.into()),
            );
        }
        if start == Start::OnTarget {
            set(
                &mut document,
                &["sim", "start_pointing"],
                Value::String("target".into()),
            );
        }
        let config_text = toml::to_string(&document)
            .map_err(|e| invalid(format!("cannot write the merged configuration: {e}")))?;
        let origin = format!("{} (merged configuration)", path.display());
        let config = crate::config::Config::from_toml(&config_text, &origin).map_err(|source| {
            TrackingScenarioError::Config {
                path: path.to_path_buf(),
                source,
            }
        })?;
        let name = match file.get("name") {
            Some(Value::String(name)) => name.clone(),
            _ => path
                .file_stem()
                .map_or_else(|| "scenario".into(), |s| s.to_string_lossy().into_owned()),
        };
        Ok(TrackingScenario {
            name,
            path: path.to_path_buf(),
            duration_s,
            config,
        })
    }
}

fn number(file: &Table, key: &str) -> Result<f64, String> {
    match file.get(key) {
        Some(Value::Float(x)) => Ok(*x),
        Some(Value::Integer(i)) => Ok(*i as f64),
        Some(other) => Err(format!("`{key}` must be a number, found {other}")),
        None => Err(format!("missing key `{key}`")),
    }
}

fn choice<'a>(
    file: &'a Table,
    key: &str,
    options: &[&'a str],
    default: &'a str,
) -> Result<&'a str, String> {
    match file.get(key) {
        None => Ok(default),
        Some(Value::String(s)) => options
            .iter()
            .find(|o| **o == s.as_str())
            .copied()
            .ok_or_else(|| {
                format!(
                    "`{key}` must be one of {}, found \"{s}\"",
                    options.join(", ")
                )
            }),
        Some(other) => Err(format!(
            "`{key}` must be one of {}, found {other}",
            options.join(", ")
        )),
    }
}

/// Deep merge: tables merge key by key, anything else replaces.
fn merge(into: &mut Table, from: &Table) {
    for (key, value) in from {
        match (into.get_mut(key), value) {
            (Some(Value::Table(a)), Value::Table(b)) => merge(a, b),
            _ => {
                into.insert(key.clone(), value.clone());
            }
        }
    }
}

/// Sets `path` (a dotted key, split) in `document` to `value`, making the
/// tables on the way (a value in the way is replaced by a table).
pub(crate) fn set(document: &mut Table, path: &[&str], value: Value) {
    let Some((last, parents)) = path.split_last() else {
        return;
    };
    let mut table = document;
    for key in parents {
        let entry = table
            .entry(key.to_string())
            .or_insert_with(|| Value::Table(Table::new()));
        if !entry.is_table() {
            *entry = Value::Table(Table::new());
        }
        let Value::Table(next) = entry else {
            return;
        };
        table = next;
    }
    table.insert(last.to_string(), value);
}

/// Keeps only the named sides (default: the first); returns their names.
fn keep_sides(document: &mut Table, wanted: Option<&Value>) -> Result<Vec<String>, String> {
    let Some(Value::Table(sides)) = document.get_mut("side") else {
        return Err("the configuration has no [side.NAME] tables".into());
    };
    let names: Vec<String> = match wanted {
        None => sides.keys().take(1).cloned().collect(),
        Some(Value::Array(items)) => items
            .iter()
            .map(|v| match v {
                Value::String(s) => Ok(s.clone()),
                other => Err(format!("`sides` must list side names, found {other}")),
            })
            .collect::<Result<_, _>>()?,
        Some(other) => {
            return Err(format!(
                "`sides` must be a list of side names, found {other}"
            ));
        }
    };
    if names.is_empty() {
        return Err("`sides` must name at least one side".into());
    }
    for name in &names {
        if !sides.contains_key(name) {
            let known: Vec<_> = sides.keys().cloned().collect();
            return Err(format!(
                "`sides` names \"{name}\", which the configuration does not have (it has {})",
                known.join(", ")
            ));
        }
    }
    sides.retain(|name, _| names.iter().any(|n| n.as_str() == name));
    Ok(names)
}

/// Sets `ptu.link = "emulator"` and `ptu.protocol = "binary"` on every
/// simulated side (a serial port is left alone).
fn through_the_emulator(document: &mut Table) {
    let Some(Value::Table(sides)) = document.get_mut("side") else {
        return;
    };
    for (_, side) in sides.iter_mut() {
        let Some(Value::Table(ptu)) = side.get_mut("ptu") else {
            continue;
        };
        if ptu.get("port").and_then(Value::as_str) == Some("sim") {
            ptu.insert("link".into(), Value::String("emulator".into()));
            ptu.insert("protocol".into(), Value::String("binary".into()));
        }
    }
}

fn first_mount_yaw(document: &Table, side: &str) -> f64 {
    document
        .get("side")
        .and_then(|s| s.get(side))
        .and_then(|s| s.get("mount_yaw_deg"))
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        .unwrap_or(0.0)
}

/// The axis script in head-frame degrees: the scenario gives pan angles of the
/// side, the simulated world wants azimuths (azimuth = mount yaw + pan).
fn shift_script(script: &Table, offset_deg: f64) -> Table {
    let mut shifted = script.clone();
    if offset_deg == 0.0 {
        return shifted;
    }
    for key in ["deg", "centre_deg", "start_deg"] {
        if let Some(v) = shifted.get_mut(key) {
            if let Some(x) = v.as_float().or_else(|| v.as_integer().map(|i| i as f64)) {
                *v = Value::Float(x + offset_deg);
            }
        }
    }
    if let Some(Value::Array(points)) = shifted.get_mut("points_s_deg") {
        for point in points.iter_mut() {
            if let Value::Array(pair) = point {
                if let Some(v) = pair.get_mut(1) {
                    if let Some(x) = v.as_float().or_else(|| v.as_integer().map(|i| i as f64)) {
                        *v = Value::Float(x + offset_deg);
                    }
                }
            }
        }
    }
    shifted
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{AxisScript, TargetMotion, TrackingLaw};

    const SINUSOID: &str = r#"
duration_s = 5
seed = 7
controller = "pid"
[target.pan]
kind = "sinusoid"
centre_deg = 44.0
amplitude_deg = 4.0
frequency_hz = 0.7
[target.tilt]
kind = "constant"
deg = 0.0
[config]
sim.camera.noise_std_grey = 1.5
"#;

    #[test]
    fn a_scenario_makes_a_checked_configuration_in_the_sides_angles() {
        let s = TrackingScenario::from_toml(SINUSOID, Path::new("sin.toml"));
        let s = match s {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(s.name, "sin");
        assert_eq!(s.config.sides.len(), 1);
        assert_eq!(s.config.sides[0].name, "right");
        assert_eq!(s.config.sim.seed, 7);
        assert_eq!(s.config.sim.camera.noise_std_grey, 1.5);
        assert_eq!(s.config.control.law, TrackingLaw::Pid);
        let TargetMotion::Scripted { pan, .. } = &s.config.sim.target.motion else {
            panic!("scripted");
        };
        // The right side is mounted at -90 deg: pan 44 is azimuth -46.
        assert_eq!(
            *pan,
            AxisScript::Sinusoid {
                centre_deg: -46.0,
                amplitude_deg: 4.0,
                frequency_hz: 0.7
            }
        );
    }

    #[test]
    fn mistakes_are_named() {
        let cases = [
            ("duration_s = 5\nspeed = 3\n", "unknown key `speed`"),
            ("seed = 1\n", "missing key `duration_s`"),
            (
                "duration_s = 5\ncontroller = \"lqr\"\n",
                "`controller` must be one of mpc, pid",
            ),
            ("duration_s = 5\nsides = [\"middle\"]\n", "names \"middle\""),
            ("duration_s = 5\n", "missing table `target`"),
        ];
        for (text, expected) in cases {
            let message = match TrackingScenario::from_toml(text, Path::new("bad.toml")) {
                Ok(_) => String::new(),
                Err(e) => e.to_string(),
            };
            assert!(message.contains(expected), "{text:?}: {message}");
        }
        // A bad value inside the overrides goes through the configuration reader.
        let bad_override = SINUSOID.replace("noise_std_grey = 1.5", "noise_std_grey = -1");
        let message = TrackingScenario::from_toml(&bad_override, Path::new("bad.toml"))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(message.contains("sim.camera.noise_std_grey"), "{message}");
    }

    #[test]
    fn a_variation_s_law_wins_over_the_scenario_s_controller() {
        let law = |variation: Option<&str>| {
            let table: Option<Table> = variation.map(|v| match v.parse() {
                Ok(t) => t,
                Err(e) => panic!("{e}"),
            });
            match TrackingScenario::parse(SINUSOID, Path::new("sin.toml"), table.as_ref()) {
                Ok(s) => s.config.control.law,
                Err(e) => panic!("{e}"),
            }
        };
        assert_eq!(law(None), TrackingLaw::Pid);
        assert_eq!(law(Some("control.law = \"mpc\"")), TrackingLaw::Mpc);
        assert_eq!(law(Some("control.pid.kd = 0.5")), TrackingLaw::Pid);
    }

    #[test]
    fn band_limited_motion_draws_its_phases_from_its_seed() {
        let phases = |seed: u32| {
            let text = SINUSOID.replace(
                "kind = \"sinusoid\"\ncentre_deg = 44.0\namplitude_deg = 4.0\nfrequency_hz = 0.7",
                &format!(
                    "kind = \"band_limited\"\ncentre_deg = 44.0\nrms_deg = 3.0\n\
                     max_frequency_hz = 0.8\nseed = {seed}"
                ),
            );
            let s = match TrackingScenario::from_toml(&text, Path::new("band.toml")) {
                Ok(s) => s,
                Err(e) => panic!("{e}"),
            };
            let TargetMotion::Scripted { pan, .. } = s.config.sim.target.motion else {
                panic!("scripted");
            };
            let AxisScript::BandLimited {
                centre_deg,
                amplitude_deg,
                max_frequency_hz,
                phases_rad,
            } = pan
            else {
                panic!("band-limited: {pan:?}");
            };
            assert_eq!(centre_deg, -46.0);
            assert!((amplitude_deg - 3.0 * (2.0_f64 / 16.0).sqrt()).abs() < 1e-12);
            assert_eq!(max_frequency_hz, 0.8);
            phases_rad
        };
        assert_eq!(phases(5).len(), 16);
        assert_eq!(phases(5), phases(5));
        assert_ne!(phases(5), phases(6));
    }
}
