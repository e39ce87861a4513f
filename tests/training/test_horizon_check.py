"""env.max_steps > algo.rollout_steps is refused for training (episodes would be cut at
every iteration's reset), and allowed for evaluation, which runs whole episodes."""

from dataclasses import replace

import pytest
from helpers import tiny_config

from ucmar.config import ConfigError, validate


def with_horizon(cfg, max_steps, rollout_steps):
    return replace(cfg, env=replace(cfg.env, max_steps=max_steps),
                   algo=replace(cfg.algo, rollout_steps=rollout_steps))


def test_an_episode_longer_than_a_rollout_is_refused_with_what_to_set(tmp_path):
    cfg = with_horizon(tiny_config(tmp_path), max_steps=128, rollout_steps=64)
    with pytest.raises(ConfigError) as info:
        validate(cfg)
    message = str(info.value)
    assert "env.max_steps=128" in message and "algo.rollout_steps=64" in message
    assert "cut at 64 steps" in message and "set algo.rollout_steps=128" in message


@pytest.mark.parametrize("max_steps, rollout_steps", [(64, 64), (32, 64), (1, 1)])
def test_episodes_that_fit_a_rollout_pass(tmp_path, max_steps, rollout_steps):
    validate(with_horizon(tiny_config(tmp_path), max_steps, rollout_steps))


def test_evaluation_may_run_longer_episodes_than_training_collected(tmp_path):
    validate(with_horizon(tiny_config(tmp_path), max_steps=256, rollout_steps=64),
             training=False)
