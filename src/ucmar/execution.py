"""The actor as it runs at execution (paper Section 5.8), assembled in one place.

An :class:`Execution` holds a policy's actor and the pieces execution touches (the gate to
harden, the recurrent core whose state the env must prime, the head whose logits a
sampling temperature divides) and the options of one execution: ``greedy`` (the actions'
mode, :func:`action_exploration`), ``temperature``, a :class:`GateOverride` and a
``shield`` (one of ``config.SHIELDS``: ``pibt`` rewrites the actor's actions into a
conflict-free joint step, ``pibt_local`` each agent's action by that step over its view,
``pibt_swap`` and ``pibt_local_swap`` the same with PIBT's swap operation,
:class:`~ucmar.modules.shield.CollisionShield`). Every path
that runs or saves the actor outside training goes through it: held-out evaluation
(:mod:`ucmar.evaluation`), POGEMA-benchmark files (:mod:`ucmar.integrations.benchmark`),
the animated episode (:mod:`ucmar.integrations.run_outputs`), the exported ``policy.pt`` and
``policy.pt2``, the failure analysis and the gate control (:mod:`ucmar.analysis`)::

    execution = Execution.of(policy, greedy=False, temperature=1.0)
    env = execution.env(env)                 # + the recurrent core's transforms
    with execution.running(seed=0) as actor:  # the actor, executing
        rollout = env.rollout(steps, actor)

:meth:`Execution.running` enters, in this order: ``torch.random.fork_rng`` (the caller's
RNG comes back on exit) and ``torch.manual_seed(seed)`` when a seed is given,
``torch.no_grad``, :func:`~ucmar.modules.gates.hard_gates` (the student gate thresholded at
its execution threshold, Eq. 21-22), :func:`~ucmar.modules.heads.sampling_temperature`,
``set_exploration_type`` (``DETERMINISTIC`` for greedy actions, ``RANDOM`` for sampled
ones) and the gate override; with a shield it yields the actor followed by a fresh
:class:`~ucmar.modules.shield.CollisionShield` (a ``TensorDictSequential``).

Gate override (:class:`GateOverride`): what the fused gate is, everything else unchanged.

- ``own``: the policy's own gate (the default: no change at all).
- ``bernoulli`` at rate ``p``: ``g ~ Bernoulli(p)`` independently per agent-step, drawn
  from a ``torch.Generator`` of its own seeded with ``seed`` at each :meth:`running`, so the
  env's and the actions' random streams are exactly those of ``own``.
- ``open``: ``g = 1`` for every active agent.
- ``near`` at distance ``d``: ``g = 1`` where another active agent stands within ``d``
  cells, else 0; ``metric`` is the selector's (``chebyshev``, the shape of the agent's
  square view, by default; ``manhattan``; ``euclidean``), and ``d`` at most the view's
  radius keeps the rule one the agent could compute from its own observation. A
  hand-written proximity rule, not a learned gate: the gate control tests it against a
  coin at its own rate, which says whether *where* agents meet is what decides when a
  message matters (beyond the paper).

The override runs after the policy's own gate (a forward hook on the gate module), so that
gate still computes and draws what it draws under ``own`` (a sampled gate consumes the
global RNG as before), and then ``gate`` and ``gate_weight`` (what multiplies ``Msg`` in the
fusion, Eq. 20/22) are replaced by ``g * active``, ``gate_prob`` by ``p`` (1 for ``open``).
The messenger and the fusion, which run after the gate, read the replaced values; for
IC3Net the gate is the agent's decision to send (its aggregator masks senders with it), for
the student gate the decision to fuse. ``bernoulli`` with ``p = 1`` is ``open`` exactly and
with ``p = 0`` closes every gate (``Fuse(z, 0) = z``: no message reaches any agent).
``gate_prob`` becomes ``p`` (1 for ``open``; the rule's own 0 or 1 for ``near``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, replace

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.config import DISTANCES, LOCAL_SHIELDS, SHIELDS, SWAP_SHIELDS, EvalConfig
from ucmar.envs.factory import with_policy_transforms
from ucmar.masking import active_mask
from ucmar.modules.gates import hard_gates
from ucmar.modules.heads import sampling_temperature
from ucmar.modules.neighbours import someone_within
from ucmar.modules.shield import CollisionShield

GATE_OVERRIDES = ("own", "bernoulli", "open", "near")


def action_exploration(greedy: bool) -> ExplorationType:
    """TorchRL's exploration type of an execution: ``DETERMINISTIC`` (the policy's mode)
    for greedy actions, ``RANDOM`` (sampled) otherwise."""
    return ExplorationType.DETERMINISTIC if greedy else ExplorationType.RANDOM


@dataclass(frozen=True)
class GateOverride:
    """The executed gate: ``mode`` one of :data:`GATE_OVERRIDES` (see the module
    docstring); ``p`` the Bernoulli rate (``bernoulli`` only, in [0, 1]); ``seed`` the seed
    of the Bernoulli draws' own generator; ``distance`` the cells of ``near`` (an integer
    >= 1) and ``metric`` its distance (one of ``config.DISTANCES``), ``near`` only."""

    mode: str = "own"
    p: float | None = None
    seed: int = 0
    distance: int | None = None
    metric: str = "chebyshev"

    def __post_init__(self) -> None:
        if self.mode not in GATE_OVERRIDES:
            raise ValueError(f"gate override {self.mode!r} is not valid; expected one of "
                             f"{list(GATE_OVERRIDES)}")
        if self.mode == "bernoulli":
            p = self.p
            if isinstance(p, bool) or not isinstance(p, int | float) or not 0.0 <= p <= 1.0:
                raise ValueError(f"the bernoulli gate's rate p={p!r} is not valid; expected a "
                                 "number in [0, 1]")
            object.__setattr__(self, "p", float(p))
        elif self.p is not None:
            raise ValueError(f"gate override {self.mode!r} takes no rate, got p={self.p!r} "
                             "(only 'bernoulli' has one)")
        d = self.distance
        if self.mode == "near":
            if isinstance(d, bool) or not isinstance(d, int) or d < 1:
                raise ValueError(f"the near gate's distance={d!r} is not valid; expected an "
                                 "integer >= 1 (cells)")
            if self.metric not in DISTANCES:
                raise ValueError(f"the near gate's metric={self.metric!r} is not valid; "
                                 f"expected one of {list(DISTANCES)}")
        elif d is not None:
            raise ValueError(f"gate override {self.mode!r} takes no distance, got "
                             f"distance={d!r} (only 'near' has one)")

    @classmethod
    def bernoulli(cls, p: float, seed: int = 0) -> GateOverride:
        return cls("bernoulli", p, seed)

    @classmethod
    def near(cls, distance: int, metric: str = "chebyshev") -> GateOverride:
        return cls("near", distance=distance, metric=metric)

    @property
    def label(self) -> str:
        """``own``, ``bernoulli(p=0.312)``, ``open``, ``near(d=2)`` (Chebyshev) or
        ``near(d=1, manhattan)``."""
        if self.mode == "bernoulli":
            return f"bernoulli(p={self.p:.3g})"
        if self.mode == "near":
            metric = "" if self.metric == "chebyshev" else f", {self.metric}"
            return f"near(d={self.distance}{metric})"
        return self.mode


OWN_GATE = GateOverride()
OPEN_GATE = GateOverride("open")


class _OverrideHook:
    """Forward hook of a gate module: rewrites its ``(*B, N, 1)`` outputs ``gate``,
    ``gate_weight`` (``g * active``) and ``gate_prob`` (``p``) by ``override``."""

    def __init__(self, override: GateOverride):
        self.override = override
        self.generators: dict[torch.device, torch.Generator] = {}

    def _generator(self, device: torch.device) -> torch.Generator:
        if device not in self.generators:
            self.generators[device] = torch.Generator(device=device).manual_seed(
                self.override.seed)
        return self.generators[device]

    def __call__(self, module, args, output: TensorDictBase) -> TensorDictBase:
        own = output.get(keys.GATE)  # (*B, N, 1)
        mode = self.override.mode
        active = active_mask(output, keys.ACTIVE, own.shape[:-1])
        if mode == "near":
            prob = someone_within(output.get(keys.POSITION), active, self.override.distance,
                                 self.override.metric).unsqueeze(-1).to(own.dtype)
        else:
            prob = torch.full_like(own, 1.0 if mode == "open" else self.override.p)
        if mode == "bernoulli":
            gate = torch.bernoulli(prob, generator=self._generator(own.device))
        else:
            gate = prob
        active = active.unsqueeze(-1).to(own.dtype)
        output.set(keys.GATE_PROB, prob)
        output.set(keys.GATE, gate * active)
        output.set(keys.GATE_WEIGHT, gate * active)
        return output


@dataclass(frozen=True)
class Execution:
    """A policy as it runs at execution (see the module docstring).

    Attributes:
        actor: the TensorDict module that acts (writes ``("agents", "action")``): a
            policy's ``ProbabilisticActor``, or a reference policy.
        gate: the gate module inside ``actor`` (hardened while running; the override's hook
            sits on it), or None.
        core: the recurrent core, whose state :meth:`env` primes, or None.
        head: the policy head, whose logits ``temperature`` divides while sampling, or None.
        greedy: the actions' mode (``DETERMINISTIC``) rather than samples (``RANDOM``).
        temperature: actions sampled from ``softmax(logits / temperature)``, > 0.
        gate_override: the executed gate (:class:`GateOverride`); not ``own`` needs a gate.
        shield: one of ``config.SHIELDS``; ``pibt`` and ``pibt_local`` rewrite the actions
            (the module docstring).
    """

    actor: object
    gate: object = None
    core: object = None
    head: object = None
    greedy: bool = False
    temperature: float = 1.0
    gate_override: GateOverride = OWN_GATE
    shield: str = EvalConfig.shield

    def __post_init__(self) -> None:
        if self.shield not in SHIELDS:
            raise ValueError(f"shield={self.shield!r} is not valid; expected one of "
                             f"{list(SHIELDS)}")
        t = self.temperature
        if isinstance(t, bool) or not isinstance(t, int | float) or not t > 0:
            raise ValueError(f"temperature={t!r} is not valid; expected a number > 0")
        if not isinstance(self.gate_override, GateOverride):
            raise TypeError(f"gate_override must be a GateOverride, got "
                            f"{type(self.gate_override).__name__}")
        if self.gate_override.mode != "own" and self.gate is None:
            raise ValueError(f"gate override {self.gate_override.mode!r} needs a policy with "
                             "a gate; this one has none")

    @classmethod
    def of(cls, policy, **options) -> Execution:
        """The execution of ``policy``, a :class:`~ucmar.modules.Policy` or its
        :class:`~ucmar.modules.actor.ActorParts`; ``options``: the other fields."""
        parts = getattr(policy, "parts", policy)
        return cls(parts.actor, gate=parts.gate, core=parts.core, head=parts.head, **options)

    def with_options(self, **changes) -> Execution:
        """The same policy with other options (``greedy``, ``temperature``,
        ``gate_override``, ``shield``)."""
        return replace(self, **changes)

    @property
    def exploration_type(self) -> ExplorationType:
        return action_exploration(self.greedy)

    def env(self, env):
        """``env`` with the transforms the recurrent core needs
        (:func:`~ucmar.envs.factory.with_policy_transforms`); ``env`` itself without one."""
        return with_policy_transforms(env, self.core)

    @contextmanager
    def running(self, seed: int | None = None) -> Iterator[object]:
        """Within this block the actor (yielded) executes; every setting comes back on
        exit, the global RNG included. ``seed``: ``torch.manual_seed(seed)`` on entry (the
        RNG is forked whether or not a seed is given)."""
        with ExitStack() as stack:
            stack.enter_context(torch.random.fork_rng())
            if seed is not None:
                torch.manual_seed(seed)
            stack.enter_context(torch.no_grad())
            stack.enter_context(hard_gates(self.gate))
            stack.enter_context(sampling_temperature(self.head, self.temperature))
            stack.enter_context(set_exploration_type(self.exploration_type))
            if self.gate_override.mode != "own":
                handle = self.gate.register_forward_hook(_OverrideHook(self.gate_override))
                stack.callback(handle.remove)
            if self.shield != "none":
                yield TensorDictSequential(self.actor, CollisionShield(
                    local=self.shield in LOCAL_SHIELDS, swap=self.shield in SWAP_SHIELDS))
            else:
                yield self.actor
