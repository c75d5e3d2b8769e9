//! `chameleon check-config`: each kind of mistake gives its message and exit code 2.

use crate::support::{DEFAULT, binary, default_with, line_of, text, write};

/// Runs check-config on `config`; returns the exit code and stderr.
fn check(config: &str) -> (i32, String) {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = write(dir.path(), "head.toml", config);
    let output = binary()
        .arg("check-config")
        .arg(&path)
        .output()
        .expect("the binary runs");
    let (_, stderr) = text(&output);
    (
        output.status.code().unwrap_or(-1),
        stderr.replace(path.to_str().unwrap_or(""), "FILE"),
    )
}

#[test]
fn the_shipped_default_is_valid() {
    let output = binary()
        .args([
            "check-config",
            concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"),
        ])
        .output()
        .expect("the binary runs");
    assert_eq!(output.status.code(), Some(0), "{:?}", text(&output));
    assert!(text(&output).0.contains("ok (2 sides)"));
}

#[test]
fn a_misspelt_key_is_an_error_with_a_suggestion() {
    let config = default_with("frame_rate_hz = 30.0", "frame_rate_h = 30.0");
    let (code, stderr) = check(&config);
    assert_eq!(code, 2);
    let line = line_of(&config, "frame_rate_h =");
    assert!(
        stderr.contains(&format!("FILE:{line}:1: `head.frame_rate_h`: expected a known key (did you mean `frame_rate_hz`?), found the unknown key `frame_rate_h` = the number 30.0")),
        "{stderr}"
    );
    // The real key is then missing, and that is said too.
    assert!(stderr.contains("`head.frame_rate_hz`: expected a number from 1 to 240, found nothing: the key is missing from [head]"), "{stderr}");
    assert!(
        stderr.contains("2 problems in the configuration"),
        "{stderr}"
    );
}

#[test]
fn a_key_without_its_unit_is_unknown() {
    let config = default_with("[vision]\n", "[vision]\nexposure = 5\n");
    let (code, stderr) = check(&config);
    assert_eq!(code, 2);
    assert!(
        stderr.contains(
            "`vision.exposure`: expected one of the keys \"detector\", \"target_radius_deg\""
        ),
        "{stderr}"
    );
}

#[test]
fn a_value_of_the_wrong_type_names_what_was_found() {
    let config = default_with("baud = 9600", "baud = \"fast\"");
    let (code, stderr) = check(&config);
    assert_eq!(code, 2);
    let line = line_of(&config, "baud = \"fast\"");
    assert!(stderr.contains(&format!("FILE:{line}:8: `side.right.ptu.baud`: expected one of 600, 1200, 2400, 4800, 9600, 19200, 38400, found the string \"fast\"")), "{stderr}");
}

#[test]
fn a_value_out_of_range_gives_the_range() {
    let (code, stderr) = check(&default_with("frame_rate_hz = 30.0", "frame_rate_hz = 0"));
    assert_eq!(code, 2);
    assert!(
        stderr
            .contains("`head.frame_rate_hz`: expected a number from 1 to 240, found the integer 0"),
        "{stderr}"
    );
}

#[test]
fn a_word_outside_the_choices_lists_them() {
    let (code, stderr) = check(&default_with("backend = \"sim\"", "backend = \"real\""));
    assert_eq!(code, 2);
    assert!(
        stderr.contains(
            "`head.backend`: expected one of \"sim\", \"hardware\", found the string \"real\""
        ),
        "{stderr}"
    );
}

#[test]
fn a_missing_section_is_named() {
    let start = DEFAULT.find("[record]").expect("the default has [record]");
    let (code, stderr) = check(&DEFAULT[..start]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("`record`: expected a table [record], found nothing: the key is missing"),
        "{stderr}"
    );
}

#[test]
fn a_syntax_error_has_its_line_and_column() {
    let config = default_with("[planner]", "[planner");
    let (code, stderr) = check(&config);
    assert_eq!(code, 2);
    let line = line_of(&config, "[planner");
    assert!(stderr.contains(&format!("FILE:{line}:")), "{stderr}");
    assert!(stderr.contains("expected valid TOML"), "{stderr}");
}

#[test]
fn values_that_contradict_each_other_are_errors() {
    let config = default_with("start_region = 1", "start_region = 7").replacen(
        "tilt_min_pos = -907",
        "tilt_min_pos = 700",
        1,
    );
    let (code, stderr) = check(&config);
    assert_eq!(code, 2);
    assert!(stderr.contains("`side.right.start_region`: expected one of this side's regions [1, 2, 3, 4, 5, 6], found region 7"), "{stderr}");
    assert!(stderr.contains("`side.right.ptu.tilt_min_pos`: expected tilt_min_pos <= 0 <= tilt_max_pos and tilt_min_pos < tilt_max_pos, found tilt_min_pos = 700, tilt_max_pos = 604"), "{stderr}");
}

#[test]
fn a_region_outside_the_pan_limits_is_refused() {
    // With the right unit mounted forward, region 6 (behind) needs pan 180 deg
    // and the unit stops at 158.9 deg.
    let (code, stderr) = check(&default_with(
        "mount_yaw_deg = -90.0",
        "mount_yaw_deg = 0.0",
    ));
    assert_eq!(code, 2);
    assert!(stderr.contains("`side.right.regions`: expected regions inside the unit's range (pan -158.9..158.9 deg, tilt -46.6..31.1 deg), found region 6 at pan 180.0 deg"), "{stderr}");
}

#[test]
fn every_problem_is_listed_at_once() {
    let config = default_with("seed = 1", "seed = -1")
        .replacen("noise_std_grey = 3.0", "noise_std_grey = true", 1)
        .replacen("fx_px = 439.6", "fx_px = 0.0", 1);
    let (code, stderr) = check(&config);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("3 problems in the configuration"),
        "{stderr}"
    );
    for key in [
        "sim.seed",
        "sim.camera.noise_std_grey",
        "side.right.camera.fx_px",
    ] {
        assert!(stderr.contains(&format!("`{key}`")), "{key}: {stderr}");
    }
}

#[test]
fn a_missing_file_is_bad_input() {
    let output = binary()
        .args(["check-config", "/nonexistent/head.toml"])
        .output()
        .expect("the binary runs");
    assert_eq!(output.status.code(), Some(2));
    assert!(
        text(&output)
            .1
            .contains("cannot read configuration /nonexistent/head.toml")
    );
}

#[test]
fn run_refuses_an_invalid_configuration_with_the_same_messages() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = write(
        dir.path(),
        "bad.toml",
        &default_with("ring_count = 10", "ring_count = 1"),
    );
    let output = binary()
        .args(["run", "--duration", "1", "--config"])
        .arg(&path)
        .output()
        .expect("the binary runs");
    assert_eq!(output.status.code(), Some(2));
    assert!(
        text(&output).1.contains(
            "`regions.ring_count`: expected an integer from 2 to 360, found the integer 1"
        )
    );
}

#[test]
fn bad_command_line_arguments_exit_2() {
    let output = binary()
        .args(["run", "--duration", "soon"])
        .output()
        .expect("the binary runs");
    assert_eq!(output.status.code(), Some(2));
    assert!(
        text(&output)
            .1
            .contains("expected a number of seconds, found \"soon\"")
    );
}

#[test]
fn an_unwritable_recording_is_refused_before_the_head_moves() {
    let output = binary()
        .args([
            "run",
            "--duration",
            "1",
            "--record",
            "/nonexistent/dir/run.jsonl",
        ])
        .output()
        .expect("the binary runs");
    assert_eq!(output.status.code(), Some(2));
    assert!(
        text(&output)
            .1
            .contains("cannot create the recording /nonexistent/dir/run.jsonl")
    );
}

#[test]
fn the_emulator_link_needs_the_simulated_port_and_a_known_word() {
    // `link = "emulator"` runs the emulator in virtual time: not with a device.
    let on_device = default_with("port = \"sim\"\n# For", "port = \"/dev/ttyUSB0\"\n# For")
        .replacen("link = \"model\"", "link = \"emulator\"", 1);
    let (code, stderr) = check(&on_device);
    assert_eq!(code, 2, "{stderr}");
    let line = line_of(&on_device, "link = \"emulator\"");
    assert!(
        stderr.contains(&format!("FILE:{line}:8: `side.right.ptu.link`: expected link = \"emulator\" only with port = \"sim\"")),
        "{stderr}"
    );
    assert!(stderr.contains("found port = \"/dev/ttyUSB0\""), "{stderr}");
    let (code, stderr) = check(&default_with("link = \"model\"", "link = \"wire\""));
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("`side.right.ptu.link`: expected \"model\" or \"emulator\""),
        "{stderr}"
    );
    // Without the key the model link is meant.
    let (code, stderr) = check(&DEFAULT.replace("link = \"model\"\n", ""));
    assert_eq!(code, 0, "{stderr}");
}

#[test]
fn a_unit_that_differs_from_the_tables_exits_2_with_the_keys_and_the_command() {
    // A slower unit and a lower frame rate: the compiled-in tables (those of the default)
    // do not fit; check-config must say so before `run` refuses them.
    let config = default_with("accel_pos_s2 = 2000", "accel_pos_s2 = 3000").replacen(
        "frame_rate_hz = 30.0",
        "frame_rate_hz = 25.0",
        1,
    );
    let (code, stderr) = check(&config);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("side.right.ptu.accel_pos_s2: tables 2000, configuration 3000"),
        "{stderr}"
    );
    assert!(
        stderr.contains("head.frame_rate_hz: tables 30, configuration 25"),
        "{stderr}"
    );
    assert!(
        stderr.contains("make them with: chameleon tables generate --config FILE --out "),
        "{stderr}"
    );
}

#[test]
fn run_refuses_tables_made_for_another_unit_with_exit_2() {
    // A stale table never reaches the controller, and exit 2 keeps systemd from
    // restarting a service that a restart cannot fix (RestartPreventExitStatus=2).
    let dir = tempfile::tempdir().expect("a temporary directory");
    let config = default_with("accel_pos_s2 = 2000", "accel_pos_s2 = 3000");
    let path = write(dir.path(), "head.toml", &config);
    let output = binary()
        .args(["run", "--duration", "1", "--config"])
        .arg(&path)
        .output()
        .expect("the binary runs");
    let (_, stderr) = text(&output);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("side.right.ptu.accel_pos_s2: tables 2000, configuration 3000"),
        "{stderr}"
    );
    assert!(
        stderr.contains("chameleon tables generate --config"),
        "{stderr}"
    );
}

/// `camera.camera_info`: the intrinsics and distortion from a checkerboard
/// calibration's YAML file, next to the configuration.
mod camera_info {
    use super::*;
    use chameleon::config::Config;

    const ROS: &str = "image_width: 320\nimage_height: 240\ncamera_name: right\n\
        camera_matrix:\n  rows: 3\n  cols: 3\n  data: [441.2, 0, 158.3, 0, 440.7, 121.9, 0, 0, 1]\n\
        distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [\
        -0.12, 0.03, 0.0004, -0.0007, 0.0]\n";

    /// The default with the right side's lens keys replaced by `camera_info`.
    fn with_camera_info(file: &str) -> String {
        let lens = "fx_px = 439.6\nfy_px = 439.6\ncx_px = 159.5\ncy_px = 119.5\n";
        let start = DEFAULT.find(lens).expect("the right side's intrinsics");
        let coefficients = "k1 = 0.0\nk2 = 0.0\nk3 = 0.0\np1 = 0.0\np2 = 0.0\n";
        let end = start
            + DEFAULT[start..].find(coefficients).expect("its distortion")
            + coefficients.len();
        format!(
            "{}camera_info = \"{file}\"\n{}",
            &DEFAULT[..start],
            &DEFAULT[end..]
        )
    }

    #[test]
    fn a_ros_file_next_to_the_configuration_gives_the_intrinsics() {
        let dir = tempfile::tempdir().expect("a temporary directory");
        write(dir.path(), "right.yaml", ROS);
        let path = write(dir.path(), "head.toml", &with_camera_info("right.yaml"));
        // From another working directory: the path is the configuration's.
        let config = Config::load(&path).expect("valid");
        let right = &config.sides[0].camera;
        assert_eq!(config.sides[0].name, "right");
        assert_eq!(
            (
                right.lens.fx_px,
                right.lens.fy_px,
                right.lens.cx_px,
                right.lens.cy_px
            ),
            (441.2, 440.7, 158.3, 121.9)
        );
        assert_eq!(
            (
                right.lens.k1,
                right.lens.k2,
                right.lens.p1,
                right.lens.p2,
                right.lens.k3
            ),
            (-0.12, 0.03, 0.0004, -0.0007, 0.0)
        );
        // The other side keeps its keys.
        assert_eq!(config.sides[1].camera.lens.fx_px, 439.6);
        let output = binary()
            .arg("check-config")
            .arg(&path)
            .output()
            .expect("runs");
        assert_eq!(output.status.code(), Some(0), "{:?}", text(&output));
    }

    #[test]
    fn a_missing_bad_or_mismatched_file_or_a_duplicate_key_is_named() {
        let dir = tempfile::tempdir().expect("a temporary directory");
        write(dir.path(), "right.yaml", ROS);
        write(
            dir.path(),
            "vga.yaml",
            &ROS.replace(
                "image_width: 320\nimage_height: 240",
                "image_width: 640\nimage_height: 480",
            ),
        );
        write(
            dir.path(),
            "skewed.yaml",
            &ROS.replace("441.2, 0, 158.3", "441.2, 2.0, 158.3"),
        );
        let both = with_camera_info("right.yaml").replacen(
            "camera_info = \"right.yaml\"\n",
            "camera_info = \"right.yaml\"\nfx_px = 400.0\n",
            1,
        );
        for (text, needle) in [
            (with_camera_info("absent.yaml"), "cannot read"),
            (with_camera_info("vga.yaml"), "calibrated at 640 x 480"),
            (with_camera_info("skewed.yaml"), "no skew"),
            (both, "no `fx_px` with `camera_info`"),
        ] {
            let path = write(dir.path(), "head.toml", &text);
            let output = binary()
                .arg("check-config")
                .arg(&path)
                .output()
                .expect("runs");
            let (_, stderr) = crate::support::text(&output);
            assert_eq!(output.status.code(), Some(2), "{needle}: {stderr}");
            assert!(stderr.contains(needle), "{needle}: {stderr}");
            assert!(stderr.contains("camera"), "{stderr}");
        }
        // Given as text (no file to be relative to), the key is refused.
        let error = Config::from_toml(&with_camera_info("right.yaml"), "text")
            .expect_err("no folder to read from");
        assert!(
            error.to_string().contains("not read from a file"),
            "{error}"
        );
    }
}
