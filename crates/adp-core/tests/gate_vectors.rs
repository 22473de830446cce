//! Every case of the reference gate vectors (`tests/data/gate-vectors/official.jsonl`, the
//! project's golden data; its README says what the fields mean), run window by window
//! through a gate configured from the case's reference options.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers unwrap fixed inputs

use adp_core::config::Config;
use adp_core::kinematics::{Kinematics, Pose};
use adp_core::{Gate, Reason, State};
use serde_json::Value;

fn vectors() -> Vec<Value> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/gate-vectors/official.jsonl"
    );
    let text = std::fs::read_to_string(path).expect("the gate vectors of the repository");
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn state(v: &Value) -> State {
    match v.as_u64() {
        Some(0) => State::Full,
        Some(1) => State::Pruned,
        other => panic!("bad state {other:?}"),
    }
}

fn points(v: &Value) -> Vec<[f64; 3]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let p = p.as_array().unwrap();
            [
                p[0].as_f64().unwrap(),
                p[1].as_f64().unwrap(),
                p[2].as_f64().unwrap(),
            ]
        })
        .collect()
}

/// The file's reason names → the project's (SPEC §4). The file calls the EMA rule's first
/// comparison `cold_start`; it is `δ_1 ≥ m_1`, an `above`.
fn expected_reason(name: &str, hold: bool) -> Reason {
    match name {
        "cold_start" | "above" => Reason::Above,
        "below" => Reason::Below,
        "insufficient_history" => Reason::InsufficientHistory,
        "streak_reset" => Reason::StreakReset,
        "between" if hold => Reason::MiddleHold,
        "between" => Reason::MiddlePrune,
        other => panic!("unknown reason {other}"),
    }
}

#[test]
fn every_reference_vector_matches_window_by_window() {
    let cases = vectors();
    assert_eq!(cases.len(), 180);
    let mut ties = 0;
    let mut windows = 0;
    for case in &cases {
        let id = &case["id"];
        let options = case["options"].as_object().unwrap();
        let config = Config::from_reference(options).unwrap();
        let hold = options["adjacent_last_state"].as_bool().unwrap();
        let mut gate = Gate::new(config.gate).unwrap();
        let omega = case["chunk_len"].as_u64().unwrap() as usize;
        let commanded = case["mode"] == "actions";
        let expected = case["expected"].as_array().unwrap();
        let positions = if commanded {
            Vec::new()
        } else {
            points(&case["positions"])
        };
        let chunks: Vec<Vec<f64>> = if commanded {
            case["actions"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| {
                    c.as_array()
                        .unwrap()
                        .iter()
                        .flat_map(|s| s.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
                        .collect()
                })
                .collect()
        } else {
            Vec::new()
        };
        if !commanded {
            gate.observe(positions[0], None).unwrap();
        }
        for e in expected {
            let k = e["window"].as_u64().unwrap() as usize;
            assert_eq!(gate.window(), k as u64 + 1, "case {id} window {k}");
            assert_eq!(
                gate.state(),
                state(&e["state"]),
                "case {id} window {k}: state while running"
            );
            if !e["closed"].as_bool().unwrap() {
                assert_eq!(e["reason"], "open");
                continue;
            }
            windows += 1;
            let decision = if commanded {
                gate.step(&chunks[k]).unwrap()
            } else {
                for p in &positions[k * omega + 1..=(k + 1) * omega] {
                    gate.observe(*p, None).unwrap();
                }
                gate.close_window()
            };
            let delta = decision.delta.unwrap();
            let want = e["delta"].as_f64().unwrap();
            if commanded {
                assert!(
                    (delta - want).abs() <= 1e-12 * want.abs().max(1e-3),
                    "case {id} window {k}: δ {delta} vs {want}"
                );
            } else {
                assert_eq!(
                    delta.to_bits(),
                    want.to_bits(),
                    "case {id} window {k}: δ {delta} vs {want}"
                );
            }
            assert_eq!(
                decision.state,
                state(&e["next_state"]),
                "case {id} window {k}: next state"
            );
            assert_eq!(
                decision.reason,
                expected_reason(e["reason"].as_str().unwrap(), hold),
                "case {id} window {k}: reason"
            );
            let (upper, lower) = (decision.thresholds.upper(), decision.thresholds.lower());
            for (name, got, want) in [
                ("upper", upper, e["upper"].as_f64()),
                ("lower", lower, e["lower"].as_f64()),
            ] {
                match (got, want) {
                    (Some(g), Some(w)) if commanded => assert!(
                        (g - w).abs() <= 1e-12 * w.abs().max(1e-3),
                        "case {id} window {k}: {name} {g} vs {w}"
                    ),
                    _ => assert_eq!(
                        got.map(f64::to_bits),
                        want.map(f64::to_bits),
                        "case {id} window {k}: {name} threshold"
                    ),
                }
            }
        }
        ties += usize::from(case["exact_tie"].as_bool().unwrap());
    }
    assert_eq!(ties, 19);
    assert!(windows > 800, "{windows} windows checked");
}

#[test]
fn forward_kinematics_reproduces_the_vectors_positions() {
    let fk = Kinematics::default(); // body frame, Euler xyz
    let mut checked = 0;
    for case in vectors().iter().filter(|c| c["mode"] == "actions") {
        let want = points(&case["fk_positions"]);
        let mut pose = Pose::identity();
        let mut got = vec![[0.0; 3]];
        for chunk in case["actions"].as_array().unwrap() {
            let flat: Vec<f64> = chunk
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|s| s.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
                .collect();
            fk.compose_chunk(&mut pose, &flat, |p| {
                got.push([p.position.x, p.position.y, p.position.z])
            });
        }
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            for i in 0..3 {
                assert!(
                    (g[i] - w[i]).abs() < 1e-12,
                    "case {}: {g:?} vs {w:?}",
                    case["id"]
                );
            }
        }
        checked += 1;
    }
    assert_eq!(checked, 20);
}
