"""The guidance channels of env.observation=guided, by hand on a 3x3 map."""

import numpy as np
import pytest
from test_env import RIGHT, scripted

from ucmar import keys
from ucmar.config import ConfigError, EnvConfig, ExperimentConfig, validate
from ucmar.envs import make_env

# goal A at (2, 2), a wall at (1, 1); shortest-path distances to A:
#   4 3 2
#   3 # 1
#   2 1 0
MAP = "a..\n.#.\n..A"
UP, DOWN, LEFT, RIGHT_CH = range(4)  # guidance channel of each move (obs channel 3 + m)


def guided_obs(actions=()):
    env = make_env("file", num_agents=1, map_str=MAP, obs_radius=1, max_steps=8,
                   observation="guided")
    if not actions:
        return env.reset().get(keys.OBSERVATION)[0].numpy()
    return scripted(env, actions)[-1].get(("next", *keys.OBSERVATION))[0].numpy()


def test_guidance_at_the_start_by_hand():
    obs = guided_obs()  # 3x3 view centred on (0, 0): view (1, 1) is the agent's cell
    assert obs.shape == (7, 3, 3)
    expected = np.zeros((4, 3, 3))
    expected[DOWN, 1, 1] = expected[RIGHT_CH, 1, 1] = 1  # (0,0): down 3, right 3 < 4
    expected[RIGHT_CH, 1, 2] = 1  # (0,1) d 3: right to (0,2) d 2; down is the wall
    expected[DOWN, 2, 1] = 1  # (1,0) d 3: down to (2,0) d 2; right is the wall
    # (1,1) is the wall, row 0 and column 0 of the view are off the map: all 0
    np.testing.assert_array_equal(obs[3:], expected)


def test_guidance_after_a_step_right_by_hand():
    obs = guided_obs([[RIGHT]])  # centred on (0, 1): view columns are map columns 0..2
    expected = np.zeros((4, 3, 3))
    expected[DOWN, 1, 0] = expected[RIGHT_CH, 1, 0] = 1  # (0,0)
    expected[RIGHT_CH, 1, 1] = 1  # (0,1)
    expected[DOWN, 1, 2] = 1  # (0,2) d 2 -> (1,2) d 1
    expected[DOWN, 2, 0] = 1  # (1,0) d 3 -> (2,0) d 2
    expected[DOWN, 2, 2] = 1  # (1,2) d 1 -> (2,2), the goal
    np.testing.assert_array_equal(obs[3:], expected)


def test_the_first_three_channels_are_pogemas():
    plain = make_env("file", num_agents=1, map_str=MAP, obs_radius=1, max_steps=8)
    obs = plain.reset().get(keys.OBSERVATION)[0].numpy()
    assert obs.shape == (3, 3, 3)
    np.testing.assert_array_equal(guided_obs()[:3], obs)
    assert plain.observation_spec[keys.OBSERVATION].shape[-3] == 3


def test_bad_observation_kind_is_refused():
    with pytest.raises(ValueError, match="observation='egocentric'"):
        make_env("random", num_agents=2, observation="egocentric")
    cfg = ExperimentConfig(env=EnvConfig(observation="egocentric"))
    with pytest.raises(ConfigError, match="env.observation"):
        validate(cfg)


def test_guided_is_refused_for_policies_until_the_builder_reads_its_channels():
    with pytest.raises(ConfigError, match="3-channel encoder"):
        validate(ExperimentConfig(env=EnvConfig(observation="guided")))
