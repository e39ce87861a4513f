"""The priority bits of env.observation=guided_priority, by hand: each agent's steps off
its goal and its start-to-goal distance, the two parts of PIBT's priority, as constant
planes of its own view."""

import numpy as np
from test_env import LEFT, RIGHT, WAIT, scripted_views

from ucmar.config import OBSERVATION_CHANNELS, PRIORITY_OFF_GOAL_STEPS, PRIORITY_START_DISTANCES
from ucmar.envs import make_env
from ucmar.envs.guidance import next_off_goal_steps, priority_bits

FIRST = OBSERVATION_CHANNELS["guided"]  # the bits follow the guided view's 7 channels
STEPS = len(PRIORITY_OFF_GOAL_STEPS)
# agent a at (0, 0) with its goal A at (0, 2); agent b at (1, 0) with its goal B nine
# moves away at (1, 9), on an open 2x10 strip
MAP = "a.A.......\nb........B"


def views(actions, map_str=MAP):
    """The (T + 1, N, C, S, S) views of an episode of scripted joint actions."""
    env = make_env("file", num_agents=2, map_str=map_str, obs_radius=1, max_steps=16,
                   observation="guided_priority", on_target="nothing")
    return scripted_views(env, actions)


def test_the_thresholds_by_hand():
    assert PRIORITY_OFF_GOAL_STEPS == (1, 2, 4, 8, 16, 32, 64)
    assert PRIORITY_START_DISTANCES[:3] == (4, 8, 12) and PRIORITY_START_DISTANCES[-1] == 48
    bits = priority_bits(np.array([0, 3, 70]), np.array([9, 0, 48]))
    assert bits.shape == (3, STEPS + len(PRIORITY_START_DISTANCES))
    assert bits[0, :STEPS].tolist() == [0] * 7
    assert bits[1, :STEPS].tolist() == [1, 1, 0, 0, 0, 0, 0]  # 3 >= 1, 2
    assert bits[2, :STEPS].tolist() == [1] * 7
    assert bits[0, STEPS:].tolist() == [1, 1] + [0] * 10  # 9 >= 4, 8
    assert not bits[1, STEPS:].any() and bits[2, STEPS:].all()


def test_steps_off_the_goal_grow_by_one_and_drop_back_on_it():
    got = next_off_goal_steps(np.array([0, 5, 5]), np.array([False, False, True]))
    assert got.tolist() == [1, 6, 0]


def test_the_env_counts_steps_off_the_goal_and_keeps_the_start_distance():
    # a walks onto its goal in two moves, waits, steps off and back; b waits throughout
    moves = [[RIGHT, WAIT], [RIGHT, WAIT], [WAIT, WAIT], [RIGHT, WAIT], [LEFT, WAIT]]
    obs = views(moves)
    assert obs.shape[2] == OBSERVATION_CHANNELS["guided_priority"]
    # the bits are constant planes: every cell of a view holds the same values
    bits = obs[:, :, FIRST:]
    np.testing.assert_array_equal(bits, bits[..., 1:2, 1:2] * np.ones((3, 3)))
    a_steps = [0, 1, 0, 0, 1, 0]  # at the start, off, on, on, off, on
    b_steps = [0, 1, 2, 3, 4, 5]  # never on its goal
    for t in range(len(moves) + 1):
        assert obs[t, 0, FIRST:FIRST + STEPS, 0, 0].tolist() == \
            (np.array(PRIORITY_OFF_GOAL_STEPS) <= a_steps[t]).tolist()
        assert obs[t, 1, FIRST:FIRST + STEPS, 0, 0].tolist() == \
            (np.array(PRIORITY_OFF_GOAL_STEPS) <= b_steps[t]).tolist()
        # start distances 2 and 9 from the episode's start, whatever the agents did since
        assert not obs[t, 0, FIRST + STEPS:].any()
        assert obs[t, 1, FIRST + STEPS:, 0, 0].tolist() == [1, 1] + [0] * 10
