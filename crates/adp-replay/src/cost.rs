//! The FLOPs estimate of a replay (SPEC §7): what the replayed pruned share `γ` saves on a
//! model from the cost model's presets.
//!
//! It assumes one forward pass per window (a policy that decodes one chunk per forward, as
//! OpenVLA-OFT does), `k = max(1, round(ρ·L_vis))` vision tokens kept in pruned windows,
//! and the paper's count of the scoring cost (both projections and every head's logits at
//! the scoring layer); the LLM backbone only (no vision encoder, no action head), or for a
//! flow-matching VLA (a preset with an action expert: `smolvla`, `pi0`, `pi05`) the
//! backbone's prefill and the expert's denoising steps over the cached prefix.

use adp_core::flops::{ModelCost, Scoring};
use adp_core::select::Rounding;

use crate::error::{ReplayError, Result};

/// An estimate of what pruning saved.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// The model.
    pub model: String,
    /// Keep ratio ρ.
    pub ratio: f64,
    /// Pruned share γ.
    pub pruned_share: f64,
    /// Vision tokens kept in a pruned window, `k`.
    pub kept: usize,
    /// Vision tokens of a full window, `L_vis`.
    pub vision: usize,
    /// `F_base / F_episode`.
    pub flops_ratio: f64,
    /// `1 − F_episode / F_base`: the share of the full-vision FLOPs saved.
    pub saved: f64,
    /// Whether the model has an action expert whose denoising steps are counted.
    pub expert: bool,
}

impl Estimate {
    /// What the estimate assumes, in one line: which parts of the model it counts.
    pub fn assumes(&self) -> String {
        let counted = if self.expert {
            "the VLM backbone's prefill and the action expert's denoising steps"
        } else {
            "LLM backbone only"
        };
        format!(
            "one forward per window, {counted}, the paper's scoring count (projections and \
             per-head Q·Kᵀ), k = max(1, round(ρ·L_vis))"
        )
    }
}

/// The estimate for `model` (a preset name) at keep ratio `ratio` and pruned share `gamma`.
///
/// # Errors
/// An unknown model ([`ReplayError::Setting`]), or a ratio or share out of range
/// ([`ReplayError::Core`]).
pub fn estimate(model: &str, ratio: f64, gamma: f64) -> Result<Estimate> {
    let cost = ModelCost::preset(model).ok_or_else(|| {
        ReplayError::Setting(format!(
            "unknown model {model:?} for the FLOPs estimate (known: {})",
            ModelCost::preset_names().join(", ")
        ))
    })?;
    let report = cost.report(ratio, gamma, Rounding::Official, Scoring::Naive)?;
    Ok(Estimate {
        model: report.model,
        ratio,
        pruned_share: gamma,
        kept: report.kept,
        vision: cost.sequence.vision,
        flops_ratio: report.flops_ratio,
        saved: 1.0 - report.mean_flops / report.base_flops,
        expert: cost.expert.is_some(),
    })
}

/// Checks a model name and keep ratio before any file is read.
///
/// # Errors
/// As [`estimate`].
pub fn check(model: &str, ratio: f64) -> Result<()> {
    estimate(model, ratio, 0.0).map(|_| ())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_figure_at_half_ratio() {
        let e = estimate("openvla-oft-7b", 0.5, 0.44).unwrap();
        assert_eq!((e.kept, e.vision), (256, 512));
        assert!((e.flops_ratio - 1.23).abs() < 0.01, "{e:?}");
        assert!((e.saved - (1.0 - 1.0 / e.flops_ratio)).abs() < 1e-12);
        let none = estimate("openvla-oft-7b", 0.75, 0.0).unwrap();
        assert_eq!(none.flops_ratio, 1.0);
        assert!(estimate("gpt", 0.5, 0.1).is_err());
        assert!(check("openvla-oft-7b", 1.5).is_err());
        assert!(e.assumes().contains("LLM backbone only"), "{}", e.assumes());
    }

    #[test]
    fn an_expert_preset_says_it_counts_the_expert() {
        let e = estimate("smolvla", 0.5, 0.44).unwrap();
        assert!(e.expert);
        assert!(e.assumes().contains("action expert"), "{}", e.assumes());
        assert!(
            !e.assumes().contains("LLM backbone only"),
            "{}",
            e.assumes()
        );
    }
}
