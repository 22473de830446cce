//! Fuzz harnesses: one function per input surface, shared by the cargo-fuzz targets in
//! `fuzz/` and by the regression and property tests in the root's
//! `tests/fuzz_regressions.rs`.
//!
//! Each harness takes arbitrary bytes and must never panic, hang, or break an invariant
//! of SPEC §4 (it asserts them). See `docs/reliability.md` for how to run the fuzzers.

use adp_core::config::{Config, GateConfig, PRESETS};
use adp_core::{Gate, Reason, State};
use adp_log::decode::cdr::{CdrPlan, CdrValues};
use adp_log::path::FieldPath;
use adp_log::ros2msg::MessageDefinition;
use std::sync::Arc;

use adp_replay::{Ignore, LogSource, ReplayOptions, replay};

/// Config parsing: the bytes as TOML, as JSON (project and reference formats), and as a
/// single override of each known key. Errors are fine; panics are not.
pub fn config(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let parsed = [Config::from_toml_str(&text), Config::from_json_str(&text)];
    for config in parsed.into_iter().flatten() {
        // Whatever parses must build a gate.
        assert!(
            Gate::new(config.gate).is_ok(),
            "a parsed config must be valid"
        );
    }
    if let Ok(value) = serde_json::from_str::<serde_json::Value>(&text) {
        for key in GateConfig::keys() {
            let mut c = GateConfig::default();
            if c.set(&key, value.clone()).is_ok() {
                assert!(
                    Gate::new(c).is_ok(),
                    "an accepted override must be valid: {key}"
                );
            }
        }
    }
}

/// The gate fed arbitrary numbers: the first byte picks a preset and a mode, the rest is
/// read as f64 (or f32) values, chunks of 7·ω, or poses. Checks SPEC §4's fail-safe: a
/// window with a non-finite value is full with `invalid_input`, and δ is always finite.
pub fn gate(data: &[u8]) {
    let Some((&head, rest)) = data.split_first() else {
        return;
    };
    let preset = PRESETS[usize::from(head % 3)];
    let omega = 1 + usize::from((head >> 2) % 8);
    let f32_input = head & 0x20 != 0;
    let observed = head & 0x40 != 0;
    let values: Vec<f64> = if f32_input {
        rest.chunks_exact(4)
            .map(|b| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])))
            .collect()
    } else {
        rest.chunks_exact(8)
            .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
            .collect()
    };
    let Ok(mut gate) = Gate::preset(preset) else {
        return;
    };
    let check = |d: &adp_core::Decision, invalid: bool| {
        if invalid {
            assert_eq!(
                (d.state, d.reason, d.delta),
                (State::Full, Reason::InvalidInput, None)
            );
        } else if let Some(delta) = d.delta {
            assert!(delta.is_finite() && delta >= 0.0, "δ = {delta}");
        }
    };
    if observed {
        for window in values.chunks(3 * omega) {
            let mut invalid = false;
            for p in window.chunks_exact(3) {
                invalid |= !p.iter().all(|v| v.is_finite());
                gate.observe([p[0], p[1], p[2]], None).ok();
            }
            let d = gate.close_window();
            check(&d, invalid);
        }
    } else {
        for chunk in values.chunks(7 * omega) {
            let invalid = !chunk.iter().all(|v| v.is_finite());
            match gate.step(chunk) {
                Ok(d) => check(&d, invalid),
                Err(_) => assert!(chunk.len() % 7 != 0, "only bad shapes are errors"),
            }
        }
    }
    // The state survives a serde round trip.
    let json = serde_json::to_string(&gate).expect("a gate serialises");
    let back: Gate = serde_json::from_str(&json).expect("and deserialises");
    assert_eq!(back.window(), gate.window());
}

/// MCAP replay of arbitrary bytes through `adp-replay`'s replay (read, choose the source
/// of motion, window, gate, audit), with each preset's source of motion and ω = 8 for logs
/// without chunks. Whatever the bytes, a report or an error, never a panic; a report's
/// counts are consistent.
pub fn mcap_replay(data: &[u8]) {
    let bytes: Arc<[u8]> = data.into();
    for preset in ["official", "paper"] {
        let Ok(mut setup) = ReplayOptions::preset(preset) else {
            return;
        };
        setup.omega = Some(8);
        setup.read.read_size = 4096;
        setup.read.max_record_bytes = 1 << 20;
        let Ok(report) = replay(&LogSource::Bytes(Arc::clone(&bytes)), &setup, &mut Ignore) else {
            continue;
        };
        let t = report.tally;
        assert!(t.decisions > 0, "a replay that decided nothing is an error");
        assert!(t.decisions <= t.windows_run && t.pruned_run <= t.windows_run);
        assert!(t.invalid + t.resets <= t.decisions);
    }
}

/// The ros2msg parser and the CDR decoder: the bytes up to the first NUL are a message
/// definition, the rest one CDR message; every numeric leaf path is requested.
pub fn ros2msg_cdr(data: &[u8]) {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let text = String::from_utf8_lossy(&data[..split]);
    let message = data.get(split + 1..).unwrap_or(&[]);
    let Ok(def) = MessageDefinition::parse("fuzz/msg/Fuzz", &text) else {
        return;
    };
    let mut requests = Vec::new();
    for field in &def.root().fields {
        if let Ok(path) = FieldPath::parse(&field.name) {
            requests.push(path);
        }
    }
    if requests.is_empty() {
        return;
    }
    for request in &requests {
        if let Ok(plan) = CdrPlan::compile(&def, std::slice::from_ref(request)) {
            let mut out = CdrValues::new();
            let _ = plan.decode(message, &mut out);
        }
    }
}
