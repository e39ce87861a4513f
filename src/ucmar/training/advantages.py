"""Reward shaping by the communication penalty (Eq. 12) and per-agent GAE."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives.value.functional import vec_generalized_advantage_estimate

from ucmar import keys
from ucmar.modules import replay_stochastic


def penalise_communication(batch: TensorDictBase, penalty: float, team: bool) -> None:
    """``r_i <- r_i - lambda * g_i`` with the hard gate ``g_i`` the agent used at that step
    (Eq. 12: the team reward minus ``lambda * sum_i g_i``, split over the agents; with a
    shared team reward every agent pays the mean ``lambda * mean_i g_i``). In place."""
    if penalty == 0.0 or keys.GATE not in batch.keys(True):
        return
    gate = batch.get(keys.GATE) * batch.get(keys.ACTIVE).unsqueeze(-1)
    if team:
        gate = gate.mean(-2, keepdim=True).expand_as(gate)
    reward_key = ("next", *keys.REWARD)
    batch.set(reward_key, batch.get(reward_key) - penalty * gate)


@torch.no_grad()
def compute_advantages(batch: TensorDictBase, value_module, gamma: float, lmbda: float) -> None:
    """Per-agent GAE on a ``(B, T)`` rollout, bootstrapping from the critic's mean ``V_wc``.

    Writes ``("agents", "advantage")`` and ``("agents", "value_target")`` ``(B, T, N, 1)``,
    and the values the critic gave. ``batch`` is ``(B, T)`` with time last (a collector's
    output, or ``(T,)``); the value of ``next`` at step t is the value at t+1 unless an episode ended
    at t. An agent's trajectory ends at its own ``done`` (it left
    the map, or the episode ended); ``terminated`` stops bootstrapping, truncation does not.
    """
    with replay_stochastic():
        value_module(batch)
    value = batch.get(keys.STATE_VALUE)
    # V(next) is the next step's V wherever the next step continues the same episode; only
    # the steps where an episode ended and each row's last step need a pass of their own
    time_dim = batch.ndim - 1
    steps = value.shape[time_dim]
    next_value = torch.cat([value.narrow(time_dim, 1, steps - 1),
                            torch.zeros_like(value.narrow(time_dim, 0, 1))], time_dim)
    boundary = batch.get(("next", "done")).squeeze(-1).clone()
    boundary[..., -1] = True
    ends = batch.get("next")[boundary]
    value_module(ends)
    next_value[boundary] = ends.get(keys.STATE_VALUE)
    advantage, target = vec_generalized_advantage_estimate(
        gamma, lmbda, value, next_value,
        batch.get(("next", *keys.REWARD)),
        batch.get(("next", *keys.DONE)),
        batch.get(("next", *keys.TERMINATED)),
        time_dim=time_dim,
    )
    batch.set(keys.ADVANTAGE, advantage)
    batch.set(keys.VALUE_TARGET, target)
