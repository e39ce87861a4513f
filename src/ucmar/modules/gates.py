"""Communication gates (paper Eq. 19 and 21) and the baselines' gates, with explicit replay.

Every gate writes three ``(*B, N, 1)`` float entries:

- ``gate_prob``: the soft gate ``g_hat`` (student) or the probability of opening (others);
- ``gate``: the hard decision ``g`` in {0, 1}, the one that is counted and penalised;
- ``gate_weight``: what multiplies ``Msg`` in the fusion (Eq. 20/22).

``gate`` and ``gate_weight`` are 0 for inactive agents (an agent off the map does not
communicate), ``gate_prob`` is left as computed (losses mask it with ``active``).

Execution vs training. A gate with ``hard=None`` follows TorchRL's exploration type
(:func:`torchrl.envs.utils.exploration_type`): ``DETERMINISTIC``, ``MODE``, ``MEAN`` and
``MEDIAN`` mean execution (hard); ``RANDOM`` or no exploration type at all mean training
(soft). Collectors run under ``RANDOM`` by default (training); evaluation runs under
``set_exploration_type(ExplorationType.DETERMINISTIC)`` (execution). Note that every TorchRL
``LossModule.forward`` (``UcmarLoss`` and a stock ``ClipPPOLoss`` alike) runs under its
``deterministic_sampling_mode``, ``DETERMINISTIC`` by default, so inside a loss a gate with
``hard=None`` is in execution mode. The student gate's default ``mode="straight_through"``
does not depend on the phase at all (the same weight, the hard ``g`` with a
straight-through gradient, in collection, loss and execution), so the loss evaluates the
policy that acted; its ``mode="soft"`` is the phase-dependent behaviour described here.

Replay. A stochastic gate (:class:`RandomGate`, :class:`IC3NetGate`, a
:class:`StudentGate` with ``mode="sampled"``) stores its draw in the
tensordict (``gate``). On a stored transition it reuses that draw instead of drawing, so any
loss over the actor (a stock ``ClipPPOLoss`` too) recomputes the very forward pass that was
collected. A stored transition is an input that holds the step's outcome,
``("next", "agents", "reward")``, as every collected rollout (and a minibatch of it) does. A
policy input never does: TorchRL's ``step_mdp`` builds it from the previous step's
``"next"`` and drops that key, and so, although it carries the previous step's stale
``gate`` over to the root, no gate replays it.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from ucmar import keys
from ucmar.config import GATE_MODES, CommConfig, ModelConfig
from ucmar.masking import active_mask

_HARD_TYPES = (
    ExplorationType.DETERMINISTIC,
    ExplorationType.MODE,
    ExplorationType.MEAN,
    ExplorationType.MEDIAN,
)
_GATE_KEYS = (keys.GATE_PROB, keys.GATE, keys.GATE_WEIGHT)
_TRANSITION = ("next", *keys.REWARD)  # present in a stored transition only


@contextmanager
def hard_gates(gate) -> Iterator[None]:
    """Within this block, ``gate`` (if it has a ``hard`` switch, as the student and IC3Net
    gates do) runs in execution mode (Eq. 21-22), and a student gate with an
    ``execution_threshold`` thresholds at it; its settings come back on exit. A gate
    without the switch, or ``None``, is left alone. Every execution path (held-out
    evaluation, the exported ``policy.pt`` and ``policy.pt2``) runs inside this block."""
    if gate is None or not hasattr(gate, "hard"):
        yield
        return
    previous_hard, previous_threshold = gate.hard, getattr(gate, "threshold", None)
    gate.hard = True
    if getattr(gate, "execution_threshold", None) is not None:
        gate.threshold = gate.execution_threshold
    try:
        yield
    finally:
        gate.hard = previous_hard
        if previous_threshold is not None:
            gate.threshold = previous_threshold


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

def replayed(tensordict: TensorDictBase, stored_key: NestedKey, transition_key: NestedKey,
             draw) -> torch.Tensor:
    """The draw stored under ``stored_key`` on a stored transition (``transition_key``
    present), else ``draw()`` (see the module docstring)."""
    stored = tensordict.get(stored_key, None)
    if stored is not None and tensordict.get(transition_key, None) is not None:
        return stored  # no draw: the random stream is untouched
    return draw()


class _StochasticGate(_Gate):
    """A gate that draws, and replays the stored draw of a stored transition (see the module
    docstring). ``in_keys`` are ``(z_obs, active, transition)``: ``transition``, by default
    ``("next", "agents", "reward")``, marks a stored transition."""

    def _replayed(self, tensordict: TensorDictBase, draw) -> torch.Tensor:
        """The stored ``gate`` on a stored transition, else ``draw()``."""
        return replayed(tensordict, self.out_keys[1], self.in_keys[2], draw)


class StudentGate(_Gate):
    """The teacher-supervised student gate ``g_hat = sigmoid(G_phi(z_obs))`` (Eq. 19, 21).

    ``G_phi`` is an MLP of the agent's own ``z_obs`` only (decentralised: agent i's gate
    never depends on another agent). ``gate = g = 1[g_hat > tau_g]`` (Eq. 21) always. What
    multiplies ``Msg`` (``gate_weight``) depends on ``mode``:

    - ``"straight_through"`` (default): ``w = g + (g_hat - sg(g_hat))`` in training *and*
      execution. Its value is exactly ``g`` (``g_hat - sg(g_hat)`` is exactly 0), so the
      policy is trained with the weight it executes (Eq. 22 in both phases, the loss's
      ``DETERMINISTIC`` pass and the collector's ``RANDOM`` pass agree, the PPO ratio is 1
      on the rollout's own data), while ``dw/dg_hat = 1`` lets the policy gradient reach
      ``G_phi`` (the straight-through estimator). ``hard`` changes nothing in this mode.
    - ``"soft"``: ``w = g_hat`` in training (Eq. 20, gradients reach ``G_phi``) and
      ``w = g`` in execution (Eq. 22); see the module docstring for how ``hard=None`` is
      resolved. Inside a TorchRL loss (``DETERMINISTIC``) the weight is then ``g`` while
      the rollout used ``g_hat``: the behaviour before the fix, kept as an option.
    - ``"sampled"`` (beyond the paper): ``g ~ Bernoulli(g_hat)`` in training and execution
      alike (as :class:`RandomGate` draws, with the student's probability), replayed on a
      stored transition, and the straight-through weight ``w = g + (g_hat - sg(g_hat))``.
      A thresholded gate keeps an agent's gate shut for as long as its own view looks the
      same (closed runs measured about twice a coin's at the same rate); a sampled one
      opens where ``g_hat`` is high and still now and then where it is middling. ``hard``
      changes nothing in this mode.

    Exploration (``explore = eps > 0``, beyond the paper). A gate trained only on what its
    teacher says can lock itself shut: where it is closed the policy never learns to read
    messages, so the teacher's counterfactual ``dH`` there stays small and keeps it closed.
    With ``eps`` the collector (training, ``RANDOM``) also opens each closed gate with
    probability ``eps``: ``gate = max(g, e)``, ``e ~ Bernoulli(eps)`` per agent-step, stored
    as ``gate_explore`` and replayed on a stored transition (as :class:`RandomGate` replays
    its draw), so the loss recomputes the forward that acted. The weight is then
    ``max(g, e) + (g_hat - sg(g_hat))``. In execution ``e = 0``: the hard gate alone.

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``active`` bool ``(*B, N)`` (optional); with
        ``explore``, ``("next", "agents", "reward")`` and ``gate_explore`` (replay); with
        ``mode="sampled"``, ``("next", "agents", "reward")`` and ``gate`` (replay).
        out: ``gate_prob``, ``gate``, ``gate_weight``, each ``(*B, N, 1)``; with ``explore``
        also ``gate_explore`` ``(*B, N, 1)``.

    Args:
        d: size of ``z_obs``.
        hidden: hidden width of ``G_phi``.
        threshold: ``tau_g`` of Eq. 21 (unused by ``mode="sampled"``).
        hard: True for execution, False for training, None to follow the exploration type
            (``mode="soft"`` only).
        detach_input: read ``z_obs`` without gradient (default), so that the gate loss (and
            the policy gradient through the gate weight) train ``G_phi`` only, not the
            encoder. With ``False`` the teacher's near-coin-flip targets early in training
            reach the shared encoder and slowed learning badly (docs/results.md).
        mode: ``"straight_through"``, ``"soft"`` or ``"sampled"``
            (:data:`ucmar.config.GATE_MODES`).
        explore: ``eps``, the probability that collection opens a closed gate (above);
            0 (default): the paper's gate.
        execution_threshold: the threshold inside :func:`hard_gates` (held-out
            evaluation, exports) in place of ``threshold`` (beyond the paper: an operating
            point on the gate's cost-utility curve); None (default): ``threshold``, so
            execution repeats training. Collection and the loss never use it.
    """

    def __init__(
        self,
        d: int = ModelConfig.hidden,
        hidden: int = ModelConfig.hidden,
        threshold: float = CommConfig.tau_g,
        hard: bool | None = None,
        detach_input: bool = CommConfig.gate_detach,
        mode: str = CommConfig.gate_mode,
        explore: float = CommConfig.gate_explore,
        execution_threshold: float | None = CommConfig.tau_exec,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS, keys.ACTIVE, _TRANSITION),
        out_keys: Sequence[NestedKey] = (*_GATE_KEYS, keys.GATE_EXPLORE),
    ) -> None:
        if not 0.0 <= explore <= 1.0:
            raise ValueError(f"explore must lie in [0, 1], got explore={explore!r}")
        # without a draw the paper's keys only: no replay key read, no extra output
        in_keys, out_keys = list(in_keys), list(out_keys)
        if explore == 0.0:
            out_keys = out_keys[:3]
            if mode != "sampled":
                in_keys = in_keys[:2]
        super().__init__(in_keys, out_keys)
        self.explore = float(explore)
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must lie in [0, 1], got threshold={threshold!r}")
        if mode not in GATE_MODES:
            raise ValueError(f"mode={mode!r} is not valid; expected one of {list(GATE_MODES)}")
        self.mode = mode
        self.net = nn.Sequential(nn.Linear(d, hidden), nn.ELU(), nn.Linear(hidden, 1))
        self.threshold = float(threshold)
        if execution_threshold is not None and not 0.0 <= execution_threshold <= 1.0:
            raise ValueError("execution_threshold must lie in [0, 1] or be None, got "
                             f"execution_threshold={execution_threshold!r}")
        self.execution_threshold = (None if execution_threshold is None
                                    else float(execution_threshold))
        self.hard = hard
        self.detach_input = detach_input

    def prob(self, z_obs: torch.Tensor) -> torch.Tensor:
        """``g_hat`` ``(*B, N, 1)`` from ``z_obs`` ``(*B, N, d)``."""
        return torch.sigmoid(self.net(z_obs.detach() if self.detach_input else z_obs))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z = tensordict.get(self.in_keys[0])
        prob = self.prob(z)
        if self.mode == "sampled":
            gate = replayed(tensordict, self.out_keys[1], self.in_keys[2],
                            lambda: torch.bernoulli(prob.detach()))
        else:
            gate = (prob > self.threshold).to(prob.dtype)
        active = self._active(tensordict, z)
        if self.explore > 0.0:
            opened = self.exploration(tensordict, prob)
            tensordict.set(self.out_keys[3], opened * active)
            gate = torch.maximum(gate, opened)
        return self._write(tensordict, prob, gate, self.weight(prob, gate), active)

    def exploration(self, tensordict: TensorDictBase, prob: torch.Tensor) -> torch.Tensor:
        """``e`` ``(*B, N, 1)``: the stored draw on a stored transition, a fresh
        ``Bernoulli(explore)`` draw in training, zeros in execution."""
        def draw() -> torch.Tensor:
            if execution_mode(self.hard):
                return torch.zeros_like(prob)
            return torch.bernoulli(torch.full_like(prob, self.explore))

        return replayed(tensordict, self.out_keys[3], self.in_keys[2], draw)

    def weight(self, prob: torch.Tensor, gate: torch.Tensor) -> torch.Tensor:
        """``gate_weight`` from ``g_hat`` and ``g`` (see the class docstring)."""
        if self.mode in ("straight_through", "sampled"):
            return gate + (prob - prob.detach())  # value g exactly, gradient d g_hat
        return gate if execution_mode(self.hard) else prob


class ConstantGate(_Gate):
    """A gate fixed at 0 (no communication, MAPPO) or 1 (always on, nearest, TarMAC).

    Keys:
        in: ``z_obs`` ``(*B, N, d)`` (for its shape), ``active`` bool ``(*B, N)`` (optional).
        out: ``gate_prob``, ``gate``, ``gate_weight``, each ``(*B, N, 1)``, all equal to
        ``value`` for active agents.
    """

    def __init__(
        self,
        value: float = CommConfig.gate_value,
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


class RandomGate(_StochasticGate):
    """A Bernoulli(p) gate, independent per agent and step (the random(p) baseline).

    Samples in training and execution alike (the baseline communicates at rate p). A stored
    transition gets its stored ``gate`` back.

    Keys:
        in: ``z_obs`` ``(*B, N, d)`` (for its shape), ``active`` bool ``(*B, N)``
        (optional), ``("next", "agents", "reward")`` and ``gate`` (replay, when present).
        out: ``gate_prob`` (= p), ``gate`` (the sample), ``gate_weight`` (= gate), each
        ``(*B, N, 1)``.
    """

    def __init__(
        self,
        p: float = CommConfig.gate_p,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS, keys.ACTIVE, _TRANSITION),
        out_keys: Sequence[NestedKey] = _GATE_KEYS,
    ) -> None:
        super().__init__(in_keys, out_keys)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must lie in [0, 1], got p={p!r}")
        self.p = float(p)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z = tensordict.get(self.in_keys[0])
        prob = torch.full((*z.shape[:-1], 1), self.p, dtype=z.dtype, device=z.device)
        gate = self._replayed(tensordict, lambda: torch.bernoulli(prob))
        return self._write(tensordict, prob, gate, gate, self._active(tensordict, z))


class IC3NetGate(_StochasticGate):
    """IC3Net's binary communication action: a Bernoulli head on the agent's own state.

    ``p = sigmoid(w . x + b)`` with ``x`` = ``z_obs`` (or the recurrent ``hidden``, pass it
    as the first in_key). The gate is sampled in training and is the mode ``1[p > 0.5]`` in
    execution (``hard`` as in :class:`StudentGate`). ``gate_log_prob = log P(gate)`` is
    written for the PPO loss to add to the action's log-prob (the gate is trained by the task
    reward through the policy gradient only). On a stored transition the stored gate is reused and its log-prob recomputed with the current parameters,
    so gradients flow. Inactive agents have gate 0 and log-prob 0 (no decision).

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``active`` bool ``(*B, N)`` (optional),
        ``("next", "agents", "reward")`` and ``gate`` (replay, when present).
        out: ``gate_prob`` (= p), ``gate``, ``gate_weight`` (= gate), each ``(*B, N, 1)``;
        ``gate_log_prob`` ``(*B, N)``.
    """

    def __init__(
        self,
        d: int = ModelConfig.hidden,
        hard: bool | None = None,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS, keys.ACTIVE, _TRANSITION),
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

        def decide() -> torch.Tensor:
            if execution_mode(self.hard):
                return (logit > 0).to(z.dtype)
            return torch.bernoulli(prob.detach())

        gate = self._replayed(tensordict, decide).detach() * active
        tensordict.set(self.out_keys[3], (self.log_prob(logit, gate) * active).squeeze(-1))
        return self._write(tensordict, prob, gate, gate, active)
