//! The options that are off by default: the score likelihood and online learning of A.

use chameleon::planner::simulate::{RunOptions, Trace, planner_scanner, run};
use chameleon::planner::{Scenario, SearchSettings};
use std::path::PathBuf;

fn base_text() -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/scan_1d_two_cameras.toml");
    std::fs::read_to_string(path).unwrap()
}

fn run_text(text: &str, steps: usize, seed: u64, with_target: bool) -> Trace {
    let scenario = Scenario::from_toml(text).unwrap();
    let mut scanner = planner_scanner(&scenario, None, SearchSettings::default()).unwrap();
    run(
        &scenario,
        &mut scanner,
        &RunOptions {
            steps,
            seed,
            with_target,
        },
    )
    .unwrap()
}

const SHARP_SCORE: &str = "
[score]
present_mean = 0.9
present_sd = 0.01
absent_mean = 0.1
absent_sd = 0.01
found_above = 0.5
";

#[test]
fn shipped_scenarios_have_both_options_off() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config");
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path
            .file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("scan_")
        {
            let s = Scenario::from_file(&path).unwrap();
            assert!(
                s.score.is_none() && s.learning.is_none(),
                "{}",
                path.display()
            );
        }
    }
}

#[test]
fn a_sharp_score_behaves_like_yes_no() {
    let yes_no = run_text(&base_text(), 30, 4, true);
    let scored = run_text(&(base_text() + SHARP_SCORE), 30, 4, true);
    // Same target path, same detections (d = 1 and scores 80 sd apart), same beliefs.
    assert_eq!(yes_no.found.map(|f| f.0), scored.found.map(|f| f.0));
    assert!(!scored.false_alarm);
    for (a, b) in yes_no.steps.iter().zip(&scored.steps) {
        for (p, q) in a.belief.iter().zip(&b.belief) {
            assert!((p - q).abs() < 1e-9, "step {}: {p} vs {q}", a.step);
        }
    }
}

#[test]
fn a_noisy_score_is_seeded_and_keeps_a_valid_belief() {
    let text = base_text()
        + "
[score]
present_mean = 0.7
present_sd = 0.2
absent_mean = 0.3
absent_sd = 0.2
found_above = 0.95
";
    let a = run_text(&text, 40, 9, false);
    let b = run_text(&text, 40, 9, false);
    assert_eq!(a, b);
    for s in &a.steps {
        assert!((s.belief.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }
    // With no target, a score of 0.95 is 3.25 sd above the absent mean: any detection is a
    // false alarm, and the trace says so.
    if a.found.is_some() {
        assert!(a.false_alarm);
    }
}

#[test]
fn learning_changes_the_model_only_once_refreshed() {
    let never = base_text() + "\n[learning]\nprior_strength = 5.0\nrefresh_every = 1000\n";
    let often = base_text() + "\n[learning]\nprior_strength = 5.0\nrefresh_every = 5\n";
    let off = run_text(&base_text(), 40, 0, false);
    assert_eq!(run_text(&never, 40, 0, false), off);
    let learned = run_text(&often, 40, 0, false);
    assert_ne!(learned.steps[39].belief, off.steps[39].belief);
    for s in &learned.steps {
        assert!((s.belief.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }
}

#[test]
fn option_errors_are_named() {
    let bad = base_text() + "\n[learning]\nprior_strength = 0.0\nrefresh_every = 5\n";
    let err = Scenario::from_toml(&bad).unwrap_err().to_string();
    assert!(err.contains("[learning]"), "{err}");
    let bad = base_text()
        + "\n[score]\npresent_mean = 0.9\npresent_sd = 0.0\nabsent_mean = 0.1\nabsent_sd = 0.1\nfound_above = 0.5\n";
    let err = Scenario::from_toml(&bad).unwrap_err().to_string();
    assert!(err.contains("[score]"), "{err}");
}
