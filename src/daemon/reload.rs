//! SIGHUP: reading the configuration again, deciding whether the running head
//! can take it, and swapping it in whole or not at all.
//!
//! The new file is validated first, exactly as at start-up (every problem
//! with its file:line:col). Then the keys that differ from the running
//! configuration are listed by comparing the two TOML documents key by key;
//! every changed key must be one the running graph can take live
//! ([`LIVE_KEYS`]). If any is not, nothing is applied and the refusal names
//! each such key with "needs a restart". An added or removed key counts as
//! changed (so writing out a default that was implicit is a change too).
//!
//! Why so few keys are live: every other value is built into a running task
//! (the units' limits into the driver session, the cameras' intrinsics into
//! vision, the planner's model into its tables, the sides into the graph's
//! shape). Changing them safely means rebuilding that task, i.e. a restart,
//! which systemd does in a few seconds. Keys become live one by one as their
//! task learns to take a new value from the configuration watch.

use crate::config::{Config, ConfigError};

/// Keys the running head applies without a restart.
pub(crate) const LIVE_KEYS: &[&str] = &[
    "record.flush_every_lines",
    "record.max_bytes",
    "record.keep_files",
];

/// What a reload did.
#[derive(Debug)]
pub(crate) enum ReloadOutcome {
    /// The new configuration is in force; these keys changed.
    Applied {
        config: Box<Config>,
        changed: Vec<String>,
    },
    /// Nothing changed.
    Unchanged,
    /// The running configuration stays; one line per reason.
    Refused { errors: Vec<String> },
}

/// Decides on `new_text` (read from `origin`) against the running
/// configuration's text (pure: no file is read here).
pub(crate) fn decide(running_text: &str, new_text: &str, origin: &str) -> ReloadOutcome {
    let config = match Config::from_file_text(new_text, std::path::Path::new(origin)) {
        Ok(config) => config,
        Err(ConfigError::Invalid(problems)) => {
            return ReloadOutcome::Refused {
                errors: problems.iter().map(|p| p.to_string()).collect(),
            };
        }
        Err(e) => {
            return ReloadOutcome::Refused {
                errors: vec![e.to_string()],
            };
        }
    };
    let changed = match (parse(running_text), parse(new_text)) {
        (Some(old), Some(new)) => changed_keys(&old, &new),
        // The running text was valid when it was loaded; the new one just
        // validated. Neither can fail to parse: refuse rather than guess.
        _ => {
            return ReloadOutcome::Refused {
                errors: vec![format!(
                    "{origin}: cannot compare with the running configuration"
                )],
            };
        }
    };
    if changed.is_empty() {
        return ReloadOutcome::Unchanged;
    }
    let needs_restart: Vec<String> = changed
        .iter()
        .filter(|key| !LIVE_KEYS.contains(&key.as_str()))
        .map(|key| format!("{origin}: `{key}` changed: needs a restart"))
        .collect();
    if needs_restart.is_empty() {
        ReloadOutcome::Applied {
            config: Box::new(config),
            changed,
        }
    } else {
        ReloadOutcome::Refused {
            errors: needs_restart,
        }
    }
}

fn parse(text: &str) -> Option<toml::Table> {
    text.parse::<toml::Table>().ok()
}

/// Dotted paths of every key whose value differs, in the order of the new
/// document (then keys only the old one has).
pub(crate) fn changed_keys(old: &toml::Table, new: &toml::Table) -> Vec<String> {
    let mut out = Vec::new();
    diff_tables("", old, new, &mut out);
    out
}

fn diff_tables(prefix: &str, old: &toml::Table, new: &toml::Table, out: &mut Vec<String>) {
    let path = |key: &str| {
        if prefix.is_empty() {
            key.to_string()
        } else {
            format!("{prefix}.{key}")
        }
    };
    for (key, new_value) in new {
        match (old.get(key), new_value) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => {
                diff_tables(&path(key), a, b, out)
            }
            (Some(old_value), _) if old_value == new_value => {}
            _ => out.push(path(key)),
        }
    }
    for key in old.keys() {
        if !new.contains_key(key) {
            out.push(path(key));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::DEFAULT_TOML;

    #[test]
    fn an_invalid_file_is_refused_with_its_problems() {
        let broken = DEFAULT_TOML.replace("frame_rate_hz = 30.0", "frame_rate_hz = \"fast\"");
        match decide(DEFAULT_TOML, &broken, "head.toml") {
            ReloadOutcome::Refused { errors } => {
                assert_eq!(errors.len(), 1, "{errors:?}");
                assert!(errors[0].starts_with("head.toml:"), "{errors:?}");
                assert!(errors[0].contains("head.frame_rate_hz"), "{errors:?}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn live_keys_are_applied() {
        let new = DEFAULT_TOML.replace("keep_files = 4", "keep_files = 9");
        match decide(DEFAULT_TOML, &new, "head.toml") {
            ReloadOutcome::Applied { config, changed } => {
                assert_eq!(changed, ["record.keep_files"]);
                assert_eq!(config.record.keep_files, 9);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn other_keys_need_a_restart_and_nothing_is_applied() {
        let new = DEFAULT_TOML
            .replace("keep_files = 4", "keep_files = 9")
            .replacen("port = \"sim\"", "port = \"/dev/ttyUSB0\"", 1);
        match decide(DEFAULT_TOML, &new, "head.toml") {
            ReloadOutcome::Refused { errors } => {
                assert_eq!(
                    errors,
                    ["head.toml: `side.right.ptu.port` changed: needs a restart"]
                );
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_same_configuration_changes_nothing() {
        let reformatted = DEFAULT_TOML.replace("frame_rate_hz = 30.0", "frame_rate_hz = 30.000");
        assert!(matches!(
            decide(DEFAULT_TOML, &reformatted, "head.toml"),
            ReloadOutcome::Unchanged
        ));
    }

    #[test]
    fn added_and_removed_keys_count() {
        let old: toml::Table = "[a]\nx = 1\ny = 2\n".parse().unwrap();
        let new: toml::Table = "[a]\nx = 1\nz = 3\n[b]\nw = 1\n".parse().unwrap();
        assert_eq!(changed_keys(&old, &new), ["a.z", "a.y", "b"]);
    }
}
