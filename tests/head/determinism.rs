//! Same configuration and seed, same recording, byte for byte.

use std::time::Duration;

use chameleon::config::Config;
use chameleon::daemon::{RunOptions, run};

use crate::support::cycles;

fn record(config: &Config, seconds: u64) -> Vec<u8> {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = dir.path().join("run.jsonl");
    let options = RunOptions {
        duration: Some(Duration::from_secs(seconds)),
        record: Some(path.clone()),
        // The start time is in the header: the same start, the same bytes.
        start_unix_s: Some(1.8e9),
        ..RunOptions::default()
    };
    let summary = run(config, &options).expect("the run starts");
    assert!(summary.is_clean(), "{summary}");
    std::fs::read(&path).expect("the recording exists")
}

#[test]
fn same_seed_same_recording_byte_for_byte() {
    let config = Config::embedded_default().expect("valid default");
    let first = record(&config, 20);
    let second = record(&config, 20);
    assert!(
        first.len() > 100_000,
        "a real recording, {} bytes",
        first.len()
    );
    assert!(first == second, "two runs of the same configuration differ");
}

#[test]
fn another_seed_gives_another_recording() {
    let config = Config::embedded_default().expect("valid default");
    let mut other = config.clone();
    other.sim.seed = 2;
    // Long enough for the target to appear: until it does (5 s on the
    // default seed), what the head does depends on no random choice.
    let (one, two) = (record(&config, 10), record(&other, 10));
    let (one, two) = (cycles(&one), cycles(&two));
    assert!(one.len() > 100, "a real run: {} cycles", one.len());
    // The cycles, not the files: the header carries the seed.
    assert!(one != two, "another seed, the same cycles");
}
