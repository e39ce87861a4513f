"""The gate learned under imitation: the demonstration gain, its targets, message dropout."""

import math
from dataclasses import replace

import pytest
import torch

from ucmar.config import ConfigError, ImitationConfig, ModelConfig, comm_preset, validate
from ucmar.losses.imitation_gate import (
    conflict_risk,
    demonstration_gain,
    dropout_logits,
    gate_score,
    imitation_gate_targets,
    move_conflicts,
)

WAIT, UP, DOWN, LEFT, RIGHT = range(5)  # POGEMA's actions: (0,0), (-1,0), (1,0), (0,-1), (0,1)


def test_move_conflicts_are_vertex_and_swap_conflicts_with_the_others_expert_moves():
    # A (2,2) and B (2,3) side by side, B's expert move LEFT into A's cell; C (0,2) moves
    # DOWN to (1,2); D (5,5) waits far away; E (2,4) is inactive and never counts.
    position = torch.tensor([[[2, 2], [2, 3], [0, 2], [5, 5], [2, 4]]])
    expert = torch.tensor([[RIGHT, LEFT, DOWN, WAIT, LEFT]])
    active = torch.tensor([[True, True, True, True, False]])
    c = move_conflicts(position, expert, active)
    # A: WAIT meets B in (2,2) (vertex); UP reaches (1,2), C's next cell (vertex); RIGHT
    # swaps with B; DOWN (3,2) and LEFT (2,1) are free.
    assert c[0, 0].tolist() == [True, True, False, False, True]
    # B: WAIT stays at (2,3), which A's expert move reaches (vertex); LEFT swaps with A;
    # RIGHT (2,4) is the inactive E's cell -> free; UP (1,3) and DOWN (3,3) are free.
    assert c[0, 1].tolist() == [True, False, False, True, False]
    # C: DOWN reaches (1,2), free (A's expert move is RIGHT); WAIT stays at (0,2): free.
    assert c[0, 2].tolist() == [False] * 5
    assert c[0, 3].tolist() == [False] * 5
    # the inactive agent's own moves are scored against the others (A reaches (2,3))
    assert c[0, 4].tolist() == [False, False, False, True, False]


def test_the_conflict_score_is_the_no_message_probability_of_a_conflicting_move():
    position = torch.tensor([[[2, 2], [2, 3], [0, 2], [5, 5], [2, 4]]])
    expert = torch.tensor([[RIGHT, LEFT, DOWN, WAIT, LEFT]])
    active = torch.tensor([[True, True, True, True, False]])
    # A: pi_obs = (1/2, 1/8, 1/8, 1/8, 1/8); conflicts on WAIT, UP, RIGHT: 1/2 + 1/8 + 1/8
    logits_obs = torch.zeros(1, 5, 5)
    logits_obs[0, 0, WAIT] = math.log(4.0)
    risk = conflict_risk(logits_obs, position, expert, active)
    # B: uniform, conflicts on WAIT and LEFT: 2/5; the inactive agent scores 0
    torch.testing.assert_close(risk, torch.tensor([[0.75, 0.4, 0.0, 0.0, 0.0]]))
    # the full logits play no part: the score is the risk of acting without the message
    score = gate_score("conflict", logits_obs, logits_obs + 7.0, expert,
                       position=position, active=active)
    torch.testing.assert_close(score, risk)
    with pytest.raises(ValueError, match="position= and active="):
        gate_score("conflict", logits_obs, logits_obs, expert)


def test_the_near_score_marks_the_agents_with_another_active_agent_one_step_away():
    # A (2,2) and B (2,3) are one step apart; C (0,2) is two steps from A; D (5,5) is alone;
    # E (6,5) is one step from D but inactive, so D has no one near and E scores 0
    position = torch.tensor([[[2, 2], [2, 3], [0, 2], [5, 5], [6, 5]]])
    active = torch.tensor([[True, True, True, True, False]])
    logits = torch.zeros(1, 5, 5)
    score = gate_score("near", logits, logits, torch.zeros(1, 5, dtype=torch.long),
                       position=position, active=active)
    assert score.tolist() == [[1.0, 1.0, 0.0, 0.0, 0.0]]


def test_the_gain_is_how_much_more_likely_the_message_makes_the_expert_action():
    # pi_obs uniform over 5 actions; pi_full: action 0 has e^(ln 4) = 4 of 4 + 4 * 1 = 8
    logits_obs = torch.zeros(1, 2, 5)
    logits_full = torch.tensor([[[math.log(4.0), 0, 0, 0, 0]] * 2])
    gain = demonstration_gain(logits_obs, logits_full, torch.tensor([[0, 1]]))
    # log(4/8) - log(1/5) = log 2.5; log(1/8) - log(1/5) = log 0.625
    torch.testing.assert_close(gain, torch.tensor([[math.log(2.5), math.log(0.625)]]))


def test_kl_and_dh_scores_are_the_teacher_quantities():
    logits_obs = torch.zeros(1, 1, 5)
    logits_full = torch.tensor([[[math.log(4.0), 0, 0, 0, 0]]])
    # KL(pi_full || uniform) = sum p log(5 p) with p = (1/2, 1/8 x 4)
    kl = 0.5 * math.log(2.5) + 4 * 0.125 * math.log(0.625)
    assert gate_score("kl", logits_obs, logits_full, torch.tensor([[0]])).item() == \
        pytest.approx(kl)
    # dH = H2(uniform top-2) - H2(1/2, 1/8 renormalised to 0.8, 0.2) = ln 2 - H(0.8)
    h = -(0.8 * math.log(0.8) + 0.2 * math.log(0.2))
    assert gate_score("dh", logits_obs, logits_full, torch.tensor([[0]])).item() == \
        pytest.approx(math.log(2) - h)
    with pytest.raises(ValueError, match="score='x'"):
        gate_score("x", logits_obs, logits_full, torch.tensor([[0]]))


def test_targets_open_the_top_share_of_informative_agent_steps():
    score = torch.tensor([[3.0, 1.0, 9.0, 5.0]])
    informative = torch.tensor([[True, True, False, True]])  # the 9 has no neighbour
    # 3 informative, top half: round(1.5) = 2 of them, the 5 and the 3
    y = imitation_gate_targets(score, informative, top=0.5)
    assert y.tolist() == [[1.0, 0.0, 0.0, 1.0]]
    assert imitation_gate_targets(score, informative, top=0.0).sum() == 0
    assert imitation_gate_targets(score, informative, top=1.0).tolist() == [[1.0, 1.0, 0.0, 1.0]]
    # a margin instead: scores above 2 among the informative
    assert imitation_gate_targets(score, informative, margin=2.0).tolist() == \
        [[1.0, 0.0, 0.0, 1.0]]
    ties = imitation_gate_targets(torch.ones(1, 4), torch.ones(1, 4, dtype=torch.bool), top=0.5)
    assert ties.sum() == 2  # exactly the share, even among ties


def test_message_dropout_takes_the_no_message_logits_at_its_rate():
    obs, full = torch.zeros(200, 8, 5), torch.ones(200, 8, 5)
    assert torch.equal(dropout_logits(obs, full, 0.0), full)
    assert torch.equal(dropout_logits(obs, full, 1.0), obs)
    mixed = dropout_logits(obs, full, 0.25, generator=torch.Generator().manual_seed(0))
    share = (mixed[..., 0] == 0).float().mean().item()
    assert abs(share - 0.25) < 0.03  # 1600 draws: 3 standard errors is about 0.03
    assert ((mixed == 0).all(-1) | (mixed == 1).all(-1)).all()  # whole rows, never mixed


@pytest.mark.parametrize("score,target", [("gain", dict(gate_top=0.5)),
                                          ("conflict", dict(gate_margin=0.02)),
                                          ("near", dict(gate_margin=0.5))])
def test_cloning_trains_the_student_gate_on_its_score(tiny, score, target):
    from ucmar.strategies import build_policy
    from ucmar.training.imitation import clone, collect_demonstrations

    cfg = tiny()
    env = replace(cfg.env, num_agents=6, on_target="nothing", collision_system="soft",
                  observation="guided")
    demos, _ = collect_demonstrations(env, 4, seed=3, gamma=0.99, num_envs=4)
    torch.manual_seed(0)
    comm = replace(comm_preset("ucmar"), relative_position=5)
    comm = replace(comm, selector=replace(comm.selector, top_k=None))
    policy = build_policy(comm, ModelConfig(hidden=32, conv_channels=8, message_dim=16), 11, 7)
    icfg = ImitationConfig(episodes=4, epochs=12, minibatch=8, lr=3e-3, message_dropout=0.5,
                           gate_score=score, **target)
    rows = clone(policy, demos, icfg, kappa=0.05, beta_v=0.5, max_grad_norm=0.5)
    assert {"loss_bc_full", "loss_bc_obs", "loss_gate", "gate_rate"} <= rows[0].keys()
    assert rows[-1]["loss_gate"] < rows[0]["loss_gate"]
    assert rows[-1]["loss_bc_full"] < rows[0]["loss_bc_full"]
    assert rows[-1]["loss_bc_obs"] < rows[0]["loss_bc_obs"]
    assert 0.0 < rows[-1]["gate_target_rate"] <= 0.5


@pytest.mark.parametrize("overrides,message", [
    (dict(gate_score="gain"), "comm.gate='constant'"),
    (dict(message_dropout=1.5), "algo.imitation.message_dropout=1.5"),
    (dict(gate_top=-0.1), "algo.imitation.gate_top=-0.1"),
    (dict(gate_score="entropy"), "algo.imitation.gate_score='entropy'"),
    (dict(gate_score="conflict", gate_margin="high"), "algo.imitation.gate_margin='high'"),
])
def test_bad_imitation_gate_settings_are_refused_by_name(tiny, overrides, message):
    cfg = tiny(comm=comm_preset("always"))
    icfg = replace(ImitationConfig(episodes=2), **overrides)
    with pytest.raises(ConfigError, match=message):
        validate(replace(cfg, algo=replace(cfg.algo, imitation=icfg)))
