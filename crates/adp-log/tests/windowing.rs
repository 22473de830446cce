//! Windowing rules (SPEC §1, observed mode in a log), case by case.
#![allow(clippy::unwrap_used)]

mod common;

use adp_core::{Reason, State};
use adp_log::{
    ChunkEvent, DecisionEvent, Event, LoggedDecision, PoseEvent, ReadOptions, Window,
    WindowCollector, Windowing, windows,
};

fn pose(t: u64, x: f64) -> Event {
    Event::Pose(PoseEvent {
        log_time: t,
        step: None,
        position: [x, 0.0, 0.0],
        orientation: None,
    })
}

fn chunk(t: u64, omega: usize) -> Event {
    Event::Chunk(ChunkEvent {
        log_time: t,
        index: None,
        actions: vec![[t as f64; 7]; omega],
    })
}

fn decision(t: u64) -> Event {
    Event::Decision(DecisionEvent {
        log_time: t,
        decision: LoggedDecision::new(1, State::Full, Reason::ColdStart),
    })
}

fn xs(w: &Window) -> Vec<f64> {
    w.poses.iter().map(|p| p.position[0]).collect()
}

fn cut(events: Vec<Event>, mode: Windowing) -> Vec<Window> {
    windows(events, mode).collect()
}

#[test]
fn poses_before_the_first_chunk_give_only_its_start_pose() {
    let w = cut(
        vec![
            pose(0, 0.0),
            pose(1, 1.0),
            pose(2, 2.0),
            chunk(3, 2),
            pose(4, 4.0),
            pose(5, 5.0),
        ],
        Windowing::ByChunks,
    );
    assert_eq!(w.len(), 1);
    assert_eq!(xs(&w[0]), [2.0, 4.0, 5.0]);
    assert!(w[0].has_start_pose && w[0].closed);
    assert_eq!(w[0].start_pose().unwrap().log_time, 2);
    assert_eq!(w[0].step_poses().len(), 2);
    assert_eq!(w[0].log_time, 3);
    assert_eq!(w[0].window, 1);
    assert_eq!(w[0].actions.as_ref().unwrap().len(), 2);
}

#[test]
fn window_ends_at_the_last_pose_before_the_next_chunk() {
    let w = cut(
        vec![
            pose(0, 0.0),
            chunk(1, 2),
            pose(2, 2.0),
            pose(3, 3.0),
            pose(4, 4.0), // an extra pose: still window 1
            chunk(5, 2),
            pose(6, 6.0),
            pose(7, 7.0),
        ],
        Windowing::ByChunks,
    );
    assert_eq!(w.len(), 2);
    assert_eq!(xs(&w[0]), [0.0, 2.0, 3.0, 4.0]);
    // window 2 starts at the last pose at or before its chunk
    assert_eq!(xs(&w[1]), [4.0, 6.0, 7.0]);
    assert!(w[1].closed);
}

#[test]
fn last_window_closes_only_with_a_pose_after_each_action() {
    let events = vec![pose(0, 0.0), chunk(1, 3), pose(2, 2.0), pose(3, 3.0)];
    let w = cut(events.clone(), Windowing::ByChunks);
    assert_eq!(w.len(), 1);
    assert!(!w[0].closed, "2 poses after the start for 3 actions");
    let mut more = events;
    more.push(pose(4, 4.0));
    let w = cut(more, Windowing::ByChunks);
    assert!(w[0].closed);
}

#[test]
fn a_window_with_too_few_poses_still_closes_when_the_next_chunk_comes() {
    let w = cut(
        vec![pose(0, 0.0), chunk(1, 8), pose(2, 2.0), chunk(3, 8)],
        Windowing::ByChunks,
    );
    assert_eq!(w.len(), 2);
    assert!(w[0].closed);
    assert_eq!(xs(&w[0]), [0.0, 2.0]);
    assert!(!w[1].closed);
    assert_eq!(xs(&w[1]), [2.0]);
}

#[test]
fn a_pose_at_the_chunks_log_time_belongs_where_the_log_order_puts_it() {
    // Logged before the chunk (simulation-time stamps): the last pose of window 1 and the
    // start of window 2 ...
    let w = cut(
        vec![
            pose(0, 0.0),
            chunk(1, 2),
            pose(2, 2.0),
            pose(3, 3.0),
            pose(4, 4.0),
            chunk(4, 2),
            pose(5, 5.0),
            pose(6, 6.0),
        ],
        Windowing::ByChunks,
    );
    assert_eq!(xs(&w[0]), [0.0, 2.0, 3.0, 4.0]);
    assert_eq!(xs(&w[1]), [4.0, 5.0, 6.0]);
    // ... and logged after it: a step of window 2.
    let w = cut(
        vec![
            pose(0, 0.0),
            chunk(1, 2),
            pose(2, 2.0),
            pose(3, 3.0),
            chunk(4, 2),
            pose(4, 4.0),
            pose(5, 5.0),
            pose(6, 6.0),
        ],
        Windowing::ByChunks,
    );
    assert_eq!(xs(&w[0]), [0.0, 2.0, 3.0]);
    assert_eq!(xs(&w[1]), [3.0, 4.0, 5.0, 6.0]);
}

#[test]
fn a_chunk_before_any_pose_has_no_start_pose() {
    let w = cut(
        vec![chunk(0, 2), pose(1, 1.0), pose(2, 2.0)],
        Windowing::ByChunks,
    );
    assert!(!w[0].has_start_pose);
    assert!(w[0].start_pose().is_none());
    assert_eq!(w[0].step_poses().len(), 2);
    assert!(w[0].closed);
}

#[test]
fn chunks_without_poses_still_give_commanded_windows() {
    let w = cut(
        vec![chunk(0, 8), decision(1), chunk(2, 8), chunk(3, 8)],
        Windowing::ByChunks,
    );
    assert_eq!(w.len(), 3);
    assert!(w.iter().all(|w| w.poses.is_empty() && w.actions.is_some()));
    assert!(w[0].closed && w[1].closed && !w[2].closed);
    assert_eq!(w.iter().map(|w| w.window).collect::<Vec<_>>(), [1, 2, 3]);
}

#[test]
fn no_chunks_cut_by_omega_steps() {
    // 10 poses: a start pose and 9 steps, three whole windows of 3 steps.
    let events: Vec<Event> = (0..10).map(|i| pose(i, i as f64)).collect();
    for mode in [
        Windowing::BySteps { omega: 3 },
        Windowing::Auto { omega: 3 },
    ] {
        let w = cut(events.clone(), mode);
        assert_eq!(w.len(), 3, "{mode:?}");
        assert_eq!(xs(&w[0]), [0.0, 1.0, 2.0, 3.0]);
        assert_eq!(xs(&w[1]), [3.0, 4.0, 5.0, 6.0]);
        assert_eq!(xs(&w[2]), [6.0, 7.0, 8.0, 9.0]);
        assert!(
            w.iter()
                .all(|w| w.closed && w.actions.is_none() && w.omega == 3)
        );
        assert_eq!(w.iter().map(|w| w.window).collect::<Vec<_>>(), [1, 2, 3]);
    }
}

#[test]
fn step_windows_and_a_partial_tail() {
    let events: Vec<Event> = (0..9).map(|i| pose(i, i as f64)).collect();
    let w = cut(events, Windowing::BySteps { omega: 3 });
    assert_eq!(w.len(), 3);
    assert!(w[0].closed && w[1].closed);
    assert_eq!(xs(&w[2]), [6.0, 7.0, 8.0]);
    assert!(!w[2].closed, "2 of 3 steps");
    assert_eq!(w[2].window, 3);
    assert_eq!(w[0].log_time, 0);
    assert_eq!(w[1].log_time, 3);
}

#[test]
fn auto_uses_chunks_when_there_are_some() {
    let w = cut(
        vec![pose(0, 0.0), pose(1, 1.0), chunk(2, 1), pose(3, 3.0)],
        Windowing::Auto { omega: 1 },
    );
    assert_eq!(w.len(), 1);
    assert_eq!(xs(&w[0]), [1.0, 3.0]);
    assert!(w[0].actions.is_some());
    // BySteps ignores chunk messages.
    let w = cut(
        vec![pose(0, 0.0), chunk(1, 5), pose(2, 2.0)],
        Windowing::BySteps { omega: 1 },
    );
    assert_eq!(w.len(), 1);
    assert!(w[0].actions.is_none());
}

#[test]
fn windower_push_hands_windows_out_as_they_close() {
    let mut w = WindowCollector::new(Windowing::ByChunks);
    assert!(w.push(&pose(0, 0.0)).is_none());
    assert!(w.push(&chunk(1, 1)).is_none());
    assert!(w.push(&pose(2, 2.0)).is_none());
    let first = w.push(&chunk(3, 1)).unwrap();
    assert_eq!(first.window, 1);
    assert!(w.push(&decision(4)).is_none());
    let rest = w.finish();
    assert_eq!(rest.len(), 1);
    assert!(!rest[0].closed);
}

#[test]
fn windows_of_a_written_episode() {
    let bytes = common::episode(20, 8, adp_log::WriterOptions::default(), false);
    let (events, _) = common::read(&bytes, &ReadOptions::default());
    let w = cut(events, Windowing::ByChunks);
    assert_eq!(w.len(), 20);
    for (i, win) in w.iter().enumerate() {
        assert_eq!(win.window, i as u64 + 1);
        assert_eq!(win.chunk_index, Some(i as u64 + 1));
        assert!(win.closed && win.has_start_pose);
        assert_eq!(win.poses.len(), 9);
        let steps: Vec<u64> = win.poses.iter().map(|p| p.step.unwrap()).collect();
        let first = i as u64 * 8;
        assert_eq!(steps, (first..=first + 8).collect::<Vec<_>>());
    }
}

/// SPEC §1 read literally over the whole stream: the reference the streaming windower is
/// compared against.
fn reference(events: &[Event], mode: Windowing) -> Vec<Window> {
    let inputs: Vec<&Event> = events
        .iter()
        .filter(|e| !matches!(e, Event::Decision(_)))
        .collect();
    let pose_of = |e: &&Event| match e {
        Event::Pose(p) => Some(*p),
        _ => None,
    };
    let chunks: Vec<usize> = (0..inputs.len())
        .filter(|&i| matches!(inputs[i], Event::Chunk(_)))
        .collect();
    let (by_chunks, omega) = match mode {
        Windowing::ByChunks => (true, 0),
        Windowing::BySteps { omega } => (false, omega.max(1)),
        Windowing::Auto { omega } => (!chunks.is_empty(), omega.max(1)),
    };
    let mut out = Vec::new();
    if by_chunks {
        for (i, &at) in chunks.iter().enumerate() {
            let Event::Chunk(c) = inputs[at] else {
                unreachable!()
            };
            let next = chunks.get(i + 1).copied().unwrap_or(inputs.len());
            let start = inputs[..at].iter().rev().find_map(pose_of);
            let steps: Vec<PoseEvent> = inputs[at + 1..next].iter().filter_map(pose_of).collect();
            out.push(Window {
                window: i as u64 + 1,
                log_time: c.log_time,
                chunk_index: c.index,
                actions: Some(c.actions.clone()),
                omega: c.actions.len(),
                has_start_pose: start.is_some(),
                closed: i + 1 < chunks.len() || steps.len() >= c.actions.len(),
                poses: start.into_iter().chain(steps).collect(),
            });
        }
    } else {
        let poses: Vec<PoseEvent> = inputs.iter().filter_map(pose_of).collect();
        let mut lo = 0;
        while lo + 1 < poses.len() {
            let hi = (lo + omega).min(poses.len() - 1);
            out.push(Window {
                window: out.len() as u64 + 1,
                log_time: poses[lo].log_time,
                chunk_index: None,
                actions: None,
                omega,
                has_start_pose: true,
                poses: poses[lo..=hi].to_vec(),
                closed: hi - lo == omega,
            });
            lo = hi;
        }
    }
    out
}

mod streams {
    use super::*;
    use proptest::prelude::*;

    /// 0: pose, 1: chunk of `n % 4` actions, 2: decision; time steps of 0 or 1 (ties).
    fn stream() -> impl Strategy<Value = Vec<Event>> {
        prop::collection::vec((0u8..3, 0usize..4, 0u64..2, -1.0f64..1.0), 0..40).prop_map(|items| {
            let mut t = 0;
            items
                .into_iter()
                .enumerate()
                .map(|(i, (kind, n, dt, x))| {
                    t += dt;
                    match kind {
                        0 => pose(t, x),
                        1 => Event::Chunk(ChunkEvent {
                            log_time: t,
                            index: Some(i as u64),
                            actions: vec![[x; 7]; n],
                        }),
                        _ => decision(t),
                    }
                })
                .collect()
        })
    }

    fn mode() -> impl Strategy<Value = Windowing> {
        prop_oneof![
            Just(Windowing::ByChunks),
            (0usize..5).prop_map(|omega| Windowing::BySteps { omega }),
            (0usize..5).prop_map(|omega| Windowing::Auto { omega }),
        ]
    }

    proptest! {
        #[test]
        fn the_streaming_windower_cuts_as_the_spec_reads(events in stream(), mode in mode()) {
            let got: Vec<Window> = windows(events.clone(), mode).collect();
            prop_assert_eq!(got, reference(&events, mode));
        }

        #[test]
        fn windows_are_handed_out_as_soon_as_they_end(events in stream(), mode in mode()) {
            // Every window but those `finish` returns ends at an event: a chunk (the next
            // window's) or a pose (the ω-th step).
            let mut c = WindowCollector::new(mode);
            let mut early = Vec::new();
            for e in &events {
                early.extend(c.push(e));
            }
            let tail = c.finish();
            let all = reference(&events, mode);
            prop_assert_eq!(early.len() + tail.len(), all.len());
            if !matches!(mode, Windowing::Auto { .. }) {
                prop_assert!(tail.len() <= 1);
            }
            prop_assert!(early.iter().all(|w| w.closed));
        }
    }
}
