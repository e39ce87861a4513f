"""examples/shield_variants.py: its shield as it is matches the library's local shield step
for step, and three variants do what they say on hand-made steps."""


import numpy as np
import pytest
import torch
from helpers import load_example
from tensordict import TensorDict

from ucmar import keys
from ucmar.modules.shield import CollisionShield

WAIT, UP, DOWN, LEFT, RIGHT = range(5)
S, C = 5, 7  # guided views of radius 2: walls, agents, goal, then the 4 guidance channels



def step_td(action, logits, position, goal, steps, nearer=None):
    """One instance; ``nearer``: per agent, the moves its guidance marks as nearer."""
    n = len(action)
    views = torch.zeros(n, C, S, S)
    for i, moves in enumerate(nearer or []):
        for m in moves:
            views[i, 2 + m, S // 2, S // 2] = 1.0  # channel 3 + (m - 1): up, down, left, right
    group = TensorDict({"action": torch.tensor(action), "logits": torch.tensor(logits),
                        "position": torch.tensor(position), "goal": torch.tensor(goal),
                        "active": torch.ones(n, dtype=torch.bool), "observation": views},
                       batch_size=[n])
    return TensorDict({keys.GROUP: group, "step_count": torch.tensor([steps])}, batch_size=[])


def test_the_base_variant_is_the_librarys_local_shield_step_for_step():
    example = load_example("shield_variants.py")
    ours, library = example.VariantShield("base"), CollisionShield(local=True)
    rng = np.random.default_rng(3)
    n = 8
    goal = rng.permutation([(r, c) for r in range(4) for c in range(4)])[:n].tolist()
    position = rng.permutation([(r, c) for r in range(4) for c in range(4)])[:n].tolist()
    for t in range(6):
        action = rng.integers(0, 5, n).tolist()
        logits = rng.normal(size=(n, 5)).astype(np.float32).tolist()
        td = step_td(action, logits, position, goal, t)
        a = ours(td.clone())[keys.ACTION]
        b = library(td.clone())[keys.ACTION]
        assert torch.equal(a, b)
        position = (np.array(position) + np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]])[
            a.numpy()]).tolist()  # free moves (no walls in these views): the shielded step


def test_park_keeps_an_agent_on_its_goal_unless_pushed():
    example = load_example("shield_variants.py")
    # agent 0 stands on its goal and drew RIGHT; nobody needs its cell
    logits = [[0.0, 0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0, 0.0]]
    td = step_td([RIGHT, WAIT], logits, [[0, 0], [3, 3]], [[0, 0], [3, 0]], 1)
    assert example.VariantShield("base")(td.clone())[keys.ACTION].tolist() == [RIGHT, WAIT]
    assert example.VariantShield("park")(td.clone())[keys.ACTION].tolist() == [WAIT, WAIT]


def test_a_late_agent_takes_the_move_its_guidance_marks_under_takeover():
    example = load_example("shield_variants.py")
    # agent 0, off its goal (priority 1 + fraction after the first step), chose to wait;
    # its guidance marks RIGHT as nearer, its logits prefer UP
    logits = [[2.0, 3.0, 0.0, 0.0, 1.0]]
    td = step_td([WAIT], logits, [[2, 2]], [[2, 4]], 0, nearer=[[RIGHT]])
    assert example.VariantShield("base")(td.clone())[keys.ACTION].tolist() == [WAIT]
    assert example.VariantShield("takeover", 1.0)(td.clone())[keys.ACTION].tolist() == [RIGHT]
    assert example.VariantShield("takeover", 5.0)(td.clone())[keys.ACTION].tolist() == [WAIT]


def test_an_unknown_variant_is_refused_by_name(tmp_path):
    example = load_example("shield_variants.py")
    with pytest.raises(SystemExit, match="'parked' is not valid.*park_mode"):
        example.main(["ckpt.pt", "file.yaml", str(tmp_path), "parked"])
