//! The range of a target both cameras hold, against the simulator's truth.

use std::time::Duration;

use chameleon::config::Config;
use chameleon::daemon::{RunOptions, run};

/// `config/bring-up/range_two_eyes.toml`: a target from 0.5 m out to 5 m in
/// front of two units 0.3 m apart. Every range is compared with the true
/// distance of the target from the midpoint of the units (the head frame's
/// origin) in the frames it was made from.
#[test]
fn the_range_is_within_its_stated_uncertainty_from_half_a_metre_to_five() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = root.join("config/bring-up/range_two_eyes.toml");
    let text = std::fs::read_to_string(&path).expect("the scenario is shipped");
    let config = Config::from_toml(&text, &path.to_string_lossy()).expect("valid");
    let midpoint: Vec<f64> = (0..3)
        .map(|k| {
            config
                .sides
                .iter()
                .map(|s| s.mount_position_m[k])
                .sum::<f64>()
                / 2.0
        })
        .collect();
    let dir = tempfile::tempdir().expect("a temporary directory");
    let record = dir.path().join("range.jsonl");
    let summary = run(
        &config,
        &RunOptions {
            duration: Some(Duration::from_secs(30)),
            record: Some(record.clone()),
            ..RunOptions::default()
        },
    )
    .expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    let lines = std::fs::read_to_string(&record).expect("the recording");
    let records: Vec<serde_json::Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON line"))
        .collect();
    let mut truth = std::collections::HashMap::new();
    for cycle in records.iter().filter(|r| r["kind"] == "cycle") {
        if let Some(p) = cycle["truth"]["target"]["position_m"].as_array() {
            let p: Vec<f64> = p.iter().filter_map(|v| v.as_f64()).collect();
            let key = (
                cycle["side"].as_str().unwrap_or("").to_string(),
                cycle["frame"].as_u64(),
            );
            truth.insert(key, p);
        }
    }
    let (mut ranges, mut within) = (0usize, 0usize);
    let (mut nearest, mut farthest) = (f64::INFINITY, 0.0f64);
    for range in records.iter().filter(|r| r["kind"] == "range") {
        let side = range["sides"][0].as_str().unwrap_or("").to_string();
        let key = (side, range["frames"][0].as_u64());
        let Some(p) = truth.get(&key) else { continue };
        let true_m = p
            .iter()
            .zip(&midpoint)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        let measured = range["range_m"].as_f64().unwrap_or(f64::NAN);
        let bound = range["range_uncertainty_m"].as_f64().unwrap_or(0.0);
        ranges += 1;
        within += usize::from((measured - true_m).abs() <= bound);
        nearest = nearest.min(true_m);
        farthest = farthest.max(true_m);
    }
    eprintln!("{within} of {ranges} ranges within their bound, {nearest:.2} to {farthest:.2} m");
    // Both sides hold the target for nearly the whole run (30 frames/s).
    assert!(ranges > 800, "{ranges} ranges with truth");
    assert!(
        nearest < 0.55 && farthest > 4.9,
        "{nearest} to {farthest} m"
    );
    assert!(
        within as f64 >= 0.95 * ranges as f64,
        "{within} of {ranges} within the stated uncertainty"
    );
}
