"""ADP for the code policies already run, without edits to that code.

- :mod:`adp.integrations.openvla_oft`: OpenVLA-OFT's ``OpenVLAForActionPrediction``,
  loaded from the upstream repository or from a Hub checkpoint's remote code;
  :func:`~adp.integrations.openvla_oft.attach` patches the instance, and its handle's
  :meth:`~adp.integrations.openvla_oft.Attachment.episode` feeds the gate from the
  evaluation loop.

Each integration needs torch (``pip install adp-py[torch]``) and imports nothing of the
policy's own code: it works on the model object it is given.
"""

from __future__ import annotations

__all__: list[str] = []
