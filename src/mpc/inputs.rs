//! What the head tables are made from, key by key, and whether a configuration's tables
//! are there.
//!
//! A table file's name carries the fingerprint of its problem ([`super::head::file_name`]),
//! and the problem is built from a handful of configuration keys ([`table_inputs`]: the
//! frame rate, each side's PTU acceleration, every `[mpc]` weight and range). `chameleon tables generate --config` writes those keys beside the tables
//! ([`MANIFEST_FILE`]) so that [`check`] can say *which* keys changed when the tables no
//! longer match, and give the exact command that makes new ones. `check-config` and `run`
//! both go through [`check`]: a stale table never reaches the controller.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::head::{HeadTables, distinct_problems};
use crate::config::{Config, MpcNorm, TrackingLaw};

/// The file `tables generate --config` writes beside the tables.
pub(crate) const MANIFEST_FILE: &str = "inputs.json";

/// Exit code of `check-config` (and `run`) when the tables do not match the configuration.
pub const EXIT_STALE: u8 = 2;

/// The configuration keys a table's problem is built from, with their values as text, in
/// a fixed order. Every key here changes some table's fingerprint and no other key does
/// (tested key by key against the default configuration).
pub(crate) fn table_inputs(config: &Config) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut put = |key: String, value: String| out.push((key, value));
    put(
        "head.frame_rate_hz".into(),
        config.head.frame_rate_hz.to_string(),
    );
    for side in &config.sides {
        let ptu = &side.ptu;
        let key = |k: &str| format!("side.{}.ptu.{k}", side.name);
        // Neither the travel nor max_speed_pos_s is here: the tables' outputs are clamped
        // to the speed at run time (head.rs), and neither is in a problem.
        put(key("accel_pos_s2"), ptu.accel_pos_s2.to_string());
        if config.mpc.pursuit.base_speed_target_accel_max_pos_s2 > 0.0 {
            // The base-speed pursuit's input bound is this speed per frame.
            put(key("base_speed_pos_s"), ptu.base_speed_pos_s.to_string());
        }
    }
    let norm = |n: MpcNorm| match n {
        MpcNorm::One => "1".to_string(),
        MpcNorm::Inf => "inf".to_string(),
    };
    let p = &config.mpc.pursuit;
    put("mpc.pursuit.horizon".into(), p.horizon.to_string());
    put("mpc.pursuit.norm".into(), norm(p.norm));
    put("mpc.pursuit.window_pos".into(), p.window_pos.to_string());
    put(
        "mpc.pursuit.error_rate_range_pos_s".into(),
        p.error_rate_range_pos_s.to_string(),
    );
    put(
        "mpc.pursuit.target_accel_max_pos_s2".into(),
        p.target_accel_max_pos_s2.to_string(),
    );
    put(
        "mpc.pursuit.weight_error".into(),
        p.weight_error.to_string(),
    );
    put(
        "mpc.pursuit.weight_error_rate".into(),
        p.weight_error_rate.to_string(),
    );
    put(
        "mpc.pursuit.weight_input".into(),
        p.weight_input.to_string(),
    );
    put(
        "mpc.pursuit.weight_input_rate".into(),
        p.weight_input_rate.to_string(),
    );
    put(
        "mpc.pursuit.base_speed_target_accel_max_pos_s2".into(),
        p.base_speed_target_accel_max_pos_s2.to_string(),
    );
    if p.base_speed_target_accel_max_pos_s2 > 0.0 {
        put(
            "mpc.pursuit.base_speed_error_rate_range_pos_s".into(),
            p.base_speed_error_rate_range_pos_s.to_string(),
        );
        put(
            "mpc.pursuit.base_speed_weight_input_rate".into(),
            p.base_speed_weight_input_rate.to_string(),
        );
    }
    let s = &config.mpc.saccade;
    put("mpc.saccade.max_horizon".into(), s.max_horizon.to_string());
    put("mpc.saccade.norm".into(), norm(s.norm));
    put(
        "mpc.saccade.target_accel_range_pos_s2".into(),
        s.target_accel_range_pos_s2.to_string(),
    );
    put(
        "mpc.saccade.terminal_window_fraction".into(),
        s.terminal_window_fraction.to_string(),
    );
    put(
        "mpc.saccade.weight_error".into(),
        s.weight_error.to_string(),
    );
    put(
        "mpc.saccade.weight_error_rate".into(),
        s.weight_error_rate.to_string(),
    );
    put(
        "mpc.saccade.weight_input".into(),
        s.weight_input.to_string(),
    );
    out
}

/// What `tables generate --config` records beside the tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Manifest {
    /// The configuration file the tables were made from.
    pub(crate) config: String,
    /// [`table_inputs`] of that configuration.
    pub(crate) inputs: BTreeMap<String, String>,
}

impl Manifest {
    pub(crate) fn of(config: &Config, config_path: &Path) -> Manifest {
        Manifest {
            config: config_path.display().to_string(),
            inputs: table_inputs(config).into_iter().collect(),
        }
    }
}

/// One key whose value differs between the tables and the configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ChangedKey {
    pub(crate) key: String,
    /// `None`: the key is not in that side (a side added or removed).
    pub(crate) tables: Option<String>,
    pub(crate) config: Option<String>,
}

impl std::fmt::Display for ChangedKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let show = |v: &Option<String>| v.clone().unwrap_or_else(|| "absent".into());
        write!(
            f,
            "{}: tables {}, configuration {}",
            self.key,
            show(&self.tables),
            show(&self.config)
        )
    }
}

/// The keys whose values differ, in key order.
pub(crate) fn changed_keys(
    tables: &BTreeMap<String, String>,
    config: &BTreeMap<String, String>,
) -> Vec<ChangedKey> {
    let mut keys: Vec<&String> = tables.keys().chain(config.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| tables.get(*k) != config.get(*k))
        .map(|k| ChangedKey {
            key: k.clone(),
            tables: tables.get(k).cloned(),
            config: config.get(k).cloned(),
        })
        .collect()
}

/// Why the tables of a configuration cannot be used.
#[derive(Debug, Clone, PartialEq)]
pub struct StaleTables {
    /// Where they were looked for (`None`: the tables compiled into the binary).
    pub(crate) dir: Option<PathBuf>,
    /// What the loader said.
    pub(crate) reason: String,
    /// The keys that changed, when it is known what the tables were made from.
    pub(crate) changed: Option<Vec<ChangedKey>>,
    /// The command that makes the right tables.
    pub(crate) generate: String,
}

impl std::fmt::Display for StaleTables {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let place = match &self.dir {
            Some(d) => format!("the MPC tables in {}", d.display()),
            None => {
                "the MPC tables compiled into the binary (those of config/default.toml)".to_string()
            }
        };
        writeln!(f, "{place} do not match this configuration:")?;
        match &self.changed {
            Some(keys) if !keys.is_empty() => {
                writeln!(f, "  keys that changed since the tables were made:")?;
                for k in keys {
                    writeln!(f, "    {k}")?;
                }
            }
            Some(_) => writeln!(f, "  {}", self.reason)?,
            None => writeln!(
                f,
                "  {} (no {MANIFEST_FILE} beside them says what they were made from)",
                self.reason
            )?,
        }
        write!(f, "  make them with: {}", self.generate)
    }
}

/// The `tables generate` command for a configuration file: into its `tables_dir`, or
/// into `mpc_tables/` beside it (and then `tables_dir` must be set).
pub(crate) fn generate_command(config: &Config, config_path: &Path) -> String {
    let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let file = absolute(config_path);
    match &config.mpc.tables_dir {
        Some(dir) => format!(
            "chameleon tables generate --config {} --out {}",
            file.display(),
            absolute(dir).display()
        ),
        None => {
            let dir = file
                .parent()
                .map(|p| p.join("mpc_tables"))
                .unwrap_or_else(|| PathBuf::from("mpc_tables"));
            format!(
                "chameleon tables generate --config {} --out {} (then set mpc.tables_dir = \"mpc_tables\" in [mpc])",
                file.display(),
                dir.display()
            )
        }
    }
}

/// What the tables of `dir` (or the compiled-in ones) were made from, if known.
fn recorded_inputs(dir: Option<&Path>) -> Option<BTreeMap<String, String>> {
    match dir {
        None => Config::embedded_default()
            .ok()
            .map(|c| table_inputs(&c).into_iter().collect()),
        Some(d) => {
            let text = std::fs::read_to_string(d.join(MANIFEST_FILE)).ok()?;
            serde_json::from_str::<Manifest>(&text)
                .ok()
                .map(|m| m.inputs)
        }
    }
}

/// Whether every table the configuration needs is there and made for it: `Ok` for the
/// PID baseline (no tables) and for tables that load; else what changed and the command.
pub fn check(config: &Config, config_path: &Path) -> Result<(), Box<StaleTables>> {
    if config.control.law != TrackingLaw::Mpc {
        return Ok(());
    }
    let dir = config.mpc.tables_dir.as_deref();
    let stale = |reason: String| {
        let changed = recorded_inputs(dir).map(|recorded| {
            let now: BTreeMap<String, String> = table_inputs(config).into_iter().collect();
            changed_keys(&recorded, &now)
        });
        Box::new(StaleTables {
            dir: dir.map(Path::to_path_buf),
            reason,
            changed,
            generate: generate_command(config, config_path),
        })
    };
    // The problems themselves may be impossible (w_max above the unit's acceleration...).
    distinct_problems(config).map_err(|e| stale(format!("the tables' problems: {e}")))?;
    HeadTables::load(config)
        .map(|_| ())
        .map_err(|e| stale(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::DEFAULT_TOML;
    use crate::messages::Axis;

    /// Every (side, axis, table) file name of a configuration.
    fn problem_files(config: &Config) -> Vec<String> {
        let mut out = Vec::new();
        for side in &config.sides {
            for axis in [Axis::Pan, Axis::Tilt] {
                let p = crate::mpc::head::axis_problems(config, side).unwrap();
                for raw in p.all() {
                    out.push(format!(
                        "{} {:?} {}",
                        side.name,
                        axis,
                        crate::mpc::head::file_name(raw)
                    ));
                }
            }
        }
        out
    }

    /// Slightly different values of the same type, to try in order (the first the schema
    /// accepts is used).
    fn nudges(value: &toml::Value) -> Vec<toml::Value> {
        match value {
            toml::Value::Integer(i) => {
                vec![toml::Value::Integer(i + 1), toml::Value::Integer(i - 1)]
            }
            toml::Value::Float(x) if *x == 0.0 => vec![toml::Value::Float(0.001)],
            toml::Value::Float(x) => {
                vec![toml::Value::Float(x * 1.01), toml::Value::Float(x * 0.99)]
            }
            toml::Value::String(s) if s == "inf" => vec![toml::Value::String("1".into())],
            _ => Vec::new(),
        }
    }

    /// Every leaf of a document with its dotted key.
    fn leaves(prefix: &str, table: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
        for (k, v) in table {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(t) => leaves(&key, t, out),
                other => out.push((key, other.clone())),
            }
        }
    }

    fn set(table: &mut toml::Table, key: &str, value: toml::Value) {
        let mut parts: Vec<&str> = key.split('.').collect();
        let last = parts.pop().unwrap();
        let mut t = table;
        for p in parts {
            t = t.get_mut(p).and_then(toml::Value::as_table_mut).unwrap();
        }
        t.insert(last.to_string(), value);
    }

    #[test]
    fn exactly_the_listed_keys_enter_the_tables_fingerprints() {
        // Every key of the default configuration, nudged one at a time: the tables'
        // file names change if and only if the key is a table input, and the manifest
        // comparison names exactly that key.
        let base_doc: toml::Table = toml::from_str(DEFAULT_TOML).unwrap();
        let base = Config::embedded_default().unwrap();
        let base_files = problem_files(&base);
        let base_inputs: BTreeMap<_, _> = table_inputs(&base).into_iter().collect();
        let mut all = Vec::new();
        leaves("", &base_doc, &mut all);
        let mut covered = Vec::new();
        for (key, value) in all {
            let candidates = nudges(&value);
            if candidates.is_empty() {
                continue;
            }
            let accepted = candidates.into_iter().find_map(|new| {
                let mut doc = base_doc.clone();
                set(&mut doc, &key, new);
                Config::from_toml(&toml::to_string(&doc).unwrap(), "nudged.toml").ok()
            });
            let Some(config) = accepted else {
                assert!(
                    !base_inputs.contains_key(&key),
                    "every nudge of table input {key} is refused by the schema: the test cannot cover it"
                );
                continue;
            };
            let files_changed = problem_files(&config) != base_files;
            let listed = base_inputs.contains_key(&key);
            assert_eq!(
                files_changed, listed,
                "{key}: fingerprints changed {files_changed}, listed as a table input {listed}"
            );
            if listed {
                let now: BTreeMap<_, _> = table_inputs(&config).into_iter().collect();
                let changed = changed_keys(&base_inputs, &now);
                // A key that switches a table on (the base-speed pursuit) also lists
                // that table's own inputs, absent before.
                assert_eq!(
                    changed
                        .iter()
                        .filter(|c| base_inputs.contains_key(&c.key))
                        .map(|c| c.key.as_str())
                        .collect::<Vec<_>>(),
                    [key.as_str()]
                );
                covered.push(key);
            }
        }
        let mut listed: Vec<&String> = base_inputs.keys().collect();
        listed.sort();
        covered.sort();
        assert_eq!(
            covered.iter().collect::<Vec<_>>(),
            listed,
            "every table input is covered by a nudge"
        );
    }

    #[test]
    fn the_default_configuration_matches_the_compiled_in_tables() {
        let config = Config::embedded_default().unwrap();
        assert_eq!(check(&config, Path::new("config/default.toml")), Ok(()));
    }

    #[test]
    fn a_changed_unit_is_refused_with_the_key_and_the_command() {
        let text = DEFAULT_TOML.replacen("accel_pos_s2 = 2000", "accel_pos_s2 = 3000", 1);
        let config = Config::from_toml(&text, "head.toml").unwrap();
        let stale = check(&config, Path::new("/etc/chameleon/head.toml")).unwrap_err();
        assert_eq!(
            stale.changed,
            Some(vec![ChangedKey {
                key: "side.right.ptu.accel_pos_s2".into(),
                tables: Some("2000".into()),
                config: Some("3000".into()),
            }])
        );
        let text = stale.to_string();
        assert!(
            text.contains(
                "chameleon tables generate --config /etc/chameleon/head.toml --out /etc/chameleon/mpc_tables"
            ),
            "{text}"
        );
    }

    #[test]
    fn a_tables_dir_with_a_manifest_names_the_changed_keys() {
        let dir = tempfile::tempdir().unwrap();
        let base = Config::embedded_default().unwrap();
        let manifest = Manifest::of(&base, Path::new("/x/head.toml"));
        std::fs::write(
            dir.path().join(MANIFEST_FILE),
            serde_json::to_string(&manifest).unwrap(),
        )
        .unwrap();
        let text = DEFAULT_TOML
            .replacen("frame_rate_hz = 30.0", "frame_rate_hz = 25.0", 1)
            .replacen(
                "[mpc]\n",
                &format!(
                    "[mpc]\ntables_dir = {:?}\n",
                    dir.path().display().to_string()
                ),
                1,
            );
        let config = Config::from_toml(&text, "head.toml").unwrap();
        let stale = check(&config, Path::new("/x/head.toml")).unwrap_err();
        let keys: Vec<String> = stale.changed.unwrap().into_iter().map(|c| c.key).collect();
        assert_eq!(keys, ["head.frame_rate_hz"]);
        assert!(stale.generate.contains(&format!(
            "--out {}",
            std::path::absolute(dir.path()).unwrap().display()
        )));
    }

    #[test]
    fn the_committed_tables_manifest_is_the_default_configurations() {
        // mpc_tables/inputs.json ships with the tables (the Debian package's
        // /usr/share/chameleon/mpc_tables): it must say what they were made from.
        let text = include_str!("../../mpc_tables/inputs.json");
        let manifest: Manifest = serde_json::from_str(text).unwrap();
        let base = Config::embedded_default().unwrap();
        assert_eq!(manifest.inputs, Manifest::of(&base, Path::new("x")).inputs);
    }

    #[test]
    fn the_pid_baseline_needs_no_tables() {
        let text = DEFAULT_TOML
            .replacen("law = \"mpc\"", "law = \"pid\"", 1)
            .replacen("accel_pos_s2 = 2000", "accel_pos_s2 = 3000", 1);
        let config = Config::from_toml(&text, "t.toml").unwrap();
        assert_eq!(check(&config, Path::new("t.toml")), Ok(()));
    }
}
