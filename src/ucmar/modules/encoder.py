"""Observation encoder ``z_obs = Enc(o)`` (paper Sec. 5.1, step 1 of Sec. 5.8)."""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from ucmar import keys
from ucmar.config import ENCODERS, OBSERVATION_CHANNELS, PRECISIONS, EnvConfig, ModelConfig
from ucmar.masking import active_mask
from ucmar.modules.shared_mlp import SharedAgentMLP
from ucmar.modules.tracing import traced


class ObservationEncoder(TensorDictModuleBase):
    """CNN + MLP encoder of the local view, parameters shared across agents.

    ``kind="cnn"`` (the paper's): ``conv3x3(C -> c) -> ELU -> conv3x3 stride 2 (c -> c) ->
    ELU -> flatten -> Linear -> ELU``. The stride-2 second conv keeps the Linear small
    (``c * ceil(S/2)^2`` inputs), so the encoder stays cheap on CPU for hundreds of agents.
    ``kind="mlp"``: ``flatten -> Linear(C S^2 -> d) -> ELU -> Linear(d -> d) -> ELU``, the
    network of TorchRL's multi-agent PPO recipe, about 10x cheaper (for speed comparisons
    and quick experiments); it is TorchRL's ``MultiAgentMLP`` (``share_params=True``,
    through :class:`~ucmar.modules.shared_mlp.SharedAgentMLP`). The CNN stays a plain
    ``nn.Sequential`` (see docs/architecture.md).

    Compute path of the CNN (``docs/performance.md``): the convolutions run in channels-last
    memory format (oneDNN's native layout on CPU: without it every conv call and its backward
    convert NCHW to a blocked layout and back, about a third of the encoder's time), and
    :meth:`set_compute` can run the net under bf16 autocast (AMX on CPU) and/or through
    ``torch.compile``. The output ``z_obs`` is always float32.

    Inactive agents (finished under ``env.on_target=finish``: padding that every loss term
    masks, never a sender, neighbour or counted agent) are not encoded: their ``z_obs`` is 0
    and only the active agents' views go through the net. Late in training most agent-steps
    of a batch can be padding (55% for a trained ``ucmar`` at a success rate of 0.91,
    ``benchmarks/inactive_agents.py``: an update epoch of that batch took 0.63x the time);
    the active agents' ``z_obs`` are the same numbers. Under ``torch.export`` / ``torch.compile``
    tracing every agent is encoded (no data-dependent shapes).

    Keys:
        in: ``observation`` float ``(*B, N, C, S, S)``, ``active`` bool ``(*B, N)``
        (optional: all agents are encoded without it).
        out: ``z_obs`` float ``(*B, N, d)``.

    Args:
        in_channels: ``C`` (3 for POGEMA: obstacles, agents, goal; 7 with the 4 guidance
            channels of ``env.observation=guided``).
        obs_size: ``S = 2R + 1``.
        d: output size.
        channels: conv channels ``c``.
        kind: ``"cnn"`` or ``"mlp"``.
    """

    def __init__(
        self,
        in_channels: int = OBSERVATION_CHANNELS[EnvConfig.observation],
        obs_size: int = 2 * EnvConfig.obs_radius + 1,
        d: int = ModelConfig.hidden,
        channels: int = ModelConfig.conv_channels,
        kind: str = ModelConfig.encoder,
        *,
        in_keys: Sequence[NestedKey] = (keys.OBSERVATION, keys.ACTIVE),
        out_keys: Sequence[NestedKey] = (keys.Z_OBS,),
    ) -> None:
        super().__init__()
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        self.in_channels = in_channels
        self.obs_size = obs_size
        self.d = d
        if kind not in ENCODERS:
            raise ValueError(f"kind={kind!r} is not valid; expected one of {ENCODERS}")
        self.kind = kind
        self.precision = "fp32"
        self.__dict__["_compiled"] = None  # not a submodule: kept out of state_dict / pickle
        reduced = (obs_size + 1) // 2
        if kind == "cnn":
            self.net = nn.Sequential(  # in-place ELUs: no conv backward reads their input
                nn.Conv2d(in_channels, channels, 3, padding=1),
                nn.ELU(inplace=True),
                nn.Conv2d(channels, channels, 3, stride=2, padding=1),
                nn.ELU(inplace=True),
                nn.Flatten(),
                nn.Linear(channels * reduced * reduced, d),
                nn.ELU(inplace=True),
            ).to(memory_format=torch.channels_last)
        else:
            self.net = nn.Sequential(
                nn.Flatten(),
                SharedAgentMLP(in_channels * obs_size * obs_size, d, depth=1, num_cells=d,
                               activate_last_layer=True),
            )

    def set_compute(self, precision: str = "fp32", compile: bool = False) -> None:
        """Choose how the net runs (the parameters and their values do not change).

        Args:
            precision: ``"fp32"``, or ``"bf16"`` to run the net under bf16 autocast (its
                convolutions and linears in bf16, parameters kept in float32).
            compile: run the net through ``torch.compile`` (dynamic shapes). If compilation
                fails, a warning is issued once and the net runs eagerly.
        """
        if precision not in PRECISIONS:
            raise ValueError(f"precision={precision!r} is not valid; expected one of "
                             f"{PRECISIONS}")
        self.precision = precision
        self.__dict__["_compiled"] = torch.compile(self.net, dynamic=True) if compile else None

    def __getstate__(self):  # a compiled callable does not pickle; the eager net does
        state = self.__dict__.copy()
        state["_compiled"] = None
        return state

    def _run(self, flat: torch.Tensor) -> torch.Tensor:
        compiled = self.__dict__.get("_compiled")
        if compiled is not None:
            try:
                return compiled(flat)
            except Exception as err:  # noqa: BLE001 - any compiler failure falls back to eager
                warnings.warn(f"torch.compile of the observation encoder failed "
                              f"({type(err).__name__}: {str(err).splitlines()[0][:200]}); "
                              "running it eagerly", RuntimeWarning, stacklevel=3)
                self.__dict__["_compiled"] = None
        return self.net(flat)

    def encode(self, observation: torch.Tensor) -> torch.Tensor:
        """``(*B, N, C, S, S)`` -> ``(*B, N, d)`` float32."""
        lead = observation.shape[:-3]
        weight = next(self.net.parameters())
        flat = observation.reshape(-1, *observation.shape[-3:]).to(weight.dtype)
        if self.kind == "cnn":
            flat = flat.contiguous(memory_format=torch.channels_last)
        with torch.autocast(weight.device.type, dtype=torch.bfloat16,
                            enabled=self.precision == "bf16"):
            z = self._run(flat)
        return z.to(weight.dtype).reshape(*lead, -1)

    def encode_active(self, observation: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        """:meth:`encode` of the agents where ``active`` (bool ``(*B, N)``) is True;
        ``z_obs = 0`` for the others. ``(*B, N, C, S, S)`` -> ``(*B, N, d)`` float32."""
        if traced() or bool(active.all()):
            return self.encode(observation)
        weight = next(self.net.parameters())
        z_obs = torch.zeros((*active.shape, self.d), dtype=weight.dtype, device=weight.device)
        if bool(active.any()):
            z_obs[active] = self.encode(observation[active])  # (A, C, S, S) -> (A, d)
        return z_obs

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        observation = tensordict.get(self.in_keys[0])
        if len(self.in_keys) > 1 and tensordict.get(self.in_keys[1], None) is not None:
            active = active_mask(tensordict, self.in_keys[1], observation.shape[:-3])
            z_obs = self.encode_active(observation, active)
        else:
            z_obs = self.encode(observation)
        tensordict.set(self.out_keys[0], z_obs)
        return tensordict
