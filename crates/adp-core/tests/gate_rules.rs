//! The gate's rules, case by case (SPEC §3–4): ties, the middle case, history
//! requirements, cold start, the consecutive-prune reset, the fail-safe.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers unwrap fixed inputs

use adp_core::config::{Config, GateConfig, RuleKind};
use adp_core::rule::{History, Middle, Ties};
use adp_core::{Decision, Gate, Reason, State, Threshold};

const F: State = State::Full;
const P: State = State::Pruned;

fn gate(f: impl FnOnce(&mut GateConfig)) -> Gate {
    let mut c = GateConfig::preset("official").unwrap();
    f(&mut c);
    Gate::new(c).unwrap()
}

fn run(g: &mut Gate, deltas: &[f64]) -> Vec<Decision> {
    deltas.iter().map(|&d| g.decide(Some(d))).collect()
}

fn states(ds: &[Decision]) -> Vec<State> {
    ds.iter().map(|d| d.state).collect()
}

fn reasons(ds: &[Decision]) -> Vec<Reason> {
    ds.iter().map(|d| d.reason).collect()
}

fn no_reset(c: &mut GateConfig) {
    c.reset = false;
}

#[test]
fn extrema_tie_at_max_prunes_under_both_conventions() {
    for ties in [Ties::Reference, Ties::Paper] {
        let mut g = gate(|c| {
            c.ties = ties;
            no_reset(c);
        });
        let d = run(&mut g, &[0.2, 0.1, 0.2]);
        assert_eq!(d[2].reason, Reason::Above, "{ties:?}");
        assert_eq!(d[2].thresholds.get(Threshold::Max), Some(0.2));
        assert_eq!(d[2].thresholds.get(Threshold::Min), Some(0.1));
    }
}

#[test]
fn extrema_tie_at_min_is_middle_for_reference_and_below_for_paper() {
    let mut reference = gate(no_reset);
    assert_eq!(
        run(&mut reference, &[0.1, 0.3, 0.1])[2].reason,
        Reason::MiddlePrune
    );
    let mut paper = gate(|c| {
        c.ties = Ties::Paper;
        no_reset(c);
    });
    let d = run(&mut paper, &[0.1, 0.3, 0.1]);
    assert_eq!((d[2].state, d[2].reason), (F, Reason::Below));
}

#[test]
fn all_equal_deltas_are_a_tie_at_max_and_prune() {
    // A still arm: δ = 0 window after window. max(P) = min(P) = δ → "≥ max" wins.
    for ties in [Ties::Reference, Ties::Paper] {
        let mut g = gate(|c| {
            c.ties = ties;
            no_reset(c);
        });
        let d = run(&mut g, &[0.0; 5]);
        assert_eq!(reasons(&d[2..]), vec![Reason::Above; 3], "{ties:?}");
    }
}

#[test]
fn middle_case_hold_keeps_the_current_state_and_prune_prunes() {
    let deltas = [0.1, 0.3, 0.2, 0.25];
    let mut prune = gate(no_reset);
    let d = run(&mut prune, &deltas);
    assert_eq!((d[2].state, d[2].reason), (P, Reason::MiddlePrune));
    let mut hold = gate(|c| {
        c.middle = Middle::Hold;
        no_reset(c);
    });
    let d = run(&mut hold, &deltas);
    // Window 4 runs full (windows 1–3 full from insufficient history), so hold keeps full.
    assert_eq!((d[2].state, d[2].reason), (F, Reason::MiddleHold));
    // After a pruned window, hold keeps pruned: 0.4 ≥ max → pruned, then 0.3 is between.
    let d = run(&mut hold, &[0.4, 0.3]);
    assert_eq!(
        (d[0].state, d[1].state, d[1].reason),
        (P, P, Reason::MiddleHold)
    );
}

#[test]
fn reference_history_needs_max_3_tau_deltas_and_compares_with_that_many() {
    // τ = 2 behaves like τ = 3 in the reference: three deltas, two previous compared.
    let mut g = gate(|c| {
        c.tau = 2;
        no_reset(c);
    });
    let d = run(&mut g, &[0.5, 0.1, 0.3, 0.2]);
    assert_eq!(reasons(&d[..2]), vec![Reason::InsufficientHistory; 2]);
    assert_eq!(
        (
            d[2].thresholds.get(Threshold::Max),
            d[2].thresholds.get(Threshold::Min)
        ),
        (Some(0.5), Some(0.1))
    );
    assert_eq!(d[2].reason, Reason::MiddlePrune); // 0.1 ≤ 0.3 < 0.5
    assert_eq!(
        (
            d[3].thresholds.get(Threshold::Max),
            d[3].thresholds.get(Threshold::Min)
        ),
        (Some(0.3), Some(0.1))
    );
    // τ = 5 needs five deltas and compares with four.
    let mut g = gate(|c| {
        c.tau = 5;
        no_reset(c);
    });
    let d = run(&mut g, &[0.5, 0.1, 0.3, 0.2, 0.05, 0.6]);
    assert_eq!(reasons(&d[..4]), vec![Reason::InsufficientHistory; 4]);
    assert_eq!(
        (
            d[4].reason,
            d[4].thresholds.get(Threshold::Max),
            d[4].thresholds.get(Threshold::Min)
        ),
        (Reason::Below, Some(0.5), Some(0.1))
    );
    assert_eq!(
        (
            d[5].thresholds.get(Threshold::Max),
            d[5].thresholds.get(Threshold::Min)
        ),
        (Some(0.3), Some(0.05))
    );
}

#[test]
fn paper_history_uses_what_exists_once_two_deltas_do() {
    let mut g = gate(|c| {
        c.history = History::Paper;
        c.ties = Ties::Paper;
        c.tau = 4;
        no_reset(c);
    });
    let d = run(&mut g, &[0.2, 0.3, 0.1, 0.25, 0.05]);
    assert_eq!(d[0].reason, Reason::InsufficientHistory);
    assert_eq!(
        (d[1].reason, d[1].thresholds.get(Threshold::Max)),
        (Reason::Above, Some(0.2))
    );
    assert_eq!(
        (
            d[2].thresholds.get(Threshold::Max),
            d[2].thresholds.get(Threshold::Min)
        ),
        (Some(0.3), Some(0.2))
    );
    assert_eq!(
        (
            d[3].thresholds.get(Threshold::Max),
            d[3].thresholds.get(Threshold::Min)
        ),
        (Some(0.3), Some(0.1))
    );
    // τ − 1 = 3 previous at most: 0.2 has left the window.
    assert_eq!(
        (
            d[4].thresholds.get(Threshold::Max),
            d[4].thresholds.get(Threshold::Min)
        ),
        (Some(0.3), Some(0.1))
    );
}

#[test]
fn insufficient_history_answers_the_initial_state() {
    let mut g = gate(|c| {
        c.initial_state = P;
        no_reset(c);
    });
    assert_eq!(g.state(), P);
    let d = run(&mut g, &[0.1, 0.2]);
    assert_eq!(states(&d), vec![P, P]);
    assert_eq!(d[0].raw, Some(P));
}

#[test]
fn cold_start_length_of_each_preset() {
    // official: windows 1–3 full through the history requirement (cold start 0).
    let mut official = Gate::preset("official").unwrap();
    assert_eq!(official.state(), F);
    let d = run(&mut official, &[0.1, 0.2, 0.3]);
    assert_eq!(states(&d[..2]), vec![F, F]);
    assert_eq!(reasons(&d[..2]), vec![Reason::InsufficientHistory; 2]);
    assert_eq!((d[2].window, d[2].state), (4, P));
    // paper: cold start 2 makes windows 1 and 2 full; window 3 is the rule's.
    let mut paper = Gate::preset("paper").unwrap();
    assert_eq!(paper.state(), F);
    let d = run(&mut paper, &[0.1, 0.2]);
    assert_eq!(
        (d[0].window, d[0].state, d[0].reason),
        (2, F, Reason::ColdStart)
    );
    assert_eq!(
        (d[1].window, d[1].state, d[1].reason),
        (3, P, Reason::Above)
    );
    // official-avg: no cold start; the EMA makes window 2 pruned (δ_1 ≥ m_1 = δ_1).
    let mut avg = Gate::preset("official-avg").unwrap();
    let d = run(&mut avg, &[0.1]);
    assert_eq!(
        (d[0].window, d[0].state, d[0].reason),
        (2, P, Reason::Above)
    );
    assert_eq!(d[0].thresholds.get(Threshold::Ema), Some(0.1));
}

#[test]
fn cold_start_overrides_the_rule_but_the_history_still_grows() {
    let mut g = gate(|c| {
        c.rule = RuleKind::Mean;
        c.cold_start = 3;
    });
    let d = run(&mut g, &[0.3, 0.2, 0.1, 0.05, 0.4]);
    assert_eq!(reasons(&d[..2]), vec![Reason::ColdStart; 2]);
    assert_eq!(d[0].raw, Some(P)); // δ_1 ≥ mean(δ_1)
    assert_eq!((d[2].state, d[2].reason), (F, Reason::Below));
    let mean = (0.3 + 0.2 + 0.1 + 0.05 + 0.4) / 5.0;
    assert_eq!(d[4].thresholds.get(Threshold::Mean), Some(mean));
    assert_eq!(d[4].state, P);
}

#[test]
fn mean_rule_includes_the_newest_delta() {
    let mut g = gate(|c| {
        c.rule = RuleKind::Mean;
        no_reset(c);
    });
    let d = run(&mut g, &[1.0, 3.0, 2.0, 2.0]);
    assert_eq!(d[1].thresholds.get(Threshold::Mean), Some(2.0));
    assert_eq!(states(&d), vec![P, P, P, P]); // 2 ≥ mean(1, 3, 2) = 2: a tie prunes
    assert_eq!(d[3].thresholds.get(Threshold::Mean), Some(2.0));
}

#[test]
fn ema_follows_its_recursion() {
    let mut g = gate(|c| {
        c.rule = RuleKind::Ema;
        c.alpha = 0.25;
        no_reset(c);
    });
    let d = run(&mut g, &[0.4, 0.8, 0.2]);
    let m2 = 0.75 * 0.4 + 0.25 * 0.8;
    let m3 = 0.75 * m2 + 0.25 * 0.2;
    assert_eq!(d[1].thresholds.get(Threshold::Ema), Some(m2));
    assert_eq!(d[2].thresholds.get(Threshold::Ema), Some(m3));
    assert_eq!(states(&d), vec![P, P, F]);
}

#[test]
fn three_pruned_windows_then_a_reset_to_full() {
    let mut g = Gate::preset("official-avg").unwrap();
    // Rising deltas: the EMA rule prunes every window.
    let d = run(&mut g, &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]);
    assert_eq!(states(&d), vec![P, P, P, F, P, P, P, F]);
    assert_eq!(d[3].reason, Reason::StreakReset);
    assert_eq!(d[3].raw, Some(P));
    assert_eq!(
        d.iter().map(|d| d.streak).collect::<Vec<_>>(),
        vec![1, 2, 3, 0, 1, 2, 3, 0]
    );
}

#[test]
fn reset_limits_zero_and_one_and_disabled() {
    let rising = [0.1, 0.2, 0.3, 0.4, 0.5];
    let mut zero = gate(|c| {
        c.rule = RuleKind::Ema;
        c.reset_limit = 0;
    });
    assert_eq!(states(&run(&mut zero, &rising)), vec![F; 5]);
    let mut one = gate(|c| {
        c.rule = RuleKind::Ema;
        c.reset_limit = 1;
    });
    assert_eq!(states(&run(&mut one, &rising)), vec![P, F, P, F, P]);
    let mut off = gate(|c| {
        c.rule = RuleKind::Ema;
        c.reset = false;
    });
    assert_eq!(states(&run(&mut off, &rising)), vec![P; 5]);
}

#[test]
fn a_pruned_initial_state_starts_the_streak_at_one() {
    let mut g = gate(|c| {
        c.rule = RuleKind::Ema;
        c.initial_state = P;
    });
    assert_eq!(g.streak(), 1);
    let d = run(&mut g, &[0.1, 0.2, 0.3]);
    assert_eq!(states(&d), vec![P, P, F]);
}

#[test]
fn a_full_decision_ends_the_streak() {
    let mut g = Gate::preset("official-avg").unwrap();
    let d = run(&mut g, &[0.1, 0.2, 0.05, 0.3, 0.4, 0.5, 0.6]);
    assert_eq!(states(&d), vec![P, P, F, P, P, P, F]);
}

#[test]
fn nan_fails_safe_and_leaves_the_history_untouched() {
    for rule in [RuleKind::Mean, RuleKind::Ema, RuleKind::Extrema] {
        let mut clean = gate(|c| c.rule = rule);
        let mut dirty = gate(|c| c.rule = rule);
        let with_nan = [0.1, 0.2, f64::NAN, 0.3, f64::INFINITY, 0.25, 0.4];
        let without: Vec<f64> = with_nan.iter().copied().filter(|d| d.is_finite()).collect();
        let d_dirty = run(&mut dirty, &with_nan);
        let d_clean = run(&mut clean, &without);
        let valid: Vec<&Decision> = d_dirty
            .iter()
            .filter(|d| d.reason != Reason::InvalidInput)
            .collect();
        assert_eq!(valid.len(), d_clean.len());
        for (a, b) in valid.iter().zip(&d_clean) {
            assert_eq!(a.thresholds, b.thresholds, "{rule:?}");
            assert_eq!(a.delta, b.delta);
        }
        for i in [2, 4] {
            assert_eq!(
                (d_dirty[i].state, d_dirty[i].reason, d_dirty[i].delta),
                (F, Reason::InvalidInput, None)
            );
            assert_eq!((d_dirty[i].raw, d_dirty[i].streak), (None, 0));
        }
        assert_eq!(dirty.deltas_seen(), 5);
    }
}

#[test]
fn an_invalid_window_ends_a_pruned_streak() {
    let mut g = Gate::preset("official-avg").unwrap();
    let d = run(&mut g, &[0.1, 0.2, f64::NAN, 0.3, 0.4, 0.5, 0.6]);
    assert_eq!(states(&d), vec![P, P, F, P, P, P, F]);
    assert_eq!(d[6].reason, Reason::StreakReset);
}

#[test]
fn nan_in_a_commanded_chunk_or_observed_pose_is_invalid_input() {
    let mut g = Gate::preset("paper").unwrap();
    let mut chunk = [[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; 8].concat();
    chunk[17] = f64::NAN;
    let d = g.step(&chunk).unwrap();
    assert_eq!(
        (d.state, d.reason, d.delta),
        (F, Reason::InvalidInput, None)
    );
    // f32 input works the same way.
    let chunk32: Vec<f32> = chunk.iter().map(|&v| v as f32).collect();
    assert_eq!(g.step(&chunk32).unwrap().reason, Reason::InvalidInput);

    let mut g = Gate::preset("official").unwrap();
    g.observe([0.0, 0.0, 0.0], None).unwrap();
    g.observe([f64::INFINITY, 0.0, 0.0], None).unwrap();
    g.observe([0.1, 0.0, 0.0], None).unwrap();
    let d = g.close_window();
    assert_eq!((d.state, d.reason), (F, Reason::InvalidInput));
    // The next window starts from the last (valid) pose.
    g.observe([0.3, 0.0, 0.0], None).unwrap();
    assert_eq!(g.close_window().delta, Some(0.19999999999999998));
    // A NaN orientation, a zero quaternion: invalid too.
    g.observe([0.3, 0.0, 0.0], Some([f64::NAN, 0.0, 0.0, 1.0]))
        .unwrap();
    assert_eq!(g.close_window().reason, Reason::InvalidInput);
}

#[test]
fn bad_shapes_are_errors_not_decisions() {
    let mut g = Gate::preset("paper").unwrap();
    let err = g.step(&[0.0f64; 13]).unwrap_err();
    assert!(err.to_string().contains("chunk: expected ω × 7"), "{err}");
    assert!(err.to_string().contains("13 values"), "{err}");
    assert!(g.step::<f64>(&[]).is_err());
    assert_eq!(g.window(), 1, "a rejected chunk changes nothing");
    let mut hypot = gate(|c| c.distance = adp_core::motion::Distance::Hypot);
    let err = hypot.observe([0.0; 3], None).unwrap_err();
    assert!(err.to_string().contains("orientation"), "{err}");
}

#[test]
fn observed_windows_share_their_boundary_pose() {
    let mut g = Gate::preset("official").unwrap();
    g.observe([0.0, 0.0, 0.0], None).unwrap();
    g.observe([1.0, 0.0, 0.0], None).unwrap();
    assert_eq!(g.close_window().delta, Some(1.0));
    assert_eq!(g.open_poses(), 1);
    g.observe([1.0, 2.0, 0.0], None).unwrap();
    assert_eq!(g.close_window().delta, Some(2.0));
    // A window nothing was observed for (only the shared pose) has no motion to
    // measure: the fail-safe, not δ = 0.
    let d = g.close_window();
    assert_eq!(
        (d.state, d.reason, d.delta),
        (F, Reason::InvalidInput, None)
    );
    // A window whose one observation is its start pose has δ = 0 (SPEC §2: fewer than
    // two points).
    let mut g = Gate::preset("official").unwrap();
    g.observe([0.5, 0.0, 0.0], None).unwrap();
    assert_eq!(g.close_window().delta, Some(0.0));
}

#[test]
fn baselines_always_never_periodic_random() {
    let deltas = [0.3; 12];
    let mut always = gate(|c| {
        c.rule = RuleKind::Always;
        no_reset(c);
    });
    let d = run(&mut always, &deltas);
    assert!(
        d.iter()
            .all(|d| (d.state, d.reason) == (P, Reason::Baseline))
    );
    let mut never = gate(|c| c.rule = RuleKind::Never);
    assert_eq!(states(&run(&mut never, &deltas)), vec![F; 12]);
    let mut periodic = gate(|c| {
        c.rule = RuleKind::Periodic;
        c.periodic_on = 2;
        c.periodic_off = 1;
        no_reset(c);
    });
    assert_eq!(
        states(&run(&mut periodic, &deltas[..6])),
        vec![P, P, F, P, P, F]
    );
    // Random: reproducible per seed, different across seeds, near p on average.
    let random = |seed| {
        let mut g = gate(|c| {
            c.rule = RuleKind::Random;
            c.p = 0.3;
            c.seed = seed;
            no_reset(c);
        });
        states(&run(&mut g, &[0.1; 2000]))
    };
    assert_eq!(random(7), random(7));
    assert_ne!(random(7), random(8));
    let share = random(7).iter().filter(|s| s.is_pruned()).count() as f64 / 2000.0;
    assert!((share - 0.3).abs() < 0.05, "{share}");
}

#[test]
fn a_serialised_gate_resumes_mid_window() {
    let mut a = Gate::preset("official").unwrap().with_history(100);
    let poses: Vec<[f64; 3]> = (0..60)
        .map(|i| {
            let t = i as f64;
            [
                0.01 * t + 0.002 * (t * 1.3).sin(),
                0.005 * (t * 0.7).cos(),
                0.0,
            ]
        })
        .collect();
    a.observe(poses[0], None).unwrap();
    let mut expected = Vec::new();
    let mut resumed = None;
    for (i, p) in poses[1..].iter().enumerate() {
        a.observe(*p, None).unwrap();
        if i == 20 {
            let json = serde_json::to_string(&a).unwrap();
            resumed = Some((serde_json::from_str::<Gate>(&json).unwrap(), i));
        }
        if (i + 1) % 6 == 0 {
            expected.push(a.close_window());
        }
    }
    let (mut b, at) = resumed.unwrap();
    let mut got: Vec<Decision> = expected[..(at + 1) / 6].to_vec();
    for (i, p) in poses[1..].iter().enumerate().skip(at + 1) {
        b.observe(*p, None).unwrap();
        if (i + 1) % 6 == 0 {
            got.push(b.close_window());
        }
    }
    assert_eq!(got, expected);
    assert_eq!(b.history().count(), a.history().count());
    let clone = a.clone();
    assert_eq!(clone, a);
}

#[test]
fn reset_starts_the_episode_over() {
    let mut g = Gate::preset("official-avg").unwrap();
    let first = run(&mut g, &[0.1, 0.3, 0.2]);
    g.reset();
    assert_eq!((g.window(), g.state(), g.deltas_seen()), (1, F, 0));
    assert_eq!(run(&mut g, &[0.1, 0.3, 0.2]), first);
}

#[test]
fn history_is_bounded() {
    let mut g = Gate::preset("official").unwrap().with_history(4);
    run(&mut g, &[0.1; 10]);
    let windows: Vec<u64> = g.history().map(|d| d.window).collect();
    assert_eq!(windows, vec![8, 9, 10, 11]);
}

#[test]
fn gates_are_clone_and_send() {
    fn assert_send<T: Send + Sync + Clone + 'static>() {}
    assert_send::<Gate>();
    let g = Gate::preset("paper").unwrap();
    let h = std::thread::spawn(move || g.window()).join().unwrap();
    assert_eq!(h, 1);
}

#[test]
fn presets_have_the_exact_values_of_spec() {
    let official = GateConfig::preset("official").unwrap();
    use adp_core::config::Source;
    use adp_core::motion::Distance;
    assert_eq!(
        (
            official.source,
            official.distance,
            official.rule,
            official.tau,
            official.ties,
            official.history,
            official.middle
        ),
        (
            Source::Observed,
            Distance::Net,
            RuleKind::Extrema,
            3,
            Ties::Reference,
            History::Reference,
            Middle::Prune
        )
    );
    assert_eq!(
        (
            official.cold_start,
            official.reset,
            official.reset_limit,
            official.initial_state
        ),
        (0, true, 3, F)
    );
    let avg = GateConfig::preset("official-avg").unwrap();
    assert_eq!((avg.rule, avg.alpha), (RuleKind::Ema, 0.5));
    let paper = GateConfig::preset("paper").unwrap();
    assert_eq!(
        (
            paper.source,
            paper.frame,
            paper.rotation.to_string(),
            paper.distance,
            paper.ties,
            paper.middle
        ),
        (
            Source::Commanded,
            adp_core::kinematics::Frame::Body,
            "xyz".to_string(),
            Distance::Arc,
            Ties::Paper,
            Middle::Prune
        )
    );
    assert_eq!((paper.tau, paper.cold_start, paper.reset_limit), (3, 2, 3));
    assert!(
        GateConfig::preset("oficial")
            .unwrap_err()
            .to_string()
            .contains("official, official-avg, paper")
    );
}

#[test]
fn config_files_toml_json_and_reference() {
    let c = Config::from_toml_str("preset = \"paper\"\ntau = 4\nframe = \"decoupled\"\n[selector]\nratio = 0.5\nsplit = [0.4, 0.6]\n").unwrap();
    assert_eq!(
        (c.gate.tau, c.gate.frame, c.gate.cold_start),
        (4, adp_core::kinematics::Frame::Decoupled, 2)
    );
    assert_eq!(
        (c.selector.ratio, c.selector.split.clone()),
        (0.5, Some(vec![0.4, 0.6]))
    );
    let j = Config::from_json_str(r#"{"preset": "official-avg", "alpha": 0.3}"#).unwrap();
    assert_eq!((j.gate.rule, j.gate.alpha), (RuleKind::Ema, 0.3));

    let err = Config::from_toml_str("tua = 3").unwrap_err().to_string();
    assert!(
        err.contains("unknown key \"tua\"") && err.contains("tau"),
        "{err}"
    );
    let err = Config::from_toml_str("tau = \"three\"")
        .unwrap_err()
        .to_string();
    assert!(err.contains("tau"), "{err}");
    let err = Config::from_toml_str("alpha = 1.5\nrule = \"ema\"")
        .unwrap_err()
        .to_string();
    assert!(err.contains("alpha"), "{err}");
    assert!(Config::from_toml_str("[selector]\nratio = 0").is_err());
    assert!(Config::from_toml_str("[selector]\nratoi = 0.5").is_err());
    assert!(
        Config::from_toml_str("not toml [")
            .unwrap_err()
            .to_string()
            .contains("invalid TOML")
    );

    // The reference's JSON, verbatim, with its own defaults for absent keys.
    let r = Config::from_json_str(
        r#"{"decision_method": "adjacent", "adjacent_extrema_window": 4, "adjacent_last_state": true,
            "initial_state": 1, "delta_method": "sum", "min_delta_pos": 0.001,
            "limit_consecutive_pruned_enabled": false, "limit_max_consecutive_pruned": 2,
            "qk_keep_ratio": 0.5, "qk_keep_split": "0.4:0.6", "qk_layer": 0, "L_eff": 0.15,
            "print_every": 10}"#,
    )
    .unwrap();
    let g = &r.gate;
    assert_eq!(
        (g.rule, g.tau, g.middle, g.initial_state),
        (RuleKind::Extrema, 4, Middle::Hold, P)
    );
    assert_eq!(
        (g.distance, g.min_step, g.reset, g.reset_limit),
        (adp_core::motion::Distance::Arc, 0.001, false, 2)
    );
    assert_eq!(
        (r.selector.ratio, r.selector.split.clone()),
        (0.5, Some(vec![0.4, 0.6]))
    );
    let noted: Vec<&str> = r.notes.iter().map(|n| n.key.as_str()).collect();
    assert_eq!(noted, vec!["L_eff", "print_every"]);
    // Absent keys: the reference's code defaults (avg, net, τ = 3, ...).
    let d = Config::from_json_str(r#"{"qk_keep_ratio": 0.6}"#).unwrap();
    assert_eq!(
        (d.gate.rule, d.gate.distance, d.gate.tau),
        (RuleKind::Ema, adp_core::motion::Distance::Net, 3)
    );
    // Values the reference reads loosely are reported, not guessed silently.
    let odd =
        Config::from_json_str(r#"{"decision_method": "adjacent_v2", "delta_method": "euclid"}"#)
            .unwrap();
    assert_eq!(odd.gate.rule, RuleKind::Extrema);
    assert_eq!(odd.gate.distance, adp_core::motion::Distance::Net);
    assert_eq!(odd.notes.len(), 2);
    let h = Config::from_json_str(r#"{"delta_method": "hypot"}"#).unwrap();
    assert_eq!(h.gate.distance, adp_core::motion::Distance::Arc);
    assert!(
        Config::from_json_str(r#"{"adjacent_extrema_window": "x"}"#)
            .unwrap_err()
            .to_string()
            .contains("adjacent_extrema_window")
    );
}

#[test]
fn initial_state_alone_does_not_make_a_reference_config() {
    // A dump of the project's own config (it has `initial_state` too) reads back as itself.
    let mut own = GateConfig::preset("paper").unwrap();
    own.initial_state = P;
    let json = serde_json::to_string(&own).unwrap();
    let back = Config::from_json_str(&json).unwrap();
    assert_eq!(back.gate, own);
    assert!(back.notes.is_empty());
    let c = Config::from_json_str(r#"{"initial_state": "pruned", "tau": 5}"#).unwrap();
    assert_eq!((c.gate.initial_state, c.gate.tau), (P, 5));
    // The reference writes it as a number.
    let r = Config::from_json_str(r#"{"initial_state": 1}"#).unwrap();
    assert_eq!((r.gate.rule, r.gate.initial_state), (RuleKind::Ema, P));
    // Project keys inside a reference config are reported, not applied.
    let mixed = Config::from_json_str(r#"{"decision_method": "adjacent", "tau": 5}"#).unwrap();
    assert_eq!(mixed.gate.tau, 3);
    assert!(
        mixed.notes[0].message.contains("project's format"),
        "{:?}",
        mixed.notes
    );
}

/// The keys of a config's notes, in order.
fn noted(c: &Config) -> Vec<&str> {
    c.notes.iter().map(|n| n.key.as_str()).collect()
}

/// Every window's state: window 1, then the decision after each of `n` windows.
fn run_states(c: &Config, n: usize) -> Vec<State> {
    let mut g = Gate::new(c.gate.clone()).unwrap();
    let mut out = vec![g.state()];
    // alternating motion: the extrema and EMA rules would answer both ways
    out.extend((0..n).map(|i| g.decide(Some(if i % 2 == 0 { 0.3 } else { 0.01 })).state));
    out
}

#[test]
fn reference_switches_dynamic_static_and_off() {
    // Dynamic (the reference's default): the gate decides; the loop overwrites
    // qk_keep_enabled with the gate's state, so the key has no effect either way.
    let dynamic = Config::from_json_str(
        r#"{"qk_keep_enabled": false, "use_dynamic_visual_strategy": true,
            "decision_method": "adjacent"}"#,
    )
    .unwrap();
    assert_eq!(dynamic.gate, GateConfig::preset("official").unwrap());
    assert_eq!(noted(&dynamic), vec!["qk_keep_enabled"]);
    assert!(dynamic.notes[0].message.contains("gate's state"));
    let unset = Config::from_json_str(r#"{"decision_method": "adjacent"}"#).unwrap();
    assert_eq!(unset.gate, dynamic.gate);
    assert!(unset.notes.is_empty());
    let states = run_states(&dynamic, 8);
    assert!(states.contains(&P) && states.contains(&F), "{states:?}");

    // Static: every window pruned from window 1 on, no reset, whatever the motion; the
    // gate keys it then ignores are noted, the selector's are not.
    let r#static = Config::from_json_str(
        r#"{"use_dynamic_visual_strategy": false, "decision_method": "adjacent",
            "limit_max_consecutive_pruned": 3, "initial_state": 0, "qk_keep_ratio": 0.5}"#,
    )
    .unwrap();
    assert_eq!(
        (
            r#static.gate.rule,
            r#static.gate.initial_state,
            r#static.gate.reset
        ),
        (RuleKind::Always, P, false)
    );
    assert_eq!(run_states(&r#static, 8), vec![P; 9]);
    assert_eq!(
        noted(&r#static),
        vec![
            "decision_method",
            "initial_state",
            "limit_max_consecutive_pruned"
        ]
    );
    assert_eq!(r#static.selector.ratio, 0.5);
    let explicit =
        Config::from_json_str(r#"{"use_dynamic_visual_strategy": 0, "qk_keep_enabled": 1}"#)
            .unwrap();
    assert_eq!(explicit.gate, r#static.gate);
    assert!(explicit.notes.is_empty(), "{:?}", explicit.notes);

    // Off: no window pruned; the selector's keys are noted too.
    let off = Config::from_json_str(
        r#"{"use_dynamic_visual_strategy": false, "qk_keep_enabled": false,
            "qk_keep_ratio": 0.5, "qk_layer": 0, "delta_method": "net"}"#,
    )
    .unwrap();
    assert_eq!(
        (off.gate.rule, off.gate.initial_state),
        (RuleKind::Never, F)
    );
    assert_eq!(run_states(&off, 8), vec![F; 9]);
    assert_eq!(
        noted(&off),
        vec!["delta_method", "qk_keep_ratio", "qk_layer"]
    );
    assert!(
        off.notes
            .iter()
            .all(|n| n.message.contains("no forward is pruned"))
    );

    // A switch must be a boolean (or 0/1), as every other flag.
    let err = Config::from_json_str(r#"{"use_dynamic_visual_strategy": "no"}"#)
        .unwrap_err()
        .to_string();
    assert!(err.contains("use_dynamic_visual_strategy"), "{err}");
    // Either switch alone marks a reference config.
    assert!(adp_core::config::is_reference(
        serde_json::json!({"qk_keep_enabled": true})
            .as_object()
            .unwrap()
    ));
}

#[test]
fn the_published_reference_config_notes_exactly_its_unread_keys() {
    // `prune_v2_config.json` as the reference's README publishes it.
    let c = Config::from_json_str(
        r#"{"qk_keep_enabled": true, "qk_layer": 0, "qk_keep_ratio": 0.75,
            "qk_keep_split": [0.4, 0.6], "qk_log_topk": 16, "qk_debug": false,
            "task_suite_name": "libero_spatial", "use_dynamic_visual_strategy": true,
            "decision_method": "adjacent", "adjacent_variant": "extrema",
            "adjacent_extrema_window": 3, "adjacent_lookback": 2, "initial_state": 0,
            "delta_method": "net", "L_eff": 0.15, "min_delta_pos": 0.0, "min_delta_rot": 0.0,
            "hysteresis_up": 0.0, "hysteresis_down": 0.0, "tol_equal": 0.0}"#,
    )
    .unwrap();
    assert_eq!(c.gate, GateConfig::preset("official").unwrap());
    assert_eq!(
        (c.selector.ratio, c.selector.split.clone(), c.selector.layer),
        (0.75, Some(vec![0.4, 0.6]), 0)
    );
    let mut keys = noted(&c);
    keys.sort_unstable();
    assert_eq!(
        keys,
        vec![
            "L_eff",
            "adjacent_lookback",
            "adjacent_variant",
            "hysteresis_down",
            "hysteresis_up",
            "min_delta_rot",
            "qk_debug",
            "qk_keep_enabled",
            "qk_log_topk",
            "task_suite_name",
            "tol_equal",
        ]
    );
}

#[test]
fn reference_keep_ratio_of_one_or_more_prunes_nothing() {
    for ratio in ["1", "1.0", "1.5", "40"] {
        let c = Config::from_json_str(&format!(r#"{{"qk_keep_ratio": {ratio}}}"#)).unwrap();
        assert_eq!(c.selector.ratio, 1.0, "{ratio}");
        assert!(c.notes.is_empty());
    }
    let below = Config::from_json_str(r#"{"qk_keep_ratio": 0.999}"#).unwrap();
    assert_eq!(below.selector.ratio, 0.999);
    for bad in ["0", "-0.5"] {
        assert!(Config::from_json_str(&format!(r#"{{"qk_keep_ratio": {bad}}}"#)).is_err());
    }
    // The project's own format keeps ρ in (0, 1].
    assert!(Config::from_toml_str("[selector]\nratio = 1.5").is_err());
    assert!(Config::from_toml_str("[selector]\nratio = 1.0").is_ok());
}

#[test]
fn overrides_one_key_at_a_time() {
    let mut c = GateConfig::preset("official").unwrap();
    c.set("rule", serde_json::json!("mean")).unwrap();
    c.set("cold_start", serde_json::json!(2)).unwrap();
    assert_eq!((c.rule, c.cold_start), (RuleKind::Mean, 2));
    let before = c.clone();
    assert!(c.set("cold_start", serde_json::json!(-1)).is_err());
    assert!(c.set("min_step", serde_json::json!(-0.1)).is_err());
    assert!(
        c.set("rotation", serde_json::json!("xyy"))
            .unwrap_err()
            .to_string()
            .contains("axis-angle")
    );
    assert_eq!(c, before, "a rejected override changes nothing");
}
