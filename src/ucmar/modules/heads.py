"""Policy head ``pi = Categorical(logits = head(z_fuse))`` (paper Eq. 23)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from ucmar import keys
from ucmar.config import ModelConfig
from ucmar.modules.shared_mlp import SharedAgentMLP


class PolicyHead(TensorDictModuleBase):
    """MLP from the fused representation to action logits, shared across agents.

    ``Linear(d, hidden) -> ELU -> Linear(hidden, n_actions)``, TorchRL's ``MultiAgentMLP``
    (``share_params=True``) through :class:`~ucmar.modules.shared_mlp.SharedAgentMLP`. Feed ``logits`` to a
    :class:`torchrl.modules.ProbabilisticActor` with ``distribution_class=Categorical``.
    :meth:`logits` is the same map on a tensor, for the teacher's ``head(z_obs)`` and
    ``head(z_full)`` (Eq. 24, 26).

    ``temperature`` (1 in training; set for execution with :func:`sampling_temperature`)
    divides the ``logits`` it writes, so that actions are sampled from
    ``softmax(logits / T)``; :meth:`logits`, what the teacher reads, is never scaled.

    Keys:
        in: ``z_fuse`` ``(*B, N, d)``.
        out: ``logits`` ``(*B, N, n_actions)``.
    """

    def __init__(
        self,
        d: int = ModelConfig.hidden,
        n_actions: int = 5,
        hidden: int = ModelConfig.hidden,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_FUSE,),
        out_keys: Sequence[NestedKey] = (keys.LOGITS,),
    ) -> None:
        super().__init__()
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        self.net = SharedAgentMLP(d, n_actions, depth=1, num_cells=hidden)
        self.temperature = 1.0

    def logits(self, z: torch.Tensor) -> torch.Tensor:
        """``(*B, N, d)`` -> ``(*B, N, n_actions)``."""
        return self.net(z)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        logits = self.logits(tensordict.get(self.in_keys[0]))
        if self.temperature != 1.0:
            logits = logits / self.temperature
        tensordict.set(self.out_keys[0], logits)
        return tensordict


@contextmanager
def sampling_temperature(head: PolicyHead | None, temperature: float = 1.0) -> Iterator[None]:
    """Within this block, ``head`` writes ``logits / temperature`` (actions sampled from
    ``softmax(logits / T)``: T > 1 more random, T < 1 nearer the greedy action); its
    setting comes back on exit. ``None`` (a policy without a head) is left alone."""
    if not temperature > 0:
        raise ValueError(f"temperature={temperature!r} is not valid; expected a number > 0")
    if head is None:
        yield
        return
    previous = head.temperature
    head.temperature = float(temperature)
    try:
        yield
    finally:
        head.temperature = previous
