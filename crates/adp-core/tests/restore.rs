//! A restored gate state (serde, Python's `__setstate__`) is checked field by field
//! (`Gate::validate`): every state a gate reaches is accepted and decides as the gate it
//! came from, and each field tampered with on its own is refused.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers unwrap fixed inputs

use adp_core::{Gate, GateConfig};
use proptest::prelude::*;
use serde_json::{Value, json};

/// A config from generated choices, valid by construction.
fn config(choice: &[u8]) -> GateConfig {
    let c = |i: usize, n: u8| choice[i] % n;
    let mut g =
        GateConfig::preset(["official", "official-avg", "paper"][c(0, 3) as usize]).unwrap();
    let rule = [
        "mean", "ema", "extrema", "always", "never", "periodic", "random",
    ][c(1, 7) as usize];
    let set = |g: &mut GateConfig, k: &str, v: Value| g.set(k, v).unwrap();
    set(&mut g, "rule", json!(rule));
    set(&mut g, "tau", json!(2 + u32::from(c(2, 4))));
    set(
        &mut g,
        "ties",
        json!(["reference", "paper"][c(3, 2) as usize]),
    );
    set(
        &mut g,
        "history",
        json!(["reference", "paper"][c(4, 2) as usize]),
    );
    set(&mut g, "middle", json!(["hold", "prune"][c(5, 2) as usize]));
    set(&mut g, "cold_start", json!(c(6, 4)));
    set(&mut g, "reset", json!(c(7, 3) != 0));
    set(&mut g, "reset_limit", json!(c(8, 4)));
    set(
        &mut g,
        "initial_state",
        json!(["full", "pruned"][c(9, 2) as usize]),
    );
    set(
        &mut g,
        "distance",
        json!(["arc", "net", "hypot"][c(10, 3) as usize]),
    );
    set(
        &mut g,
        "frame",
        json!(["body", "world", "decoupled"][c(11, 3) as usize]),
    );
    set(&mut g, "alpha", json!([0.5, 0.25, 1.0][c(12, 3) as usize]));
    set(&mut g, "periodic_on", json!(1 + c(13, 3)));
    set(&mut g, "periodic_off", json!(c(14, 3)));
    set(&mut g, "p", json!(0.5));
    set(&mut g, "seed", json!(u64::from(c(15, 200))));
    g
}

/// One call a user can make, drawn from generated numbers.
#[derive(Debug, Clone)]
enum Op {
    Step(Vec<f64>),
    StepFrom(Vec<f64>, [f64; 3], [f64; 4]),
    Decide(Option<f64>),
    Observe([f64; 3], [f64; 4]),
    Close,
    CloseInvalid,
    Limit(usize),
    Reset,
}

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -0.05f64..0.05,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(0.0),
        1 => Just(1e300),
        1 => Just(-1.0),
    ]
}

fn op() -> impl Strategy<Value = Op> {
    let chunk = (1usize..4).prop_flat_map(|w| prop::collection::vec(value(), w * 7));
    let position = || prop::array::uniform3(value());
    let quaternion = || prop::array::uniform4(value());
    prop_oneof![
        3 => chunk.clone().prop_map(Op::Step),
        1 => (chunk, position(), quaternion()).prop_map(|(c, p, q)| Op::StepFrom(c, p, q)),
        2 => prop::option::of(value()).prop_map(Op::Decide),
        6 => (position(), quaternion()).prop_map(|(p, q)| Op::Observe(p, q)),
        2 => Just(Op::Close),
        1 => Just(Op::CloseInvalid),
        1 => (0usize..6).prop_map(Op::Limit),
        1 => Just(Op::Reset),
    ]
}

fn apply(g: &mut Gate, op: &Op) {
    // Errors (a shape, a step while a window is open, a missing orientation) change
    // nothing; they are part of what a user does.
    match op {
        Op::Step(c) => drop(g.step(c)),
        Op::StepFrom(c, p, q) => drop(g.step_from_quaternion(c, *p, *q)),
        Op::Decide(d) => drop(g.decide(*d)),
        Op::Observe(p, q) => drop(g.observe(*p, Some(*q))),
        Op::Close => drop(g.close_window()),
        Op::CloseInvalid => drop(g.close_window_invalid()),
        Op::Limit(n) => g.set_history_limit(*n),
        Op::Reset => g.reset(),
    }
}

fn round_trip(g: &Gate) -> Gate {
    let back: Gate = serde_json::from_value(serde_json::to_value(g).unwrap()).unwrap();
    if let Err(e) = back.validate() {
        panic!(
            "a reached state is refused: {e}\n{}",
            serde_json::to_string(g).unwrap()
        );
    }
    back
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// Every state a gate reaches through its own methods restores, and the restored
    /// gate decides as the original.
    #[test]
    fn every_reached_state_is_accepted(
        choice in prop::collection::vec(any::<u8>(), 16),
        ops in prop::collection::vec(op(), 1..60),
        limit in 0usize..5,
    ) {
        let mut g = Gate::new(config(&choice)).unwrap().with_history(limit);
        round_trip(&g);
        for op in &ops {
            apply(&mut g, op);
            let mut back = round_trip(&g);
            // (the commanded scratch window is not part of the state)
            prop_assert_eq!(serde_json::to_value(&back).unwrap(), serde_json::to_value(&g).unwrap());
            let mut again = g.clone();
            prop_assert_eq!(back.decide(Some(0.01)), again.decide(Some(0.01)));
        }
    }
}

/// A gate that has seen a bit of everything: decisions of each kind in its history, an
/// open observed window, a tracked pose.
fn busy(preset: &str, rule: &str) -> Value {
    let mut c = GateConfig::preset(preset).unwrap();
    c.set("rule", json!(rule)).unwrap();
    let mut g = Gate::new(c).unwrap().with_history(6);
    for k in 0..7 {
        g.step(&[0.01 * f64::from(k + 1), 0.0, 0.0, 0.1, 0.0, 0.0, 1.0].repeat(4))
            .unwrap();
    }
    g.decide(None);
    g.observe([0.0, 0.0, 0.0], Some([0.0, 0.0, 0.0, 1.0]))
        .unwrap();
    g.observe([0.01, 0.0, 0.0], Some([0.0, 0.0, 0.1, 1.0]))
        .unwrap();
    let v = serde_json::to_value(&g).unwrap();
    serde_json::from_value::<Gate>(v.clone())
        .unwrap()
        .validate()
        .unwrap();
    v
}

/// Asserts that `good` tampered with is refused; false when the tampering does not apply
/// to this state (it changed nothing).
fn refused(good: &Value, what: &str, tamper: impl Fn(&mut Value)) -> bool {
    let mut v = good.clone();
    tamper(&mut v);
    if &v == good {
        return false;
    }
    if let Ok(g) = serde_json::from_value::<Gate>(v) {
        if let Ok(()) = g.validate() {
            panic!("{what}: accepted");
        }
    }
    true
}

/// Moves a state to window `w`, its kept decisions with it.
fn at_window(v: &mut Value, w: u64) {
    v["window"] = json!(w);
    let history = v["history"].as_array_mut().unwrap();
    let n = history.len() as u64;
    for (i, d) in history.iter_mut().enumerate() {
        d["window"] = json!(w - (n - 1 - i as u64));
    }
}

/// Each field of the state, changed alone to a value no gate reaches, is refused (the
/// hardening round's cases first, then a variant of each field), in a state with kept
/// decisions and in one without (whose history cannot give the tampering away).
#[test]
fn each_field_tampered_alone_is_refused() {
    let mut applied = std::collections::BTreeMap::<&str, usize>::new();
    for (preset, rule) in [
        ("paper", "extrema"),
        ("official", "extrema"),
        ("official-avg", "ema"),
        ("paper", "mean"),
        ("official", "random"),
    ] {
        let with_history = busy(preset, rule);
        let mut without = with_history.clone();
        without["history"] = json!([]);
        serde_json::from_value::<Gate>(without.clone())
            .unwrap()
            .validate()
            .unwrap();
        let last = with_history["history"].as_array().unwrap().len() - 1;
        let window = with_history["window"].as_u64().unwrap();
        type Case = (&'static str, Box<dyn Fn(&mut Value)>);
        let fields: Vec<Case> = vec![
            // The three cases, and variants.
            ("window 2^64 - 1", Box::new(|v| at_window(v, u64::MAX))),
            ("window 2^63", Box::new(|v| at_window(v, 1 << 63))),
            ("window 0", Box::new(|v| v["window"] = json!(0))),
            (
                "an all-zero commanded rotation",
                Box::new(|v| {
                    v["pose"]["rotation"] = json!([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
                }),
            ),
            (
                "a reflection as the commanded rotation",
                Box::new(|v| {
                    v["pose"]["rotation"] = json!([-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
                }),
            ),
            (
                "a scaled commanded rotation",
                Box::new(|v| {
                    v["pose"]["rotation"] = json!([2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0]);
                }),
            ),
            (
                "an EMA of NaN",
                Box::new(|v| v["rule"]["ema"] = json!("nan")),
            ),
            (
                "an EMA of infinity",
                Box::new(|v| v["rule"]["ema"] = json!("inf")),
            ),
            (
                "a negative EMA",
                Box::new(|v| v["rule"]["ema"] = json!(-0.5)),
            ),
            (
                "an EMA for another rule, or none after deltas",
                Box::new(|v| {
                    v["rule"]["ema"] = if v["rule"]["ema"].is_null() {
                        json!(0.1)
                    } else {
                        Value::Null
                    };
                }),
            ),
            // rule: every counter.
            (
                "a sum of NaN",
                Box::new(|v| v["rule"]["sum"] = json!("nan")),
            ),
            (
                "a negative sum",
                Box::new(|v| v["rule"]["sum"] = json!(-1.0)),
            ),
            (
                "a sum below a kept delta or the EMA",
                Box::new(|v| {
                    if !v["rule"]["recent"].as_array().unwrap().is_empty()
                        || !v["rule"]["ema"].is_null()
                    {
                        v["rule"]["sum"] = json!(1e-9);
                    }
                }),
            ),
            (
                "more deltas seen than windows closed",
                Box::new(move |v| {
                    v["rule"]["count"] = json!(window);
                    v["rule"]["answers"] = json!(window);
                }),
            ),
            (
                "answers that are not the deltas seen",
                Box::new(|v| {
                    let a = v["rule"]["answers"].as_u64().unwrap();
                    v["rule"]["answers"] = json!(a + 1);
                }),
            ),
            (
                "a generator that is not the seed's",
                Box::new(|v| {
                    let r = v["rule"]["rng"].as_u64().unwrap();
                    v["rule"]["rng"] = json!(r ^ 1);
                }),
            ),
            (
                "a kept delta of NaN, or one kept where none is",
                Box::new(|v| {
                    if let Some(first) = v["rule"]["recent"]
                        .as_array_mut()
                        .and_then(|r| r.first_mut())
                    {
                        *first = json!("nan");
                    } else {
                        v["rule"]["recent"] = json!([0.1]);
                    }
                }),
            ),
            (
                "fewer deltas kept than seen",
                Box::new(|v| {
                    let recent = v["rule"]["recent"].as_array_mut().unwrap();
                    if recent.pop().is_none() {
                        v["rule"]["capacity"] = json!(3);
                    }
                }),
            ),
            // the state machine.
            (
                "a streak of a full state",
                Box::new(|v| {
                    v["state"] = json!("full");
                    v["streak"] = json!(2);
                }),
            ),
            (
                "a streak past the reset limit",
                Box::new(|v| {
                    v["state"] = json!("pruned");
                    v["streak"] = json!(40);
                }),
            ),
            // open window and its flags.
            (
                "an invalid open window that observed nothing",
                Box::new(|v| {
                    v["open_invalid"] = json!(true);
                    v["observed"] = json!(false);
                }),
            ),
            (
                "an open window whose start pose is not a rotation",
                Box::new(|v| {
                    v["open"]["first"][1] = json!([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
                }),
            ),
            (
                "an open window whose start position is NaN",
                Box::new(|v| {
                    v["open"]["first"][0][0] = json!("nan");
                }),
            ),
            (
                "an angle step of NaN",
                Box::new(|v| {
                    v["open"]["angle_steps"] = json!(["nan"]);
                }),
            ),
            (
                "a window without its points",
                Box::new(|v| v["open"]["points"] = json!(5)),
            ),
        ];
        let history: Vec<Case> = vec![
            (
                "a newest decision for another window",
                Box::new(move |v| {
                    v["history"][last]["window"] = json!(window + 7);
                }),
            ),
            (
                "a newest decision with another state",
                Box::new(move |v| {
                    let s = if v["history"][last]["state"] == "full" {
                        "pruned"
                    } else {
                        "full"
                    };
                    v["history"][last]["state"] = json!(s);
                }),
            ),
            (
                "an invalid decision with a delta",
                Box::new(move |v| {
                    v["history"][last]["delta"] = json!(0.2);
                }),
            ),
            (
                "a decision with a negative delta",
                Box::new(move |v| {
                    v["history"][0]["delta"] = json!(-0.2);
                }),
            ),
            (
                "a decision with a threshold its rule has not",
                Box::new(move |v| {
                    let t = &mut v["history"][0]["thresholds"];
                    let other = if t["ema"].is_null() { "ema" } else { "mean" };
                    t[other] = json!(0.1);
                }),
            ),
            (
                "a decision with a negative threshold",
                Box::new(move |v| {
                    let t = v["history"][0]["thresholds"].as_object_mut().unwrap();
                    for value in t.values_mut().filter(|x| !x.is_null()) {
                        *value = json!(-1.0);
                    }
                    if t.values().all(Value::is_null) {
                        t.insert("max".into(), json!(-1.0));
                    }
                }),
            ),
            (
                "a decision whose reason contradicts its delta and thresholds",
                Box::new(move |v| {
                    let d = &mut v["history"][2];
                    let r = d["reason"].as_str().unwrap().to_string();
                    let (reason, state) = if r == "above" {
                        ("below", "full")
                    } else {
                        ("above", "pruned")
                    };
                    d["reason"] = json!(reason);
                    d["raw"] = json!(state);
                    d["state"] = json!(state);
                }),
            ),
            (
                "a decision with a reason its rule never gives",
                Box::new(move |v| {
                    v["history"][0]["reason"] = json!("middle_hold");
                    v["history"][0]["raw"] = v["history"][0]["state"].clone();
                }),
            ),
            (
                "a kept decision with a wrong delta",
                Box::new(move |v| {
                    let d = v["history"][1]["delta"].as_f64().unwrap_or(0.0);
                    v["history"][1]["delta"] = json!(d + 0.5);
                }),
            ),
            (
                "a history that skips a window",
                Box::new(move |v| {
                    v["history"][0]["window"] = json!(1);
                }),
            ),
        ];
        for (what, tamper) in &fields {
            let n = usize::from(refused(
                &with_history,
                &format!("{preset}/{rule}: {what}"),
                tamper,
            )) + usize::from(refused(
                &without,
                &format!("{preset}/{rule} (no history): {what}"),
                tamper,
            ));
            *applied.entry(what).or_default() += n;
        }
        for (what, tamper) in &history {
            if rule == "random" && *what == "a kept decision with a wrong delta" {
                continue; // a baseline compares δ with nothing: an older δ cannot be checked
            }
            let n = refused(&with_history, &format!("{preset}/{rule}: {what}"), tamper);
            *applied.entry(what).or_default() += usize::from(n);
        }
    }
    for (what, n) in applied {
        assert!(n > 0, "{what}: applied to no state");
    }
}

/// A restored pruned state inside the cold start is refused: the cold start runs full.
#[test]
fn a_pruned_window_inside_the_cold_start_is_refused() {
    let mut c = GateConfig::preset("paper").unwrap();
    c.set("cold_start", json!(5)).unwrap();
    let mut g = Gate::new(c).unwrap();
    g.decide(Some(0.1));
    g.decide(Some(0.2));
    let good = serde_json::to_value(&g).unwrap();
    round_trip(&g);
    assert!(refused(
        &good,
        "pruned in window 3 of a cold start of 5",
        |v| {
            v["state"] = json!("pruned");
            v["streak"] = json!(1);
        }
    ));
}

/// Window numbers stop short of wrapping, and a restored gate at the last one decides
/// without overflowing.
#[test]
fn window_numbers_never_wrap() {
    let mut v = busy("official", "extrema");
    v["history"] = json!([]);
    v["window"] = json!(adp_core::gate::MAX_WINDOW);
    let mut g: Gate = serde_json::from_value(v).unwrap();
    g.validate().unwrap();
    let d = g.decide(Some(0.1));
    assert_eq!(d.window, adp_core::gate::MAX_WINDOW + 1);
    assert!(
        g.validate().is_err(),
        "beyond the last window a state is refused"
    );
}

/// A composed rotation stays within the tolerance over many steps: long episodes are
/// never refused for rounding.
#[test]
fn long_episodes_stay_rigid() {
    let mut c = GateConfig::preset("paper").unwrap();
    c.set("distance", json!("net")).unwrap(); // tracks the pose
    let mut g = Gate::new(c).unwrap();
    let mut rng = adp_testkit::rng::Rng::new(5);
    let mut chunk = vec![0.0; 8 * 7];
    for _ in 0..50_000 {
        for v in chunk.iter_mut() {
            *v = 0.3 * rng.signed();
        }
        g.step(&chunk).unwrap();
    }
    assert!(adp_core::kinematics::is_rotation(&g.pose().rotation));
    let drift =
        (g.pose().rotation.transpose() * g.pose().rotation - nalgebra::Matrix3::identity()).amax();
    assert!(drift < 1e-10, "drift {drift} after 400 000 steps");
    round_trip(&g);
}

/// `decide` with a negative δ (no distance is negative) is the fail-safe, so a gate fed
/// one still restores.
#[test]
fn a_negative_delta_is_invalid_input() {
    let mut g = Gate::preset("official").unwrap().with_history(3);
    for d in [-1.0, -0.0, -1e-300, f64::NEG_INFINITY] {
        let decision = g.decide(Some(d));
        if d == 0.0 {
            assert_eq!(decision.delta, Some(0.0));
        } else {
            assert_eq!(decision.reason, adp_core::Reason::InvalidInput, "{d}");
        }
        round_trip(&g);
    }
}

/// A start pose whose rotation is not a rotation is invalid input, as a NaN one is, and
/// leaves the tracked pose alone.
#[test]
fn a_start_pose_that_is_not_rigid_is_invalid_input() {
    use adp_core::kinematics::Pose;
    let mut c = GateConfig::preset("paper").unwrap();
    c.set("distance", json!("net")).unwrap();
    let mut g = Gate::new(c).unwrap();
    let chunk = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0].repeat(4);
    for rotation in [
        nalgebra::Matrix3::zeros(),
        nalgebra::Matrix3::from_diagonal_element(-1.0),
        nalgebra::Matrix3::from_diagonal_element(1.5),
    ] {
        let before = *g.pose();
        let start = Pose {
            position: nalgebra::Vector3::zeros(),
            rotation,
        };
        let d = g.step_from(&chunk, &start).unwrap();
        assert_eq!(d.reason, adp_core::Reason::InvalidInput);
        assert_eq!(*g.pose(), before);
        round_trip(&g);
    }
}

/// With every decision since window 1 kept, the rule's count and `Σ δ` must be those of
/// their deltas, bit for bit, for every rule (the EMA and extrema rules never read the
/// sum, so nothing else would notice a forged one); a state whose history was cut can
/// only be checked against the deltas it keeps.
#[test]
fn the_rules_sum_is_that_of_the_decisions_kept_since_window_1() {
    for (preset, rule) in [
        ("official-avg", "ema"),
        ("official", "extrema"),
        ("paper", "extrema"),
        ("paper", "mean"),
        ("official", "random"),
    ] {
        let mut c = GateConfig::preset(preset).unwrap();
        c.set("rule", json!(rule)).unwrap();
        let mut g = Gate::new(c).unwrap().with_history(100);
        for k in 0..8 {
            g.step(&[0.01 * f64::from(k + 1), 0.0, 0.0, 0.1, 0.0, 0.0, 1.0].repeat(4))
                .unwrap();
        }
        let good = serde_json::to_value(&g).unwrap();
        let sum = good["rule"]["sum"].as_f64().unwrap();
        assert!(sum > 0.0);
        let what = |w: &str| format!("{preset}/{rule}: {w}");
        for (name, value) in [
            ("an infinite sum", json!("inf")),
            ("a sum of 1e308", json!(1e308)),
            (
                "a sum one ulp off",
                json!(f64::from_bits(sum.to_bits() + 1)),
            ),
        ] {
            assert!(refused(&good, &what(name), |v| v["rule"]["sum"] = value.clone()));
        }
        // Cut to its newest decisions, a sum no rule but the mean reads can no longer be
        // told apart.
        if rule == "mean" {
            continue;
        }
        let mut cut = good.clone();
        let kept: Vec<Value> = cut["history"].as_array().unwrap()[4..].to_vec();
        cut["history"] = Value::Array(kept);
        cut["rule"]["sum"] = json!(sum * 2.0);
        let g: Gate = serde_json::from_value(cut.clone()).unwrap();
        g.validate().unwrap();
        // ...but never one below the deltas it keeps, which added to it.
        let kept: f64 = cut["history"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|d| d["delta"].as_f64())
            .sum();
        for below in [kept * 0.5, 0.0] {
            assert!(refused(&cut, &what("a sum below the kept deltas'"), |v| {
                v["rule"]["sum"] = json!(below);
            }));
        }
    }
}
