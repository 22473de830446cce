"""How array arguments are read: in place when possible, else converted once."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from adp._convert import as_array

torch = pytest.importorskip("torch")


def test_float32_arrays_and_cpu_tensors_are_read_in_place() -> None:
    # In a fresh interpreter, break the converter before anything is converted: the
    # calls below must never reach it.
    code = textwrap.dedent(
        """
        import numpy as np
        import adp, adp._convert
        def refuse(obj, name, dtype):
            raise AssertionError(f"{name} was converted")
        adp._convert.as_array = refuse
        rng = np.random.default_rng(0)
        text = rng.normal(size=(4, 16)).astype(np.float32)
        vision = rng.normal(size=(8, 16)).astype(np.float32)
        w = rng.normal(size=(16, 16)).astype(np.float32)
        g = np.ones(16, np.float32)
        q = adp.Query.build(text, w, w, 2, norm_weight=g)
        s = q.score(vision)
        adp.select(s, 0.5)
        adp.select_batch(np.stack([s, s]), 0.5)
        adp.score(text, vision, 2)
        adp.Gate("paper").step(np.zeros((8, 7), np.float32))
        adp.Gate("paper").step(np.zeros((8, 7), np.float64))
        ro = vision.copy(); ro.setflags(write=False)
        q.score(ro)
        print("in place")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "in place"


def test_cpu_float32_tensor_is_shared_not_copied() -> None:
    t = torch.randn(5, 8)
    arr = as_array(t, "x", "float32")
    assert np.shares_memory(arr, t.numpy())
    needs_grad = torch.randn(5, 8, requires_grad=True)
    assert np.shares_memory(as_array(needs_grad, "x", "float32"), needs_grad.detach().numpy())


def test_other_tensors_are_converted_once() -> None:
    t = torch.randn(5, 8)
    for other in (
        t.to(torch.bfloat16),
        t.to(torch.float16),
        t.to(torch.float64),
        t.T.contiguous().T,
    ):
        arr = as_array(other, "x", "float32")
        assert arr.dtype == np.float32
        assert arr.flags.c_contiguous
        np.testing.assert_allclose(arr, other.float().numpy(), rtol=1e-2, atol=1e-2)


def test_numpy_conversions() -> None:
    x = np.arange(12, dtype=np.int32).reshape(3, 4)
    assert as_array(x, "x", "float32").dtype == np.float32
    assert as_array(x.T, "x", "float32").flags.c_contiguous
    same = np.zeros((3, 4), np.float32)
    assert as_array(same, "x", "float32") is same
