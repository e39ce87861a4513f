"""examples/shield_reference.py: the shield with the guidance channels' ranking in place of
a policy. The ranking by hand, and the command on a tiny benchmark file, where two or
three agents on open maps all reach their goals with every shield."""


import numpy as np
import pytest
from helpers import load_example, tiny_benchmark_file

WAIT, UP, DOWN, LEFT, RIGHT = range(5)



def test_a_move_nearer_the_goal_first_then_waiting():
    example = load_example("shield_reference.py")
    views = np.zeros((3, 7, 3, 3))
    views[0, 3 + 3, 1, 1] = 1.0  # agent 0: right is nearer
    views[1, 3 + 0, 1, 1] = views[1, 3 + 2, 1, 1] = 1.0  # agent 1: up and left
    rng = np.random.default_rng(0)
    for _ in range(20):
        ranking = np.argsort(-example.nearest_first_logits(views, rng), axis=-1)
        assert ranking[0, 0] == RIGHT and ranking[0, 1] == WAIT
        assert set(ranking[1, :2]) == {UP, LEFT} and ranking[1, 2] == WAIT
        assert ranking[2, 0] == WAIT  # no move nearer: on its goal, it waits


def test_every_shield_on_a_tiny_file(tmp_path, capsys):
    path = tiny_benchmark_file(tmp_path / "bench")
    load_example("shield_reference.py").main([str(path), "3", "2"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:4] == ["shield", "instances", "CSR", "ISR"]
    rows = {line.split()[0]: line.split()[1:4] for line in lines[1:]}
    assert set(rows) == {"pibt", "pibt_local", "pibt_swap", "pibt_local_swap"}
    for instances, csr, isr in rows.values():  # 2 maps x 2 seeds
        assert instances == "4" and float(csr) == 1.0 and float(isr) == 1.0
    with pytest.raises(SystemExit, match="'cs' is not valid"):
        load_example("shield_reference.py").main([str(path), "3", "2", "pibt,cs"])
