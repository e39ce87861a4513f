"""Initialisation of the message path (messenger value projections and fusion).

With PyTorch's default ``nn.Linear`` init (uniform in ``+-1/sqrt(fan_in)``, a standard
deviation of ``1/sqrt(3 fan_in)``), each bias-free layer shrinks a vector's norm by about
``1/sqrt(3)``. The message passes four of them (``W_msg``, ``W_v`` in the messenger, ``W_m``,
``W_o`` in the fusion) and the fusion's sigmoid context (about 0.5), so at initialisation
``|Fuse(z, Msg) - z| / |z|`` was about 0.04 and ``KL(pi_full || pi_obs)`` about 4e-6 nats:
the message could not move the policy, and the teacher's ``dH`` was noise.
``"orthogonal"`` makes those layers norm-preserving (orthogonal weights, gain 1), so the
fused update has the size of ``z`` times the context gate. Only the *message's* layers are
re-initialised: the attention's queries and keys, and the context ``W_c``, keep PyTorch's
init. Bias-free layers stay bias-free, so ``Fuse(z, 0) == z`` holds whatever the init.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn

from ucmar.config import MESSAGE_INITS


def init_message_layers(layers: Iterable[nn.Linear], init: str) -> None:
    """Re-initialise ``layers`` in place: ``"orthogonal"`` (gain 1) or ``"default"``
    (leave PyTorch's init). Raises ``ValueError`` for another name."""
    if init not in MESSAGE_INITS:
        raise ValueError(f"init={init!r} is not valid; expected one of {list(MESSAGE_INITS)}")
    if init == "default":
        return
    with torch.no_grad():
        for layer in layers:
            nn.init.orthogonal_(layer.weight, gain=1.0)
