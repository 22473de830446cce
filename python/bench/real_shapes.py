"""What ADP does to a policy's latency at the shapes it runs: OpenVLA-OFT's
``predict_action`` (upstream's code, random weights) with its real layer widths and
fewer layers, timed unattached, attached with the gate full and pruned at
ρ = 0.3 … 0.7, per layer, and extrapolated to the real depth.

    python python/bench/real_shapes.py                     # 2 LLM layers, float32, CPU
    python python/bench/real_shapes.py --layers 3 --images 3 --json out.json
    python python/bench/real_shapes.py --tiny --repeats 1  # the tests' small shapes

Needs the OpenVLA-OFT environment (``python/requirements-openvla.txt``) with the adp-py
wheel, and upstream's files (``../shared/third_party/openvla-oft`` beside the repository,
or ``--upstream PATH``). ``python/bench/gpu.py`` runs the same measurement at full depth on
a CUDA GPU.

**What is built.** Upstream's ``OpenVLAForActionPrediction`` with the config of the
released checkpoints (``dinosiglip-vit-so-224px`` + ``llama2-7b-pure``): Llama-2-7B layers
(``D = 4096``, MLP 11 008, 32 heads of 128, vocabulary 32 064) but ``--layers`` of them
instead of 32; DINOv2 ViT-L/14 with registers (1024 wide, 24 blocks) and SigLIP
So400m/14 (1152 wide, 27 blocks) at 224 px, 256 patches per image, with
``--vision-depth`` blocks each; the L1 regression head and the proprio projector at
``D = 4096``. The prompt has 35 text tokens (the cost model's ``openvla-oft-7b`` layout),
so the language model sees BOS + 256·C patches + proprio + 35 + 56 action placeholders
+ stop: 606 tokens with two images, 862 with three. To keep the footprint small the input
embedding and the output head share one table (``tie_word_embeddings``; Llama-2 has two,
the compute is the same): about 3 GiB in float32 with 2 layers, half in bfloat16.

**What is timed.** Each variant is one ``predict_action`` call; the variants alternate
within each round (the order rotated from round to round) and every figure is a median
over ``--repeats`` rounds, so a noisy machine hurts them alike. Hooks on every decoder
layer and vision block time them inside the call (CPU: ``perf_counter``; CUDA: events).
A call at the real depth is extrapolated as ``T + Σ_g (n_g/b_g − 1)·T_g``: ``T`` the call
as built, ``T_g`` the time in group ``g``'s ``b_g`` blocks that ran, ``n_g`` the number
that run at the real depth (the vision backbones stop at their second-to-last block
where timm does). Everything else (embedding, output head, projector, action head,
adp's scoring and selection) runs once per call and is counted as measured.

**Policies.** ``POLICIES`` maps a name to a class with the interface of
:class:`OpenVLAOFT` (build, variants, timed groups, cost-model layout); the π0 / SmolVLA
shapes go there once their integration exists.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Optional, Protocol

import numpy as np

BENCH = Path(__file__).resolve().parent
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

REPO = BENCH.parents[1]
UPSTREAM = REPO.parent / "shared" / "third_party" / "openvla-oft"
EPISODE_LOG = REPO / "examples" / "pick_place.mcap"
RATIOS = (0.3, 0.4, 0.5, 0.6, 0.7)
# The paper's FLOPs ratio ("Speedup", LLM FLOPs over an episode) for ρ = 0.3 … 0.7.
PAPER = {0.3: 1.35, 0.4: 1.29, 0.5: 1.23, 0.6: 1.17, 0.7: 1.13}
UNNORM_KEY = "bench"
# BOS, then 34 prompt ids ("In: What action should the robot take to …?\nOut:" as upstream
# tokenises a LIBERO instruction, random ids for the words); predict_action appends the
# empty token 29871, so the language model sees 35 text tokens after BOS.
PROMPT = [1, 512, 29901, 1724, 3158, 881, 278, 19964, 2125, 304]
PROMPT += [5191, 278, 4628, 12580, 297, 278, 2246, 7480, 322, 2058, 372, 373, 278, 1559, 278]
PROMPT += [15284, 310, 278, 1473, 16423, 29889, 29973, 13, 3744, 29901]


# --- clocks: host time on the CPU, CUDA events on a GPU --------------------------------


class Clock:
    """Host wall time: ``mark`` returns a timestamp, ``ms`` the time between two."""

    name = "perf_counter"

    def mark(self) -> Any:
        return time.perf_counter_ns()

    def sync(self) -> None:
        pass

    def ms(self, start: Any, end: Any) -> float:
        return float(end - start) / 1e6


class CudaClock(Clock):
    """CUDA events on the current stream (read after ``sync``)."""

    name = "CUDA events"

    def __init__(self, torch: Any) -> None:
        self.torch = torch

    def mark(self) -> Any:
        event = self.torch.cuda.Event(enable_timing=True)
        event.record()
        return event

    def sync(self) -> None:
        self.torch.cuda.synchronize()

    def ms(self, start: Any, end: Any) -> float:
        return float(start.elapsed_time(end))


# --- timed groups of blocks ----------------------------------------------------------


@dataclass
class Group:
    """Blocks of one kind (the decoder layers, one backbone's blocks): ``blocks`` as
    built, ``real`` how many the real model has."""

    name: str
    blocks: list[Any]
    real: int


@dataclass
class Sample:
    """One timed call: its time, the time inside each group, the blocks that ran in each
    (distinct modules and invocations), the language model's sequence length."""

    total_ms: float
    group_ms: dict[str, float]
    fired: dict[str, int]
    invocations: dict[str, int]
    sequence: Optional[int]


def scale(group: Group, fired: int) -> float:
    """``n_g / b_g``: the blocks that run at the real depth over those that ran as built.
    Blocks past the last one a forward uses never run, at either depth."""
    if fired == 0:
        return 1.0
    return (group.real - len(group.blocks) + fired) / fired


def extrapolate(sample: Sample, groups: list[Group]) -> float:
    """The call at the real depth: ``T + Σ_g (n_g/b_g − 1)·T_g``."""
    extra = sum((scale(g, sample.fired[g.name]) - 1.0) * sample.group_ms[g.name] for g in groups)
    return sample.total_ms + extra


class Stopwatch:
    """Times calls and the blocks of ``groups`` inside them (forward hooks; a block that
    runs twice in a call, as the language model does per DDIM step, counts twice)."""

    def __init__(self, clock: Clock, groups: list[Group], sequence_of: Optional[str]) -> None:
        self.clock = clock
        self.groups = groups
        self._marks: list[tuple[str, int, Any, Any]] = []
        self._open: dict[int, Any] = {}
        self._sequence: Optional[int] = None
        self._handles = []
        for g in groups:
            for i, block in enumerate(g.blocks):
                first = g.name == sequence_of and i == 0
                self._handles.append(block.register_forward_pre_hook(self._pre(first)))
                self._handles.append(block.register_forward_hook(self._post(g.name, i)))

    def _pre(self, first: bool) -> Callable[..., None]:
        def hook(module: Any, args: Any) -> None:
            if first and self._sequence is None and args:
                self._sequence = int(args[0].shape[1])
            self._open[id(module)] = self.clock.mark()

        return hook

    def _post(self, name: str, index: int) -> Callable[..., None]:
        def hook(module: Any, _args: Any, _out: Any) -> None:
            start = self._open.pop(id(module))
            self._marks.append((name, index, start, self.clock.mark()))

        return hook

    def time(self, fn: Callable[[], Any]) -> Sample:
        self._marks, self._sequence = [], None
        self.clock.sync()
        start = self.clock.mark()
        fn()
        end = self.clock.mark()
        self.clock.sync()
        group_ms = {g.name: 0.0 for g in self.groups}
        seen: dict[str, set[int]] = {g.name: set() for g in self.groups}
        invocations = {g.name: 0 for g in self.groups}
        for name, index, a, b in self._marks:
            group_ms[name] += self.clock.ms(a, b)
            seen[name].add(index)
            invocations[name] += 1
        return Sample(
            total_ms=self.clock.ms(start, end),
            group_ms=group_ms,
            fired={k: len(v) for k, v in seen.items()},
            invocations=invocations,
            sequence=self._sequence,
        )

    def close(self) -> None:
        for h in self._handles:
            h.remove()


# --- policies --------------------------------------------------------------------------


class Policy(Protocol):
    """What the benchmark needs of a policy (see :class:`OpenVLAOFT`)."""

    name: str

    def describe(self) -> str: ...

    def groups(self) -> list[Group]: ...

    def sequence_of(self) -> Optional[str]: ...

    def variants(self, ratios: tuple[float, ...]) -> dict[str, Optional[float]]: ...

    def use(self, ratio: Optional[float], attached: bool) -> None: ...

    def call(self) -> Any: ...

    def flops_model(self) -> dict[str, Any]: ...

    def overhead(self, clock: Clock, repeats: int) -> dict[str, float]: ...

    def close(self) -> None: ...


def text_config(args: argparse.Namespace) -> dict[str, Any]:
    """Llama-2-7B's layer shapes (or the tests' tiny ones) with ``--layers`` layers."""
    if args.tiny:
        widths = dict(hidden_size=64, intermediate_size=128, num_attention_heads=4)
    else:
        widths = dict(hidden_size=4096, intermediate_size=11008, num_attention_heads=32)
    return dict(
        **widths,
        num_key_value_heads=widths["num_attention_heads"],
        num_hidden_layers=args.layers,
        vocab_size=32064,
        pad_token_id=32000,
        max_position_embeddings=2048,
        rms_norm_eps=1e-5,
        tie_word_embeddings=True,
    )


class OpenVLAOFT:
    """OpenVLA-OFT from upstream's files at real widths (``--tiny``: the tests' two
    ``vit_tiny_patch16_224`` and a 64-wide Llama), attached with
    ``adp.integrations.openvla_oft``."""

    name = "openvla-oft-7b"
    LLM_LAYERS = 32
    VISION_DEPTH: ClassVar[dict[str, int]] = {
        "DINOv2 ViT-L/14 block": 24,
        "SigLIP So400m/14 block": 27,
    }

    def __init__(self, args: argparse.Namespace) -> None:
        import torch
        from openvla_oft import import_upstream

        import adp
        from adp.integrations import openvla_oft

        self.torch, self.adp, self.integration = torch, adp, openvla_oft
        self.args = args
        up = import_upstream(args.upstream)
        self.dtype = getattr(torch, args.dtype)
        self.device = torch.device(args.device)
        bounds = {"q01": [-1.0] * 7, "q99": [1.0] * 7, "min": [-1.0] * 7, "max": [1.0] * 7}
        config = up.configuration.OpenVLAConfig(
            vision_backbone_id="dinosiglip-vit-so-224px",
            llm_backbone_id="llama2-7b-pure",
            image_sizes=[224, 224],
            norm_stats={UNNORM_KEY: {"action": bounds}},
            text_config=text_config(args),
        )
        if args.tiny:
            config.timm_model_ids = ["vit_tiny_patch16_224", "vit_tiny_patch16_224"]
        timm = up.modeling.timm
        create = timm.create_model

        def reduced(*a: Any, **kw: Any) -> Any:  # the backbones with --vision-depth blocks
            if args.vision_depth is not None:
                kw["depth"] = args.vision_depth
            return create(*a, **kw)

        torch.manual_seed(0)
        previous = torch.get_default_dtype()
        torch.set_default_dtype(self.dtype)
        timm.create_model = reduced
        try:
            with self.device, warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model = up.modeling.OpenVLAForActionPrediction(config).eval()
                hidden = config.text_config.hidden_size
                head = up.heads.L1RegressionActionHead(
                    input_dim=hidden, hidden_dim=hidden, action_dim=7
                )
                proprio = up.projectors.ProprioProjector(llm_dim=hidden, proprio_dim=8)
        finally:
            timm.create_model = create
            torch.set_default_dtype(previous)
        lm = model.language_model
        assert lm.lm_head.weight is lm.model.embed_tokens.weight, "the table is not shared"
        model.vision_backbone.set_num_images_in_input(args.images)
        self.model = model
        g = torch.Generator().manual_seed(1)
        ids = torch.tensor([PROMPT])
        pixels = torch.randn(1, 6 * args.images, 224, 224, generator=g)
        self.kwargs: dict[str, Any] = dict(
            input_ids=ids.to(self.device),
            attention_mask=torch.ones_like(ids).to(self.device),
            pixel_values=pixels.to(self.device, self.dtype),
            unnorm_key=UNNORM_KEY,
            do_sample=False,
            proprio=np.linspace(-0.5, 0.5, 8),
            proprio_projector=proprio.eval(),
            action_head=head.eval(),
        )
        self.split = [0.4, 0.6] if args.images == 2 else None
        self.full_gate = adp.Gate("official")
        self.pruned_gate = adp.Gate("official", initial_state="pruned")
        self.handle: Any = None
        self.selector: Any = None  # kept across attachments: the query cache survives
        self.params = sum(p.numel() for p in model.parameters())
        self.params += sum(p.numel() for p in head.parameters())

    def describe(self) -> str:
        a = self.args
        widths = "tiny widths" if a.tiny else "Llama-2-7B widths"
        vb = self.model.vision_backbone
        depth = f"{len(vb.featurizer.blocks)} DINOv2 + {len(vb.fused_featurizer.blocks)} SigLIP"
        attention = self.model.language_model.config._attn_implementation
        return (
            f"{self.name}: upstream OpenVLA-OFT, {widths}, {a.layers} of "
            f"{self.LLM_LAYERS} LLM layers ({attention} attention), vision blocks {depth} "
            f"(real: 24 + 27), {a.images} images × {vb.get_num_patches()} patches, "
            f"L1 head, {a.dtype}, {self.params / 1e9:.2f} B parameters built"
        )

    def groups(self) -> list[Group]:
        vb = self.model.vision_backbone
        depth = self.VISION_DEPTH
        dino, siglip = list(depth)
        return [
            Group("LLM layer", list(self.model.language_model.model.layers), self.LLM_LAYERS),
            Group(dino, list(vb.featurizer.blocks), depth[dino]),
            Group(siglip, list(vb.fused_featurizer.blocks), depth[siglip]),
        ]

    def sequence_of(self) -> Optional[str]:
        return "LLM layer"

    def variants(self, ratios: tuple[float, ...]) -> dict[str, Optional[float]]:
        out: dict[str, Optional[float]] = {"upstream": None, "attached, full": 1.0}
        out.update({f"pruned ρ={r:g}": r for r in ratios})
        return out

    def use(self, ratio: Optional[float], attached: bool) -> None:
        """Unattached (``attached=False``), attached full (``ratio=1``) or pruned at
        ``ratio``: one attachment, its gate and keep ratio switched between calls."""
        if not attached:
            if self.handle is not None:
                self.handle.detach()
                self.handle = None
            return
        if self.handle is None:
            self.handle = self.integration.attach(
                self.model, gate=self.full_gate, ratio=0.5, split=self.split
            )
            if self.selector is None:
                self.selector = self.handle.selector
            self.handle.selector = self.selector
        assert ratio is not None
        self.handle.gate = self.full_gate if ratio >= 1.0 else self.pruned_gate
        if ratio < 1.0:
            self.selector.ratio = ratio

    def call(self) -> Any:
        with self.torch.inference_mode():
            return self.model.predict_action(**self.kwargs)

    def flops_model(self) -> dict[str, Any]:
        """The cost model's description of what was built, at the real depth."""
        model = self.adp.flops_model("openvla-oft-7b")
        lm = self.model.language_model.config
        vision = self.model.vision_backbone.get_num_patches() * self.args.images
        model.update(
            name=self.name if not self.args.tiny else "openvla-oft-tiny",
            hidden=lm.hidden_size,
            intermediate=lm.intermediate_size,
            heads={
                "heads": lm.num_attention_heads,
                "kv_heads": lm.num_key_value_heads,
                "head_dim": lm.hidden_size // lm.num_attention_heads,
            },
        )
        # Text: the prompt after BOS and the empty token predict_action appends.
        model["sequence"] = dict(model["sequence"], vision=vision, text=len(PROMPT))
        return model

    def overhead(self, clock: Clock, repeats: int) -> dict[str, float]:
        """adp's own cost at these shapes: building the query (once per instruction) and
        scoring + selecting (every pruned step), on the inputs of a real pruned call."""
        torch = self.torch
        self.use(0.5, attached=True)
        seen: dict[str, Any] = {}
        select = self.selector.select

        def recording(vision: Any, text: Any, token_ids: Any = None, **kw: Any) -> Any:
            seen.update(vision=vision, text=text, token_ids=token_ids)
            return select(vision, text, token_ids=token_ids, **kw)

        self.selector.select = recording
        try:
            self.call()
        finally:
            del self.selector.select
        vision, text, ids = seen["vision"], seen["text"], seen["token_ids"]

        def timed(fn: Callable[[], Any]) -> float:
            clock.sync()
            a = clock.mark()
            fn()
            b = clock.mark()
            clock.sync()
            return clock.ms(a, b)

        with torch.inference_mode():
            build = [timed(lambda: self.selector.query(text)) for _ in range(repeats)]
            step = [
                timed(lambda: self.selector.select(vision, text, token_ids=ids))
                for _ in range(repeats)
            ]
        med = statistics.median
        return {"query_build_ms": med(build), "score_select_ms": med(step)}

    def close(self) -> None:
        self.use(None, attached=False)


POLICIES: dict[str, Callable[[argparse.Namespace], Policy]] = {"openvla-oft": OpenVLAOFT}


# --- the measurement -------------------------------------------------------------------


def gamma_of(log: Optional[Path]) -> tuple[Optional[float], str]:
    """The pruned share γ of a replayed log (``adp.replay``, the log's own preset)."""
    import adp

    if log is None or not log.is_file():
        return None, f"no log at {log}"
    r = adp.replay(str(log))
    return float(r.report["gamma"]), (
        f"{log.name}: {r.report['pruned']} of {r.report['windows']} windows pruned"
    )


@dataclass
class Result:
    description: str
    device: str
    clock: str
    repeats: int
    rows: list[dict[str, Any]] = field(default_factory=list)
    overhead: dict[str, float] = field(default_factory=dict)
    episode: list[dict[str, Any]] = field(default_factory=list)
    gamma: Optional[float] = None
    gamma_source: str = ""


def measure(policy: Policy, clock: Clock, args: argparse.Namespace) -> Result:
    import adp

    groups = policy.groups()
    watch = Stopwatch(clock, groups, policy.sequence_of())
    variants = policy.variants(tuple(args.ratios))
    names = list(variants)

    def run(name: str) -> Sample:
        ratio = variants[name]
        policy.use(ratio, attached=ratio is not None)
        return watch.time(policy.call)

    for name in names:  # warm up: kernels, the query cache
        for _ in range(args.warmup):
            run(name)
    samples: dict[str, list[Sample]] = {n: [] for n in names}
    for r in range(args.repeats):
        order = names[r % len(names) :] + names[: r % len(names)]
        for name in order:
            samples[name].append(run(name))
    watch.close()
    overhead = policy.overhead(clock, max(3, args.repeats))
    policy.use(None, attached=False)

    model = policy.flops_model()
    llm = groups[0]
    med = statistics.median
    rows = []
    for name in names:
        s = samples[name]
        ratio = variants[name]
        row: dict[str, Any] = {
            "variant": name,
            "ratio": ratio,
            "sequence": s[0].sequence,
            "call_ms": med([x.total_ms for x in s]),
            "real_depth_ms": med([extrapolate(x, groups) for x in s]),
        }
        for g in groups:
            per_block = [x.group_ms[g.name] / max(1, x.invocations[g.name]) for x in s]
            row[f"{g.name} ms"] = med(per_block)
            row[f"{g.name} real ms"] = med(
                [x.group_ms[g.name] * scale(g, x.fired[g.name]) for x in s]
            )
        row["vision_real_ms"] = sum(row[f"{g.name} real ms"] for g in groups[1:])
        row["rest_ms"] = med(
            [x.total_ms - sum(x.group_ms.values()) for x in s]
        )  # embedding, head, projector, adp
        if ratio is not None and ratio < 1.0:
            report = adp.flops(ratio, 1.0, model=model, scoring="cached")
            row["flops_ratio"] = report["flops_ratio"]
            row["flops_sequence"] = report["pruned_sequence_len"]
        else:
            row["flops_ratio"] = 1.0
            row["flops_sequence"] = adp.flops(0.5, 1.0, model=model)["sequence_len"]
        rows.append(row)
    # Speedups: the median over rounds of each round's ratio to upstream (the variants of
    # a round ran seconds apart, so the machine's load hits both sides of a ratio alike).
    base = samples[names[0]]
    for name, row in zip(names, rows):
        pairs = list(zip(base, samples[name]))
        per_layer = [
            (a.group_ms[llm.name] / a.invocations[llm.name])
            / (b.group_ms[llm.name] / b.invocations[llm.name])
            for a, b in pairs
        ]
        row["llm_layer_speedup"] = med(per_layer)
        row["real_depth_speedup"] = med(
            [extrapolate(a, groups) / extrapolate(b, groups) for a, b in pairs]
        )
    result = Result(
        description=policy.describe(),
        device=args.device_name,
        clock=clock.name,
        repeats=args.repeats,
        rows=rows,
        overhead=overhead,
    )
    result.gamma, result.gamma_source = gamma_of(args.replay)
    if args.gamma is not None:
        result.gamma, result.gamma_source = args.gamma, "--gamma"
    if result.gamma is not None:
        result.episode = episode_rows(rows, model, result.gamma)
    return result


def episode_rows(
    rows: list[dict[str, Any]], model: dict[str, Any], gamma: float
) -> list[dict[str, Any]]:
    """The episode-level speedup at pruned share γ: ``T_full / (γ·T_pruned + (1 − γ)·
    T_full)``, from the measured times (language model alone and the whole call, at the
    real depth) beside the cost model's FLOPs ratio (the paper's count) and the paper's."""
    import adp

    out = []
    for row in rows:
        ratio = row["ratio"]
        if ratio is None or ratio >= 1.0:
            continue
        # From the per-round speedups s = T_full / T_pruned: 1 / (γ/s + 1 − γ).
        llm_speedup = row["llm_layer_speedup"]
        out.append(
            {
                "ratio": ratio,
                "llm": 1.0 / (gamma / llm_speedup + 1.0 - gamma),
                "end_to_end": 1.0 / (gamma / row["real_depth_speedup"] + 1.0 - gamma),
                "flops_naive": adp.flops(ratio, gamma, model=model, scoring="naive")["flops_ratio"],
                "paper": PAPER.get(round(ratio, 2)),
            }
        )
    return out


# --- output ----------------------------------------------------------------------------


def fmt_ms(ms: float) -> str:
    return f"{ms:.1f}" if ms >= 10 else f"{ms:.2f}" if ms >= 1 else f"{ms:.3f}"


def table(result: Result) -> str:
    llm = "LLM layer"
    lines = [
        result.description,
        f"device {result.device}; {result.clock}; median of {result.repeats} rounds",
        "",
        "| variant | S | call as built (ms) | per LLM layer (ms) | vision at real depth (ms)"
        " | rest (ms) | call at real depth (ms) | per-layer speedup | end-to-end speedup"
        " | FLOPs model (LLM) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result.rows:
        lines.append(
            f"| {r['variant']} | {r['sequence']} | {fmt_ms(r['call_ms'])} | "
            f"{fmt_ms(r[f'{llm} ms'])} | {fmt_ms(r['vision_real_ms'])} | "
            f"{fmt_ms(r['rest_ms'])} | {fmt_ms(r['real_depth_ms'])} | "
            f"{r['llm_layer_speedup']:.2f}× | {r['real_depth_speedup']:.2f}× | "
            f"{r['flops_ratio']:.2f}× |"
        )
    o = result.overhead
    full = result.rows[0]["real_depth_ms"]
    pruned = [r for r in result.rows if r["ratio"] is not None and r["ratio"] < 1.0]
    mid = min(pruned, key=lambda r: abs(r["ratio"] - 0.5)) if pruned else result.rows[0]
    lines += [
        "",
        f"adp's own cost at these shapes (inputs of a pruned call, ρ = {mid['ratio']}):",
        f"  query build, once per instruction  {fmt_ms(o['query_build_ms'])} ms = "
        f"{100 * o['query_build_ms'] / full:.3f} % of one full call at real depth",
        f"  score + select, per pruned step    {fmt_ms(o['score_select_ms'])} ms = "
        f"{100 * o['score_select_ms'] / mid['real_depth_ms']:.3f} % of one pruned call "
        "at real depth",
    ]
    if result.episode:
        lines += [
            "",
            f"episode: γ = {result.gamma:.3f} ({result.gamma_source}); "
            "T_full / (γ·T_pruned + (1 − γ)·T_full)",
            "| ρ | LLM, measured | end to end, measured | FLOPs model (LLM, naive scoring)"
            " | paper |",
            "|---|---|---|---|---|",
        ]
        for e in result.episode:
            paper = f"{e['paper']:.2f}×" if e["paper"] else "—"
            lines.append(
                f"| {e['ratio']:g} | {e['llm']:.2f}× | {e['end_to_end']:.2f}× | "
                f"{e['flops_naive']:.2f}× | {paper} |"
            )
    return "\n".join(lines)


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--policy", choices=sorted(POLICIES), default="openvla-oft")
    p.add_argument("--tiny", action="store_true", help="the tests' small widths")
    p.add_argument("--layers", type=int, default=2, help="LLM layers built (real: 32)")
    p.add_argument(
        "--vision-depth", type=int, default=2, help="blocks per vision backbone (0: real)"
    )
    p.add_argument("--images", type=int, choices=[2, 3], default=2)
    p.add_argument("--dtype", choices=["float32", "bfloat16"], default="float32")
    p.add_argument("--device", default="cpu")
    p.add_argument("--ratios", type=float, nargs="+", default=list(RATIOS))
    p.add_argument("--repeats", type=int, default=5, help="rounds (each variant once)")
    p.add_argument("--warmup", type=int, default=1, help="calls per variant before timing")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--replay", type=Path, default=EPISODE_LOG, help="log whose γ to use")
    p.add_argument("--gamma", type=float, default=None, help="pruned share γ (over --replay)")
    p.add_argument("--upstream", type=Path, default=UPSTREAM)
    p.add_argument("--json", type=Path, default=None)
    return p


def run(args: argparse.Namespace, clock: Optional[Clock] = None) -> Result:
    import torch

    if not all(0 < r < 1 for r in args.ratios):
        sys.exit("--ratios: each ρ must be in (0, 1)")
    if args.threads:
        torch.set_num_threads(args.threads)
    if clock is None:
        clock = CudaClock(torch) if args.device.startswith("cuda") else Clock()
    if args.device.startswith("cuda"):
        args.device_name = f"{args.device} ({torch.cuda.get_device_name()})"
    else:
        cpu = platform.processor() or platform.machine()
        args.device_name = f"cpu ({cpu}, {os.cpu_count()} cores, {torch.get_num_threads()} threads)"
    args.device_name += f", torch {torch.__version__}, CPython {platform.python_version()}"
    if args.vision_depth == 0:
        args.vision_depth = None
    policy = POLICIES[args.policy](args)
    try:
        return measure(policy, clock, args)
    finally:
        policy.close()


def write_json(result: Result, path: Path) -> None:
    path.write_text(json.dumps(result.__dict__, indent=2, default=str) + "\n")


def main(argv: Optional[list[str]] = None) -> Result:
    args = parser(__doc__.split("\n\n")[0]).parse_args(argv)
    result = run(args)
    print(table(result))
    if args.json:
        write_json(result, args.json)
    return result


if __name__ == "__main__":
    main()
