"""The collision shield at execution as a TensorDict module (``eval.shield=pibt``,
``pibt_local`` and their ``_swap`` forms)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from ucmar import keys
from ucmar.envs.collision_shield import ShieldPriorities, shield_step
from ucmar.envs.guidance import GUIDANCE_SLICE

OBSTACLE_CHANNEL = 0  # the walls channel of every observation (ucmar.envs.pogema)


class CollisionShield(TensorDictModuleBase):
    """Rewrites the actor's actions into a joint step with no vertex and no swap conflict:
    CS-PIBT (:mod:`ucmar.envs.collision_shield`), each agent's actions ranked by its policy
    (the chosen action first, then by logit), PIBT's priorities carried from step to step.

    Beyond the paper: the shield runs after the actor; the actor, its gate and its
    messages are unchanged. By default it is one step over every agent of an instance at
    once (centralised at execution, ``pibt``). With ``local=True`` each agent keeps its own
    action of that step over the agents in its view only
    (:func:`~ucmar.envs.collision_shield.local_shield_actions`; ``pibt_local``,
    decentralised). With ``swap=True`` (``pibt_swap``, ``pibt_local_swap``) PIBT's step
    has its swap operation, read from the views' guidance channels
    (:mod:`ucmar.envs.shield_swap`; the observation must be ``guided`` or one built on it).
    Its state, the priorities, restarts where ``step_count`` is 0 (an episode's first
    step); :meth:`reset` forgets it.

    Keys:
        in: ``action`` ``(*B, N)``, ``logits`` ``(*B, N, 5)``, ``position`` and ``goal``
            ``(*B, N, 2)``, ``active`` ``(*B, N)``, ``observation`` ``(*B, N, C, S, S)``
            (its walls channel around the agent; with ``swap``, the guidance channels
            too), ``step_count`` ``(*B, 1)``.
        out: ``action`` ``(*B, N)``.
    """

    def __init__(self, *, in_keys: Sequence[NestedKey] = (
            keys.ACTION, keys.LOGITS, keys.POSITION, keys.GOAL, keys.ACTIVE,
            keys.OBSERVATION, keys.STEP_COUNT),
            out_keys: Sequence[NestedKey] = (keys.ACTION,), local: bool = False,
            swap: bool = False) -> None:
        super().__init__()
        self.local, self.swap = local, swap
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        self.priorities = ShieldPriorities()

    def reset(self) -> None:
        self.priorities = ShieldPriorities()

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        action, logits, position, goal, active, observation, steps = (
            tensordict.get(k) for k in self.in_keys)
        shape = action.shape  # (*B, N)
        n = shape[-1]
        views = observation.reshape(-1, n, *observation.shape[-3:])
        obstacles = views[:, :, OBSTACLE_CHANNEL]
        guidance = None
        if self.swap:
            if views.shape[2] < GUIDANCE_SLICE.stop:
                raise ValueError(
                    f"the swap shield reads the guidance channels of env.observation=guided; "
                    f"this observation has {views.shape[2]} channels")
            guidance = views[:, :, GUIDANCE_SLICE].numpy()
        shielded = shield_step(
            self.priorities, action.reshape(-1, n).numpy(),
            logits.reshape(-1, n, logits.shape[-1]).float().numpy(), obstacles.numpy(),
            position.reshape(-1, n, 2).numpy(), goal.reshape(-1, n, 2).numpy(),
            active.reshape(-1, n).numpy(), steps.reshape(-1).numpy() == 0, local=self.local,
            guidance=guidance)
        tensordict.set(self.out_keys[0],
                       torch.from_numpy(shielded).reshape(shape).to(action.dtype))
        return tensordict
