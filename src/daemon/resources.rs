//! Start-up checks: every table, port and camera the configuration names must
//! be there before anything starts, so the head never runs half-configured.
//!
//! The check is a list of [`Resource`]s, each with the configuration key that
//! names it; [`required`] builds the list from a configuration (adding a kind
//! of resource is one line there), [`missing`] returns the ones that are not
//! there. The daemon refuses to start with exit code [`EXIT_MISSING`] and one
//! line per missing resource.

use std::path::{Path, PathBuf};

use crate::config::{CameraSource, Config, PtuPort, TrackingLaw};

/// Exit code of `chameleon run` when a named resource is missing.
pub const EXIT_MISSING: u8 = 3;

/// Something the configuration names that must exist at start-up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Resource {
    pub(crate) kind: ResourceKind,
    /// The configuration key that names it (`side.right.ptu.port`).
    pub(crate) key: String,
    pub(crate) path: PathBuf,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ResourceKind {
    /// A serial port with a PTU on it: a character device (or a pty link).
    SerialPort,
    /// A V4L2 camera device.
    Camera,
    /// A recorded camera's folder, with its timestamp file.
    RecordedCamera,
    /// An explicit MPC table file.
    Table,
}

impl ResourceKind {
    pub(crate) fn word(self) -> &'static str {
        match self {
            ResourceKind::SerialPort => "serial port",
            ResourceKind::Camera => "camera",
            ResourceKind::RecordedCamera => "recorded camera folder",
            ResourceKind::Table => "MPC table",
        }
    }
}

/// Every resource the configuration names.
pub(crate) fn required(config: &Config) -> Vec<Resource> {
    let mut list = Vec::new();
    for side in &config.sides {
        if let PtuPort::Serial(path) = &side.ptu.port {
            list.push(Resource {
                kind: ResourceKind::SerialPort,
                key: format!("side.{}.ptu.port", side.name),
                path: PathBuf::from(path),
            });
        }
        match &side.camera.source {
            CameraSource::Sim => {}
            CameraSource::Recorded { dir } => list.push(Resource {
                kind: ResourceKind::RecordedCamera,
                key: format!("side.{}.camera.recorded_dir", side.name),
                path: dir.clone(),
            }),
            CameraSource::V4l2(v4l2) => list.push(Resource {
                kind: ResourceKind::Camera,
                key: format!("side.{}.camera.device", side.name),
                path: v4l2.device.path(),
            }),
        }
    }
    // MPC tables read from a directory (the compiled-in ones cannot be
    // missing): one line per table file the tracking controller loads. A
    // configuration whose problems cannot even be built is left to the
    // loader, which says why.
    if let (TrackingLaw::Mpc, Some(dir)) = (config.control.law, &config.mpc.tables_dir) {
        if let Ok(problems) = crate::mpc::head::distinct_problems(config) {
            for raw in &problems {
                list.push(Resource {
                    kind: ResourceKind::Table,
                    key: "mpc.tables_dir".to_string(),
                    path: dir.join(crate::mpc::head::file_name(raw)),
                });
            }
        }
    }
    list
}

/// Why a resource is not usable, or `None` when it is.
pub(crate) fn problem(resource: &Resource) -> Option<String> {
    let path: &Path = &resource.path;
    let why = match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => "does not exist".to_string(),
        Err(e) => format!("cannot be read: {e}"),
        Ok(meta) => match resource.kind {
            ResourceKind::SerialPort | ResourceKind::Camera => {
                use std::os::unix::fs::FileTypeExt;
                if meta.file_type().is_char_device() {
                    return None;
                }
                "is not a character device".to_string()
            }
            ResourceKind::Table => {
                if meta.is_file() {
                    return None;
                }
                "is not a file".to_string()
            }
            ResourceKind::RecordedCamera => {
                let timestamps = crate::vision::camera::TIMESTAMPS_FILE;
                if !meta.is_dir() {
                    "is not a folder".to_string()
                } else if path.join(timestamps).is_file() {
                    return None;
                } else {
                    format!("has no {timestamps}")
                }
            }
        },
    };
    Some(format!(
        "{} {} (`{}`) {why}",
        resource.kind.word(),
        path.display(),
        resource.key
    ))
}

/// One line per resource that is not there, in configuration order.
pub(crate) fn missing(resources: &[Resource]) -> Vec<String> {
    resources.iter().filter_map(problem).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::DEFAULT_TOML;

    #[test]
    fn names_each_missing_port_with_its_key() {
        let text = DEFAULT_TOML
            .replacen("port = \"sim\"", "port = \"/dev/null\"", 1)
            .replacen("port = \"sim\"", "port = \"/nonexistent/ttyUSB7\"", 1);
        let config = Config::from_toml(&text, "t.toml").unwrap();
        let list = required(&config);
        assert_eq!(list.len(), 2);
        // /dev/null is a character device: there.
        assert_eq!(
            missing(&list),
            ["serial port /nonexistent/ttyUSB7 (`side.left.ptu.port`) does not exist"]
        );
    }

    #[test]
    fn a_plain_file_is_not_a_port() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("tty");
        std::fs::write(&file, "").unwrap();
        let resource = Resource {
            kind: ResourceKind::SerialPort,
            key: "side.x.ptu.port".into(),
            path: file,
        };
        assert!(problem(&resource).is_some_and(|p| p.ends_with("is not a character device")));
    }

    #[test]
    fn every_table_of_a_tables_dir_is_named_when_missing() {
        let text = DEFAULT_TOML.replacen(
            "[mpc]\n",
            "[mpc]\ntables_dir = \"/nonexistent/tables\"\n",
            1,
        );
        let config = Config::from_toml(&text, "t.toml").unwrap();
        let list = required(&config);
        // One file per distinct table of the default head (the sides share
        // theirs, and so do the axes): pursuit and f_1..f_N_max.
        let tables = crate::mpc::head::distinct_problems(&config).unwrap().len();
        assert_eq!(tables, config.mpc.saccade.max_horizon + 1);
        assert_eq!(list.len(), tables);
        let problems = missing(&list);
        assert_eq!(problems.len(), tables);
        assert!(
            problems
                .iter()
                .all(|p| p.contains("/nonexistent/tables/") && p.contains("`mpc.tables_dir`")),
            "{problems:?}"
        );
    }

    #[test]
    fn camera_sources_name_their_folder_or_device() {
        use crate::config::{V4l2DeviceName, V4l2Format, V4l2Source};
        let mut config = Config::embedded_default().unwrap();
        config.sides[0].camera.source = CameraSource::Recorded {
            dir: "/nonexistent/rec/right".into(),
        };
        config.sides[1].camera.source = CameraSource::V4l2(V4l2Source {
            device: V4l2DeviceName::Index(97),
            frame_rate_hz: 30,
            pixel_format: V4l2Format::Yuyv,
        });
        assert_eq!(
            missing(&required(&config)),
            [
                "recorded camera folder /nonexistent/rec/right (`side.right.camera.recorded_dir`) does not exist",
                "camera /dev/video97 (`side.left.camera.device`) does not exist",
            ]
        );
    }

    #[test]
    fn the_simulated_head_needs_nothing() {
        let config = Config::embedded_default().unwrap();
        assert!(required(&config).is_empty());
    }
}
