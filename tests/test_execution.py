"""The actor as it runs at execution (ucmar.execution): the numbers of the evaluation
before the Execution object existed, the gate overrides' invariants (Bernoulli p=1 is all
open, p=0 closes every gate, the draws leave the env's and the actions' streams alone, the
rate is p), the settings restored on exit, bad overrides refused by name, and the collision
shield: a shielded policy never bumps into a wall or an agent."""

from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import exploration_type

from ucmar import keys
from ucmar.config import EnvConfig, ModelConfig, comm_preset
from ucmar.envs.factory import make_env_from_config
from ucmar.evaluation import evaluate_execution, evaluate_policy
from ucmar.execution import (
    GATE_OVERRIDES,
    OPEN_GATE,
    Execution,
    GateOverride,
    _OverrideHook,
    action_exploration,
)
from ucmar.strategies import build_policy

ENV = EnvConfig(family="random", num_agents=4, size=10, max_steps=24, obs_radius=3,
                map_options={"density": 0.2})
MODEL = ModelConfig(hidden=16, conv_channels=8, message_dim=16, quantiles=4)


def wide_policy(strategy: str = "ucmar", **comm):
    """An untrained policy with wide random weights (gates and actions vary with the view)."""
    torch.manual_seed(1)
    policy = build_policy(replace(comm_preset(strategy), **comm), MODEL, 7, 3)
    with torch.no_grad():
        for p in policy.actor.parameters():
            p.normal_(0.0, 0.6)
    return policy.eval()


def rollout(execution: Execution, env_cfg: EnvConfig = ENV, num_envs: int = 4, seed: int = 0):
    """One ``(num_envs, T)`` held-out rollout of ``execution``, torch seeded with ``seed``."""
    env = execution.env(make_env_from_config(env_cfg, num_envs=num_envs, seed=0, split="eval"))
    env.set_seed(seed)
    with execution.running(seed) as actor:
        return env.rollout(env_cfg.max_steps, actor, break_when_any_done=False)


def episodes(execution: Execution, n: int = 6):
    return evaluate_execution(execution, ENV, episodes=n, num_envs=3, seed=2).episodes


def assert_same_episodes(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_evaluation_numbers_are_those_of_the_code_before_execution():
    """The per-episode numbers below were printed by ``evaluate_policy`` as it was before
    the :class:`Execution` object (the execution settings assembled by hand in it, commit
    2e38531): the same policy, env and seeds give the same numbers now."""
    policy = wide_policy(tau_exec=0.45)
    parts = policy.parts
    common = dict(episodes=6, num_envs=4, seed=3, hard_gate=parts.gate, head=parts.head)
    results = {"sampled": evaluate_policy(policy.actor, ENV, **common).episodes,
               "greedy": evaluate_policy(policy.actor, ENV, greedy=True, **common).episodes,
               "hot": evaluate_policy(policy.actor, ENV, temperature=2.0, **common).episodes}
    expected = {
        ("sampled", "gate_rate"): [0.7604166865348816, 0.6354166865348816, 0.75, 0.8125, 0.25,
                                 0.6666666865348816],
        ("sampled", "messages_per_agent_step"): [1.2083333730697632, 1.90625, 1.75,
                                               1.7604166269302368, 0.375, 1.6875],
        ("greedy", "gate_rate"): [0.7604166865348816, 0.6354166865348816, 0.75, 0.875, 0.25,
                                0.7708333134651184],
        ("greedy", "messages_per_agent_step"): [1.2083333730697632, 1.90625, 1.75, 2.125, 0.375,
                                              2.2916667461395264],
        ("hot", "gate_rate"): [0.7395833134651184, 0.65625, 0.5208333134651184, 0.65625, 0.25,
                             0.6666666865348816],
        ("hot", "messages_per_agent_step"): [1.1875, 1.96875, 0.8333333134651184,
                                           1.1979166269302368, 0.375, 1.53125],
    }
    for (actions, metric), values in expected.items():
        assert results[actions][metric].tolist() == pytest.approx(values, abs=1e-6), metric
    # evaluate_policy is the Execution that evaluate_execution runs
    execution = Execution.of(policy)
    assert_same_episodes(
        evaluate_execution(execution, ENV, episodes=6, num_envs=4, seed=3).episodes,
        results["sampled"])


def test_bernoulli_one_is_open_and_both_are_an_own_gate_open_everywhere():
    # execution threshold 0: g = 1[g_hat > 0], open for every active agent
    policy = wide_policy(tau_exec=0.0)
    own = Execution.of(policy)
    a, b, c = (episodes(own.with_options(gate_override=g))
               for g in (GateOverride(), OPEN_GATE, GateOverride.bernoulli(1.0, seed=5)))
    assert (a["gate_rate"] == 1).all()
    assert_same_episodes(a, b)
    assert_same_episodes(b, c)
    ra, rb = (rollout(own.with_options(gate_override=g)) for g in (GateOverride(), OPEN_GATE))
    assert torch.equal(ra.get(keys.ACTION), rb.get(keys.ACTION))
    assert torch.equal(ra.get(keys.Z_FUSE), rb.get(keys.Z_FUSE))


def test_bernoulli_zero_closes_every_gate_as_a_closed_own_gate_does():
    # execution threshold 1: g = 1[g_hat > 1], closed everywhere: no message reaches anyone
    policy = wide_policy(tau_exec=1.0)
    own = Execution.of(policy)
    closed = own.with_options(gate_override=GateOverride.bernoulli(0.0))
    a, b = episodes(own), episodes(closed)
    assert (a["gate_rate"] == 0).all() and (a["messages_per_agent_step"] == 0).all()
    assert_same_episodes(a, b)
    r = rollout(closed)
    assert torch.equal(r.get(keys.Z_FUSE), r.get(keys.Z_OBS))  # Fuse(z, 0) = z


def test_the_override_reaches_the_fusion():
    policy = wide_policy()
    own, opened = (rollout(Execution.of(policy, gate_override=g))
                   for g in (GateOverride(), OPEN_GATE))
    assert 0 < float(own.get(keys.GATE).mean()) < 1
    assert (opened.get(keys.GATE).squeeze(-1)[opened.get(keys.ACTIVE)] == 1).all()
    assert not torch.equal(own.get(keys.Z_FUSE), opened.get(keys.Z_FUSE))
    assert not torch.equal(own.get(keys.ACTION), opened.get(keys.ACTION))


def test_the_bernoulli_draws_leave_the_env_and_action_streams_alone():
    """``none`` sends zero messages, so its actions cannot depend on the gate: with any
    override the sampled actions and the paths are those of its own gate, only the gate
    differs."""
    policy = wide_policy("none")
    runs = {g.label: rollout(Execution.of(policy, gate_override=g), seed=4)
            for g in (GateOverride(), GateOverride.bernoulli(0.5, seed=9), OPEN_GATE)}
    own = runs["own"]
    for r in runs.values():
        assert torch.equal(r.get(keys.ACTION), own.get(keys.ACTION))
        assert torch.equal(r.get(("next", keys.POSITION)), own.get(("next", keys.POSITION)))
    rates = {k: float(r.get(keys.GATE).mean()) for k, r in runs.items()}
    assert rates["own"] == 0 and 0.3 < rates["bernoulli(p=0.5)"] < 0.7 and rates["open"] > 0.9


@pytest.mark.parametrize("p", [0.1, 0.3, 0.8])
def test_the_bernoulli_rate_is_p_on_many_agent_steps(p):
    policy = wide_policy()
    env = replace(ENV, num_agents=8, size=12, max_steps=32, on_target="nothing")
    r = rollout(Execution.of(policy, gate_override=GateOverride.bernoulli(p, seed=3)), env,
                num_envs=16)
    active = r.get(keys.ACTIVE)
    gate = r.get(keys.GATE).squeeze(-1)
    assert active.sum() == 16 * 32 * 8  # 4096 agent-steps: the rate's sd is below 0.008
    assert float(gate[active].mean()) == pytest.approx(p, abs=0.03)
    assert (gate[~active] == 0).all()


def test_the_near_gate_opens_where_another_active_agent_is_within_d_cells():
    """Hand-placed agents, distances worked out by hand: by Chebyshev (0, 0) and (2, 1) are
    2 apart, (2, 1) and (5, 5) 4 apart, (5, 5) and (9, 9) 4 apart; the inactive (5, 6)
    beside (5, 5) does not count, and an inactive agent's own gate stays shut."""
    position = torch.tensor([[[0, 0], [2, 1], [5, 5], [9, 9], [5, 6]]])
    active = torch.tensor([[True, True, True, True, False]])
    expected = {  # Manhattan 3, 7, 8 and squared Euclidean 5, 25, 32 for the same pairs
        (1, "chebyshev"): [0, 0, 0, 0, 0], (2, "chebyshev"): [1, 1, 0, 0, 0],
        (4, "chebyshev"): [1, 1, 1, 1, 0], (2, "manhattan"): [0, 0, 0, 0, 0],
        (3, "manhattan"): [1, 1, 0, 0, 0], (8, "manhattan"): [1, 1, 1, 1, 0],
        (2, "euclidean"): [0, 0, 0, 0, 0], (5, "euclidean"): [1, 1, 1, 0, 0]}
    for (d, metric), want in expected.items():
        td = TensorDict({keys.POSITION: position, keys.ACTIVE: active,
                         keys.GATE: torch.full((1, 5, 1), 0.5)}, batch_size=[1])
        out = _OverrideHook(GateOverride.near(d, metric))(None, (td,), td)
        assert out.get(keys.GATE).squeeze(-1).tolist() == [want], (d, metric)
        assert out.get(keys.GATE_WEIGHT).squeeze(-1).tolist() == [want], (d, metric)
    assert GateOverride.near(3).label == "near(d=3)"
    assert GateOverride.near(1, "manhattan").label == "near(d=1, manhattan)"


def test_the_bernoulli_draws_repeat_with_their_seed_and_change_with_it():
    policy = wide_policy("none")
    a, b, c = (rollout(Execution.of(policy, gate_override=GateOverride.bernoulli(0.5, seed=s)))
               for s in (1, 1, 2))
    assert torch.equal(a.get(keys.GATE), b.get(keys.GATE))
    assert not torch.equal(a.get(keys.GATE), c.get(keys.GATE))


def test_every_setting_comes_back_after_running():
    policy = wide_policy(tau_exec=0.45)
    gate, head = policy.parts.gate, policy.parts.head
    before = (gate.hard, gate.threshold, head.temperature, exploration_type())
    rng = torch.random.get_rng_state()
    execution = Execution.of(policy, greedy=True, temperature=0.5,
                             gate_override=GateOverride.bernoulli(0.5))
    with execution.running(seed=7) as actor:
        assert actor is policy.actor
        assert gate.hard is True and gate.threshold == 0.45 and head.temperature == 0.5
        assert exploration_type() == action_exploration(True) and len(gate._forward_hooks) == 1
        assert not torch.is_grad_enabled()
        torch.rand(3)
    assert (gate.hard, gate.threshold, head.temperature, exploration_type()) == before
    assert len(gate._forward_hooks) == 0 and torch.is_grad_enabled()
    assert torch.equal(torch.random.get_rng_state(), rng)


def test_bad_overrides_and_options_are_refused_by_name():
    with pytest.raises(ValueError, match=r"'coin'.*\['own', 'bernoulli', 'open', 'near'\]"):
        GateOverride("coin")
    assert GATE_OVERRIDES == ("own", "bernoulli", "open", "near")
    for bad in (0, 1.5, True, None):
        with pytest.raises(ValueError, match=rf"distance={bad!r} is not valid"):
            GateOverride("near", distance=bad)
    with pytest.raises(ValueError, match=r"metric='taxi' is not valid.*'manhattan'"):
        GateOverride.near(1, "taxi")
    with pytest.raises(ValueError, match=r"'open' takes no distance"):
        GateOverride("open", distance=2)
    with pytest.raises(ValueError, match=r"p=1.5"):
        GateOverride.bernoulli(1.5)
    with pytest.raises(ValueError, match=r"p=None"):
        GateOverride("bernoulli")
    with pytest.raises(ValueError, match=r"'open' takes no rate"):
        GateOverride("open", 0.5)
    with pytest.raises(ValueError, match="needs a policy with a gate"):
        Execution(torch.nn.Identity(), gate_override=OPEN_GATE)
    with pytest.raises(ValueError, match="temperature=0"):
        Execution(torch.nn.Identity(), temperature=0)
    with pytest.raises(ValueError, match=r"shield='cs' is not valid.*\['none', 'pibt', 'pibt_local', 'pibt_swap', 'pibt_local_swap'\]"):
        Execution(torch.nn.Identity(), shield="cs")


@pytest.mark.parametrize("on_target", ["finish", "nothing"])
def test_a_shielded_policy_never_bumps_into_an_agent_or_a_wall(on_target):
    """Crowded ``soft`` maps: the untrained policy's own moves are refused often (blocked by
    an agent or a wall); CS-PIBT's never are, arrived agents leaving the map included."""
    crowded = replace(ENV, num_agents=14, size=7, collision_system="soft", on_target=on_target)
    bumps = {}
    for shield in ("none", "pibt", "pibt_local"):
        out = rollout(Execution.of(wide_policy(), shield=shield), crowded)
        bumps[shield] = (int(out.get(("next", keys.COLLISIONS)).max()),  # counts of every step
                         int(out.get(("next", keys.OBSTACLE_BUMPS)).max()))
    assert min(bumps["none"]) > 0
    assert bumps["pibt"] == (0, 0)
    # each agent's step over its view (radius 3 on a 7x7 map): never a wall, and fewer
    # collisions than unshielded (two views' steps may still conflict)
    assert bumps["pibt_local"][1] == 0 and bumps["pibt_local"][0] < bumps["none"][0]


def test_one_held_out_env_serves_every_method_with_the_instances_of_its_own():
    """The pipeline evaluates the policy and the references on one env
    (:func:`~ucmar.evaluation.evaluation_env`): every round re-seeds it, so each method gets
    the numbers an env of its own gives, a recurrent policy's transforms over it included."""
    from ucmar.evaluation import AStarPolicy, UniformRandomPolicy, evaluation_env

    torch.manual_seed(1)
    recurrent = build_policy(comm_preset("ucmar"), replace(MODEL, recurrent="gru"), 7, 3)
    methods = {"policy": lambda: Execution.of(wide_policy()),
               "recurrent": lambda: Execution.of(recurrent),
               "uniform": lambda: Execution(UniformRandomPolicy()),
               "astar": lambda: Execution(AStarPolicy(ENV.obs_radius))}
    held_out = dict(episodes=5, num_envs=3, seed=2)
    shared = evaluation_env(ENV, episodes=5, num_envs=3)
    for make in methods.values():
        alone = evaluate_execution(make(), ENV, **held_out).episodes
        assert_same_episodes(evaluate_execution(make(), ENV, **held_out, env=shared).episodes,
                             alone)
    with pytest.raises(ValueError, match=r"env has batch size \(3,\).*needs \(2,\)"):
        evaluate_execution(Execution(UniformRandomPolicy()), ENV, episodes=5, num_envs=2,
                           env=shared)
