"""PogemaBatch.fix_instances: slots replay the given instances at every reset."""

import numpy as np
import pytest

from ucmar.envs import PogemaEnv
from ucmar.envs.maps import MapInstance, generate


def test_every_reset_plays_the_fixed_instance_until_cleared():
    env = PogemaEnv("random", 3, size=8, batch_size=2, density=0.1)
    a, b = generate("random", 3, 11, size=8, density=0.1), generate("random", 3, 12, size=8,
                                                                    density=0.1)
    env.core.fix_instances([a, b])
    for _ in range(2):
        td = env.reset()
        assert np.array_equal(td["agents", "position"][0].numpy(), a.starts)
        assert np.array_equal(td["agents", "position"][1].numpy(), b.starts)
        assert np.array_equal(td["agents", "goal"][1].numpy(), b.goals)
    env.core.fix_instances(None)
    td = env.reset()
    assert env.instance(0) != a and env.instance(1) != b


def test_wrong_count_shape_or_agents_are_refused():
    env = PogemaEnv("random", 3, size=8, batch_size=2, density=0.1)
    inst = generate("random", 3, 1, size=8, density=0.1)
    with pytest.raises(ValueError, match="got 1 instances for 2 slots"):
        env.core.fix_instances([inst])
    small = MapInstance(np.zeros((5, 5), bool), inst.starts % 5, (inst.starts % 5 + 1) % 5,
                        name="small")
    with pytest.raises(ValueError, match=r"\(5, 5\) with 3 agents; this batch needs \(8, 8\)"):
        env.core.fix_instances([inst, small])
    with pytest.raises(ValueError, match="with 2 agents"):
        env.core.fix_instances([inst, generate("random", 2, 1, size=8, density=0.1)])
