"""The history channel of env.observation=guided_history, by hand: where the agents stood
one step before, seen from where each agent stands now."""

import numpy as np
import pytest
from test_env import RIGHT, WAIT, scripted_views

from ucmar.envs import make_env
from ucmar.envs.pogema import PogemaBatch
from ucmar.integrations.pogema import agents_before

# agents a at (0, 0) and b at (0, 3) on an open 2x5 strip; goals A at (0, 1), B at (1, 4)
MAP = "aA.b.\n....B"
HISTORY = 7  # the channel after obstacles, agents, goal and the 4 guidance channels


def views(actions, on_target="nothing", radius=1, map_str=MAP):
    """The (T + 1, N, 8, S, S) views of an episode of scripted joint actions."""
    env = make_env("file", num_agents=2, map_str=map_str, obs_radius=radius, max_steps=8,
                   observation="guided_history", on_target=on_target)
    return scripted_views(env, actions)


def test_first_step_shows_the_agents_where_they_stand():
    obs = views([])[0]
    assert obs.shape == (2, 8, 3, 3)
    np.testing.assert_array_equal(obs[:, HISTORY], obs[:, 1])


def test_after_a_step_the_channel_holds_the_cells_left():
    obs = views([[RIGHT, RIGHT]])[1]  # a: (0,0) -> (0,1); b: (0,3) -> (0,4)
    # a's 3x3 view is centred on (0, 1): it sees (0, 0) at view (1, 0), b's old cell
    # (0, 3) is two columns away, out of its view
    want_a = np.zeros((3, 3))
    want_a[1, 0] = 1
    # b's view is centred on (0, 4): b's own old cell (0, 3) is view (1, 0)
    want_b = np.zeros((3, 3))
    want_b[1, 0] = 1
    np.testing.assert_array_equal(obs[0, HISTORY], want_a)
    np.testing.assert_array_equal(obs[1, HISTORY], want_b)
    # the agents channel shows each agent at the centre now
    assert obs[0, 1, 1, 1] == 1 and obs[1, 1, 1, 1] == 1


def test_an_agent_that_leaves_the_map_is_seen_one_step_more():
    # on_target=finish: a at (0, 2) steps onto its goal (0, 3) and leaves the map; b waits
    # at (0, 4). b's 5x5 view (radius 2) is centred on (0, 4): map column c is view
    # column c - 2, map row 0 is view row 2.
    obs = views([[RIGHT, WAIT], [WAIT, WAIT]], on_target="finish", radius=2,
                map_str="..aAb\n....B")
    b = 1
    assert obs[1, b, 1, 2, 1] == 0  # agents channel: a has left (0, 3)
    want = np.zeros((5, 5))
    want[2, 0] = want[2, 2] = 1  # a a step ago at (0, 2), and b itself
    np.testing.assert_array_equal(obs[1, b, HISTORY], want)
    want[2, 0] = 0  # a step later a is gone from the history too
    np.testing.assert_array_equal(obs[2, b, HISTORY], want)


def test_the_env_and_pogema_agent_build_the_same_channel():
    env = PogemaBatch("random", 6, size=8, seed=3, observation="guided_history",
                      on_target="nothing", collision_system="soft", max_steps=8)
    before = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(4):
        now = env.step(rng.integers(0, 5, size=(1, 6)))
        got = agents_before(now["position"][0], before["position"][0], before["active"][0], 5)
        np.testing.assert_array_equal(now["observation"][0, :, HISTORY], got)
        before = now


@pytest.mark.parametrize("radius", [1, 2])
def test_agents_before_by_hand(radius):
    position = np.array([[2, 2], [4, 4]])
    before = np.array([[2, 1], [3, 4]])
    got = agents_before(position, before, np.array([True, True]), radius)
    side = 2 * radius + 1
    want = np.zeros((2, side, side))
    want[0, radius, radius - 1] = 1  # agent 0 came from the left
    want[1, radius - 1, radius] = 1  # agent 1 came from above
    if radius == 2:  # (3, 4) is in 0's view at offset (1, 2); (2, 1) in 1's at (-2, -3): no
        want[0, radius + 1, radius + 2] = 1
    np.testing.assert_array_equal(got, want)
    inactive = agents_before(position, before, np.array([True, False]), radius)
    assert inactive[1].sum() == 0 and inactive[0, radius, radius - 1] == 1
