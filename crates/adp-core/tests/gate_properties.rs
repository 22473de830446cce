//! Properties of SPEC §2 over random chunks (proptest): forward kinematics against plain
//! 4×4 homogeneous products, arc = Σ‖v_u‖ in the body and decoupled frames, arc and net
//! against their sums written out, net ≤ arc, and decisions invariant to scaling every
//! translation.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers unwrap fixed inputs

use adp_core::Gate;
use adp_core::config::GateConfig;
use adp_core::kinematics::{EulerOrder, Frame, Kinematics, Pose, RotationParam};
use adp_core::motion::{Distance, Motion};
use proptest::prelude::*;

type M4 = [[f64; 4]; 4];

fn mul(a: &M4, b: &M4) -> M4 {
    let mut c = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..4 {
                c[i][j] += a[i][k] * b[k][j];
            }
        }
    }
    c
}

fn identity() -> M4 {
    let mut m = [[0.0; 4]; 4];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    m
}

/// Elementary rotations written out independently of the crate.
fn rot(axis: char, a: f64) -> M4 {
    let (s, c) = (a.sin(), a.cos());
    let r = match axis {
        'x' => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        'y' => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    };
    let mut m = identity();
    for i in 0..3 {
        m[i][..3].copy_from_slice(&r[i]);
    }
    m
}

/// Rodrigues' formula for an axis-angle vector.
fn rot_axis_angle(r: [f64; 3]) -> M4 {
    let theta = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let mut m = identity();
    if theta == 0.0 {
        return m;
    }
    let k = [r[0] / theta, r[1] / theta, r[2] / theta];
    let kx = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    for i in 0..3 {
        for j in 0..3 {
            let kk: f64 = (0..3).map(|l| kx[i][l] * kx[l][j]).sum();
            m[i][j] =
                f64::from(u8::from(i == j)) + theta.sin() * kx[i][j] + (1.0 - theta.cos()) * kk;
        }
    }
    m
}

fn trans(v: [f64; 3]) -> M4 {
    let mut m = identity();
    for i in 0..3 {
        m[i][3] = v[i];
    }
    m
}

fn step_matrix(rotation: RotationParam, a: &[f64]) -> (M4, [f64; 3]) {
    let r = match rotation {
        RotationParam::AxisAngle => rot_axis_angle([a[3], a[4], a[5]]),
        RotationParam::Euler(order) => {
            let name = order.name().as_bytes();
            let angle = |axis: u8| a[3 + usize::from(axis - b'x')];
            let mut m = identity();
            for &axis in name {
                m = mul(&m, &rot(axis as char, angle(axis)));
            }
            m
        }
    };
    (r, [a[0], a[1], a[2]])
}

/// Forward kinematics as 4×4 products: body `T·M`, world `M·T`, decoupled
/// `Tr(v)·Tr(p)·R_u·Tr(−p)·T` (rotation about the end effector, then a world translation).
fn fk_homogeneous(frame: Frame, rotation: RotationParam, chunk: &[f64]) -> Vec<[f64; 3]> {
    let mut t = identity();
    let mut out = vec![[0.0; 3]];
    for a in chunk.chunks_exact(7) {
        let (r, v) = step_matrix(rotation, a);
        let mut m = r;
        for i in 0..3 {
            m[i][3] = v[i];
        }
        t = match frame {
            Frame::Body => mul(&t, &m),
            Frame::World => mul(&m, &t),
            Frame::Decoupled => {
                let p = [t[0][3], t[1][3], t[2][3]];
                let about_p = mul(&mul(&trans(p), &r), &trans([-p[0], -p[1], -p[2]]));
                mul(&trans(v), &mul(&about_p, &t))
            }
        };
        out.push([t[0][3], t[1][3], t[2][3]]);
    }
    out
}

fn fk_crate(k: &Kinematics, chunk: &[f64]) -> Vec<[f64; 3]> {
    let mut pose = Pose::identity();
    let mut out = vec![[0.0; 3]];
    k.compose_chunk(&mut pose, chunk, |p| {
        out.push([p.position.x, p.position.y, p.position.z])
    });
    out
}

fn chunk_strategy(max_steps: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(
        (
            prop::array::uniform3(-0.05f64..0.05),
            prop::array::uniform3(-0.6f64..0.6),
        ),
        1..=max_steps,
    )
    .prop_map(|steps| {
        steps
            .into_iter()
            .flat_map(|(t, r)| [t[0], t[1], t[2], r[0], r[1], r[2], 1.0])
            .collect()
    })
}

fn frames() -> impl Strategy<Value = Frame> {
    prop_oneof![
        Just(Frame::Body),
        Just(Frame::World),
        Just(Frame::Decoupled)
    ]
}

fn rotations() -> impl Strategy<Value = RotationParam> {
    prop_oneof![
        (0..6usize).prop_map(|i| RotationParam::Euler(EulerOrder::ALL[i])),
        Just(RotationParam::AxisAngle)
    ]
}

/// `‖b − a‖`.
fn length(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

fn norms(chunk: &[f64]) -> f64 {
    chunk
        .chunks_exact(7)
        .map(|a| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt())
        .sum()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn fk_equals_homogeneous_products(frame in frames(), rotation in rotations(), chunk in chunk_strategy(12)) {
        let k = Kinematics { frame, rotation, ..Kinematics::default() };
        let got = fk_crate(&k, &chunk);
        let want = fk_homogeneous(frame, rotation, &chunk);
        for (g, w) in got.iter().zip(&want) {
            for i in 0..3 {
                prop_assert!((g[i] - w[i]).abs() < 1e-12, "{frame:?} {rotation}: {g:?} vs {w:?}");
            }
        }
    }

    #[test]
    fn arc_is_the_sum_of_translation_norms_in_body_and_decoupled(
        decoupled in any::<bool>(), rotation in rotations(), chunk in chunk_strategy(16)
    ) {
        let frame = if decoupled { Frame::Decoupled } else { Frame::Body };
        let k = Kinematics { frame, rotation, ..Kinematics::default() };
        let arc = Motion { distance: Distance::Arc, ..Motion::default() }.of_positions(&fk_crate(&k, &chunk));
        let sum = norms(&chunk);
        prop_assert!((arc - sum).abs() <= 1e-12 * sum.max(1e-9), "{arc} vs {sum}");
        // The gate's commanded δ (which uses this identity) agrees with FK positions.
        let mut cfg = GateConfig::preset("paper").unwrap();
        cfg.frame = frame;
        cfg.rotation = rotation;
        let d = Gate::new(cfg).unwrap().step(&chunk).unwrap().delta.unwrap();
        prop_assert!((d - arc).abs() <= 1e-12 * arc.max(1e-9), "{d} vs {arc}");
    }

    /// `arc` and `net` of the crate's FK positions against the same sums written out over
    /// the homogeneous-product positions (`Σ_t ‖p_{t+1} − p_t‖`, `‖p_ω − p_0‖`), then
    /// `net ≤ arc`.
    #[test]
    fn net_and_arc_as_written_out_and_net_never_exceeds_arc(
        frame in frames(), rotation in rotations(), chunk in chunk_strategy(16)
    ) {
        let k = Kinematics { frame, rotation, ..Kinematics::default() };
        let points = fk_crate(&k, &chunk);
        let arc = Motion { distance: Distance::Arc, ..Motion::default() }.of_positions(&points);
        let net = Motion { distance: Distance::Net, ..Motion::default() }.of_positions(&points);
        let want = fk_homogeneous(frame, rotation, &chunk);
        let want_arc: f64 = want.windows(2).map(|w| length(w[0], w[1])).sum();
        let want_net = length(want[0], want[want.len() - 1]);
        prop_assert!((arc - want_arc).abs() <= 1e-12 * want_arc.max(1e-9), "arc {arc} vs {want_arc}");
        prop_assert!((net - want_net).abs() <= 1e-12 * want_net.max(1e-9), "net {net} vs {want_net}");
        prop_assert!(net <= arc * (1.0 + 1e-12) + 1e-15, "net {net} > arc {arc}");
    }

    /// Scaling every translation by 2^e scales every δ exactly (powers of two are exact in
    /// floating point), so every decision is the same.
    #[test]
    fn decisions_are_invariant_to_scaling_translations(
        net in any::<bool>(), preset in prop_oneof![Just("paper"), Just("official"), Just("official-avg")],
        e in -6i32..6, chunks in prop::collection::vec(chunk_strategy(8), 4..24)
    ) {
        let mut cfg = GateConfig::preset(preset).unwrap();
        cfg.distance = if net { Distance::Net } else { Distance::Arc };
        let scale = 2f64.powi(e);
        let mut a = Gate::new(cfg.clone()).unwrap();
        let mut b = Gate::new(cfg).unwrap();
        for chunk in &chunks {
            let scaled: Vec<f64> = chunk.chunks_exact(7).flat_map(|s| {
                [s[0] * scale, s[1] * scale, s[2] * scale, s[3], s[4], s[5], s[6]]
            }).collect();
            let (da, db) = (a.step(chunk).unwrap(), b.step(&scaled).unwrap());
            prop_assert_eq!(da.state, db.state);
            prop_assert_eq!(da.reason, db.reason);
            prop_assert_eq!(da.delta.map(|d| d * scale), db.delta);
        }
    }

    /// Same for observed positions: every state identical when all positions are scaled.
    #[test]
    fn observed_decisions_are_invariant_to_scaling(
        e in -6i32..6, steps in prop::collection::vec(prop::array::uniform3(-0.05f64..0.05), 16..120)
    ) {
        let scale = 2f64.powi(e);
        let mut a = Gate::preset("official").unwrap();
        let mut b = Gate::preset("official").unwrap();
        let mut p = [0.0; 3];
        a.observe(p, None).unwrap();
        b.observe(p, None).unwrap();
        for (i, s) in steps.iter().enumerate() {
            for j in 0..3 { p[j] += s[j]; }
            a.observe(p, None).unwrap();
            b.observe([p[0] * scale, p[1] * scale, p[2] * scale], None).unwrap();
            if i % 8 == 7 {
                let (da, db) = (a.close_window(), b.close_window());
                prop_assert_eq!(da.state, db.state);
                prop_assert_eq!(da.reason, db.reason);
                prop_assert_eq!(da.delta.map(|d| d * scale), db.delta);
            }
        }
    }
}
