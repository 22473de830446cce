"""adp.flops: the cost model (SPEC §7)."""

from __future__ import annotations

import pytest

import adp

# The paper's FLOPs ratios for ρ = 0.3 … 0.7 (its "Speedup" column).
PAPER = {0.3: 1.35, 0.4: 1.29, 0.5: 1.23, 0.6: 1.17, 0.7: 1.13}


def test_paper_figures_with_one_pruned_share() -> None:
    for ratio, want in PAPER.items():
        report = adp.flops(ratio, 0.44)
        assert abs(report["flops_ratio"] - want) <= 0.02, (ratio, report)


def test_report_fields() -> None:
    r = adp.flops(0.5, 0.44, model="openvla-oft-7b", scoring="naive")
    assert (r["kept"], r["sequence_len"], r["pruned_sequence_len"]) == (256, 606, 350)
    assert r["mean_flops"] == pytest.approx(0.44 * r["pruned_flops"] + 0.56 * r["base_flops"])
    cached = adp.flops(0.5, 0.44, scoring="cached")
    assert cached["score_flops"] == 4 * 512 * 4096
    assert adp.flops(0.5, 0.44, scoring="free")["score_flops"] == 0


def test_custom_model() -> None:
    model = adp.flops_model("openvla-oft-7b")
    assert model["layers"] == 32
    model["layers"] = 16
    model["name"] = "half"
    r = adp.flops(0.5, 1.0, model=model)
    assert r["model"] == "half"
    assert r["base_flops"] == pytest.approx(adp.flops(0.5, 1.0)["base_flops"] / 2)


def test_errors() -> None:
    with pytest.raises(adp.InvalidValueError, match=r"pruned_share: must lie in \[0, 1\]"):
        adp.flops(0.5, 1.5)
    with pytest.raises(adp.ConfigError, match="unknown model"):
        adp.flops(0.5, 0.4, model="gpt")
    with pytest.raises(adp.ConfigError, match="model"):
        adp.flops(0.5, 0.4, model={"layers": 3})
    with pytest.raises(adp.InvalidValueError, match="scoring: expected"):
        adp.flops(0.5, 0.4, scoring="fast")  # type: ignore[arg-type]
