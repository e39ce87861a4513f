"""CollisionShield as a TensorDict module: the walls read from the views, a hand-worked
step on a batch of two instances, any leading batch shape, its priorities restarting
where ``step_count`` is 0, the local variant's steps over each agent's view, and the swap
shields reading the guidance channels."""

import numpy as np
import pytest
import torch
from helpers import views
from tensordict import TensorDict

from ucmar import keys
from ucmar.modules.shield import CollisionShield

WAIT, UP, DOWN, LEFT, RIGHT = range(5)
S = 5  # views of radius 2


def corridor_views(n: int) -> torch.Tensor:
    """``(n, 3, S, S)`` views of agents in a one-row corridor: walls above and below."""
    views = torch.zeros(n, 3, S, S)
    views[:, 0, 1, :] = 1.0
    views[:, 0, 3, :] = 1.0
    return views


def step_td(action, logits, position, goal, steps):
    n = len(action)
    group = TensorDict({"action": torch.tensor(action), "logits": torch.tensor(logits),
                        "position": torch.tensor(position), "goal": torch.tensor(goal),
                        "active": torch.ones(n, dtype=torch.bool),
                        "observation": corridor_views(n)}, batch_size=[n])
    return TensorDict({keys.GROUP: group, "step_count": torch.tensor([steps])}, batch_size=[])


def test_a_corridor_swap_is_refused_and_a_wall_move_is_never_taken():
    # A at (0, 0) wants right, B at (0, 1) wants left; A is farther from its goal (higher
    # priority): A takes B's cell, B may not swap nor stay and is not let up (a wall), so
    # it goes right, its last free option
    logits = [[0.0, 3.0, 0.0, 0.0, 1.0], [0.5, 2.0, 0.0, 1.0, 0.0]]  # both like "up" best
    td = step_td([RIGHT, LEFT], logits, [[0, 0], [0, 1]], [[0, 5], [0, 0]], steps=0)
    out = CollisionShield()(td)
    assert out[keys.ACTION].tolist() == [RIGHT, RIGHT]


def test_any_leading_batch_shape_and_priorities_that_restart_with_the_episode():
    shield = CollisionShield()
    # two slots of one instance each; in both, A (agent 0) and B want one cell (0, 1)
    position = [[[0, 0], [0, 2]], [[0, 0], [0, 2]]]
    goal = [[[0, 3], [0, 0]], [[0, 1], [0, 0]]]  # slot 0: A farther (3 > 2); slot 1: B
    logits = torch.zeros(2, 2, 5)
    group = TensorDict({"action": torch.tensor([[RIGHT, LEFT], [RIGHT, LEFT]]),
                        "logits": logits, "position": torch.tensor(position),
                        "goal": torch.tensor(goal), "active": torch.ones(2, 2, dtype=torch.bool),
                        "observation": corridor_views(4).reshape(2, 2, 3, S, S)},
                       batch_size=[2, 2])
    td = TensorDict({keys.GROUP: group, "step_count": torch.tensor([[0], [0]])}, batch_size=[2])
    first = shield(td.clone())[keys.ACTION]
    # the winner takes (0, 1); the loser's next choice is waiting (logits all 0: action 0)
    assert first.tolist() == [[RIGHT, WAIT], [WAIT, LEFT]]
    # a step later slot 1 starts a new episode in which A is the farther one
    td[keys.GROUP]["goal"][1] = torch.tensor([[0, 4], [0, 1]])
    td["step_count"] = torch.tensor([[1], [0]])
    assert shield(td.clone())[keys.ACTION].tolist() == [[RIGHT, WAIT], [RIGHT, WAIT]]


def test_the_local_shield_sees_a_chain_only_as_far_as_the_view():
    # a corridor of four cells, walled at its right end: A (0, 0) wants right, B, C and D
    # wait, D against the wall. Over the instance A's push runs B -> C -> D, D cannot move,
    # so no one moves. With views of radius 2 A sees B and C, not D: in its own step C
    # moves on into D's cell and A moves right; B sees all four and waits.
    n = 4
    position = [[0, 0], [0, 1], [0, 2], [0, 3]]
    goal = [[0, 9], [0, 1], [0, 2], [0, 3]]  # A off its goal (the highest), the rest on
    group = TensorDict({"action": torch.tensor([RIGHT, WAIT, WAIT, WAIT]),
                        "logits": torch.zeros(n, 5), "position": torch.tensor(position),
                        "goal": torch.tensor(goal), "active": torch.ones(n, dtype=torch.bool),
                        "observation": corridor_views(n)}, batch_size=[n])
    group["observation"][3, 0, 2, 3] = 1.0  # the wall right of D
    td = TensorDict({keys.GROUP: group, "step_count": torch.tensor([0])}, batch_size=[])
    assert CollisionShield()(td.clone())[keys.ACTION].tolist() == [WAIT] * 4
    local = CollisionShield(local=True)(td.clone())[keys.ACTION].tolist()
    assert local == [RIGHT, WAIT, WAIT, WAIT]  # A's and B's steps conflict: the env settles it


def test_the_swap_shield_reads_the_guidance_channels():
    # a corridor (1, 0)-(1, 3), closed on the left, opening at (1, 4); A on (1, 3) heads
    # for the dead end (1, 0), B on (1, 2) for the opening (1, 4); A starts farther from
    # its goal, so it goes first. Plain PIBT: A pushes B deeper in (B may not swap nor
    # stay). With the swap (tests/envs/test_shield_swap.py) A steps back and B follows.
    grid = np.array([[1, 1, 1, 1, 0, 1], [0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 0, 1]])
    positions, goals = [(1, 3), (1, 2)], [(1, 0), (1, 4)]
    walls, guidance = views(grid, positions, goals, radius=S // 2)
    observation = torch.zeros(2, 7, S, S)
    observation[:, 0], observation[:, 3:7] = torch.tensor(walls), torch.tensor(guidance)
    logits = torch.tensor([[0.0, -5.0, -5.0, 2.0, 1.0], [0.0, -5.0, -5.0, 1.0, 2.0]])
    group = TensorDict({"action": torch.tensor([LEFT, RIGHT]), "logits": logits,
                        "position": torch.tensor(positions), "goal": torch.tensor(goals),
                        "active": torch.ones(2, dtype=torch.bool), "observation": observation},
                       batch_size=[2])
    td = TensorDict({keys.GROUP: group, "step_count": torch.tensor([0])}, batch_size=[])
    assert CollisionShield()(td.clone())[keys.ACTION].tolist() == [LEFT, LEFT]
    for local in (False, True):
        shield = CollisionShield(swap=True, local=local)
        assert shield(td.clone())[keys.ACTION].tolist() == [RIGHT, RIGHT]
    with pytest.raises(ValueError, match="guidance channels.*has 3 channels"):
        CollisionShield(swap=True)(step_td([WAIT], [[0.0] * 5], [[0, 0]], [[0, 0]], steps=0))
