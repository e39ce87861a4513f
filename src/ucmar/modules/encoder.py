"""Observation encoder ``z_obs = Enc(o)`` (paper Sec. 5.1, step 1 of Sec. 5.8)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from ucmar import keys
from ucmar.config import ENCODERS


class ObservationEncoder(TensorDictModuleBase):
    """CNN + MLP encoder of the local view, parameters shared across agents.

    ``kind="cnn"`` (the paper's): ``conv3x3(C -> c) -> ELU -> conv3x3 stride 2 (c -> c) ->
    ELU -> flatten -> Linear -> ELU``. The stride-2 second conv keeps the Linear small
    (``c * ceil(S/2)^2`` inputs), so the encoder stays cheap on CPU for hundreds of agents.
    ``kind="mlp"``: ``flatten -> Linear(C S^2 -> d) -> ELU -> Linear(d -> d) -> ELU``, the
    network of TorchRL's multi-agent PPO recipe, about 10x cheaper (for speed comparisons
    and quick experiments).

    Keys:
        in: ``observation`` float ``(*B, N, C, S, S)``.
        out: ``z_obs`` float ``(*B, N, d)``.

    Args:
        in_channels: ``C`` (3 for POGEMA: obstacles, agents, goal).
        obs_size: ``S = 2R + 1``.
        d: output size.
        channels: conv channels ``c``.
        kind: ``"cnn"`` or ``"mlp"``.
    """

    def __init__(
        self,
        in_channels: int = 3,
        obs_size: int = 11,
        d: int = 64,
        channels: int = 32,
        kind: str = "cnn",
        *,
        in_keys: Sequence[NestedKey] = (keys.OBSERVATION,),
        out_keys: Sequence[NestedKey] = (keys.Z_OBS,),
    ) -> None:
        super().__init__()
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        self.in_channels = in_channels
        self.obs_size = obs_size
        if kind not in ENCODERS:
            raise ValueError(f"kind={kind!r} is not valid; expected one of {ENCODERS}")
        reduced = (obs_size + 1) // 2
        if kind == "cnn":
            self.net = nn.Sequential(
                nn.Conv2d(in_channels, channels, 3, padding=1),
                nn.ELU(),
                nn.Conv2d(channels, channels, 3, stride=2, padding=1),
                nn.ELU(),
                nn.Flatten(),
                nn.Linear(channels * reduced * reduced, d),
                nn.ELU(),
            )
        else:
            self.net = nn.Sequential(
                nn.Flatten(), nn.Linear(in_channels * obs_size * obs_size, d), nn.ELU(),
                nn.Linear(d, d), nn.ELU(),
            )

    def encode(self, observation: torch.Tensor) -> torch.Tensor:
        """``(*B, N, C, S, S)`` -> ``(*B, N, d)``."""
        lead = observation.shape[:-3]
        dtype = next(self.net.parameters()).dtype
        flat = observation.reshape(-1, *observation.shape[-3:]).to(dtype)
        return self.net(flat).reshape(*lead, -1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_keys[0], self.encode(tensordict.get(self.in_keys[0])))
        return tensordict
