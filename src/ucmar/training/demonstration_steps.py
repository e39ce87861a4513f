"""What a demonstration holds of each env step, and the returns that follow it.

Shared by the planner's demonstrations (:mod:`ucmar.training.imitation`) and the student's
relabelled episodes (:mod:`ucmar.training.aggregation`), so that the two kinds of data have
the same entries and cannot drift apart.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from ucmar import keys

# what a step keeps of the env's tensordict (plus the expert action and the return)
STEP_KEYS = (keys.OBSERVATION, keys.POSITION, keys.GOAL, keys.ACTIVE)


def step_record(td: TensorDictBase, expert_action: torch.Tensor) -> TensorDict:
    """The entries of :data:`STEP_KEYS` of ``td`` ``(B, N)``, with ``expert_action``."""
    step = td.select(*STEP_KEYS).clone()
    step.set(keys.EXPERT_ACTION, expert_action)
    return step


def discounted_returns(rewards: list[torch.Tensor], valid: torch.Tensor,
                       gamma: float) -> torch.Tensor:
    """``(T, B, N)``: ``sum_s gamma^s r_{t+s}`` of each agent to the end of its episode;
    ``rewards``: ``T`` tensors ``(B, N)``, ``valid`` ``(T, B)``: the slot's episode is still
    running at step ``t`` (returns are zero past its end)."""
    reward = torch.stack(rewards)
    returns = torch.zeros_like(reward)
    following = torch.zeros_like(reward[0])
    for t in reversed(range(len(rewards))):
        following = (reward[t] + gamma * following) * valid[t, :, None]
        returns[t] = following
    return returns


def compact(block: TensorDict) -> TensorDict:
    """``block`` with its observation stored as uint8 (the channels are 0/1: 4x smaller)."""
    block.set(keys.OBSERVATION, block.get(keys.OBSERVATION).to(torch.uint8))
    return block
