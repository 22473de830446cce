"""The prefix of a flow-matching VLA and its pruned form.

``embed_prefix`` returns the prefix the backbone prefills: per camera its image tokens
(SmolVLA with ``add_image_special_tokens``: two start tokens before and an end token
after them), then the language tokens, then SmolVLA's state token (and SmolVLA's zero
padding up to ``prefix_length``), as three tensors: ``embs`` ``(B, S, D)``,
``pad_masks`` ``(B, S)`` (false for padding, and for every image token of a camera a
sample lacks) and ``att_masks`` ``(B, S)`` (the block boundaries of the prefix-LM mask).
lerobot derives everything else from them: the 2-D attention mask
(``make_att_2d_masks``), the positions ``cumsum(pad_masks) − 1``, the suffix's offset
``Σ pad_masks`` and the prefix length ``pad_masks.shape[1]`` in every denoising step.

:func:`prune` keeps ``k`` of the ``L_vis`` image tokens: it gathers the three tensors at
the kept tokens (every non-image token kept, the order unchanged), so that each of
those derived quantities follows. Where only some samples of a batch are pruned, the
prefix keeps its length and the dropped tokens of the pruned samples are masked out
(``pad_masks`` false), which the positions and masks then skip the same way.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import torch

from adp._errors import ShapeError

__all__ = ["Layout", "Pruned", "prune"]


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where one prefix's tokens are: ``cameras`` the ``(start, length)`` of each
    camera's image tokens, ``language`` that of the language tokens, ``length`` ``S``."""

    cameras: tuple[tuple[int, int], ...]
    language: tuple[int, int]
    length: int

    @property
    def views(self) -> list[int]:
        """The image tokens per camera (the selector's views)."""
        return [n for _, n in self.cameras]

    @property
    def vision_len(self) -> int:
        """``L_vis``, the image tokens of all cameras."""
        return sum(self.views)

    def vision_positions(self, device: torch.device) -> torch.Tensor:
        """The prefix positions of the ``L_vis`` image tokens, in camera order."""
        spans = [torch.arange(s, s + n, device=device) for s, n in self.cameras]
        return torch.cat(spans) if spans else torch.zeros(0, dtype=torch.long, device=device)

    def other_positions(self, device: torch.device) -> torch.Tensor:
        """The prefix positions of every other token (language, state, special, padding)."""
        keep = torch.ones(self.length, dtype=torch.bool, device=device)
        keep[self.vision_positions(device)] = False
        return torch.nonzero(keep).reshape(-1)

    def check(self, embs: torch.Tensor, where: str) -> None:
        """``embs`` has this layout's length and the image spans fit in it."""
        if embs.dim() != 3 or int(embs.shape[1]) != self.length:
            raise ShapeError(
                f"{where}: the prefix has {tuple(embs.shape)} tokens, expected "
                f"(B, {self.length}, D) from its cameras {self.views} and language "
                f"tokens {self.language[1]}; this lerobot lays out its prefix differently"
            )


@dataclasses.dataclass(frozen=True)
class Pruned:
    """A pruned prefix: the three tensors ``embed_prefix`` returns, and for the
    positions: ``positions`` ``(B, S')`` the unpruned position of each token kept
    (``cumsum(pad_masks) − 1`` of the full prefix) and ``dropped`` ``(B, 1)`` the
    attended tokens each sample lost (the suffix's offset moves by that much)."""

    embs: torch.Tensor
    pad_masks: torch.Tensor
    att_masks: torch.Tensor
    positions: torch.Tensor
    dropped: torch.Tensor

    @property
    def length(self) -> int:
        """``S'``, the pruned prefix's length."""
        return int(self.pad_masks.shape[1])


def prune(
    embs: torch.Tensor,
    pad_masks: torch.Tensor,
    att_masks: torch.Tensor,
    layout: Layout,
    indices: torch.Tensor,
    samples: Optional[list[bool]] = None,
) -> Pruned:
    """Keeps the image tokens ``indices`` ``(B, k)`` (ascending, into the ``L_vis`` image
    tokens of all cameras) of each sample and every other token, in order.

    ``samples``: which samples are pruned (default all). With all of them the three
    tensors are gathered to ``S' = S − L_vis + k`` tokens; otherwise the prefix keeps
    its ``S`` tokens and the dropped image tokens of the pruned samples get
    ``pad_masks`` false."""
    layout.check(embs, "embed_prefix")
    batch, device = int(embs.shape[0]), embs.device
    full = torch.cumsum(pad_masks.long(), dim=1) - 1
    vision = layout.vision_positions(device)
    kept = vision[indices.to(device)]  # (B, k) prefix positions of the kept image tokens
    if samples is None or all(samples):
        other = layout.other_positions(device).expand(batch, -1)
        keep, _ = torch.sort(torch.cat([other, kept], dim=1), dim=1)
        gather = keep.unsqueeze(-1).expand(-1, -1, embs.shape[-1])
        new_pad = pad_masks.gather(1, keep)
        pruned = Pruned(
            embs=embs.gather(1, gather),
            pad_masks=new_pad,
            att_masks=att_masks.gather(1, keep),
            positions=full.gather(1, keep),
            dropped=(pad_masks.long().sum(1) - new_pad.long().sum(1)).unsqueeze(1),
        )
        return pruned
    rows = torch.tensor([bool(s) for s in samples], device=device)
    drop = torch.zeros(pad_masks.shape, dtype=torch.bool, device=device)
    drop[:, vision] = True
    drop.scatter_(1, kept, False)
    drop &= rows.unsqueeze(1)
    new_pad = pad_masks.masked_fill(drop, False)
    return Pruned(
        embs=embs,
        pad_masks=new_pad,
        att_masks=att_masks,
        positions=full,
        dropped=(pad_masks.long().sum(1) - new_pad.long().sum(1)).unsqueeze(1),
    )
