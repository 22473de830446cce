//! `adp.flops`: the cost model of a pruned forward pass (SPEC §7), over
//! `adp_core::flops`.

use adp_core::flops::{ModelCost, Scoring};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use serde_json::Value;

use crate::errors::{self, core};
use crate::{args, convert};

fn model(obj: &Bound<'_, PyAny>) -> PyResult<ModelCost> {
    if let Ok(name) = obj.cast::<PyString>() {
        let name = &*convert::unicode(name, "model")?;
        return ModelCost::preset(name).ok_or_else(|| {
            errors::config(format!(
                "unknown model {}; presets are {}",
                adp_core::error::brief(&format!("{name:?}")),
                ModelCost::preset_names().join(", ")
            ))
        });
    }
    let dict = obj.cast::<PyDict>().map_err(|_| {
        errors::input_type(
            "model",
            format!(
                "expected a preset name or a dict describing the model, got {}",
                convert::type_name(obj)
            ),
        )
    })?;
    let map = convert::dict_to_json(dict, "model")?;
    let model: ModelCost = serde_json::from_value(Value::Object(map)).map_err(|e| {
        errors::config(format!("model: {}", adp_core::error::brief(&e.to_string())))
    })?;
    core(model.validate())?;
    Ok(model)
}

/// The cost model (SPEC §7) for keep ratio `ratio` and a share `pruned_share` of pruned
/// forwards: per layer `F(S) = 2·S²·D + 4·S·D² + 6·S·D·M`, `F_base = H·F(S)`,
/// `F_ADP = F_score + H·F(S')` with `S' = S − L_vis + k`, and the FLOPs ratio
/// `F_base / (γ·F_ADP + (1 − γ)·F_base)`.
///
/// `model`: a preset name (`"openvla-oft-7b"`) or a dict with `name`, `layers`, `hidden`,
/// `intermediate`, `heads` (`{"heads", "kv_heads", "head_dim"}`) and `sequence`
/// (`{"bos", "vision", "proprio", "text", "action", "stop"}`), and for a flow-matching VLA
/// (presets `smolvla`, `pi0`, `pi05`) an `expert` (`{"layers", "cross_layers", "hidden",
/// "intermediate", "heads", "prefix_kv", "tokens", "steps"}`: the action expert, whose
/// `steps` denoising steps attend to the pruned prefix). `scoring`: how `F_score` is
/// counted: `"naive"` (projections and `Q·Kᵀ`, the paper's count), `"factorised"`,
/// `"cached"` (query built once per instruction), `"free"`. Returns a dict: `model`,
/// `ratio`, `pruned_share`, `kept`, `sequence_len`, `pruned_sequence_len`, `base_flops`,
/// `score_flops`, `pruned_flops`, `mean_flops`, `flops_ratio`.
#[pyfunction]
#[pyo3(
    signature = (ratio, pruned_share, model = None, rounding = String::from("official"), scoring = String::from("naive")),
    text_signature = "(ratio, pruned_share, model=None, rounding='official', scoring='naive')"
)]
pub fn flops<'py>(
    py: Python<'py>,
    #[pyo3(from_py_with = args::ratio)] ratio: f64,
    #[pyo3(from_py_with = args::pruned_share)] pruned_share: f64,
    model: Option<&Bound<'py, PyAny>>,
    #[pyo3(from_py_with = args::rounding)] rounding: String,
    #[pyo3(from_py_with = args::scoring)] scoring: String,
) -> PyResult<Bound<'py, PyAny>> {
    let model = match model {
        Some(m) if !m.is_none() => self::model(m)?,
        _ => ModelCost::preset("openvla-oft-7b")
            .ok_or_else(|| errors::config("the openvla-oft-7b preset is missing"))?,
    };
    let rounding = args::choice(&rounding, "rounding")?;
    let scoring: Scoring = args::choice(&scoring, "scoring")?;
    let report = core(model.report(ratio, pruned_share, rounding, scoring))?;
    let value = serde_json::to_value(report)
        .map_err(|e| errors::value("report", format!("does not serialise: {e}")))?;
    convert::json_to_py(py, &value)
}

/// The model description of a cost-model preset, as a dict (see `flops`).
#[pyfunction]
#[pyo3(
    signature = (name = String::from("openvla-oft-7b")),
    text_signature = "(name='openvla-oft-7b')"
)]
pub fn flops_model<'py>(
    py: Python<'py>,
    #[pyo3(from_py_with = args::name)] name: String,
) -> PyResult<Bound<'py, PyAny>> {
    let model = ModelCost::preset(&name).ok_or_else(|| {
        errors::config(format!(
            "unknown model {}; presets are {}",
            adp_core::error::brief(&format!("{name:?}")),
            ModelCost::preset_names().join(", ")
        ))
    })?;
    let value = serde_json::to_value(model)
        .map_err(|e| errors::value("model", format!("does not serialise: {e}")))?;
    convert::json_to_py(py, &value)
}
