//! Which keys a configuration has, their units, ranges and cross-checks.
//!
//! Each `read_*` function takes one section, returns `None` when anything in
//! it is wrong (the problems are recorded), and always finishes the section so
//! that unknown keys are reported even when known ones are wrong.

use super::camera_info::{self, CameraInfo};
use super::reader::{Problems, ReadFile, Section, as_i64, parse_document};
use super::*;

/// Reads a whole document into a validated configuration, or every problem.
pub(super) fn read(
    text: &str,
    origin: &str,
    files: Option<ReadFile<'_>>,
) -> Result<Config, Vec<Problem>> {
    let mut problems = Problems::new(origin, text);
    if let Some(files) = files {
        problems = problems.with_files(files);
    }
    let document = parse_document(text, &mut problems);
    if !problems.is_empty() {
        // A document with syntax errors is not walked: its tree is partial and
        // would add a "missing key" for everything after the error.
        return Err(problems.into_vec());
    }
    let mut root = Section::root(&document);
    let head = root
        .table("head", &mut problems)
        .and_then(|s| read_head(s, &mut problems));
    let regions = root
        .table("regions", &mut problems)
        .and_then(|s| read_regions(s, &mut problems));
    let sim = root
        .table("sim", &mut problems)
        .and_then(|s| read_sim(s, &mut problems));
    let planner = root
        .table("planner", &mut problems)
        .and_then(|s| read_planner(s, &mut problems));
    let sides = root.table("side", &mut problems).and_then(|s| {
        let backend = head.as_ref().map(|h| h.backend);
        read_sides(s, regions.as_ref(), backend, &mut problems)
    });
    let vision = root
        .table("vision", &mut problems)
        .and_then(|s| read_vision(s, &mut problems));
    let record = root
        .table("record", &mut problems)
        .and_then(|s| read_record(s, &mut problems));
    let control = root
        .table("control", &mut problems)
        .and_then(|s| read_control(s, &mut problems));
    let service = match root.optional_table("service", &mut problems) {
        Some(s) => read_service(s, &mut problems),
        None => Some(ServiceConfig {
            status_socket: StatusSocket::Auto,
            live_view: None,
        }),
    };
    let mpc = root
        .table("mpc", &mut problems)
        .and_then(|s| read_mpc(s, &mut problems));
    root.finish(&mut problems);
    match (
        head, sim, regions, planner, sides, vision, record, control, service, mpc,
    ) {
        (
            Some(head),
            Some(sim),
            Some(regions),
            Some(planner),
            Some(sides),
            Some(vision),
            Some(record),
            Some(control),
            Some(service),
            Some(mpc),
        ) if problems.is_empty() => Ok(Config {
            mpc,
            head,
            sim,
            regions,
            planner,
            sides,
            vision,
            record,
            control,
            service,
        }),
        _ => Err(problems.into_vec()),
    }
}

fn read_head(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<HeadConfig> {
    let backend =
        s.choice("backend", &["sim", "hardware"], p)
            .map(|backend| match backend.as_str() {
                "hardware" => Backend::Hardware,
                _ => Backend::Sim,
            });
    let frame_rate_hz = s.number("frame_rate_hz", 1.0, 240.0, p);
    s.finish(p);
    Some(HeadConfig {
        backend: backend?,
        frame_rate_hz: frame_rate_hz?,
    })
}

fn read_sim(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<SimConfig> {
    let seed = s.integer("seed", 0, i64::MAX, p).map(|v| v as u64);
    let realtime = s.boolean("realtime", p);
    let camera = s.table("camera", p).and_then(|c| read_sim_camera(c, p));
    let world = s.table("world", p).and_then(|w| read_world(w, p));
    let target = s.table("target", p).and_then(|t| read_target(t, p));
    // Optional: where the simulated units point at t = 0.
    let start_pointing = if s.has("start_pointing") {
        match s
            .choice("start_pointing", &["zero", "target"], p)
            .as_deref()
        {
            Some("target") => Some(StartPointing::Target),
            Some(_) => Some(StartPointing::Zero),
            None => None,
        }
    } else {
        Some(StartPointing::Zero)
    };
    let plant = match s.optional_table("plant", p) {
        Some(t) => read_plant(t, p),
        None => Some(PlantConfig::default()),
    };
    s.finish(p);
    Some(SimConfig {
        plant: plant?,
        seed: seed?,
        realtime: realtime?,
        camera: camera?,
        world: world?,
        target: target?,
        start_pointing: start_pointing?,
    })
}

fn read_plant(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<PlantConfig> {
    let mut maybe = |s: &mut Section<'_, '_>, key: &str, min: f64, max: f64| {
        if s.has(key) {
            s.number(key, min, max, p).map(Some)
        } else {
            Some(None)
        }
    };
    let accel_pos_s2 = maybe(&mut s, "accel_pos_s2", 1.0, 1e6);
    let base_speed_pos_s = maybe(&mut s, "base_speed_pos_s", 0.0, 1e5);
    let exposure_s = maybe(&mut s, "exposure_s", 0.0, 1.0);
    let command_jitter_s = maybe(&mut s, "command_jitter_s", 0.0, 1.0);
    s.finish(p);
    Some(PlantConfig {
        accel_pos_s2: accel_pos_s2?,
        base_speed_pos_s: base_speed_pos_s?,
        exposure_s: exposure_s?.unwrap_or(0.0),
        command_jitter_s: command_jitter_s?.unwrap_or(0.0),
    })
}

fn read_sim_camera(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<SimCameraConfig> {
    let latency_frames = s.integer("latency_frames", 0, 10, p).map(|v| v as u32);
    let noise_std_grey = s.number("noise_std_grey", 0.0, 64.0, p);
    s.finish(p);
    Some(SimCameraConfig {
        latency_frames: latency_frames?,
        noise_std_grey: noise_std_grey?,
    })
}

fn read_world(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<WorldConfig> {
    let texture_cell_deg = s.number("texture_cell_deg", 0.05, 45.0, p);
    s.finish(p);
    Some(WorldConfig {
        texture_cell_deg: texture_cell_deg?,
    })
}

fn read_target(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<TargetConfig> {
    let radius_deg = s.number("radius_deg", 0.05, 30.0, p);
    let grey = s.integer("grey", 0, 255, p).map(|v| v as u8);
    let motion_kind = s.choice("motion", &["markov", "scripted"], p);
    let motion = match motion_kind.as_deref() {
        Some("markov") => s.table("markov", p).and_then(|m| read_markov(m, p)),
        Some("scripted") => {
            let pan = s.table("pan", p).and_then(|a| read_axis_script(a, p));
            let tilt = s.table("tilt", p).and_then(|a| read_axis_script(a, p));
            match (pan, tilt) {
                (Some(pan), Some(tilt)) => Some(TargetMotion::Scripted { pan, tilt }),
                _ => None,
            }
        }
        _ => None,
    };
    let range = read_range(&mut s, p);
    s.finish(p);
    Some(TargetConfig {
        radius_deg: radius_deg?,
        grey: grey?,
        motion: motion?,
        range: range?,
    })
}

/// The target's range: `range_m` (constant) or `range_points_s_m` (waypoints),
/// at most one of them; neither: infinitely far.
fn read_range(s: &mut Section<'_, '_>, p: &mut Problems<'_>) -> Option<Option<RangeScript>> {
    const MIN_M: f64 = 0.05;
    const MAX_M: f64 = 1e4;
    match (s.has("range_m"), s.has("range_points_s_m")) {
        (false, false) => Some(None),
        (true, true) => {
            s.optional(
                "range_points_s_m",
                (),
                "either range_m or range_points_s_m, not both",
                p,
                |_| None,
            );
            s.optional("range_m", (), "", p, |_| Some(()));
            None
        }
        (true, false) => s
            .number("range_m", MIN_M, MAX_M, p)
            .map(|m| Some(RangeScript::Constant { m })),
        (false, true) => {
            let expected = format!(
                "a non-empty array of [time_s, m] pairs with increasing times, each range from {MIN_M} to {MAX_M} m"
            );
            s.required("range_points_s_m", &expected, p, |v| {
                let points = time_value_pairs(v)?;
                points
                    .iter()
                    .all(|&(_, m)| (MIN_M..=MAX_M).contains(&m))
                    .then_some(Some(RangeScript::Waypoints { points_s_m: points }))
            })
        }
    }
}

fn read_markov(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<TargetMotion> {
    let step_s = s.number("step_s", 0.01, 3600.0, p);
    let appear_prob = s.number("appear_prob", 0.0, 1.0, p);
    let stay_prob = s.number("stay_prob", 0.0, 1.0, p);
    let exit_prob = s.number("exit_prob", 0.0, 1.0, p);
    check_stay_and_exit(&s, stay_prob, exit_prob, p);
    s.finish(p);
    Some(TargetMotion::Markov(MarkovTargetConfig {
        step_s: step_s?,
        appear_prob: appear_prob?,
        stay_prob: stay_prob?,
        exit_prob: exit_prob?,
    }))
}

/// A ring target model leaves `1 - stay - exit` to the neighbours.
fn check_stay_and_exit(
    s: &Section<'_, '_>,
    stay: Option<f64>,
    exit: Option<f64>,
    p: &mut Problems<'_>,
) {
    if let (Some(stay), Some(exit)) = (stay, exit) {
        if stay + exit > 1.0 + 1e-12 {
            p.push(
                s.span_of("exit_prob"),
                &s.key_path("exit_prob"),
                "stay_prob + exit_prob <= 1 (the rest goes to the neighbours)",
                format!("stay_prob + exit_prob = {}", stay + exit),
            );
        }
    }
}

fn read_axis_script(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<AxisScript> {
    let kind = s.choice(
        "kind",
        &[
            "constant",
            "sinusoid",
            "constant_accel",
            "waypoints",
            "band_limited",
        ],
        p,
    );
    let script = match kind.as_deref() {
        Some("constant") => s
            .number("deg", -360.0, 360.0, p)
            .map(|deg| AxisScript::Constant { deg }),
        Some("sinusoid") => {
            let centre_deg = s.number("centre_deg", -360.0, 360.0, p);
            let amplitude_deg = s.number("amplitude_deg", 0.0, 180.0, p);
            let frequency_hz = s.number("frequency_hz", 0.0, 50.0, p);
            Some(AxisScript::Sinusoid {
                centre_deg: centre_deg?,
                amplitude_deg: amplitude_deg?,
                frequency_hz: frequency_hz?,
            })
        }
        Some("constant_accel") => {
            let start_deg = s.number("start_deg", -360.0, 360.0, p);
            let base_speed_deg_s = s.number("base_speed_deg_s", -1000.0, 1000.0, p);
            let base_duration_s = s.number("base_duration_s", 0.0, 3600.0, p);
            let accel_deg_s2 = s.number("accel_deg_s2", -10000.0, 10000.0, p);
            Some(AxisScript::ConstantAccel {
                start_deg: start_deg?,
                base_speed_deg_s: base_speed_deg_s?,
                base_duration_s: base_duration_s?,
                accel_deg_s2: accel_deg_s2?,
            })
        }
        Some("waypoints") => read_waypoints(&mut s, p),
        Some("band_limited") => read_band_limited(&mut s, p),
        _ => None,
    };
    s.finish(p);
    script
}

/// `kind = "band_limited"`: `centre_deg`, `rms_deg`, `max_frequency_hz`,
/// optional `components` (16) and `seed` (1), which draws the phases.
fn read_band_limited(s: &mut Section<'_, '_>, p: &mut Problems<'_>) -> Option<AxisScript> {
    use rand::{RngExt, SeedableRng};
    let centre_deg = s.number("centre_deg", -360.0, 360.0, p);
    let rms_deg = s.number("rms_deg", 0.0, 90.0, p);
    let max_frequency_hz = s.number("max_frequency_hz", 0.0, 15.0, p);
    let components = s.optional("components", 16, "an integer from 1 to 256", p, |v| {
        as_i64(v).filter(|n| (1..=256).contains(n))
    });
    let seed = s.optional("seed", 1, "a non-negative integer", p, |v| {
        as_i64(v).filter(|n| *n >= 0)
    });
    let (components, seed) = (components?, seed?);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed as u64);
    let phases_rad = (0..components)
        .map(|_| rng.random_range(0.0..std::f64::consts::TAU))
        .collect();
    Some(AxisScript::BandLimited {
        centre_deg: centre_deg?,
        // RMS of K sines of amplitude a: a sqrt(K / 2).
        amplitude_deg: rms_deg? * (2.0 / components as f64).sqrt(),
        max_frequency_hz: max_frequency_hz?,
        phases_rad,
    })
}

fn read_waypoints(s: &mut Section<'_, '_>, p: &mut Problems<'_>) -> Option<AxisScript> {
    let expected = "a non-empty array of [time_s, deg] pairs with increasing times";
    s.required("points_s_deg", expected, p, |v| {
        time_value_pairs(v).map(|points| AxisScript::Waypoints {
            points_s_deg: points,
        })
    })
}

/// A non-empty array of `[time_s, value]` pairs with increasing times from 0 on.
fn time_value_pairs(v: &toml::de::DeValue<'_>) -> Option<Vec<(f64, f64)>> {
    use toml::de::DeValue;
    let number = |v: &DeValue<'_>| match v {
        DeValue::Float(x) => x.as_str().parse::<f64>().ok().filter(|x| x.is_finite()),
        DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
            .ok()
            .map(|v| v as f64),
        _ => None,
    };
    let DeValue::Array(items) = v else {
        return None;
    };
    let mut points = Vec::with_capacity(items.len());
    for item in items.iter() {
        let DeValue::Array(pair) = item.get_ref() else {
            return None;
        };
        if pair.len() != 2 {
            return None;
        }
        let time_s = number(pair.first()?.get_ref())?;
        let value = number(pair.get(1)?.get_ref())?;
        if points.last().is_some_and(|&(t, _)| time_s <= t) || time_s < 0.0 {
            return None;
        }
        points.push((time_s, value));
    }
    (!points.is_empty()).then_some(points)
}

fn read_regions(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<RingRegions> {
    let count = s.integer("ring_count", 2, 360, p).map(|v| v as usize);
    let elevation_deg = s.number("elevation_deg", -90.0, 90.0, p);
    s.finish(p);
    Some(RingRegions {
        count: count?,
        elevation_deg: elevation_deg?,
    })
}

fn read_planner(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<PlannerConfig> {
    let step_s = s.number("step_s", 0.05, 3600.0, p);
    let kind = match s.choice("kind", &["sweep", "markov_dp"], p).as_deref() {
        Some("sweep") => Some(PlannerKind::Sweep),
        Some("markov_dp") => read_dp_planner(&mut s, step_s, p).map(PlannerKind::MarkovDp),
        _ => None,
    };
    s.finish(p);
    Some(PlannerConfig {
        step_s: step_s?,
        kind: kind?,
    })
}

fn read_dp_planner(
    s: &mut Section<'_, '_>,
    step_s: Option<f64>,
    p: &mut Problems<'_>,
) -> Option<DpPlannerConfig> {
    let others_look_at_target = s
        .choice("on_detection", &["others_keep_scanning", "others_look"], p)
        .map(|c| c == "others_look");
    let horizon = s.integer("horizon", 1, 6, p).map(|v| v as usize);
    // Optional: a fraction of the step by default.
    let deadline_s = if s.has("deadline_s") {
        s.number("deadline_s", 1e-4, 3600.0, p)
    } else {
        step_s.map(|step| step * crate::config::DEFAULT_DEADLINE_FRACTION)
    };
    let reward = s.number("reward", 0.0, 1e9, p);
    let detection = s.number("detection", 0.0, 1.0, p);
    let appear_prob = s.number("appear_prob", 0.0, 1.0, p);
    let stay_prob = s.number("stay_prob", 0.0, 1.0, p);
    let exit_prob = s.number("exit_prob", 0.0, 1.0, p);
    check_stay_and_exit(s, stay_prob, exit_prob, p);
    Some(DpPlannerConfig {
        others_look_at_target: others_look_at_target?,
        horizon: horizon?,
        deadline_s: deadline_s?,
        reward: reward?,
        detection: detection?,
        appear_prob: appear_prob?,
        stay_prob: stay_prob?,
        exit_prob: exit_prob?,
    })
}

fn read_sides(
    mut s: Section<'_, '_>,
    regions: Option<&RingRegions>,
    backend: Option<Backend>,
    p: &mut Problems<'_>,
) -> Option<Vec<SideConfig>> {
    let span = s.span();
    let path = s.path().to_string();
    let named = s.named_tables(p);
    if named.is_empty() {
        p.push(
            span,
            &path,
            "at least one [side.NAME] table",
            "none".to_string(),
        );
    }
    let mut sides = Vec::new();
    let mut all_ok = true;
    for (name, section) in named {
        match read_side(name, section, regions, backend, p) {
            Some(side) => sides.push(side),
            None => all_ok = false,
        }
    }
    s.finish(p);
    (all_ok && !sides.is_empty()).then_some(sides)
}

fn read_side(
    name: String,
    mut s: Section<'_, '_>,
    ring: Option<&RingRegions>,
    backend: Option<Backend>,
    p: &mut Problems<'_>,
) -> Option<SideConfig> {
    let max_region = ring.map_or(360, |r| r.count as i64);
    let mount_yaw_deg = s.number("mount_yaw_deg", -180.0, 180.0, p);
    let mount_position_m = s.optional(
        "mount_position_m",
        [0.0; 3],
        "three numbers [x, y, z], metres in the head frame, each within +-10",
        p,
        |v| {
            let toml::de::DeValue::Array(items) = v else {
                return None;
            };
            let values: Vec<f64> = items
                .iter()
                .map(|item| as_f64_value(item.get_ref()).filter(|x| x.abs() <= 10.0))
                .collect::<Option<_>>()?;
            <[f64; 3]>::try_from(values).ok()
        },
    );
    let regions = s
        .integer_list("regions", 1, max_region, p)
        .map(|v| v.into_iter().map(|r| r as usize).collect::<Vec<_>>());
    let start_region = s
        .integer("start_region", 1, max_region, p)
        .map(|v| v as usize);
    let camera = s.table("camera", p).and_then(|c| read_camera(c, p));
    let ptu = s.table("ptu", p).and_then(|t| read_ptu(t, p));
    if backend == Some(Backend::Hardware) {
        // The real head's graph holds no simulated world: nothing of a side
        // may need one.
        if let Some(ptu) = &ptu {
            if matches!(ptu.port, PtuPort::Sim | PtuPort::VirtualEmulator) {
                p.push(
                    s.span_of("ptu"),
                    &format!("{}.port", s.key_path("ptu")),
                    "a serial device or \"emulator\" (a pty) with head.backend = \"hardware\"",
                    "port = \"sim\"".to_string(),
                );
            }
        }
        if let Some(camera) = &camera {
            if camera.source == CameraSource::Sim {
                p.push(
                    s.span_of("camera"),
                    &format!("{}.source", s.key_path("camera")),
                    "\"recorded\" or \"v4l2\" with head.backend = \"hardware\"",
                    "source = \"sim\"".to_string(),
                );
            }
        }
    }
    if let (Some(regions), Some(start)) = (&regions, start_region) {
        if !regions.contains(&start) {
            p.push(
                s.span_of("start_region"),
                &s.key_path("start_region"),
                &format!("one of this side's regions {regions:?}"),
                format!("region {start}"),
            );
        }
    }
    if let (Some(ring), Some(yaw), Some(regions), Some(ptu)) = (ring, mount_yaw_deg, &regions, &ptu)
    {
        check_reachable(&s, ring, yaw, regions, ptu, p);
    }
    s.finish(p);
    Some(SideConfig {
        name,
        mount_yaw_deg: mount_yaw_deg?,
        mount_position_m: mount_position_m?,
        regions: regions?,
        start_region: start_region?,
        camera: camera?,
        ptu: ptu?,
    })
}

/// Every region a side scans must lie inside its unit's pan and tilt limits
/// (pan against the pan limits, tilt against the tilt limits).
fn check_reachable(
    s: &Section<'_, '_>,
    ring: &RingRegions,
    mount_yaw_deg: f64,
    regions: &[usize],
    ptu: &PtuConfig,
    p: &mut Problems<'_>,
) {
    let deg = ptu.deg_per_pos();
    let pan_range = (ptu.pan_min_pos as f64 * deg, ptu.pan_max_pos as f64 * deg);
    let tilt_range = (ptu.tilt_min_pos as f64 * deg, ptu.tilt_max_pos as f64 * deg);
    for &region in regions {
        let pan = wrap_deg(ring.azimuth_deg(region) - mount_yaw_deg);
        let tilt = ring.elevation_deg;
        let pan_ok = pan >= pan_range.0 && pan <= pan_range.1;
        let tilt_ok = tilt >= tilt_range.0 && tilt <= tilt_range.1;
        if !(pan_ok && tilt_ok) {
            p.push(
                s.span_of("regions"),
                &s.key_path("regions"),
                &format!(
                    "regions inside the unit's range (pan {:.1}..{:.1} deg, tilt {:.1}..{:.1} deg)",
                    pan_range.0, pan_range.1, tilt_range.0, tilt_range.1
                ),
                format!("region {region} at pan {pan:.1} deg, tilt {tilt:.1} deg"),
            );
        }
    }
}

fn read_camera(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<CameraConfig> {
    let source = read_camera_source(&mut s, p);
    let width_px = s.integer("width_px", 16, 8192, p).map(|v| v as u32);
    let height_px = s.integer("height_px", 16, 8192, p).map(|v| v as u32);
    let lens = if s.has("camera_info") {
        read_camera_info(&mut s, width_px, height_px, p)
    } else {
        read_lens(&mut s, width_px, height_px, p)
    };
    // The camera's rotation on its unit (geometry.rs CameraMount), from
    // `chameleon calibrate`; optional, 0 = a perfect mount. Beyond 10 degrees
    // the camera is not on its unit the way this program assumes.
    let mut angle = |key: &str| optional_number(&mut s, key, 0.0, -10.0, 10.0, p);
    let (roll_deg, pitch_deg, yaw_deg) = (angle("roll_deg"), angle("pitch_deg"), angle("yaw_deg"));
    // How the *simulated* camera really sits (what calibrate must find, and
    // what an uncalibrated configuration gets wrong); default: as configured.
    let sim_mount = if ["sim_roll_deg", "sim_pitch_deg", "sim_yaw_deg"]
        .iter()
        .any(|k| s.has(k))
    {
        let mut angle = |key: &str| optional_number(&mut s, key, 0.0, -10.0, 10.0, p);
        let (r, q, y) = (
            angle("sim_roll_deg"),
            angle("sim_pitch_deg"),
            angle("sim_yaw_deg"),
        );
        Some(Some([r?, q?, y?]))
    } else {
        Some(None)
    };
    s.finish(p);
    let lens = lens?;
    Some(CameraConfig {
        roll_deg: roll_deg?,
        pitch_deg: pitch_deg?,
        yaw_deg: yaw_deg?,
        sim_mount_deg: sim_mount?,
        source: source?,
        lens,
    })
}

/// The intrinsics and distortion written as keys: `fx_px`, `fy_px`, `cx_px`,
/// `cy_px` and the optional Brown-Conrady `k1`, `k2`, `k3`, `p1`, `p2`
/// (geometry.rs; 0 = an ideal lens, as the simulated camera's).
fn read_lens(
    s: &mut Section<'_, '_>,
    width_px: Option<u32>,
    height_px: Option<u32>,
    p: &mut Problems<'_>,
) -> Option<CameraInfo> {
    let fx_px = s.number("fx_px", 1.0, 1e6, p);
    let fy_px = s.number("fy_px", 1.0, 1e6, p);
    let cx_px = s.number("cx_px", 0.0, 8192.0, p);
    let cy_px = s.number("cy_px", 0.0, 8192.0, p);
    for (key, centre, size) in [("cx_px", cx_px, width_px), ("cy_px", cy_px, height_px)] {
        if let (Some(c), Some(n)) = (centre, size) {
            if c > f64::from(n) {
                p.push(
                    s.span_of(key),
                    &s.key_path(key),
                    &format!("a principal point inside the image (0..{n})"),
                    format!("{c}"),
                );
            }
        }
    }
    let mut coefficient = |key: &str| optional_number(s, key, 0.0, -100.0, 100.0, p);
    let (k1, k2, k3) = (coefficient("k1"), coefficient("k2"), coefficient("k3"));
    let (p1, p2) = (coefficient("p1"), coefficient("p2"));
    Some(CameraInfo {
        width_px: width_px?,
        height_px: height_px?,
        fx_px: fx_px?,
        fy_px: fy_px?,
        cx_px: cx_px?,
        cy_px: cy_px?,
        k1: k1?,
        k2: k2?,
        p1: p1?,
        p2: p2?,
        k3: k3?,
    })
}

/// The intrinsics and distortion from `camera_info`, a checkerboard
/// calibration's YAML file (ROS `camera_info` or OpenCV `FileStorage`,
/// `config::camera_info`), relative to the configuration file. The keys it
/// replaces must be absent, and its image size must be the camera's.
fn read_camera_info(
    s: &mut Section<'_, '_>,
    width_px: Option<u32>,
    height_px: Option<u32>,
    p: &mut Problems<'_>,
) -> Option<CameraInfo> {
    for key in [
        "fx_px", "fy_px", "cx_px", "cy_px", "k1", "k2", "k3", "p1", "p2",
    ] {
        if s.has(key) {
            let expected = format!("no `{key}` with `camera_info` (the file gives it)");
            s.optional(key, (), &expected, p, |_| None);
        }
    }
    let path = s.string("camera_info", p)?;
    let read = p
        .read_file(&path)
        .and_then(|text| camera_info::parse(&text).map_err(|e| e.to_string()));
    let info = match read {
        Ok(info) => info,
        Err(e) => {
            let expected = "a ROS camera_info or OpenCV calibration YAML file";
            p.push(
                s.span_of("camera_info"),
                &s.key_path("camera_info"),
                expected,
                format!("{path}: {e}"),
            );
            return None;
        }
    };
    let size = (width_px?, height_px?);
    if size != (info.width_px, info.height_px) {
        p.push(
            s.span_of("camera_info"),
            &s.key_path("camera_info"),
            &format!(
                "a calibration of the {} x {} image (width_px, height_px)",
                size.0, size.1
            ),
            format!(
                "{path}: calibrated at {} x {}",
                info.width_px, info.height_px
            ),
        );
        return None;
    }
    Some(info)
}

/// `source` and the keys that go with it: `recorded_dir` for "recorded";
/// `device`, `frame_rate_hz`, `pixel_format` for "v4l2". A key of another
/// source is an error, as is "v4l2" in a binary without the `camera` feature.
fn read_camera_source(s: &mut Section<'_, '_>, p: &mut Problems<'_>) -> Option<CameraSource> {
    let source = s.choice("source", &["sim", "recorded", "v4l2"], p);
    let source = source.as_deref();
    for (key, owner) in [
        ("recorded_dir", "recorded"),
        ("device", "v4l2"),
        ("frame_rate_hz", "v4l2"),
        ("pixel_format", "v4l2"),
    ] {
        if s.has(key) && source.is_some_and(|found| found != owner) {
            let found = source.unwrap_or_default();
            s.optional(
                key,
                (),
                &format!("no `{key}` unless source = \"{owner}\" (source is \"{found}\")"),
                p,
                |_| None,
            );
        }
    }
    match source? {
        "sim" => Some(CameraSource::Sim),
        "recorded" => s
            .string("recorded_dir", p)
            .map(|dir| CameraSource::Recorded { dir: dir.into() }),
        _ if !cfg!(feature = "camera") => {
            p.push(
                s.span_of("source"),
                &s.key_path("source"),
                "\"sim\" or \"recorded\": this binary was built without the `camera` \
                 feature, which \"v4l2\" needs (build with `cargo build --features camera`)",
                "the string \"v4l2\"".to_string(),
            );
            None
        }
        _ => {
            let device = s.required(
                "device",
                "a device index (0 for /dev/video0) or a device path",
                p,
                |v| match v {
                    toml::de::DeValue::String(path) if !path.is_empty() => {
                        Some(V4l2DeviceName::Path(path.to_string()))
                    }
                    other => as_i64_value(other)
                        .and_then(|i| u32::try_from(i).ok())
                        .map(V4l2DeviceName::Index),
                },
            );
            let frame_rate_hz = s.integer("frame_rate_hz", 1, 240, p).map(|v| v as u32);
            let pixel_format = s
                .choice("pixel_format", &["yuyv", "mjpeg", "grey"], p)
                .map(|f| match f.as_str() {
                    "mjpeg" => V4l2Format::Mjpeg,
                    "grey" => V4l2Format::Grey,
                    _ => V4l2Format::Yuyv,
                });
            Some(CameraSource::V4l2(V4l2Source {
                device: device?,
                frame_rate_hz: frame_rate_hz?,
                pixel_format: pixel_format?,
            }))
        }
    }
}

/// An optional number in `[min, max]`; absent gives `default`.
fn optional_number(
    s: &mut Section<'_, '_>,
    key: &str,
    default: f64,
    min: f64,
    max: f64,
    p: &mut Problems<'_>,
) -> Option<f64> {
    if s.has(key) {
        s.number(key, min, max, p)
    } else {
        s.optional(key, default, "", p, |_| None)
    }
}

/// Baud rates the PTU-D46 is known to speak; a list, not a range, because a
/// typo such as 960 must not pass.
const BAUD_RATES: [i64; 7] = [600, 1200, 2400, 4800, 9600, 19200, 38400];

fn read_ptu(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<PtuConfig> {
    let port = s.string("port", p).map(|port| match port.as_str() {
        "sim" => PtuPort::Sim,
        "emulator" => PtuPort::Emulator,
        _ => PtuPort::Serial(port),
    });
    // `link`: how a simulated unit (`port = "sim"`) is reached; optional,
    // "model" by default.
    let link_emulator = s.optional(
        "link",
        false,
        "\"model\" or \"emulator\" (the latter with port = \"sim\")",
        p,
        |v| match v {
            toml::de::DeValue::String(text) => match text.as_ref() {
                "model" => Some(false),
                "emulator" => Some(true),
                _ => None,
            },
            _ => None,
        },
    );
    let port = match (port, link_emulator) {
        (Some(PtuPort::Sim), Some(true)) => Some(PtuPort::VirtualEmulator),
        (Some(other), Some(true)) => {
            p.push(
                s.span_of("link"),
                &s.key_path("link"),
                "link = \"emulator\" only with port = \"sim\" (port = \"emulator\" is the emulator on a pty, in wall time)",
                match other {
                    PtuPort::Serial(path) => format!("port = {path:?}"),
                    _ => "port = \"emulator\"".to_string(),
                },
            );
            None
        }
        (port, _) => port,
    };
    let baud = s.required(
        "baud",
        "one of 600, 1200, 2400, 4800, 9600, 19200, 38400",
        p,
        |v| match v {
            toml::de::DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
                .ok()
                .filter(|b| BAUD_RATES.contains(b))
                .map(|b| b as u32),
            _ => None,
        },
    );
    let resolution_arcsec = s.number("resolution_arcsec", 1.0, 3600.0, p);
    let pos = |s: &mut Section<'_, '_>, key: &str, p: &mut Problems<'_>| {
        s.integer(key, -32768, 32767, p).map(|v| v as i32)
    };
    let pan_min_pos = pos(&mut s, "pan_min_pos", p);
    let pan_max_pos = pos(&mut s, "pan_max_pos", p);
    let tilt_min_pos = pos(&mut s, "tilt_min_pos", p);
    let tilt_max_pos = pos(&mut s, "tilt_max_pos", p);
    let speed = |s: &mut Section<'_, '_>, key: &str, p: &mut Problems<'_>| {
        s.integer(key, 1, 65535, p).map(|v| v as u32)
    };
    let max_speed_pos_s = speed(&mut s, "max_speed_pos_s", p);
    let min_speed_pos_s = speed(&mut s, "min_speed_pos_s", p);
    let base_speed_pos_s = speed(&mut s, "base_speed_pos_s", p);
    let accel_pos_s2 = s
        .integer("accel_pos_s2", 1, i64::from(u32::MAX), p)
        .map(|v| v as u32);
    let command_budget_per_s = s.number("command_budget_per_s", 0.1, 1000.0, p);
    let protocol = s
        .choice("protocol", &["auto", "binary", "ascii"], p)
        .map(|protocol| match protocol.as_str() {
            "binary" => PtuProtocol::Binary,
            "ascii" => PtuProtocol::Ascii,
            _ => PtuProtocol::Auto,
        });
    let binary_command_budget_per_s = s.number("binary_command_budget_per_s", 0.1, 1000.0, p);
    for (min_key, min, max_key, max) in [
        ("pan_min_pos", pan_min_pos, "pan_max_pos", pan_max_pos),
        ("tilt_min_pos", tilt_min_pos, "tilt_max_pos", tilt_max_pos),
    ] {
        if let (Some(lo), Some(hi)) = (min, max) {
            if !(lo <= 0 && 0 <= hi && lo < hi) {
                p.push(
                    s.span_of(min_key),
                    &s.key_path(min_key),
                    &format!("{min_key} <= 0 <= {max_key} and {min_key} < {max_key}"),
                    format!("{min_key} = {lo}, {max_key} = {hi}"),
                );
            }
        }
    }
    if let (Some(lo), Some(base), Some(hi)) = (min_speed_pos_s, base_speed_pos_s, max_speed_pos_s) {
        if !(lo <= base && base <= hi) {
            p.push(
                s.span_of("base_speed_pos_s"),
                &s.key_path("base_speed_pos_s"),
                "min_speed_pos_s <= base_speed_pos_s <= max_speed_pos_s",
                format!("{lo} <= {base} <= {hi} does not hold"),
            );
        }
    }
    s.finish(p);
    Some(PtuConfig {
        port: port?,
        baud: baud?,
        resolution_arcsec: resolution_arcsec?,
        pan_min_pos: pan_min_pos?,
        pan_max_pos: pan_max_pos?,
        tilt_min_pos: tilt_min_pos?,
        tilt_max_pos: tilt_max_pos?,
        max_speed_pos_s: max_speed_pos_s?,
        min_speed_pos_s: min_speed_pos_s?,
        base_speed_pos_s: base_speed_pos_s?,
        accel_pos_s2: accel_pos_s2?,
        command_budget_per_s: command_budget_per_s?,
        protocol: protocol?,
        binary_command_budget_per_s: binary_command_budget_per_s?,
    })
}

fn read_vision(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<VisionConfig> {
    let detector = match s.choice("detector", &["ncc", "dark_disc"], p).as_deref() {
        Some("ncc") => s
            .number("target_radius_deg", 0.05, 30.0, p)
            .map(|target_radius_deg| VisionDetector::Ncc { target_radius_deg }),
        Some("dark_disc") => {
            let dark_threshold_grey = s.integer("dark_threshold_grey", 1, 255, p).map(|v| v as u8);
            let min_target_px = s.integer("min_target_px", 1, 1 << 24, p).map(|v| v as u32);
            Some(VisionDetector::DarkDisc {
                dark_threshold_grey: dark_threshold_grey?,
                min_target_px: min_target_px?,
            })
        }
        _ => None,
    };
    // The windowed tracker and the scanning detector (thesis 7.3): optional,
    // the defaults are `TrackerSettings::default()`'s and
    // `DetectorSettings::default()`'s, where each is argued.
    let mut tracker_integer = |key: &str, default: u32, min: i64, max: i64| {
        if s.has(key) {
            s.integer(key, min, max, p).map(|v| v as u32)
        } else {
            s.optional(key, default, "", p, |_| None)
        }
    };
    let search_half_window_px = tracker_integer("search_half_window_px", 48, 2, 1024);
    let template_size_px = tracker_integer("template_size_px", 32, 3, 256);
    let mut score = |key: &str, default: f64| optional_number(&mut s, key, default, -1.0, 1.0, p);
    let ncc_lost_below = score("ncc_lost_below", 0.6);
    let anchor_lost_below = score("anchor_lost_below", 0.68);
    let ncc_update_above = score("ncc_update_above", 0.85);
    let ncc_refresh_below = score("ncc_refresh_below", 0.95);
    if let (Some(lost), Some(update), Some(refresh)) =
        (ncc_lost_below, ncc_update_above, ncc_refresh_below)
    {
        if !(lost <= update && update <= refresh) {
            p.push(
                s.span_of("ncc_update_above"),
                &s.key_path("ncc_update_above"),
                "ncc_lost_below <= ncc_update_above <= ncc_refresh_below",
                format!("{lost}, {update}, {refresh}"),
            );
        }
    }
    let occlusion_strip_fraction =
        optional_number(&mut s, "occlusion_strip_fraction", 0.25, 0.0, 0.45, p);
    let scan_max_head_speed_deg_s =
        optional_number(&mut s, "scan_max_head_speed_deg_s", 20.0, 0.0, 1e4, p);
    let direction_std_deg = optional_number(
        &mut s,
        "direction_std_deg",
        DEFAULT_DIRECTION_STD_DEG,
        1e-4,
        10.0,
        p,
    );
    s.finish(p);
    Some(VisionConfig {
        detector: detector?,
        tracker: VisionTrackerConfig {
            search_half_window_px: search_half_window_px?,
            template_size_px: template_size_px?,
            ncc_lost_below: ncc_lost_below?,
            anchor_lost_below: anchor_lost_below?,
            ncc_update_above: ncc_update_above?,
            ncc_refresh_below: ncc_refresh_below?,
        },
        occlusion_strip_fraction: occlusion_strip_fraction?,
        scan_max_head_speed_deg_s: scan_max_head_speed_deg_s?,
        direction_std_deg: direction_std_deg?,
    })
}

fn read_record(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<RecordConfig> {
    let flush_every_lines = s
        .integer("flush_every_lines", 1, 1 << 20, p)
        .map(|v| v as u32);
    let max_bytes = s.optional(
        "max_bytes",
        None,
        "an integer from 0 (never rotate) or 4096 to 2^50",
        p,
        |v| match as_i64_value(v)? {
            0 => Some(None),
            n if (4096..=1i64 << 50).contains(&n) => Some(Some(n as u64)),
            _ => None,
        },
    );
    let keep_files = s.optional("keep_files", 4, "an integer from 0 to 1000", p, |v| {
        as_i64_value(v)
            .filter(|n| (0..=1000).contains(n))
            .map(|n| n as u32)
    });
    s.finish(p);
    Some(RecordConfig {
        flush_every_lines: flush_every_lines?,
        max_bytes: max_bytes?,
        keep_files: keep_files?,
    })
}

/// A finite number (an integer counts).
fn as_f64_value(v: &toml::de::DeValue<'_>) -> Option<f64> {
    match v {
        toml::de::DeValue::Float(x) => x.as_str().parse::<f64>().ok().filter(|x| x.is_finite()),
        other => as_i64_value(other).map(|i| i as f64),
    }
}

fn as_i64_value(v: &toml::de::DeValue<'_>) -> Option<i64> {
    match v {
        toml::de::DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix()).ok(),
        _ => None,
    }
}

fn read_service(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<ServiceConfig> {
    let status_socket = s.optional(
        "status_socket",
        StatusSocket::Auto,
        "\"auto\", \"off\" or an absolute path",
        p,
        |v| match v {
            toml::de::DeValue::String(text) => match text.as_ref() {
                "auto" => Some(StatusSocket::Auto),
                "off" => Some(StatusSocket::Off),
                path if path.starts_with('/') => Some(StatusSocket::Path(path.to_string())),
                _ => None,
            },
            _ => None,
        },
    );
    let live_view = s.optional(
        "live_view",
        None,
        "\"off\" or an address such as \"127.0.0.1:8765\"",
        p,
        |v| match v {
            toml::de::DeValue::String(text) if text.as_ref() == "off" => Some(None),
            toml::de::DeValue::String(text) => text.parse().ok().map(Some),
            _ => None,
        },
    );
    s.finish(p);
    Some(ServiceConfig {
        status_socket: status_socket?,
        live_view: live_view?,
    })
}

fn read_control(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<ControlConfig> {
    let law = match s.choice("law", &["mpc", "pid"], p).as_deref() {
        Some("mpc") => Some(TrackingLaw::Mpc),
        Some("pid") => Some(TrackingLaw::Pid),
        _ => None,
    };
    let lost_after_frames = s.integer("lost_after_frames", 1, 1000, p).map(|v| v as u32);
    let reacquire_frames = s
        .integer("reacquire_frames", 1, 10_000, p)
        .map(|v| v as u32);
    let max_saccade_s = s.number("max_saccade_s", 0.05, 10.0, p);
    let settle_frames = s.integer("settle_frames", 1, 100, p).map(|v| v as u32);
    let target_jerk_density = s.number("target_jerk_density_pos2_s5", 1.0, 1e12, p);
    let measurement_std_pos = s.number("measurement_std_pos", 1e-3, 1000.0, p);
    let pid = s.table("pid", p).and_then(|t| read_pid(t, p));
    s.finish(p);
    Some(ControlConfig {
        law: law?,
        lost_after_frames: lost_after_frames?,
        reacquire_frames: reacquire_frames?,
        max_saccade_s: max_saccade_s?,
        settle_frames: settle_frames?,
        target_jerk_density_pos2_s5: target_jerk_density?,
        measurement_std_pos: measurement_std_pos?,
        pid: pid?,
    })
}

fn read_pid(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<PidConfig> {
    let kp_per_s = s.number("kp_per_s", 0.0, 1000.0, p);
    let ki_per_s2 = s.number("ki_per_s2", 0.0, 10_000.0, p);
    let kd = s.number("kd", 0.0, 100.0, p);
    let feed_forward = s.number("feed_forward", 0.0, 2.0, p);
    // Optional (false): configurations written before the key keep their meaning.
    let base_speed_jumps = if s.has("base_speed_jumps") {
        s.boolean("base_speed_jumps", p)
    } else {
        Some(false)
    };
    s.finish(p);
    Some(PidConfig {
        kp_per_s: kp_per_s?,
        ki_per_s2: ki_per_s2?,
        kd: kd?,
        feed_forward: feed_forward?,
        base_speed_jumps: base_speed_jumps?,
    })
}

fn read_mpc_norm(s: &mut Section<'_, '_>, p: &mut Problems<'_>) -> Option<MpcNorm> {
    s.choice("norm", &["1", "inf"], p)
        .map(|n| match n.as_str() {
            "1" => MpcNorm::One,
            _ => MpcNorm::Inf,
        })
}

fn read_mpc(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<MpcConfig> {
    let tables_dir = s.optional(
        "tables_dir",
        None,
        "a directory path (a string)",
        p,
        |v| match v {
            toml::de::DeValue::String(d) if !d.is_empty() => {
                Some(Some(std::path::PathBuf::from(d.as_ref())))
            }
            _ => None,
        },
    );
    let pursuit = s.table("pursuit", p).and_then(|t| read_pursuit(t, p));
    let saccade = s.table("saccade", p).and_then(|t| read_saccade(t, p));
    s.finish(p);
    Some(MpcConfig {
        tables_dir: tables_dir?,
        pursuit: pursuit?,
        saccade: saccade?,
    })
}

fn read_pursuit(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<PursuitConfig> {
    let horizon = s.integer("horizon", 2, 4, p).map(|v| v as usize);
    let norm = read_mpc_norm(&mut s, p);
    let window_pos = s.number("window_pos", 1.0, 10_000.0, p);
    let error_rate_range_pos_s = s.number("error_rate_range_pos_s", 1.0, 100_000.0, p);
    let target_accel_max_pos_s2 = s.number("target_accel_max_pos_s2", 0.0, 1e6, p);
    let weight_error = s.number("weight_error", 0.0, 1e6, p);
    let weight_error_rate = s.number("weight_error_rate", 0.0, 1e6, p);
    let weight_input = s.number("weight_input", 0.0, 1e6, p);
    let weight_input_rate = optional_number(&mut s, "weight_input_rate", 0.0, 0.0, 1e6, p);
    let base_accel = optional_number(
        &mut s,
        "base_speed_target_accel_max_pos_s2",
        0.0,
        0.0,
        1e6,
        p,
    );
    let base_rate = optional_number(
        &mut s,
        "base_speed_error_rate_range_pos_s",
        1000.0,
        1.0,
        100_000.0,
        p,
    );
    let base_rate_weight =
        optional_number(&mut s, "base_speed_weight_input_rate", 1.0, 0.0, 1e6, p);
    s.finish(p);
    Some(PursuitConfig {
        horizon: horizon?,
        norm: norm?,
        window_pos: window_pos?,
        error_rate_range_pos_s: error_rate_range_pos_s?,
        target_accel_max_pos_s2: target_accel_max_pos_s2?,
        weight_error: weight_error?,
        weight_error_rate: weight_error_rate?,
        weight_input: weight_input?,
        weight_input_rate: weight_input_rate?,
        base_speed_target_accel_max_pos_s2: base_accel?,
        base_speed_error_rate_range_pos_s: base_rate?,
        base_speed_weight_input_rate: base_rate_weight?,
    })
}

fn read_saccade(mut s: Section<'_, '_>, p: &mut Problems<'_>) -> Option<SaccadeConfig> {
    let max_horizon = s.integer("max_horizon", 1, 12, p).map(|v| v as usize);
    let norm = read_mpc_norm(&mut s, p);
    let target_accel_range_pos_s2 = s.number("target_accel_range_pos_s2", 0.0, 1e6, p);
    let terminal_window_fraction = s.number("terminal_window_fraction", 0.05, 1.0, p);
    let weight_error = s.number("weight_error", 0.0, 1e6, p);
    let weight_error_rate = s.number("weight_error_rate", 0.0, 1e6, p);
    let weight_input = s.number("weight_input", 0.0, 1e6, p);
    s.finish(p);
    Some(SaccadeConfig {
        max_horizon: max_horizon?,
        norm: norm?,
        target_accel_range_pos_s2: target_accel_range_pos_s2?,
        terminal_window_fraction: terminal_window_fraction?,
        weight_error: weight_error?,
        weight_error_rate: weight_error_rate?,
        weight_input: weight_input?,
    })
}
