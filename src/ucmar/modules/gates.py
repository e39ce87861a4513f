"""Communication gates (paper Eq. 19 and 21) and the baselines' gates, plus stochastic replay.

Every gate writes three ``(*B, N, 1)`` float entries:

- ``gate_prob``: the soft gate ``g_hat`` (student) or the probability of opening (others);
- ``gate``: the hard decision ``g`` in {0, 1}, the one that is counted and penalised;
- ``gate_weight``: what multiplies ``Msg`` in the fusion (Eq. 20/22).

``gate`` and ``gate_weight`` are 0 for inactive agents (an agent off the map does not
communicate), ``gate_prob`` is left as computed (losses mask it with ``active``).

Execution vs training. A gate with ``hard=None`` follows TorchRL's exploration type
(:func:`torchrl.envs.utils.exploration_type`): ``DETERMINISTIC``, ``MODE``, ``MEAN`` and
``MEDIAN`` mean execution (hard); ``RANDOM`` or no exploration type at all mean training
(soft). In torchrl 0.15 ``exploration_type()`` returns ``None`` outside any
``set_exploration_type`` block, so a bare forward (as in a PPO loss) is a training forward;
collectors run under ``RANDOM`` by default (training); evaluation should run under
``set_exploration_type(ExplorationType.DETERMINISTIC)`` (execution).

Replay. Stochastic gates (:class:`RandomGate`, :class:`IC3NetGate`) sample a fresh gate on
every call, except inside :func:`replay_stochastic`, where they reuse the ``gate`` already
in the tensordict (the one stored in the rollout) so the loss recomputes the very forward
pass that was collected. Replay is explicit and not "the key is present", because TorchRL's
``step_mdp`` carries the previous step's entries over into the next step's input.
"""

from __future__ import annotations

import threading
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from ucmar import keys
from ucmar.modules.neighbours import active_mask

_HARD_TYPES = (
    ExplorationType.DETERMINISTIC,
    ExplorationType.MODE,
    ExplorationType.MEAN,
    ExplorationType.MEDIAN,
)
_GATE_KEYS = (keys.GATE_PROB, keys.GATE, keys.GATE_WEIGHT)
_state = threading.local()


@contextmanager
def replay_stochastic(enabled: bool = True) -> Iterator[None]:
    """Within this block, stochastic gates reuse the ``gate`` stored in their input.

    Thread-local: a thread started inside the block does not inherit it. Nestable; the
    previous setting comes back on exit.

    Examples:
        >>> with replay_stochastic():
        ...     dist = actor.get_dist(batch)  # the rollout's gates, the current parameters
    """
    previous = replay_enabled()
    _state.replay = bool(enabled)
    try:
        yield
    finally:
        _state.replay = previous


def replay_enabled() -> bool:
    """Whether :func:`replay_stochastic` is active in this thread."""
    return getattr(_state, "replay", False)


@contextmanager
def hard_gates(gate) -> Iterator[None]:
    """Within this block, ``gate`` (if it has a ``hard`` switch, as the student and IC3Net
    gates do) runs in execution mode (Eq. 21-22); its setting comes back on exit. A gate
    without the switch, or ``None``, is left alone."""
    if gate is None or not hasattr(gate, "hard"):
        yield
        return
    previous = gate.hard
    gate.hard = True
    try:
        yield
    finally:
        gate.hard = previous


def execution_mode(hard: bool | None) -> bool:
    """Resolve a gate's ``hard`` attribute: an explicit bool wins, None follows the
    exploration type (deterministic/mode/mean/median -> True; random or unset -> False)."""
    if hard is not None:
        return bool(hard)
    current = exploration_type()
    return current is not None and current in _HARD_TYPES


class _Gate(TensorDictModuleBase):
    """Shared key handling: in ``(z_obs, active)``, out ``(gate_prob, gate, gate_weight)``."""

    def __init__(self, in_keys: Sequence[NestedKey], out_keys: Sequence[NestedKey]) -> None:
        super().__init__()
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)

    def _active(self, tensordict: TensorDictBase, z: torch.Tensor) -> torch.Tensor:
        """Float ``(*B, N, 1)`` active mask."""
        return active_mask(tensordict, self.in_keys[1], z.shape[:-1]).unsqueeze(-1).to(z.dtype)

    def _write(self, tensordict, prob, gate, weight, active) -> TensorDictBase:
        tensordict.set(self.out_keys[0], prob)
        tensordict.set(self.out_keys[1], gate * active)
        tensordict.set(self.out_keys[2], weight * active)
        return tensordict

    def _stored_gate(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        """The gate to replay, or None when not replaying."""
        if not replay_enabled():
            return None
        stored = tensordict.get(self.out_keys[1], None)
        if stored is None:
            warnings.warn(
                f"{type(self).__name__}: replay_stochastic() is on but {self.out_keys[1]} is "
                "not in the input; sampling a fresh gate",
                stacklevel=3,
            )
        return stored


class StudentGate(_Gate):
    """The teacher-supervised student gate ``g_hat = sigmoid(G_phi(z_obs))`` (Eq. 19, 21).

    ``G_phi`` is an MLP of the agent's own ``z_obs`` only (decentralised: agent i's gate
    never depends on another agent). ``gate = 1[g_hat > threshold]`` (Eq. 21) always;
    ``gate_weight = g_hat`` in training (soft, Eq. 20, gradients reach ``G_phi``) and
    ``= gate`` in execution (hard, Eq. 22). See the module docstring for how ``hard=None``
    is resolved.

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``active`` bool ``(*B, N)`` (optional).
        out: ``gate_prob``, ``gate``, ``gate_weight``, each ``(*B, N, 1)``.

    Args:
        d: size of ``z_obs``.
        hidden: hidden width of ``G_phi``.
        threshold: ``tau_g`` of Eq. 21.
        hard: True for execution, False for training, None to follow the exploration type.
        detach_input: read ``z_obs`` without gradient (default), so that the gate loss (and
            the policy gradient through the soft gate) train ``G_phi`` only, not the
            encoder. With ``False`` the teacher's near-coin-flip targets early in training
            reach the shared encoder and slowed learning badly (docs/results.md).
    """

    def __init__(
        self,
        d: int = 64,
        hidden: int = 64,
        threshold: float = 0.5,
        hard: bool | None = None,
        detach_input: bool = True,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS, keys.ACTIVE),
        out_keys: Sequence[NestedKey] = _GATE_KEYS,
    ) -> None:
        super().__init__(in_keys, out_keys)
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must lie in [0, 1], got threshold={threshold!r}")
        self.net = nn.Sequential(nn.Linear(d, hidden), nn.ELU(), nn.Linear(hidden, 1))
        self.threshold = float(threshold)
        self.hard = hard
        self.detach_input = detach_input

    def prob(self, z_obs: torch.Tensor) -> torch.Tensor:
        """``g_hat`` ``(*B, N, 1)`` from ``z_obs`` ``(*B, N, d)``."""
        return torch.sigmoid(self.net(z_obs.detach() if self.detach_input else z_obs))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z = tensordict.get(self.in_keys[0])
        prob = self.prob(z)
        gate = (prob > self.threshold).to(prob.dtype)
        weight = gate if execution_mode(self.hard) else prob
        return self._write(tensordict, prob, gate, weight, self._active(tensordict, z))


class ConstantGate(_Gate):
    """A gate fixed at 0 (no communication, MAPPO) or 1 (always on, nearest, TarMAC).

    Keys:
        in: ``z_obs`` ``(*B, N, d)`` (for its shape), ``active`` bool ``(*B, N)`` (optional).
        out: ``gate_prob``, ``gate``, ``gate_weight``, each ``(*B, N, 1)``, all equal to
        ``value`` for active agents.
    """

    def __init__(
        self,
        value: float = 1.0,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS, keys.ACTIVE),
        out_keys: Sequence[NestedKey] = _GATE_KEYS,
    ) -> None:
        super().__init__(in_keys, out_keys)
        if value not in (0, 1):
            raise ValueError(f"value must be 0 or 1, got value={value!r}")
        self.value = float(value)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z = tensordict.get(self.in_keys[0])
        prob = torch.full((*z.shape[:-1], 1), self.value, dtype=z.dtype, device=z.device)
        return self._write(tensordict, prob, prob, prob, self._active(tensordict, z))


class RandomGate(_Gate):
    """A Bernoulli(p) gate, independent per agent and step (the random(p) baseline).

    Samples in training and execution alike (the baseline communicates at rate p). Inside
    :func:`replay_stochastic` it reuses the ``gate`` found in the input.

    Keys:
        in: ``z_obs`` ``(*B, N, d)`` (for its shape), ``active`` bool ``(*B, N)``
        (optional), and ``gate`` when replaying.
        out: ``gate_prob`` (= p), ``gate`` (the sample), ``gate_weight`` (= gate), each
        ``(*B, N, 1)``.
    """

    def __init__(
        self,
        p: float = 0.5,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS, keys.ACTIVE),
        out_keys: Sequence[NestedKey] = _GATE_KEYS,
    ) -> None:
        super().__init__(in_keys, out_keys)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must lie in [0, 1], got p={p!r}")
        self.p = float(p)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z = tensordict.get(self.in_keys[0])
        prob = torch.full((*z.shape[:-1], 1), self.p, dtype=z.dtype, device=z.device)
        gate = self._stored_gate(tensordict)
        if gate is None:
            gate = torch.bernoulli(prob)
        return self._write(tensordict, prob, gate, gate, self._active(tensordict, z))


class IC3NetGate(_Gate):
    """IC3Net's binary communication action: a Bernoulli head on the agent's own state.

    ``p = sigmoid(w . x + b)`` with ``x`` = ``z_obs`` (or the recurrent ``hidden``, pass it
    as the first in_key). The gate is sampled in training and is the mode ``1[p > 0.5]`` in
    execution (``hard`` as in :class:`StudentGate`). ``gate_log_prob = log P(gate)`` is
    written for the PPO loss to add to the action's log-prob (the gate is trained by the task
    reward through the policy gradient only). Inside :func:`replay_stochastic` the stored
    gate is reused and its log-prob recomputed with the current parameters, so gradients
    flow. Inactive agents have gate 0 and log-prob 0 (no decision).

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``active`` bool ``(*B, N)`` (optional), and ``gate``
        when replaying.
        out: ``gate_prob`` (= p), ``gate``, ``gate_weight`` (= gate), each ``(*B, N, 1)``;
        ``gate_log_prob`` ``(*B, N)``.
    """

    def __init__(
        self,
        d: int = 64,
        hard: bool | None = None,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS, keys.ACTIVE),
        out_keys: Sequence[NestedKey] = (*_GATE_KEYS, keys.GATE_LOG_PROB),
    ) -> None:
        super().__init__(in_keys, out_keys)
        self.logit = nn.Linear(d, 1)
        self.hard = hard

    def log_prob(self, logit: torch.Tensor, gate: torch.Tensor) -> torch.Tensor:
        """Bernoulli log-prob of ``gate`` under ``logit``, both ``(*B, N, 1)``."""
        return gate * nn.functional.logsigmoid(logit) + (1 - gate) * nn.functional.logsigmoid(
            -logit
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z = tensordict.get(self.in_keys[0])
        logit = self.logit(z)
        prob = torch.sigmoid(logit)
        active = self._active(tensordict, z)
        gate = self._stored_gate(tensordict)
        if gate is None:
            if execution_mode(self.hard):
                gate = (logit > 0).to(z.dtype)
            else:
                gate = torch.bernoulli(prob.detach())
        gate = gate.detach() * active
        tensordict.set(self.out_keys[3], (self.log_prob(logit, gate) * active).squeeze(-1))
        return self._write(tensordict, prob, gate, gate, active)
