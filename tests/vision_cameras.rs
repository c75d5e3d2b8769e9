//! Camera sources from the configuration (`side.NAME.camera.source`): the
//! errors that name their key, the start-up check of a recorded folder
//! (exit 3, as a missing port), and `--record-frames` replayed through the
//! recorded backend with the same detections.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use chameleon::config::{CameraSource, Config, DEFAULT_TOML};
use chameleon::daemon::{RunOptions, run};

/// The default configuration with one edit, which must apply.
fn with(from: &str, to: &str) -> String {
    assert!(
        DEFAULT_TOML.contains(from),
        "{from:?} is not in the default"
    );
    DEFAULT_TOML.replacen(from, to, 1)
}

/// The problems of a configuration that must be refused.
fn refused(text: &str) -> String {
    match Config::from_toml(text, "t.toml") {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    }
}

const RIGHT_CAMERA: &str = "[side.right.camera]\n";

#[test]
fn an_unknown_source_is_named_with_the_choices() {
    let text = with("source = \"sim\"", "source = \"webcam\"");
    let e = refused(&text);
    assert!(
        e.contains("`side.right.camera.source`: expected one of \"sim\", \"recorded\", \"v4l2\", found the string \"webcam\""),
        "{e}"
    );
}

#[test]
fn a_recorded_source_needs_its_folder() {
    let text = with("source = \"sim\"", "source = \"recorded\"");
    let e = refused(&text);
    assert!(
        e.contains("`side.right.camera.recorded_dir`: expected a string, found nothing: the key is missing from [side.right.camera]"),
        "{e}"
    );
}

#[test]
fn a_key_of_another_source_is_refused() {
    let text = with(
        RIGHT_CAMERA,
        "[side.right.camera]\nrecorded_dir = \"rec\"\n",
    );
    let e = refused(&text);
    assert!(
        e.contains(
            "`side.right.camera.recorded_dir`: expected no `recorded_dir` unless source = \"recorded\" (source is \"sim\")"
        ),
        "{e}"
    );
}

#[cfg(not(feature = "camera"))]
#[test]
fn v4l2_in_a_binary_without_the_camera_feature_says_which_feature() {
    let text = with("source = \"sim\"", "source = \"v4l2\"");
    let e = refused(&text);
    assert!(
        e.contains("`side.right.camera.source`: expected \"sim\" or \"recorded\": this binary was built without the `camera` feature"),
        "{e}"
    );
    assert!(e.contains("cargo build --features camera"), "{e}");
}

#[cfg(feature = "camera")]
#[test]
fn v4l2_reads_device_rate_and_format() {
    let text = with(
        "source = \"sim\"",
        "source = \"v4l2\"\ndevice = \"/dev/video3\"\nframe_rate_hz = 30\npixel_format = \"mjpeg\"",
    );
    let config = Config::from_toml(&text, "t.toml").expect("valid");
    match &config.sides[0].camera.source {
        CameraSource::V4l2(v) => {
            assert_eq!(v.device.path(), Path::new("/dev/video3"));
            assert_eq!(v.frame_rate_hz, 30);
            assert_eq!(v.pixel_format, chameleon::config::V4l2Format::Mjpeg);
        }
        other => panic!("{other:?}"),
    }
    // An index names /dev/videoN; a missing key is named.
    let text = with("source = \"sim\"", "source = \"v4l2\"\ndevice = 2");
    let e = refused(&text);
    assert!(e.contains("`side.right.camera.frame_rate_hz`"), "{e}");
    assert!(e.contains("`side.right.camera.pixel_format`"), "{e}");
}

#[test]
fn distortion_and_tracker_keys_are_read_and_checked() {
    let text = with("k1 = 0.0", "k1 = -0.21").replacen(
        "search_half_window_px = 48",
        "search_half_window_px = 30",
        1,
    );
    let config = Config::from_toml(&text, "t.toml").expect("valid");
    assert_eq!(config.sides[0].camera.lens.k1, -0.21);
    assert_eq!(config.sides[1].camera.lens.k1, 0.0);
    assert_eq!(config.vision.tracker.search_half_window_px, 30);
    // Contradictory thresholds, and a score out of range.
    let e = refused(&with("ncc_update_above = 0.85", "ncc_update_above = 0.5"));
    assert!(
        e.contains("`vision.ncc_update_above`: expected ncc_lost_below <= ncc_update_above <= ncc_refresh_below, found 0.6, 0.5, 0.95"),
        "{e}"
    );
    let e = refused(&with("ncc_lost_below = 0.6", "ncc_lost_below = 1.5"));
    assert!(
        e.contains("`vision.ncc_lost_below`: expected a number from -1 to 1"),
        "{e}"
    );
    // The keys are optional: without them, the documented defaults.
    let text: String = DEFAULT_TOML
        .lines()
        .filter(|l| !(l.starts_with("k1 =") || l.starts_with("ncc_lost_below =")))
        .map(|l| format!("{l}\n"))
        .collect();
    let config = Config::from_toml(&text, "t.toml").expect("valid");
    assert_eq!(config.sides[0].camera.lens.k1, 0.0);
    assert_eq!(config.vision.tracker.ncc_lost_below, 0.6);
}

/// `chameleon run --config FILE`: exit code and stderr.
fn run_binary(config: &Path, args: &[&str]) -> (Option<i32>, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_chameleon"))
        .arg("run")
        .arg("--config")
        .arg(config)
        .args(args)
        .output()
        .expect("the binary runs");
    (
        output.status.code(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn a_missing_recorded_folder_stops_the_start_with_exit_3() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let missing = dir.path().join("no-such-recording");
    let text = with(
        "source = \"sim\"",
        &format!(
            "source = \"recorded\"\nrecorded_dir = \"{}\"",
            missing.display()
        ),
    );
    let path = dir.path().join("head.toml");
    std::fs::write(&path, text).expect("written");
    let (code, stderr) = run_binary(&path, &["--duration", "1"]);
    assert_eq!(code, Some(3), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "recorded camera folder {} (`side.right.camera.recorded_dir`) does not exist",
            missing.display()
        )),
        "{stderr}"
    );
    // A folder without its timestamp file is named too.
    std::fs::create_dir(&missing).expect("created");
    let (code, stderr) = run_binary(&path, &["--duration", "1"]);
    assert_eq!(code, Some(3), "{stderr}");
    assert!(stderr.contains("has no timestamps.txt"), "{stderr}");
}

#[cfg(feature = "camera")]
#[test]
fn a_missing_v4l2_device_stops_the_start_with_exit_3() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let text = with(
        "source = \"sim\"",
        "source = \"v4l2\"\ndevice = \"/dev/chameleon-no-such-video\"\nframe_rate_hz = 30\npixel_format = \"yuyv\"",
    );
    let path = dir.path().join("head.toml");
    std::fs::write(&path, text).expect("written");
    let (code, stderr) = run_binary(&path, &["--duration", "1"]);
    assert_eq!(code, Some(3), "{stderr}");
    assert!(
        stderr.contains(
            "camera /dev/chameleon-no-such-video (`side.right.camera.device`) does not exist"
        ),
        "{stderr}"
    );
}

#[test]
fn an_unwritable_record_frames_path_is_bad_input() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let file = dir.path().join("a-file");
    std::fs::write(&file, "").expect("written");
    let config = dir.path().join("head.toml");
    std::fs::write(&config, DEFAULT_TOML).expect("written");
    let under_a_file = file.join("frames");
    let (code, stderr) = run_binary(
        &config,
        &[
            "--duration",
            "1",
            "--record-frames",
            under_a_file.to_str().expect("utf-8"),
        ],
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("--record-frames"), "{stderr}");
}

/// The default head with a target swinging 4 deg either side of forward,
/// where both cameras start: detections from the first second on.
fn swinging_target() -> String {
    let (Some(markov), Some(regions)) = (
        DEFAULT_TOML.find("[sim.target.markov]"),
        DEFAULT_TOML.find("[regions]"),
    ) else {
        panic!("the default has a Markov target and regions");
    };
    let script = "[sim.target.pan]\nkind = \"sinusoid\"\ncentre_deg = 0.0\namplitude_deg = 4.0\n\
                  frequency_hz = 0.3\n\n[sim.target.tilt]\nkind = \"constant\"\ndeg = 1.0\n\n";
    format!(
        "{}{script}{}",
        &DEFAULT_TOML[..markov],
        &DEFAULT_TOML[regions..]
    )
    .replacen("motion = \"markov\"", "motion = \"scripted\"", 1)
}

/// Each side's measurement per frame index, from a recording.
fn measurements(recording: &Path) -> BTreeMap<(String, u64), serde_json::Value> {
    let text = std::fs::read_to_string(recording).expect("the recording is there");
    text.lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).expect("JSON"))
        .filter(|l| l["kind"] == "cycle")
        .map(|l| {
            let side = l["side"].as_str().unwrap_or_default().to_string();
            let frame = l["frame"].as_u64().expect("a frame index");
            ((side, frame), l["measurement"].clone())
        })
        .collect()
}

#[test]
fn frames_recorded_from_a_run_replay_to_the_same_detections() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let frames = dir.path().join("frames");
    let live = Config::from_toml(&swinging_target(), "swing.toml").expect("valid");
    let options = |record: &Path, record_frames: Option<&Path>| RunOptions {
        duration: Some(Duration::from_secs(3)),
        record: Some(record.to_path_buf()),
        record_frames: record_frames.map(Path::to_path_buf),
        ..RunOptions::default()
    };
    let first = dir.path().join("live.jsonl");
    let summary = run(&live, &options(&first, Some(&frames))).expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    // The same head, its cameras replaying what was written.
    let mut replay = live.clone();
    for side in &mut replay.sides {
        side.camera.source = CameraSource::Recorded {
            dir: frames.join(&side.name),
        };
    }
    let second = dir.path().join("replay.jsonl");
    let summary = run(&replay, &options(&second, None)).expect("the replay starts");
    assert!(summary.is_clean(), "{summary}");
    let (live, replayed) = (measurements(&first), measurements(&second));
    let detections = live.values().filter(|m| !m.is_null()).count();
    assert!(detections >= 40, "only {detections} detections to compare");
    // Every frame the live run measured, the replay measured alike (the
    // replay may miss the last frame, delivered as the run stopped).
    let mut compared = 0;
    for (key, measured) in &live {
        if let Some(again) = replayed.get(key) {
            assert_eq!(measured, again, "side {} frame {}", key.0, key.1);
            compared += 1;
        }
    }
    assert!(compared + 2 >= live.len(), "{compared} of {}", live.len());
    // The recording's layout: a timestamp file and one PGM per frame.
    let right = frames.join("right");
    let timestamps = std::fs::read_to_string(right.join("timestamps.txt")).expect("written");
    let first_line = timestamps.lines().nth(1).expect("a frame");
    assert!(
        first_line.starts_with("0 0.000000 frame_000000.pgm "),
        "{first_line}"
    );
    assert!(right.join("frame_000000.pgm").is_file());
}
