"""Behaviour cloning of prioritised planning: the demonstrations hold the planner's moves and
the discounted returns that followed, cloning fits them, and the loop runs it first."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from ucmar import keys, run_files
from ucmar.config import (
    ConfigError,
    EnvConfig,
    ImitationConfig,
    ModelConfig,
    RewardConfig,
    comm_preset,
    validate,
)
from ucmar.envs.pogema import MOVES
from ucmar.strategies import build_policy
from ucmar.training.imitation import clone, collect_demonstrations
from ucmar.training.loop import train

GOAL_ONLY = RewardConfig(goal=1.0, step_cost=0.0, shaping=0.0)


def one_agent_env():
    return EnvConfig(family="random", num_agents=1, size=8, max_steps=32, on_target="nothing",
                     collision_system="soft", reward=GOAL_ONLY, map_options={"density": 0.2})


def test_one_agent_demonstration_is_its_shortest_trip_with_the_discounted_goal_reward():
    """Alone, the planner walks a shortest path: each kept step's action moves the agent to
    the next kept step's position, the episode ends on the goal (the last action enters it),
    and with only the goal reward (1 on arrival) the return at step t of a trip of M steps
    is gamma^(M - 1 - t)."""
    gamma = 0.9
    demos, summary = collect_demonstrations(one_agent_env(), 1, seed=0, gamma=gamma, num_envs=1)
    m = demos.shape[0]
    assert summary["solved_kept"] == 1 and summary["env_steps"] == m
    pos = demos.get(keys.POSITION)[:, 0].numpy()
    act = demos.get(keys.EXPERT_ACTION)[:, 0].numpy()
    goal = demos.get(keys.GOAL)[0, 0].numpy()
    after = pos + MOVES[act]
    np.testing.assert_array_equal(after[:-1], pos[1:])
    np.testing.assert_array_equal(after[-1], goal)
    assert (act != 0).all()  # alone: never a wait
    assert m >= np.abs(goal - pos[0]).sum()  # a shortest path on the map: at least the L1 distance
    expected = gamma ** (m - 1 - np.arange(m))
    np.testing.assert_allclose(demos.get(keys.VALUE_TARGET)[:, 0, 0].numpy(), expected, rtol=1e-6)
    assert demos.get(keys.OBSERVATION).dtype == torch.uint8  # bit-packed views


def test_demonstrations_keep_only_solved_episodes_and_as_many_as_asked():
    env = replace(one_agent_env(), num_agents=6)
    demos, summary = collect_demonstrations(env, 5, seed=1, gamma=0.99, num_envs=4)
    assert summary["solved_kept"] == 5 and summary["instances"] >= 8
    assert demos.get(keys.OBSERVATION).shape[1:] == (6, 3, 11, 2)  # 11 cells a row: 2 bytes
    # every kept step is before its episode's end: at least one agent is not on its goal
    on_goal = (demos.get(keys.POSITION) == demos.get(keys.GOAL)).all(-1)
    assert not on_goal.all(-1).any()


def test_cloning_fits_the_planner_actions():
    """A few hundred agent-steps of 6-agent demonstrations, 30 epochs: the policy's most
    likely action is the planner's on most of them (from chance, about 1/5)."""
    env = replace(one_agent_env(), num_agents=6)
    demos, _ = collect_demonstrations(env, 4, seed=2, gamma=0.99, num_envs=4)
    torch.manual_seed(0)
    policy = build_policy(comm_preset("none"), ModelConfig(hidden=32, conv_channels=8), 11, 3)
    rows = clone(policy, demos, ImitationConfig(episodes=4, epochs=30, minibatch=8, lr=3e-3),
                 kappa=0.05, beta_v=0.5, max_grad_norm=0.5)
    assert len(rows) == 30
    assert rows[0]["accuracy"] < 0.5 and rows[-1]["accuracy"] > 0.8
    assert rows[-1]["loss_bc"] < rows[0]["loss_bc"] and rows[-1]["loss_critic"] < rows[0]["loss_critic"]


def test_training_clones_first_and_writes_imitation_csv(tiny, tmp_path):
    cfg = tiny(algo=replace(tiny().algo, imitation=ImitationConfig(episodes=2, epochs=2)))
    cfg = replace(cfg, env=replace(cfg.env, on_target="nothing", collision_system="soft"))
    train(cfg)
    rows = (tmp_path / "run" / run_files.IMITATION_CSV).read_text().splitlines()
    assert rows[0].startswith("instances,solved_kept") and len(rows) == 3  # header + 2 epochs


@pytest.mark.parametrize("field,value,message", [
    ("episodes", -1, "algo.imitation.episodes=-1"),
    ("epochs", 0, "algo.imitation.epochs=0"),
    ("lr", 0.0, "algo.imitation.lr=0.0"),
])
def test_bad_imitation_values_are_refused_by_name(tiny, field, value, message):
    cfg = tiny()
    cfg = replace(cfg, algo=replace(cfg.algo, imitation=replace(ImitationConfig(), **{field: value})))
    with pytest.raises(ConfigError, match=message):
        validate(cfg)


def test_imitation_with_a_recurrent_core_is_refused(tiny):
    cfg = tiny()
    cfg = replace(cfg, model=replace(cfg.model, recurrent="gru"),
                  algo=replace(cfg.algo, imitation=ImitationConfig(episodes=3)))
    with pytest.raises(ConfigError, match="recurrent core"):
        validate(cfg)


def test_imitation_alone_is_a_whole_run(tiny, tmp_path):
    """algo.total_frames=0 with imitation: the cloned policy is evaluated and exported, its
    checkpoint (iteration 0) resumes as a finished run, and there is no PPO log."""
    from ucmar.pipeline import run_experiment
    from ucmar.training.checkpoint import load_checkpoint

    cfg = tiny(algo=replace(tiny().algo, total_frames=0,
                            imitation=ImitationConfig(episodes=2, epochs=1)))
    cfg = replace(cfg, env=replace(cfg.env, on_target="nothing", collision_system="soft"))
    run = tmp_path / "run"
    summary = run_experiment(cfg)
    assert load_checkpoint(run / run_files.CHECKPOINT)["iteration"] == 0
    assert not (run / run_files.METRICS_CSV).exists()
    assert (run / run_files.RESULTS_JSON).is_file() and (run / run_files.POLICY).is_file()
    assert 0.0 <= summary["eval"]["success_rate"][0] <= 1.0
    stamp = (run / run_files.RESULTS_JSON).stat().st_mtime_ns
    assert run_experiment(replace(cfg, resume=True))["seed"] == cfg.seed
    assert (run / run_files.RESULTS_JSON).stat().st_mtime_ns == stamp  # nothing redone


def test_zero_frames_without_imitation_is_refused(tiny):
    cfg = tiny()
    with pytest.raises(ConfigError, match="algo.total_frames=0"):
        validate(replace(cfg, algo=replace(cfg.algo, total_frames=0)))


def test_linear_cloning_schedule_sets_each_minibatch_rate(monkeypatch):
    """8 env steps in minibatches of 4, two epochs: the rates, read off the optimiser at each
    step, are lr * (1 - (e + b/2) / 2) = lr * [1, 3/4, 1/2, 1/4]; over a schedule of 4
    epochs (the rounds' too) the same two epochs are its first half."""
    rates = []
    step = torch.optim.Adam.step

    def recording_step(self, *args, **kwargs):
        rates.append(self.param_groups[0]["lr"])
        return step(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", recording_step)
    demos, _ = collect_demonstrations(replace(one_agent_env(), num_agents=3), 2, seed=2,
                                      gamma=0.99, num_envs=2)
    demos = demos[:8]
    icfg = ImitationConfig(episodes=2, epochs=2, minibatch=4, lr=2e-3, lr_schedule="linear")
    for schedule_epochs, expected in ((None, [1, 0.75, 0.5, 0.25]), (4, [1, 0.875, 0.75, 0.625])):
        rates.clear()
        policy = build_policy(comm_preset("none"), ModelConfig(hidden=16, conv_channels=4), 11, 3)
        clone(policy, demos, icfg, kappa=0.05, beta_v=0.5, max_grad_norm=0.5,
              schedule_epochs=schedule_epochs)
        assert rates == pytest.approx([2e-3 * f for f in expected], rel=1e-12)


def test_the_communication_cost_waits_for_beta_c_start():
    """``beta_c_start=1``: the first epoch clones exactly as without the cost (the gate's
    parameters after it equal a twin run's with ``beta_c=0``, ``loss_comm`` is 0); in the
    second, ``loss_comm`` is ``beta_c`` times the mean soft gate, in (0, beta_c), and the
    gate's parameters leave the twin's."""
    demos, _ = collect_demonstrations(replace(one_agent_env(), num_agents=3), 2, seed=2,
                                      gamma=0.99, num_envs=2)
    demos = demos[:8]

    def cloned(**options):
        torch.manual_seed(0)
        policy = build_policy(comm_preset("ucmar"), ModelConfig(hidden=16, conv_channels=4),
                              11, 3)
        gates = []  # the gate's parameters after each epoch
        icfg = ImitationConfig(episodes=2, epochs=2, minibatch=4, **options)
        rows = clone(policy, demos, icfg, kappa=0.05, beta_v=0.5, max_grad_norm=0.5,
                     on_epoch=lambda _: gates.append(
                         [p.detach().clone() for p in policy.parts.gate.parameters()]))
        return rows, gates

    def same(a, b):
        return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))

    warm, warm_gates = cloned(beta_c=0.5, beta_c_start=1)
    _, plain_gates = cloned()
    assert warm[0]["loss_comm"] == 0.0 and same(warm_gates[0], plain_gates[0])
    assert 0.0 < warm[1]["loss_comm"] < 0.5 and not same(warm_gates[1], plain_gates[1])


def test_unknown_cloning_schedule_is_refused_by_name(tiny):
    cfg = tiny()
    cfg = replace(cfg, algo=replace(cfg.algo, imitation=ImitationConfig(lr_schedule="cosine")))
    with pytest.raises(ConfigError, match="algo.imitation.lr_schedule='cosine'"):
        validate(cfg)
