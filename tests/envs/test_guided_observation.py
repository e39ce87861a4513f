"""The guidance channels of env.observation=guided, by hand on a 3x3 map, and a policy
that reads them (built, trained one iteration, evaluated; refused on 3 channels)."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from helpers import tiny_config
from PIL import Image
from test_env import RIGHT, scripted

from ucmar import keys, render_command
from ucmar.checkpoint_evaluation import IncompatibleCheckpointError, load_for_evaluation
from ucmar.config import (
    CommConfig,
    ConfigError,
    EnvConfig,
    ExperimentConfig,
    ModelConfig,
    validate,
)
from ucmar.envs import make_env
from ucmar.strategies import build_policy, observation_shape
from ucmar.training.loop import train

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


def _first_conv(policy):
    return next(m for m in policy.parts.encoder.modules() if isinstance(m, torch.nn.Conv2d))


def test_a_guided_policy_reads_the_seven_channels_of_the_guided_env():
    env = make_env("random", num_agents=3, size=8, obs_radius=2, max_steps=8, seed=0,
                   observation="guided")
    assert observation_shape(EnvConfig(observation="guided", obs_radius=2)) == (7, 5)
    torch.manual_seed(0)
    policy = build_policy(CommConfig(), ModelConfig(hidden=16, conv_channels=8,
                                                    message_dim=16, quantiles=4),
                          env.core.observation_side, env.core.observation_channels)
    assert policy.parts.encoder.in_channels == 7
    assert _first_conv(policy).weight.shape[1] == 7  # (c, C, 3, 3)
    td = env.reset()
    with torch.no_grad():
        logits = policy.actor(td.clone()).get(keys.LOGITS)
        assert logits.shape == (3, 5)  # (N, actions)
        # the guidance channels reach the logits: without them the logits change
        blind = td.clone()
        blind.get(keys.OBSERVATION)[..., 3:, :, :] = 0
        assert td.get(keys.OBSERVATION)[..., 3:, :, :].sum() > 0
        assert not torch.allclose(policy.actor(blind).get(keys.LOGITS), logits)


def test_one_training_iteration_on_the_guided_env_and_its_checkpoint_interface(tmp_path):
    base = tiny_config(tmp_path / "run")
    cfg = replace(base, env=replace(base.env, observation="guided"),
                  algo=replace(base.algo, total_frames=32))  # 2 envs x 16 steps: 1 iteration
    policy, row = train(cfg)
    assert policy.parts.encoder.in_channels == 7
    assert row["iteration"] == 0 and row["frames"] == 32  # the first and only iteration
    assert all(np.isfinite(v) for k, v in row.items() if k.startswith("loss_"))
    checkpoint = tmp_path / "run" / "checkpoint.pt"
    _, trained, _, loaded = load_for_evaluation(checkpoint, episodes=2, num_envs=1)
    assert trained.env.observation == "guided" and loaded.parts.encoder.in_channels == 7
    # POGEMA's 3-channel observations are a different interface: refused, both shapes named
    with pytest.raises(IncompatibleCheckpointError,
                       match=r"env.observation: checkpoint 'guided' != requested 'pogema'"
                             r".*\(7, 11, 11\).*\(3, 11, 11\)"):
        load_for_evaluation(checkpoint, replace(trained.env, observation="pogema"),
                            episodes=2, num_envs=1)
    # the render command animates it on a guided env of the checkpoint's rules
    gif = tmp_path / "guided.gif"
    render_command.main(["random", "--agents", "3", "--size", "8", "density=0.2",
                         "--checkpoint", str(checkpoint), "--frames", "3", "--out", str(gif)])
    assert Image.open(gif).n_frames == 3
