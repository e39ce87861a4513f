"""Label hygiene of behaviour cloning (``algo.imitation.goal_wait_cap`` and ``dedup``).

Under ``on_target="nothing"`` an arrived agent stays on its goal, and in a demonstration
most of its remaining steps are the expert's "wait" there: about half of all labels of
LaCAM's 32-agent Random episodes (``docs/results.md``). They teach little (the guidance
channels already say "you are home"), and they swamp the rare steps that matter, such as
an arrived agent stepping off its goal to let another pass. MAPF-GPT (Andreychuk et al.
2025) cleans its data the same two ways: it caps the share of such labels and drops
repeated (observation, action) pairs.

The demonstrations keep whole env steps ``(M, N)`` (the messages read the other agents of
a step), so a dropped label is not removed: :func:`cloned_mask` marks the agent-steps whose
expert action enters the cross-entropy (:data:`~ucmar.keys.CLONED`); the others still act
as senders and still fit the critic.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from ucmar import keys

WAIT = 0  # POGEMA's action 0 (ucmar.envs.moves.MOVES[0] is (0, 0))
_HASH_STREAM = 0x4C42  # the seed of the random projection that hashes views


def goal_waits(demos: TensorDict) -> torch.Tensor:
    """``(M, N)`` bool: active agent-steps standing on their own goal whose expert action
    is to wait there."""
    on_goal = (demos.get(keys.POSITION) == demos.get(keys.GOAL)).all(-1)
    return on_goal & (demos.get(keys.EXPERT_ACTION) == WAIT) & demos.get(keys.ACTIVE)


def view_action_hash(demos: TensorDict) -> np.ndarray:
    """``(M, N)`` uint64: a hash of each agent-step's own view and expert action (a fixed
    random projection of the view's bytes, wrapping in 64 bits; distinct pairs collide
    with probability about ``2**-64`` per pair)."""
    view = demos.get(keys.OBSERVATION)
    m, n = view.shape[:2]
    flat = view.reshape(m * n, -1).numpy()
    rng = np.random.default_rng(_HASH_STREAM)
    weights = rng.integers(1, 2**63, size=flat.shape[1] + 1, dtype=np.uint64) | np.uint64(1)
    action = demos.get(keys.EXPERT_ACTION).reshape(-1).numpy().astype(np.uint64)
    h = np.empty(m * n, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for start in range(0, m * n, 8192):  # row chunks keep the uint64 copy small
            rows = flat[start:start + 8192].astype(np.uint64)
            h[start:start + 8192] = (rows * weights[:-1]).sum(1, dtype=np.uint64) \
                + (action[start:start + 8192] + np.uint64(1)) * weights[-1]
    return h.reshape(m, n)


def cloned_mask(demos: TensorDict, *, goal_wait_cap: float | None = None,
                dedup: bool = False, seed: int = 0) -> tuple[torch.Tensor, dict]:
    """``(M, N)`` bool: the agent-steps of ``demos`` whose label is cloned, and a summary.

    Start from the active agent-steps. ``dedup``: keep the first of each (own view, expert
    action) pair (:func:`view_action_hash`). ``goal_wait_cap = c``: keep a uniformly
    drawn subset (generator seeded ``seed``) of the remaining wait-at-goal labels
    (:func:`goal_waits`) so that they are at most a share ``c`` of the kept labels: with
    ``W`` of them among ``K`` kept, ``floor(c (K - W) / (1 - c))`` stay. The summary holds
    the shares, for ``imitation.csv``.
    """
    active = demos.get(keys.ACTIVE)
    keep = active.clone()
    summary = {"labels": int(active.sum())}
    if dedup:
        h = view_action_hash(demos).reshape(-1)
        flat_keep = keep.reshape(-1).numpy()
        index = np.flatnonzero(flat_keep)
        _, first = np.unique(h[index], return_index=True)
        unique = np.zeros_like(flat_keep)
        unique[index[first]] = True
        keep = torch.from_numpy(unique.reshape(keep.shape))
        summary["dedup_kept"] = int(keep.sum()) / max(summary["labels"], 1)
    if goal_wait_cap is not None:
        waits = goal_waits(demos) & keep
        w, k = int(waits.sum()), int(keep.sum())
        allowed = int(np.floor(goal_wait_cap * (k - w) / (1.0 - goal_wait_cap)))
        if w > allowed:
            where = torch.nonzero(waits.reshape(-1)).squeeze(-1)
            generator = torch.Generator().manual_seed(seed)
            dropped = where[torch.randperm(len(where), generator=generator)[allowed:]]
            flat = keep.reshape(-1).clone()
            flat[dropped] = False
            keep = flat.reshape(keep.shape)
        summary["goal_wait_share"] = float((waits & keep).sum()) / max(int(keep.sum()), 1)
    summary["cloned"] = int(keep.sum())
    return keep, summary
