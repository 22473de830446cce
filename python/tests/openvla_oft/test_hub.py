"""The Hub path, offline: a tiny checkpoint saved with ``save_pretrained``, its
``config.json`` carrying upstream's ``auto_map``, the modeling files copied beside it,
loaded with ``trust_remote_code=True`` as upstream's ``get_vla`` loads a Hub checkpoint:
the model's class is the checkpoint's remote code, not the local one, and attach works
on it with the same results."""

from __future__ import annotations

import json
import shutil
import warnings
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import adp

torch = pytest.importorskip("torch")

from openvla_reference import keep_count  # noqa: E402

from adp.integrations import openvla_oft  # noqa: E402

# What upstream's update_auto_map writes into a checkpoint's config.json.
AUTO_MAP = {
    "AutoConfig": "configuration_prismatic.OpenVLAConfig",
    "AutoModelForVision2Seq": "modeling_prismatic.OpenVLAForActionPrediction",
}


@pytest.fixture(scope="module")
def hub_model(ov: SimpleNamespace, model: Any, tmp_path_factory: pytest.TempPathFactory) -> Any:
    import transformers
    import transformers.dynamic_module_utils as dynamic

    checkpoint = tmp_path_factory.mktemp("hub") / "openvla-7b-oft-tiny"
    model.save_pretrained(checkpoint)
    config = json.loads((checkpoint / "config.json").read_text())
    config["auto_map"] = AUTO_MAP
    (checkpoint / "config.json").write_text(json.dumps(config, indent=2))
    hf = ov.upstream.src / "prismatic" / "extern" / "hf"
    for name in ("modeling_prismatic.py", "configuration_prismatic.py", "processing_prismatic.py"):
        shutil.copy(hf / name, checkpoint / name)
    # Remote code is copied into the dynamic-modules cache: a temporary one here.
    modules = tmp_path_factory.mktemp("modules")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(dynamic, "HF_MODULES_CACHE", str(modules))
        mp.setenv("HF_HUB_OFFLINE", "1")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = transformers.AutoModelForVision2Seq.from_pretrained(
                checkpoint, trust_remote_code=True, low_cpu_mem_usage=True
            )
    loaded.vision_backbone.set_num_images_in_input(2)  # as get_vla does
    return loaded.eval()


def test_the_checkpoint_runs_remote_code(ov: SimpleNamespace, hub_model: Any) -> None:
    local = ov.upstream.modeling.OpenVLAForActionPrediction
    assert type(hub_model).__name__ == "OpenVLAForActionPrediction"
    assert type(hub_model) is not local
    assert not isinstance(hub_model, local)
    assert type(hub_model).__module__.startswith("transformers_modules.")


@pytest.mark.parametrize("head", ["l1", "diffusion"])
def test_attach_to_the_hub_model_gives_the_local_results(
    ov: SimpleNamespace, model: Any, hub_model: Any, heads: SimpleNamespace, head: str
) -> None:
    inp = ov.inputs(2, seed=4)
    want = ov.predict(model, heads, head, True, **inp)
    got = ov.predict(hub_model, heads, head, True, **inp)
    assert np.array_equal(got[0], want[0])  # the same weights and code: the same model
    kept = {}
    for name, m in (("local", model), ("hub", hub_model)):
        gate = adp.Gate("official", initial_state="pruned")
        with openvla_oft.attach(m, gate=gate, ratio=0.5, split=[0.4, 0.6]) as handle:
            with ov.LanguageModelInputs(m) as lm:
                actions, hidden = ov.predict(m, heads, head, True, **inp)
            kept[name] = (handle.last_indices, actions, hidden, lm.lengths)
        assert "predict_action" not in vars(m)
    assert torch.equal(kept["hub"][0], kept["local"][0])
    assert np.array_equal(kept["hub"][1], kept["local"][1])
    assert torch.equal(kept["hub"][2], kept["local"][2])
    assert kept["hub"][3] == kept["local"][3]
    vision = 2 * ov.PATCHES
    full_length = 1 + vision + 1 + int(head == "diffusion") + 16 + 1 + 56 + 1
    assert kept["hub"][3][0] == full_length - (vision - keep_count(0.5, vision))
    assert not np.array_equal(kept["hub"][1], want[0])  # pruning changed the actions
