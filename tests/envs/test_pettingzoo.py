import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.test import parallel_api_test

from ucmar.envs import make_pettingzoo_env


def test_is_a_real_parallel_env_and_passes_the_api_test():
    env = make_pettingzoo_env("random", num_agents=4, size=8, max_steps=20)
    assert isinstance(env, ParallelEnv)
    parallel_api_test(env, num_cycles=50)


def test_finished_agents_leave_the_agent_list():
    env = make_pettingzoo_env("file", num_agents=2, map_str="aA..\nb..B", max_steps=10)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"agent_0", "agent_1"} and obs["agent_0"].shape == (3, 11, 11)
    _, rew, term, _, _ = env.step({"agent_0": 4, "agent_1": 0})
    assert term == {"agent_0": True, "agent_1": False} and rew["agent_0"] == 1.0
    assert env.agents == ["agent_1"]
    assert np.isfinite(rew["agent_1"])
