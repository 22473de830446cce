//! The fuzz harnesses (`adp_fuzzing`) as tests: every input the fuzzers kept
//! (`fuzz/regressions/<target>/`), the bundled example and the conformance files, and
//! random inputs from proptest, so CI exercises the same code paths without a fuzzer.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers unwrap fixed inputs

use std::path::{Path, PathBuf};

use proptest::prelude::*;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                out.extend(files(&path));
            } else {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

/// Runs `harness` on every kept input of `target`; a corpus that is missing or empty
/// fails (a renamed folder would otherwise turn the test into one that checks nothing).
fn run_corpus(target: &str, harness: fn(&[u8])) {
    let dir = root().join("fuzz/regressions").join(target);
    let inputs = files(&dir);
    assert!(!inputs.is_empty(), "no kept inputs in {}", dir.display());
    for path in &inputs {
        let data = std::fs::read(path).unwrap();
        harness(&data);
    }
}

#[test]
fn config_regressions() {
    run_corpus("config", adp_fuzzing::config);
    adp_fuzzing::config(br#"{"decision_method": "adjacent", "adjacent_extrema_window": 1}"#);
    adp_fuzzing::config(b"preset = \"paper\"\ntau = 4294967295\n");
}

#[test]
fn gate_regressions() {
    run_corpus("gate", adp_fuzzing::gate);
}

#[test]
fn ros2msg_cdr_regressions() {
    run_corpus("ros2msg_cdr", adp_fuzzing::ros2msg_cdr);
}

#[test]
fn mcap_replay_regressions_conformance_files_and_truncations() {
    run_corpus("mcap_replay", adp_fuzzing::mcap_replay);
    // Third-party files beside the repository: skipped, said on stderr, when absent.
    let conformance = root().join("../shared/testdata/mcap-conformance");
    if conformance.is_dir() {
        let mcaps: Vec<_> = files(&conformance)
            .into_iter()
            .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
            .collect();
        assert!(mcaps.len() >= 208, "{} conformance files", mcaps.len());
        for path in mcaps {
            adp_fuzzing::mcap_replay(&std::fs::read(path).unwrap());
        }
    } else {
        adp_testkit::skipped(
            "the conformance files: third-party test data missing: \
             ../shared/testdata/mcap-conformance (beside the repository)",
        );
    }
    let example = root().join("examples/pick_place.mcap");
    if let Ok(bytes) = std::fs::read(&example) {
        for cut in (0..bytes.len()).step_by(97) {
            adp_fuzzing::mcap_replay(&bytes[..cut]);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn gate_survives_random_streams(data in prop::collection::vec(any::<u8>(), 0..2048)) {
        adp_fuzzing::gate(&data);
    }

    #[test]
    fn gate_survives_special_values(head in any::<u8>(), picks in prop::collection::vec(0usize..8, 0..400)) {
        let specials = [0.0, -0.0, 1e308, -1e308, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.01];
        let mut data = vec![head & !0x20];
        for i in picks {
            data.extend_from_slice(&specials[i].to_le_bytes());
        }
        adp_fuzzing::gate(&data);
    }

    #[test]
    fn config_survives_random_text(text in "[ -~\n]{0,200}") {
        adp_fuzzing::config(text.as_bytes());
    }

    #[test]
    fn mcap_replay_survives_random_bytes(data in prop::collection::vec(any::<u8>(), 0..4096)) {
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        bytes.extend_from_slice(&data);
        adp_fuzzing::mcap_replay(&bytes);
    }
}
