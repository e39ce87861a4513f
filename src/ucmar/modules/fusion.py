"""Message fusion ``z_fuse = Fuse(z_obs, g * Msg)`` (paper Eq. 20 and 22)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from ucmar import keys
from ucmar.config import CommConfig, ModelConfig
from ucmar.modules.message_init import init_message_layers


class MessageFusion(TensorDictModuleBase):
    """Residual, context-modulated fusion with ``Fuse(z, 0) == z`` exactly.

    ``Fuse(z, m) = z + W_o( tanh(W_m m) * sigmoid(W_c z + b_c) )`` with ``W_m`` and ``W_o``
    bias-free. A zero message gives ``tanh(0) = 0``, a zero product and a zero residual,
    so ``Fuse(z, 0)`` is ``z`` itself (``torch.equal``): a closed gate yields exactly the
    no-communication representation the teacher evaluates (Eq. 24), and
    ``z_delta = z_fuse - z_obs`` (Eq. 33) is exactly 0. The sigmoid context term lets the
    agent's own state decide which message features to take in; ``context=False`` drops it
    (``z + W_o tanh(W_m m)``). ``init="orthogonal"`` (default) makes ``W_m`` and ``W_o``
    orthogonal so that a message moves ``z`` measurably at initialisation; ``"default"``
    keeps PyTorch's init (see :mod:`ucmar.modules.message_init`).

    The module applies the gate to the message before fusing, as Eq. 20/22 write it:
    ``z_fuse = Fuse(z_obs, gate_weight * Msg)``. :meth:`fuse` is the bare ``Fuse`` (the
    teacher's ungated ``z_full = Fuse(z_obs, Msg)``, Eq. 25).

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``message`` ``(*B, N, d_msg)``, ``gate_weight``
        ``(*B, N, 1)``.
        out: ``z_fuse`` ``(*B, N, d)``.
    """

    def __init__(
        self,
        d: int = ModelConfig.hidden,
        d_msg: int | None = None,
        hidden: int | None = None,
        context: bool = True,
        init: str = CommConfig.message_init,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS, keys.MESSAGE, keys.GATE_WEIGHT),
        out_keys: Sequence[NestedKey] = (keys.Z_FUSE,),
    ) -> None:
        super().__init__()
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        d_msg = d_msg or d
        hidden = hidden or d
        self.w_m = nn.Linear(d_msg, hidden, bias=False)
        self.w_c = nn.Linear(d, hidden) if context else None
        self.w_o = nn.Linear(hidden, d, bias=False)
        init_message_layers((self.w_m, self.w_o), init)

    def fuse(self, z: torch.Tensor, message: torch.Tensor) -> torch.Tensor:
        """``Fuse(z, m)``: ``(*B, N, d)``, ``(*B, N, d_msg)`` -> ``(*B, N, d)``."""
        update = torch.tanh(self.w_m(message))
        if self.w_c is not None:
            update = update * torch.sigmoid(self.w_c(z))
        return z + self.w_o(update)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z, message, weight = (tensordict.get(key) for key in self.in_keys[:3])
        tensordict.set(self.out_keys[0], self.fuse(z, weight * message))
        return tensordict
