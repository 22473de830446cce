"""ADP for the code policies already run, without edits to that code.

- :mod:`adp.integrations.openvla_oft`: OpenVLA-OFT's ``OpenVLAForActionPrediction``,
  loaded from the upstream repository or from a Hub checkpoint's remote code;
  :func:`~adp.integrations.openvla_oft.attach` patches the instance, and its handle's
  :meth:`~adp.integrations.openvla_oft.Attachment.episode` feeds the gate from the
  evaluation loop.
- :mod:`adp.integrations.lerobot`: LeRobot's SmolVLA, π0 and π0.5 (lerobot 0.5-0.6);
  :func:`~adp.integrations.lerobot.attach` patches the policy instance, whose
  ``select_action``, ``predict_action_chunk`` and ``reset`` drive the gate, in a
  rollout loop of one's own or in ``lerobot-eval``.

Each integration needs torch (``pip install adp-py[torch]``) and imports nothing of the
policy's own code: it works on the model object it is given.
"""

from __future__ import annotations

__all__: list[str] = []
