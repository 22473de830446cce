//! Hostile inputs to the gate, the config readers, the selector's quotas and the cost
//! model: each is an error or a fail-safe decision, with a short message, after bounded
//! work (bytes read, not seconds: a hang is left to the harness's timeout), and a refused
//! input changes nothing.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers unwrap fixed inputs

use adp_core::config::{Config, GateConfig};
use adp_core::flops::ModelCost;
use adp_core::gate::MAX_WINDOW_POSES;
use adp_core::kinematics::Pose;
use adp_core::select::{Rounding, view_quotas};
use adp_core::{Gate, Reason, State};

const MOVE: [f64; 7] = [0.02, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];

fn chunk() -> Vec<f64> {
    [MOVE; 8].concat()
}

fn invalid(d: &adp_core::Decision) -> bool {
    (d.state, d.reason, d.delta) == (State::Full, Reason::InvalidInput, None)
}

#[test]
fn closing_a_window_nothing_was_observed_for_is_invalid_input() {
    let mut g = Gate::preset("official").unwrap();
    // Before: four closes on a fresh gate gave δ = 0 four times, and the fourth pruned
    // (0 ≥ max(0, 0), reason `above`).
    for _ in 0..4 {
        let d = g.close_window();
        assert!(invalid(&d), "{d:?}");
    }
    assert_eq!(g.deltas_seen(), 0, "nothing entered the rule's history");
}

#[test]
fn a_bad_start_pose_is_invalid_input_not_the_previous_pose() {
    for (position, orientation) in [
        ([f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
        ([0.0, f64::INFINITY, 0.0], [0.0, 0.0, 0.0, 1.0]),
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]),
        ([0.0, 0.0, 0.0], [0.0, f64::NEG_INFINITY, 0.0, 1.0]),
    ] {
        let mut g = Gate::preset("paper").unwrap();
        g.step(&chunk()).unwrap();
        let pose = *g.pose();
        let d = g
            .step_from_quaternion(&chunk(), position, orientation)
            .unwrap();
        assert!(invalid(&d), "{position:?} {orientation:?}: {d:?}");
        assert_eq!(*g.pose(), pose, "the tracked pose is kept");
        // The Pose form of the same call.
        let mut h = Gate::preset("paper").unwrap();
        let bad = Pose::from_quaternion(position, orientation);
        if !bad.is_finite() {
            assert!(invalid(&h.step_from(&chunk(), &bad).unwrap()));
        }
    }
    // A bad shape is still an error, not a decision, whatever the start pose.
    let mut g = Gate::preset("paper").unwrap();
    assert!(
        g.step_from_quaternion(&[0.0; 13], [f64::NAN; 3], [0.0; 4])
            .is_err()
    );
    assert_eq!(g.window(), 1);
}

#[test]
fn an_invalid_observation_does_not_leak_into_a_commanded_step() {
    let mut g = Gate::preset("official").unwrap();
    g.observe([f64::NAN, 0.0, 0.0], None).unwrap();
    let before = g.clone();
    let err = g.step(&chunk()).unwrap_err();
    assert!(err.to_string().contains("close_window"), "{err}");
    assert_eq!(g, before, "a refused step changes nothing");
    assert!(invalid(&g.close_window()));
    // The next commanded window is decided from its own chunk.
    let d = g.step(&chunk()).unwrap();
    assert_eq!(d.reason, Reason::InsufficientHistory, "{d:?}");
    assert!(d.delta.is_some());
}

#[test]
fn forgetting_close_window_keeps_memory_bounded() {
    let mut g = Gate::preset("official").unwrap();
    for i in 0..(MAX_WINDOW_POSES + 5000) {
        g.observe([i as f64 * 1e-3, 0.0, 0.0], None).unwrap();
        assert!(g.open_poses() <= MAX_WINDOW_POSES);
    }
    assert!(invalid(&g.close_window()), "an overlong window is invalid");
    // The newest pose starts the next window.
    let last = (MAX_WINDOW_POSES + 4999) as f64 * 1e-3;
    g.observe([last + 0.5, 0.0, 0.0], None).unwrap();
    let d = g.close_window().delta.unwrap();
    assert!((d - 0.5).abs() < 1e-9, "{d}");
}

#[test]
fn view_quotas_with_a_huge_total_are_clipped_to_the_views() {
    // Before: Σ quotas overflowed (2⁶³ + 2⁶³) and the repair loop counted up from 0 (an
    // overflow panic in a debug build, a hang in a release one).
    for rounding in [Rounding::Official, Rounding::Paper] {
        for k in [usize::MAX, usize::MAX - 1, usize::MAX / 2 + 1] {
            let quotas = view_quotas(k, &[1, 1], None, rounding).unwrap();
            assert_eq!(quotas, [1, 1], "k = {k}: clipped to the view sizes");
            let quotas = view_quotas(k, &[3, 5, 7], Some(&[0.2, 0.3, 0.5]), rounding).unwrap();
            assert_eq!(quotas, [3, 5, 7], "k = {k}");
        }
    }
}

#[test]
fn a_restored_gate_must_be_consistent() {
    let mut g = Gate::preset("official").unwrap().with_history(4);
    for k in 0..9 {
        g.decide(Some(0.1 * f64::from(k)));
    }
    g.observe([0.0, 0.0, 0.0], None).unwrap();
    let good = serde_json::to_value(&g).unwrap();
    let back: Gate = serde_json::from_value(good.clone()).unwrap();
    back.validate().unwrap();
    assert_eq!(back, g);

    let tamper = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v = good.clone();
        f(&mut v);
        serde_json::from_value::<Gate>(v).map(|g| g.validate())
    };
    type Tamper<'a> = (&'a str, &'a dyn Fn(&mut serde_json::Value));
    let cases: [Tamper<'_>; 7] = [
        ("window 0", &|v| v["window"] = 0.into()),
        ("streak of a full state", &|v| {
            v["state"] = "full".into();
            v["streak"] = 2.into();
        }),
        ("streak above the reset limit", &|v| {
            v["state"] = "pruned".into();
            v["streak"] = 40.into();
        }),
        ("rule of another config", &|v| v["config"]["tau"] = 5.into()),
        ("history over its limit", &|v| {
            v["history_limit"] = 1.into();
        }),
        ("bad config", &|v| v["config"]["alpha"] = 7.0.into()),
        ("open window without its points", &|v| {
            v["open"]["points"] = 5.into();
        }),
    ];
    for (what, f) in cases {
        if let Ok(Ok(())) = tamper(f) {
            panic!("{what}: accepted");
        }
    }
}

#[test]
fn every_rule_parameter_is_checked_whatever_the_rule() {
    for (key, value) in [
        ("alpha", serde_json::json!(1.5)),
        ("alpha", serde_json::json!(-0.1)),
        ("alpha", serde_json::json!(0.0)),
        ("tau", serde_json::json!(1)),
        ("p", serde_json::json!(2.0)),
    ] {
        let mut c = GateConfig::preset("official").unwrap(); // the extrema rule
        let before = c.clone();
        let err = c.set(key, value.clone()).unwrap_err();
        assert!(err.to_string().contains(key), "{key} = {value}: {err}");
        assert_eq!(c, before);
    }
    // The reference's JSON: `adjacent_extrema_window: 1` with its default "avg" rule.
    let err = Config::from_json_str(r#"{"adjacent_extrema_window": 1}"#).unwrap_err();
    assert!(err.to_string().contains("tau"), "{err}");
    let err =
        Config::from_json_str(r#"{"preset": "paper", "rule": "mean", "alpha": 3}"#).unwrap_err();
    assert!(err.to_string().contains("alpha"), "{err}");
}

#[test]
fn json_configs_refuse_duplicate_keys_at_any_depth() {
    for text in [
        r#"{"cold_start": 1, "cold_start": 2}"#,
        r#"{"preset": "paper", "selector": {"ratio": 0.5, "ratio": 0.6}}"#,
        r#"{"decision_method": "avg", "decision_method": "adjacent"}"#,
    ] {
        let err = Config::from_json_str(text).unwrap_err();
        assert!(err.to_string().contains("duplicate key"), "{text}: {err}");
    }
    assert!(Config::from_json_str(r#"{"cold_start": 1, "reset_limit": 2}"#).is_ok());
    // Deep nesting is an error, not a stack overflow.
    let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    assert!(Config::from_json_str(&format!(r#"{{"selector": {deep}}}"#)).is_err());
}

#[test]
fn toml_nan_is_reported_as_nan() {
    for (text, key) in [
        ("min_step = nan", "min_step"),
        ("lever_arm = inf", "lever_arm"),
        ("[selector]\nratio = -nan", "selector.ratio"),
    ] {
        let err = Config::from_toml_str(text).unwrap_err().to_string();
        assert!(
            err.contains(key) && err.contains("finite") && !err.contains("null"),
            "{text}: {err}"
        );
    }
}

#[test]
fn config_files_are_read_with_a_size_cap() {
    let err = Config::from_path("/dev/zero").unwrap_err().to_string();
    assert!(err.contains("larger than"), "{err}");
    let dir = std::env::temp_dir().join(format!("adp-hostile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.json");
    std::fs::write(&big, format!("{{\"notes\": \"{}\"}}", "x".repeat(2 << 20))).unwrap();
    assert!(Config::from_path(&big).is_err());
    assert!(Config::from_path(&dir).is_err(), "a directory");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A named pipe `config.toml` in a new folder of its own (the folder, the pipe).
#[cfg(unix)]
fn config_fifo(name: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("adp-hostile-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("config.toml");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success(), "mkfifo {}", fifo.display());
    (dir, fifo)
}

/// The cap bounds what is read, not only what is kept: a FIFO fed up to 16 caps' worth of
/// spaces gives up at the cap, so the feeder gets no further than the cap plus the pipe's
/// buffer.
#[cfg(target_os = "linux")]
#[test]
fn a_config_reader_stops_reading_at_the_cap() {
    use adp_core::config::MAX_CONFIG_BYTES;
    use std::io::Write;

    let (dir, fifo) = config_fifo("cap");
    let limit = 16 * MAX_CONFIG_BYTES;
    // A config pipe is read when its writer is there (it is never waited for): a reader
    // that reads nothing holds the pipe open until the feeder has opened its end.
    let holder = {
        use std::os::unix::fs::OpenOptionsExt;
        std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(0o4000) // O_NONBLOCK on Linux
            .open(&fifo)
            .unwrap()
    };
    let (opened, ready) = std::sync::mpsc::channel();
    let feeder = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            let mut f = std::fs::OpenOptions::new().write(true).open(&fifo).unwrap();
            opened.send(()).unwrap();
            let block = vec![b' '; 4096];
            let mut written = 0_u64;
            // Stops when the reader has closed its end (EPIPE; the test harness ignores
            // SIGPIPE) or at the limit.
            while written < limit {
                match f.write(&block) {
                    Ok(n) => written += n as u64,
                    Err(_) => break,
                }
            }
            written
        })
    };
    ready.recv().unwrap();
    let err = Config::from_path(&fifo).unwrap_err().to_string();
    drop(holder); // no reader left: the feeder's next write fails and it stops
    let written = feeder.join().unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(err.contains("larger than"), "{err}");
    // A pipe buffers at most 1 MiB (Linux's default maximum, `fs.pipe-max-size`).
    assert!(
        written <= MAX_CONFIG_BYTES + 1 + (1 << 20),
        "{written} bytes fed to a reader capped at {MAX_CONFIG_BYTES}"
    );
}

/// A config that is a named pipe nobody writes to is refused at once ("nothing to
/// read"), never waited on (`adp.replay(config=fifo)` hung in `open()`, Ctrl-C ignored).
#[cfg(unix)]
#[test]
fn a_config_pipe_with_no_writer_is_refused_at_once() {
    let (dir, fifo) = config_fifo("nowriter");
    let err = Config::from_path(&fifo).unwrap_err().to_string();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(err.contains("nothing to read"), "{err}");
}

#[test]
fn error_messages_never_echo_a_whole_value() {
    let huge = serde_json::Value::Array(vec![serde_json::json!(0.5); 1_000_000]);
    let mut c = GateConfig::preset("official").unwrap();
    let err = c.set("tau", huge).unwrap_err().to_string();
    assert!(err.len() < 400, "{} bytes", err.len());
    let long_key = "k".repeat(100_000);
    let err = c.set(&long_key, 1.into()).unwrap_err().to_string();
    assert!(err.len() < 1000, "{} bytes", err.len());
    let err = GateConfig::preset(&"p".repeat(100_000))
        .unwrap_err()
        .to_string();
    assert!(err.len() < 400, "{} bytes", err.len());
    let text = format!(r#"{{"qk_keep_split": "{}"}}"#, "9".repeat(100_000));
    let err = Config::from_json_str(&text).unwrap_err().to_string();
    assert!(err.len() < 400, "{} bytes", err.len());
}

#[test]
fn model_descriptions_must_hold_together() {
    let good = ModelCost::preset("openvla-oft-7b").unwrap();
    good.validate().unwrap();
    type Change = (&'static str, fn(&mut ModelCost));
    let cases: [Change; 6] = [
        ("layers", |m| m.layers = 0),
        ("hidden", |m| m.hidden = 0),
        ("heads", |m| m.heads.kv_heads = 3),
        ("heads", |m| m.heads.kv_heads = 64),
        ("vision", |m| m.sequence.vision = 0),
        ("text", |m| m.sequence.text = usize::MAX),
    ];
    for (name, f) in cases {
        let mut m = good.clone();
        f(&mut m);
        let err = m
            .report(0.5, 0.4, Rounding::Official, Default::default())
            .unwrap_err();
        assert!(err.to_string().contains(name), "{name}: {err}");
    }
}
