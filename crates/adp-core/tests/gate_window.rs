//! `Gate::close_window_from` (a whole observed window in one call) against the
//! pose-by-pose path (`observe` per pose, then `close_window`) on random trajectories
//! (proptest), with non-finite poses, every distance and the float32 input; its checks.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers unwrap fixed inputs

use adp_core::config::GateConfig;
use adp_core::motion::Distance;
use adp_core::{Error, Gate, Reason};
use proptest::prelude::*;

/// A gate of `preset` measuring with `distance` (hypot needs orientations).
fn gate(preset: &str, distance: Distance) -> Gate {
    let mut cfg = GateConfig::preset(preset).unwrap();
    cfg.distance = distance;
    Gate::new(cfg).unwrap().with_history(64)
}

/// A continuous trajectory cut into windows of `omegas[i] + 1` poses that share their
/// boundary poses, with a unit quaternion per pose; `bad[i]` puts NaN or ±Inf into an
/// interior pose of window `i` (never a shared one).
fn windows(steps: &[[f64; 6]], omegas: &[usize], bad: &[u8]) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut p = [0.4, 0.0, 0.2];
    let mut angle = 0.0f64;
    let mut pose = |s: &[f64; 6]| {
        for k in 0..3 {
            p[k] += s[k];
        }
        angle += s[3];
        let (sin, cos) = (angle / 2.0).sin_cos();
        (p, [0.0, 0.0, sin, cos])
    };
    let mut out = Vec::new();
    let mut start = pose(&[0.0; 6]);
    let mut next = steps.iter().cycle();
    for (i, &omega) in omegas.iter().enumerate() {
        let (mut positions, mut quats) = (start.0.to_vec(), start.1.to_vec());
        for _ in 0..omega {
            let (q_p, q_q) = pose(next.next().unwrap());
            positions.extend(q_p);
            quats.extend(q_q);
            start = (q_p, q_q);
        }
        let rows = positions.len() / 3;
        let flaw = bad.get(i).copied().unwrap_or(0);
        if flaw > 0 && rows > 2 {
            let row = 1 + usize::from(flaw) % (rows - 2);
            let value = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][usize::from(flaw) % 3];
            if flaw % 2 == 0 {
                positions[3 * row + usize::from(flaw) % 3] = value;
            } else {
                quats[4 * row + usize::from(flaw) % 4] = value;
            }
        }
        out.push((positions, quats));
    }
    out
}

fn pose_by_pose(g: &mut Gate, first: bool, positions: &[f64], quats: &[f64], with_q: bool) {
    let skip = usize::from(!first); // later windows start at the pose the last one left
    for (p, q) in positions
        .chunks_exact(3)
        .zip(quats.chunks_exact(4))
        .skip(skip)
    {
        let q = with_q.then(|| [q[0], q[1], q[2], q[3]]);
        g.observe([p[0], p[1], p[2]], q).unwrap();
    }
}

fn step() -> impl Strategy<Value = [f64; 6]> {
    let t = -0.05..0.05f64;
    (t.clone(), t.clone(), t, -0.3..0.3f64, Just(0.0), Just(0.0))
        .prop_map(|(a, b, c, d, e, f)| [a, b, c, d, e, f])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn one_call_decides_as_pose_by_pose(
        steps in prop::collection::vec(step(), 1..40),
        omegas in prop::collection::vec(1usize..12, 1..24),
        bad in prop::collection::vec(prop_oneof![6 => Just(0u8), 1 => 1u8..12], 24),
        preset in prop::sample::select(vec!["official", "official-avg", "paper"]),
        distance in prop::sample::select(vec![Distance::Net, Distance::Arc, Distance::Hypot]),
        with_q in any::<bool>(),
    ) {
        let with_q = with_q || distance == Distance::Hypot;
        let mut by_pose = gate(preset, distance);
        let mut at_once = gate(preset, distance);
        for (i, (positions, quats)) in windows(&steps, &omegas, &bad).iter().enumerate() {
            pose_by_pose(&mut by_pose, i == 0, positions, quats, with_q);
            let want = by_pose.close_window();
            let q = with_q.then_some(quats.as_slice());
            let got = at_once.close_window_from(positions, q).unwrap();
            prop_assert_eq!(got, want, "window {}", i + 1);
            prop_assert_eq!(at_once.open_poses(), by_pose.open_poses());
        }
        prop_assert_eq!(&at_once, &by_pose); // the whole state, history included
    }

    #[test]
    fn float32_reads_as_its_float64_value(
        steps in prop::collection::vec(step(), 1..20),
        omegas in prop::collection::vec(1usize..10, 1..12),
    ) {
        let mut wide = gate("official", Distance::Net);
        let mut narrow = gate("official", Distance::Net);
        for (positions, _) in windows(&steps, &omegas, &[]) {
            let p32: Vec<f32> = positions.iter().map(|&v| v as f32).collect();
            let p64: Vec<f64> = p32.iter().map(|&v| f64::from(v)).collect();
            let want = wide.close_window_from::<f64, f64>(&p64, None).unwrap();
            prop_assert_eq!(narrow.close_window_from::<f32, f32>(&p32, None).unwrap(), want);
        }
    }
}

#[test]
fn the_first_row_replaces_the_pose_the_last_window_left() {
    let mut g = gate("official", Distance::Net);
    let w1 = [0.0, 0.0, 0.0, 0.1, 0.0, 0.0];
    assert_eq!(
        g.close_window_from::<f64, f64>(&w1, None).unwrap().delta,
        Some(0.1)
    );
    assert_eq!(g.open_poses(), 1);
    // Starts elsewhere: δ is measured from its own first row, not from 0.1.
    let w2 = [5.0, 0.0, 0.0, 5.0, 0.3, 0.0];
    let d = g.close_window_from::<f64, f64>(&w2, None).unwrap();
    assert_eq!(d.delta, Some(0.3));
    // A single pose has no motion (SPEC §2: fewer than two points, δ = 0).
    let one = g
        .close_window_from::<f64, f64>(&[1.0, 2.0, 3.0], None)
        .unwrap();
    assert_eq!(one.delta, Some(0.0));
}

#[test]
fn a_non_finite_start_or_end_is_invalid_input_and_the_next_window_starts_clean() {
    for bad_row in [0, 2] {
        let mut g = gate("official", Distance::Net);
        let mut w = vec![0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.2, 0.0, 0.0];
        w[3 * bad_row + 1] = f64::NAN;
        let d = g.close_window_from::<f64, f64>(&w, None).unwrap();
        assert_eq!((d.reason, d.delta), (Reason::InvalidInput, None));
        assert_eq!(g.deltas_seen(), 0, "an invalid window adds no δ");
        let next = g
            .close_window_from::<f64, f64>(&[0.2, 0.0, 0.0, 0.2, 0.0, 0.5], None)
            .unwrap();
        assert_eq!(next.delta, Some(0.5));
    }
}

#[test]
fn bad_shapes_and_mixing_with_observe_are_errors_that_change_nothing() {
    let mut g = gate("official", Distance::Net);
    g.close_window_from::<f64, f64>(&[0.0; 6], None).unwrap();
    let before = g.clone();
    let shape = |r: adp_core::Result<adp_core::Decision>| match r {
        Err(Error::Shape { name, .. }) => name,
        other => panic!("expected a shape error, got {other:?}"),
    };
    assert_eq!(
        shape(g.close_window_from::<f64, f64>(&[], None)),
        "positions"
    );
    assert_eq!(
        shape(g.close_window_from::<f64, f64>(&[0.0; 7], None)),
        "positions"
    );
    let q = [0.0, 0.0, 0.0, 1.0];
    assert_eq!(
        shape(g.close_window_from(&[0.0; 6], Some(&q[..]))),
        "orientations"
    );
    assert_eq!(g, before);

    let mut hypot = gate("official", Distance::Hypot);
    let e = hypot.close_window_from::<f64, f64>(&[0.0; 6], None);
    assert!(
        matches!(
            e,
            Err(Error::Value {
                name: "orientations",
                ..
            })
        ),
        "{e:?}"
    );

    g.observe([0.0, 0.0, 0.0], None).unwrap();
    let before = g.clone();
    let e = g.close_window_from::<f64, f64>(&[0.0; 6], None);
    assert!(
        matches!(
            e,
            Err(Error::Value {
                name: "positions",
                ..
            })
        ),
        "{e:?}"
    );
    assert_eq!(g, before);
}
