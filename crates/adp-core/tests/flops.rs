//! The cost model (SPEC §7) against the paper's published FLOPs ratios and against
//! figures worked out by hand.

use adp_core::flops::{ExpertCost, ModelCost, PRESET_NAMES, Scoring, SequenceLayout};
use adp_core::score::Heads;
use adp_core::select::Rounding;

fn oft() -> ModelCost {
    ModelCost::preset("openvla-oft-7b").expect("the preset exists")
}

/// The paper's FLOPs-ratio column (its "Speedup" column), ρ = 0.3 … 0.7.
const PAPER: [(f64, f64); 5] = [
    (0.3, 1.35),
    (0.4, 1.29),
    (0.5, 1.23),
    (0.6, 1.17),
    (0.7, 1.13),
];

#[test]
fn reproduces_the_papers_flops_ratios_at_one_pruned_share() {
    let model = oft();
    for rounding in [Rounding::Official, Rounding::Paper] {
        for (ratio, published) in PAPER {
            let report = model.report(ratio, 0.44, rounding, Scoring::Naive).unwrap();
            assert!(
                (report.flops_ratio - published).abs() <= 0.02,
                "ρ = {ratio} ({rounding:?}): {} vs the paper's {published}",
                report.flops_ratio
            );
        }
    }
}

#[test]
fn layer_and_forward_costs_by_hand() {
    let model = oft();
    // S = 1 + 512 + 1 + 35 + 56 + 1 = 606;
    // F(606) = 2·606²·4096 + 4·606·4096² + 6·606·4096·11008 = 207 619 129 344.
    assert_eq!(model.sequence.len(), 606);
    assert_eq!(model.layer_flops(606), 207_619_129_344.0);
    assert_eq!(model.base_flops(), 32.0 * 207_619_129_344.0);
    // ρ = 0.5: k = 256, S' = 350, F(350) = 119 178 035 200.
    assert_eq!(model.pruned_sequence_len(256), 350);
    let naive_score = 18_501_074_944.0; // 2·35·4096·4096 + 2·512·4096·4096 + 2·35·512·4096
    assert_eq!(model.score_flops(Scoring::Naive), naive_score);
    assert_eq!(
        model.pruned_flops(256, Scoring::Naive),
        naive_score + 32.0 * 119_178_035_200.0
    );
    let episode = model.episode_flops(100, 0.25, 256, Scoring::Free).unwrap();
    assert_eq!(
        episode,
        100.0 * (0.25 * 32.0 * 119_178_035_200.0 + 0.75 * 32.0 * 207_619_129_344.0)
    );
}

#[test]
fn scoring_costs_order_as_expected() {
    let model = oft();
    let naive = model.score_flops(Scoring::Naive);
    let factorised = model.score_flops(Scoring::Factorised);
    let cached = model.score_flops(Scoring::Cached);
    // SPEC §5: about 18 GFLOP naive, about 70 MFLOP factorised, a few MFLOP cached.
    assert!((18e9..19e9).contains(&naive), "{naive}");
    assert!((65e6..80e6).contains(&factorised), "{factorised}");
    assert_eq!(cached, 4.0 * 512.0 * 4096.0);
    assert_eq!(model.score_flops(Scoring::Free), 0.0);
    let ratio = |s| {
        model
            .report(0.5, 0.44, Rounding::Official, s)
            .unwrap()
            .flops_ratio
    };
    assert!(ratio(Scoring::Naive) < ratio(Scoring::Factorised));
    assert!(ratio(Scoring::Factorised) < ratio(Scoring::Cached));
    assert!(ratio(Scoring::Cached) < ratio(Scoring::Free));
}

#[test]
fn shares_and_ratios_are_checked() {
    let model = oft();
    assert_eq!(
        model
            .report(0.5, 0.0, Rounding::Official, Scoring::Naive)
            .unwrap()
            .flops_ratio,
        1.0
    );
    assert!(
        model
            .report(0.5, 1.5, Rounding::Official, Scoring::Naive)
            .is_err()
    );
    assert!(
        model
            .report(0.5, -0.1, Rounding::Official, Scoring::Naive)
            .is_err()
    );
    assert!(
        model
            .report(0.0, 0.44, Rounding::Official, Scoring::Naive)
            .is_err()
    );
    assert!(
        model
            .episode_flops(10, f64::NAN, 256, Scoring::Naive)
            .is_err()
    );
    // Keeping everything with free scoring costs what the baseline costs.
    let all = model
        .report(1.0, 1.0, Rounding::Official, Scoring::Free)
        .unwrap();
    assert_eq!((all.kept, all.flops_ratio), (512, 1.0));
}

#[test]
fn presets_are_found_by_name_and_round_trip_through_json() {
    assert!(!PRESET_NAMES.is_empty());
    assert_eq!(ModelCost::preset_names(), PRESET_NAMES);
    for name in PRESET_NAMES {
        let model = ModelCost::preset(name).unwrap();
        assert_eq!(&model.name, name);
        let json = serde_json::to_string(&model).unwrap();
        assert_eq!(serde_json::from_str::<ModelCost>(&json).unwrap(), model);
    }
    assert!(ModelCost::preset("openvla-7b-typo").is_none());
    let custom: ModelCost = serde_json::from_str(
        r#"{"name": "tiny", "layers": 2, "hidden": 8, "intermediate": 16,
            "heads": {"heads": 2, "kv_heads": 1, "head_dim": 4},
            "sequence": {"bos": 1, "vision": 4, "proprio": 0, "text": 2, "action": 0, "stop": 0}}"#,
    )
    .unwrap();
    assert_eq!(custom.heads, Heads::gqa(2, 1, 4));
    assert_eq!(
        custom.sequence,
        SequenceLayout {
            bos: 1,
            vision: 4,
            proprio: 0,
            text: 2,
            action: 0,
            stop: 0
        }
    );
    // F(7) = 2·49·8 + 4·7·64 + 6·7·8·16 = 784 + 1792 + 5376.
    assert_eq!(custom.layer_flops(7), 7952.0);
    // Naive scoring: 2·2·8·8 + 2·4·8·4 + 2·2·4·8 = 256 + 256 + 128.
    assert_eq!(custom.score_flops(Scoring::Naive), 640.0);
}

/// A tiny flow-matching VLA: 2 VLM layers over a 9-token prefix (4 vision), an expert
/// of 3 layers (1 cross-attention) over 2 suffix tokens, 2 steps.
fn tiny_vla() -> ModelCost {
    serde_json::from_str(
        r#"{"name": "tiny-vla", "layers": 2, "hidden": 8, "intermediate": 16,
            "heads": {"heads": 2, "kv_heads": 1, "head_dim": 4},
            "sequence": {"bos": 0, "vision": 4, "proprio": 1, "text": 4, "action": 0, "stop": 0},
            "expert": {"layers": 3, "cross_layers": 1, "hidden": 4, "intermediate": 8,
                       "heads": {"heads": 2, "kv_heads": 1, "head_dim": 4},
                       "prefix_kv": 4, "tokens": 2, "steps": 2}}"#,
    )
    .expect("the tiny VLA's description parses")
}

#[test]
fn an_expert_step_by_hand() {
    let model = tiny_vla();
    let e = model.expert.unwrap();
    // q_e = 8, kv_e = 4, D_e = 4, M_e = 8, S_a = 2, S_p = 9:
    // self layer:  4·2·4·(8 + 4) + 6·2·4·8 + 4·2·(9 + 2)·8 = 384 + 384 + 704 = 1472;
    // cross layer: 4·2·4·8 + 4·9·4·4 + 6·2·4·8 + 4·2·9·8 = 256 + 576 + 384 + 576 = 1792.
    assert_eq!(e.step_flops(9), 2.0 * 1472.0 + 1792.0);
    assert_eq!(e.flops(9), 2.0 * (2.0 * 1472.0 + 1792.0));
    // The chunk: the prefill H·F(9) = 2·(2·81·8 + 4·9·64 + 6·9·8·16) = 2·10512, then T·E(9).
    assert_eq!(model.layer_flops(9), 10512.0);
    assert_eq!(model.base_flops(), 2.0 * 10512.0 + e.flops(9));
    // Pruned to k = 2: S_p' = 7 in the prefill and in every denoising step.
    assert_eq!(model.pruned_sequence_len(2), 7);
    assert_eq!(
        model.pruned_flops(2, Scoring::Free),
        2.0 * model.layer_flops(7) + e.flops(7)
    );
}

#[test]
fn the_expert_saves_linearly_in_the_dropped_tokens() {
    // E(S) − E(S') = (S − S')·(H_self·4·S_a·q_e + H_cross·(4·kv_p·kv_e + 4·S_a·q_e)).
    for name in ["smolvla", "pi0", "pi05"] {
        let e = ModelCost::preset(name).unwrap().expert.unwrap();
        let (q, kv) = (e.heads.q_dim() as f64, e.heads.kv_dim() as f64);
        let sa = e.tokens as f64;
        let per_token = (e.layers - e.cross_layers) as f64 * 4.0 * sa * q
            + e.cross_layers as f64 * (4.0 * e.prefix_kv as f64 * kv + 4.0 * sa * q);
        for dropped in [1usize, 64, 256] {
            let saved = e.step_flops(600) - e.step_flops(600 - dropped);
            assert_eq!(saved, dropped as f64 * per_token, "{name}");
        }
    }
}

#[test]
fn flow_matching_presets_from_the_published_sizes() {
    let smolvla = ModelCost::preset("smolvla").unwrap();
    assert_eq!(
        (smolvla.layers, smolvla.hidden, smolvla.heads),
        (16, 960, Heads::gqa(15, 5, 64))
    );
    assert_eq!(
        (smolvla.sequence.vision, smolvla.sequence.len()),
        (128, 177)
    );
    let e = smolvla.expert.unwrap();
    assert_eq!(
        (e.layers, e.cross_layers, e.hidden, e.intermediate),
        (16, 8, 720, 2048)
    );
    assert_eq!((e.tokens, e.steps, e.prefix_kv), (50, 10, 320));
    let pi0 = ModelCost::preset("pi0").unwrap();
    assert_eq!(
        (pi0.layers, pi0.hidden, pi0.intermediate),
        (18, 2048, 16384)
    );
    assert_eq!((pi0.sequence.vision, pi0.sequence.len()), (512, 560));
    let e = pi0.expert.unwrap();
    assert_eq!(
        (e.layers, e.hidden, e.heads, e.tokens),
        (18, 1024, Heads::gqa(8, 1, 256), 51)
    );
    let pi05 = ModelCost::preset("pi05").unwrap();
    assert_eq!(
        (pi05.sequence.len(), pi05.expert.unwrap().tokens),
        (712, 50)
    );
    for model in [&smolvla, &pi0, &pi05] {
        model.validate().unwrap();
        let e = model.expert.unwrap();
        // The expert's ten steps are a real share of the chunk, and shrink with k.
        let share = e.flops(model.sequence.len()) / model.base_flops();
        assert!((0.05..0.9).contains(&share), "{}: {share}", model.name);
        let all = model
            .report(0.5, 1.0, Rounding::Official, Scoring::Cached)
            .unwrap();
        assert_eq!(all.kept, model.sequence.vision / 2);
        assert!(
            all.flops_ratio > 1.05 && all.flops_ratio < 2.0,
            "{}: {}",
            model.name,
            all.flops_ratio
        );
        let none = model
            .report(0.5, 0.0, Rounding::Official, Scoring::Cached)
            .unwrap();
        assert_eq!(none.flops_ratio, 1.0);
    }
}

#[test]
fn expert_descriptions_are_checked() {
    let mut model = tiny_vla();
    model.validate().unwrap();
    let mut e = model.expert.unwrap();
    e.cross_layers = 4;
    model.expert = Some(e);
    let err = model.validate().unwrap_err().to_string();
    assert!(err.contains("expert.cross_layers"), "{err}");
    e.cross_layers = 0;
    e.steps = 0;
    model.expert = Some(e);
    let err = model.validate().unwrap_err().to_string();
    assert!(err.contains("expert.steps"), "{err}");
    e.steps = 1;
    e.heads.kv_heads = 3;
    model.expert = Some(e);
    assert!(model.validate().is_err());
    let unknown = r#"{"layers": 1, "cross_layers": 0, "hidden": 1, "intermediate": 1,
        "heads": {"heads": 1, "kv_heads": 1, "head_dim": 1}, "prefix_kv": 1, "tokens": 1,
        "steps": 1, "depth": 3}"#;
    assert!(serde_json::from_str::<ExpertCost>(unknown).is_err());
}
