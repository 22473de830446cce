//! The gate loop is the windower feeding the gate: on random event streams its decisions
//! are those of a gate fed, by hand, the windows SPEC §1 cuts.
#![allow(clippy::unwrap_used)]

use adp_core::config::Source;
use adp_core::{Decision, Gate};
use adp_log::{ChunkEvent, Event, Input, PoseEvent, Window, Windowing, windows};
use adp_replay::engine::{Engine, Record};
use proptest::prelude::*;

/// 0: pose (NaN now and then), 1: chunk of `n` actions; time steps of 0 or 1 (ties).
fn stream() -> impl Strategy<Value = Vec<Event>> {
    prop::collection::vec((0u8..2, 0usize..4, 0u64..2, -1.0f64..1.0, 0u8..20), 0..60).prop_map(
        |items| {
            let mut t = 0;
            items
                .into_iter()
                .map(|(kind, n, dt, x, nan)| {
                    t += dt;
                    let x = if nan == 0 { f64::NAN } else { x };
                    if kind == 0 {
                        Event::Pose(PoseEvent {
                            log_time: t,
                            step: None,
                            position: [x, 0.5 * x, 0.0],
                            orientation: None,
                        })
                    } else {
                        let a = [0.01 * x, 0.02, -0.01 * x, 0.0, 0.0, 0.0, 1.0];
                        Event::Chunk(ChunkEvent {
                            log_time: t,
                            index: None,
                            actions: vec![a; n],
                        })
                    }
                })
                .collect()
        },
    )
}

fn engine(events: &[Event], preset: &str, mode: Source, poses_only: Option<usize>) -> Vec<Record> {
    let mut e = Engine::new(Gate::preset(preset).unwrap(), mode, poses_only);
    let mut out = Vec::new();
    for ev in events {
        out.extend(e.push(Input::of(ev).unwrap()).unwrap());
    }
    out.extend(e.finish().unwrap());
    out
}

/// A gate fed each owned window by hand: the start pose of window 1, then each step
/// pose; a closed window decides (a later window's start is the gate's carried pose). A
/// chunk with no actions (one the reader could not decode) makes its window invalid input.
fn by_hand(windows: &[Window], preset: &str) -> Vec<Decision> {
    let mut gate = Gate::preset(preset).unwrap();
    let mut out = Vec::new();
    for w in windows {
        if let (1, Some(p)) = (w.window, w.start_pose()) {
            gate.observe(p.position, p.orientation).unwrap();
        }
        for p in w.step_poses() {
            gate.observe(p.position, p.orientation).unwrap();
        }
        if w.closed {
            out.push(match &w.actions {
                Some(a) if a.is_empty() => gate.close_window_invalid(),
                _ => gate.close_window(),
            });
        }
    }
    out
}

proptest! {
    #[test]
    fn observed_decisions_are_the_windows_fed_to_a_gate(events in stream(), omega in 1usize..5) {
        for preset in ["official", "official-avg", "paper"] {
            let got = engine(&events, preset, Source::Observed, None);
            let cut: Vec<Window> = windows(events.clone(), Windowing::ByChunks).collect();
            let want = by_hand(&cut, preset);
            prop_assert_eq!(got.iter().map(|r| r.decision).collect::<Vec<_>>(), want);

            let got = engine(&events, preset, Source::Observed, Some(omega));
            let cut: Vec<Window> = windows(events.clone(), Windowing::BySteps { omega }).collect();
            prop_assert_eq!(got.iter().map(|r| r.decision).collect::<Vec<_>>(), by_hand(&cut, preset));
            // A decision is stamped with its window's last pose.
            let closed = cut.iter().filter(|w| w.closed);
            for (r, w) in got.iter().zip(closed) {
                prop_assert_eq!(r.log_time, w.poses.last().unwrap().log_time);
            }
        }
    }

    #[test]
    fn commanded_decisions_are_one_step_per_chunk(events in stream()) {
        for preset in ["official", "paper"] {
            let got = engine(&events, preset, Source::Commanded, None);
            let mut gate = Gate::preset(preset).unwrap();
            let want: Vec<(u64, Decision)> = events
                .iter()
                .filter_map(|e| match e {
                    Event::Chunk(c) if c.actions.is_empty() => Some((c.log_time, gate.decide(None))),
                    Event::Chunk(c) => Some((c.log_time, gate.step(c.actions.as_flattened()).unwrap())),
                    _ => None,
                })
                .collect();
            prop_assert_eq!(got.iter().map(|r| (r.log_time, r.decision)).collect::<Vec<_>>(), want);
        }
    }
}
