//! The cost model (SPEC §7) against the paper's published FLOPs ratios and against
//! figures worked out by hand.

use adp_core::flops::{ModelCost, PRESET_NAMES, Scoring, SequenceLayout};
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
