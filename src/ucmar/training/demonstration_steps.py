"""What a demonstration holds of each env step, and the returns that follow it.

Shared by the planner's demonstrations (:mod:`ucmar.training.imitation`) and the student's
relabelled episodes (:mod:`ucmar.training.aggregation`), so that the two kinds of data have
the same entries and cannot drift apart.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from ucmar import keys

# what a step keeps of the env's tensordict (plus the expert action and the return)
STEP_KEYS = (keys.OBSERVATION, keys.POSITION, keys.GOAL, keys.ACTIVE)


def step_record(td: TensorDictBase, expert_action: torch.Tensor) -> TensorDict:
    """The entries of :data:`STEP_KEYS` of ``td`` ``(B, N)``, with ``expert_action``; the
    observation bit-packed (:func:`pack_views`) from the step on."""
    step = td.select(*(k for k in STEP_KEYS if k != keys.OBSERVATION)).clone()
    step.set(keys.OBSERVATION, pack_views(td.get(keys.OBSERVATION)))
    step.set(keys.EXPERT_ACTION, expert_action)
    return step


def pack_views(view: torch.Tensor) -> torch.Tensor:
    """``(..., C, S, S)`` 0/1 views as uint8 ``(..., C, S, ceil(S / 8))``: each row's cells
    one bit each (``numpy.packbits`` along the last axis), 32x smaller than float32 at
    ``S = 11`` (less the padding bits). The views are square, so the packed shape names
    the views' own (:func:`unpack_views`). A view holding anything but 0 and 1 is refused."""
    if view.numel() and not bool(((view == 0) | (view == 1)).all()):
        raise ValueError("demonstrations store 0/1 views; this observation holds other "
                         f"values ({view.unique()[:8].tolist()})")
    return torch.from_numpy(np.packbits(view.to(torch.uint8).numpy(), axis=-1))


def unpack_views(packed: torch.Tensor) -> torch.Tensor:
    """The float32 views ``(..., C, S, S)`` of :func:`pack_views`'s ``packed``."""
    side = packed.shape[-2]
    view = np.unpackbits(packed.numpy(), axis=-1, count=side)
    return torch.from_numpy(view).float()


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
