"""PogemaAgent in a plain pogema_v0 loop takes the actions ucmar's own evaluation takes."""

import numpy as np
import pytest
import torch
from pogema import GridConfig, pogema_v0
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.config import LOCAL_SHIELDS, OBSERVATION_CHANNELS, SWAP_SHIELDS
from ucmar.envs import PogemaEnv
from ucmar.envs.factory import with_policy_transforms
from ucmar.envs.maps import generate
from ucmar.integrations.export import export_policy
from ucmar.integrations.pogema import (
    ObservationTypeError,
    PogemaAgent,
    _mapf_views,
    observations_to_arrays,
)
from ucmar.modules import hard_gates
from ucmar.modules.shield import CollisionShield

from .conftest import tiny_parts

R, N, T = 3, 6, 12


def instance(seed=4):
    return generate("random", N, seed=seed, size=8, density=0.15)


def ucmar_actions(actor_path, inst, on_target, collision_system, core=None,
                  observation="pogema", shield="none"):
    """(T, N) greedy actions of ucmar's evaluation path (env + pickled actor; ``shield``
    one of ``config.SHIELDS`` but none: followed by that collision shield)."""
    env = PogemaEnv("random", N, size=8, max_steps=T, on_target=on_target,
                    collision_system=collision_system, obs_radius=R, batch_size=1,
                    split="eval", density=0.15, observation=observation)
    env.core.fix_instances([inst])
    env = with_policy_transforms(env, core)
    actor = torch.load(actor_path, weights_only=False)
    if shield != "none":
        actor = TensorDictSequential(actor, CollisionShield(
            local=shield in LOCAL_SHIELDS, swap=shield in SWAP_SHIELDS))
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = env.rollout(T, actor, break_when_any_done=True)
    return rollout.get(keys.ACTION)[0].numpy()


def pogema_actions(agent, inst, on_target, collision_system):
    env = pogema_v0(GridConfig(**inst.to_pogema_kwargs(), obs_radius=R, on_target=on_target,
                               collision_system=collision_system, max_episode_steps=T,
                               observation_type="MAPF", seed=0))
    obs, _ = env.reset()
    agent.reset_states()
    out = []
    while True:
        actions = agent.act(obs)
        out.append(list(actions))  # a copy: POGEMA's soft collisions rewrite refused moves
        obs, _, terminated, truncated, _ = env.step(actions)
        if all(terminated) or all(truncated):
            return np.array(out)


@pytest.mark.parametrize("strategy", ["ucmar", "ic3net"])
@pytest.mark.parametrize("file", ["policy.pt2", "policy.pt"])
@pytest.mark.parametrize("on_target", ["nothing", "finish"])
def test_same_greedy_actions_as_ucmar_evaluation(exported, strategy, file, on_target):
    _, pt, _ = exported[strategy]
    inst = instance()
    want = ucmar_actions(pt, inst, on_target, "priority")
    agent = PogemaAgent.load(pt.parent / file, greedy=True, on_target=on_target)
    got = pogema_actions(agent, inst, on_target, "priority")
    assert got.shape == want.shape and len(got) >= 2
    if on_target == "finish":  # inactive agents' actions are ignored by both envs
        moving = np.ones_like(want, dtype=bool)
        env = pogema_v0(GridConfig(**inst.to_pogema_kwargs(), obs_radius=R, on_target="finish",
                                   max_episode_steps=T, seed=0))
        env.reset()
        for t, a in enumerate(want):
            moving[t] = [env.unwrapped.grid.is_active[i] for i in range(N)]
            env.step(a.tolist())
        assert np.array_equal(got[moving], want[moving])
    else:
        assert np.array_equal(got, want)
    assert agent.last_gate.shape == (N,)


def test_recurrent_policy_pt_carries_its_state_as_ucmar_evaluation_does(tmp_path):
    parts = tiny_parts("ic3net", recurrent="gru")
    with hard_gates(parts.gate):
        torch.save(parts.actor, tmp_path / "policy.pt")
    inst = instance()
    want = ucmar_actions(tmp_path / "policy.pt", inst, "nothing", "priority", core=parts.core)
    agent = PogemaAgent.load(tmp_path / "policy.pt", greedy=True)
    assert np.array_equal(pogema_actions(agent, inst, "nothing", "priority"), want)
    # the state matters: an agent that forgets it every step acts differently
    forgetful = PogemaAgent.load(tmp_path / "policy.pt", greedy=True)
    forgetful.act = lambda obs, act=forgetful.act: (forgetful.reset_states(), act(obs))[1]
    assert not np.array_equal(pogema_actions(forgetful, inst, "nothing", "priority"), want)


def test_observation_conversion_reproduces_pogema_default_observation():
    inst = instance(seed=7)
    kwargs = dict(**inst.to_pogema_kwargs(), obs_radius=R, max_episode_steps=T, seed=0)
    mapf, _ = pogema_v0(GridConfig(**kwargs, observation_type="MAPF")).reset()
    default, _ = pogema_v0(GridConfig(**kwargs)).reset()
    obs, position, goal = observations_to_arrays(mapf)
    assert np.array_equal(obs, np.stack(default))  # goal channel clipped as POGEMA clips it
    assert np.array_equal(position, inst.starts) and np.array_equal(goal, inst.goals)


def test_refuses_other_observation_types_saying_why(exported):
    agent = PogemaAgent.load(exported["ucmar"][2], greedy=True)
    inst = instance()
    for obs_type in ("default", "POMAPF"):
        obs, _ = pogema_v0(GridConfig(**inst.to_pogema_kwargs(), obs_radius=R, seed=0,
                                      observation_type=obs_type)).reset()
        with pytest.raises(ObservationTypeError, match="observation_type='MAPF'.*positions"):
            agent.act(obs)


def test_pt2_refuses_sampling_and_bad_paths(exported, tmp_path):
    with pytest.raises(ValueError, match="greedy=True"):
        PogemaAgent.load(exported["ucmar"][2], greedy=False)
    with pytest.raises(FileNotFoundError, match="no exported policy"):
        PogemaAgent.load(tmp_path / "missing.pt2")
    (tmp_path / "x.onnx").write_text("")
    with pytest.raises(ValueError, match="neither a .pt2 nor a .pt"):
        PogemaAgent.load(tmp_path / "x.onnx")


@pytest.mark.parametrize("shield", ["pibt", "pibt_local"])
def test_the_shielded_team_takes_the_shielded_actions_of_ucmar_evaluation(exported, shield):
    """``shield="pibt"`` (or ``pibt_local``) in plain pogema_v0 (``soft``, the benchmark's
    rules): the actions ucmar's evaluation takes behind a ``CollisionShield``, which differ
    from the unshielded ones; two episodes, so the shield's priorities restart with the
    second."""
    _, pt, pt2 = exported["ucmar"]
    agent = PogemaAgent.load(pt, greedy=True, shield=shield)
    plain = PogemaAgent.load(pt, greedy=True)
    differs = False
    for inst in (instance(4), instance(5)):
        want = ucmar_actions(pt, inst, "nothing", "soft", shield=shield)
        got = pogema_actions(agent, inst, "nothing", "soft")
        assert got.shape == want.shape and np.array_equal(got, want)
        unshielded = pogema_actions(plain, inst, "nothing", "soft")
        steps = min(len(unshielded), len(got))
        differs |= not np.array_equal(unshielded[:steps], got[:steps])
    assert differs
    with pytest.raises(ValueError, match="does not give; load policy.pt"):
        PogemaAgent.load(pt2, greedy=True, shield=shield)
    with pytest.raises(ValueError, match=r"shield='cs' is not valid.*\['none', 'pibt', 'pibt_local', 'pibt_swap', 'pibt_local_swap'\]"):
        PogemaAgent.load(pt, greedy=True, shield="cs")


def test_sampled_actions_from_policy_pt_are_reproducible_under_a_seed(exported):
    agent = PogemaAgent.load(exported["ucmar"][1], greedy=False)
    inst = instance()
    torch.manual_seed(3)
    a = pogema_actions(agent, inst, "nothing", "soft")
    torch.manual_seed(3)
    b = pogema_actions(agent, inst, "nothing", "soft")
    assert np.array_equal(a, b) and set(np.unique(a)) <= set(range(5))


def exported_tiny_actor(root, in_channels):
    """``root`` holding ``policy.pt`` and ``policy.pt2`` of a tiny ucmar actor that reads
    ``in_channels``-channel views."""
    parts = tiny_parts("ucmar", in_channels=in_channels)
    with hard_gates(parts.gate):
        torch.save(parts.actor, root / "policy.pt")
    export_policy(parts, root / "policy.pt2")
    return root


@pytest.fixture(scope="module")
def guided(tmp_path_factory):
    """A tiny ucmar actor trained on env.observation=guided (3 + 4 guidance channels)."""
    return exported_tiny_actor(tmp_path_factory.mktemp("guided"), 7)


@pytest.fixture(scope="module")
def with_history(tmp_path_factory):
    """A tiny ucmar actor of env.observation=guided_history (the guided 7 + the agents a
    step before)."""
    return exported_tiny_actor(tmp_path_factory.mktemp("history"), 8)


@pytest.fixture(scope="module")
def with_priority(tmp_path_factory):
    """A tiny ucmar actor of env.observation=guided_priority (the guided 7 + the priority
    bits)."""
    return exported_tiny_actor(tmp_path_factory.mktemp("priority"),
                               OBSERVATION_CHANNELS["guided_priority"])


@pytest.mark.parametrize("observation", ["guided", "guided_history", "guided_priority"])
@pytest.mark.parametrize("file", ["policy.pt2", "policy.pt"])
@pytest.mark.parametrize("on_target", ["nothing", "finish"])
def test_guided_policies_take_the_actions_of_ucmar_evaluation(request, observation, file,
                                                              on_target):
    root = request.getfixturevalue({"guided": "guided", "guided_history": "with_history",
                                    "guided_priority": "with_priority"}[observation])
    insts = [instance(seed) for seed in (4, 5)]  # a second episode: other map, other goals
    agent = PogemaAgent.load(root / file, greedy=True, on_target=on_target)
    for inst in insts:
        # "priority": plain pogema_v0's soft rules lose agents from its occupancy grid
        # (docs/environment.md), which ucmar's env repairs, so the two episodes could part
        want = ucmar_actions(root / "policy.pt", inst, on_target, "priority",
                             observation=observation)
        got = pogema_actions(agent, inst, on_target, "priority")
        assert got.shape == want.shape and len(got) >= 2
        if on_target == "nothing":
            assert np.array_equal(got, want)
        else:  # finished agents' actions are ignored: compare the first two steps
            assert np.array_equal(got[:2], want[:2])


@pytest.mark.parametrize("shield", ["pibt_swap", "pibt_local_swap"])
def test_the_swap_shields_take_the_actions_of_ucmar_evaluation(guided, shield):
    """The swap shields read the guidance channels PogemaAgent builds: the same actions as
    ucmar's evaluation behind ``CollisionShield(swap=True)``; a policy without those
    channels is refused by name. (Under ``priority``, as the guided policies' test above:
    plain pogema_v0's ``soft`` rules lose agents from its occupancy grid.)"""
    agent = PogemaAgent.load(guided / "policy.pt", greedy=True, shield=shield)
    for inst in (instance(4), instance(5)):
        want = ucmar_actions(guided / "policy.pt", inst, "nothing", "priority",
                             observation="guided", shield=shield)
        got = pogema_actions(agent, inst, "nothing", "priority")
        assert got.shape == want.shape and np.array_equal(got, want)


def test_a_swap_shield_needs_the_guidance_channels(exported):
    with pytest.raises(ValueError, match=r"shield='pibt_swap' reads the guidance channels"):
        PogemaAgent.load(exported["ucmar"][1], greedy=True, shield="pibt_swap")


def test_pogema_agent_builds_the_priority_bits_of_ucmar_env(with_priority):
    # the same instance and joint actions in ucmar's env and in pogema_v0: the priority
    # planes PogemaAgent adds equal the env's at every step
    inst = instance()
    env = PogemaEnv("random", N, size=8, max_steps=T, on_target="nothing",
                    collision_system="priority", obs_radius=R, batch_size=1, split="eval",
                    density=0.15, observation="guided_priority")
    env.core.fix_instances([inst])
    plain = pogema_v0(GridConfig(**inst.to_pogema_kwargs(), obs_radius=R, on_target="nothing",
                                 collision_system="priority", max_episode_steps=T,
                                 observation_type="MAPF", seed=0))
    agent = PogemaAgent.load(with_priority / "policy.pt", greedy=True)
    agent.reset_states()
    td, (obs, _) = env.reset(), plain.reset()
    rng = np.random.default_rng(1)
    first = OBSERVATION_CHANNELS["guided"]
    for _ in range(T - 1):
        views, position, goal = _mapf_views(obs, agent._guide)
        planes = agent._priority_planes(position, goal, views.shape[1])  # (N, S, S, K)
        want = td.get(keys.OBSERVATION)[0, :, first:].numpy()  # (N, K, S, S)
        np.testing.assert_array_equal(np.moveaxis(planes, -1, 1), want)
        actions = rng.integers(0, 5, size=N)
        td.set(keys.ACTION, torch.from_numpy(actions)[None])
        td = env.step(td).get("next")
        obs, *_ = plain.step(actions.tolist())
    assert agent._priority[0].max() >= 1  # the steps off the goal did count up


def test_guidance_views_from_mapf_observations_by_hand(guided):
    # a 3x5 room with a wall in the middle row; agent at (0, 0), goal at (2, 4): both ways
    # round the wall are 6 moves, so from the start "down" and "right" lead nearer
    grid = ".....\n.###.\n....."
    env = pogema_v0(GridConfig(map=grid, agents_xy=[[0, 0]], targets_xy=[[2, 4]],
                               obs_radius=1, max_episode_steps=8, observation_type="MAPF",
                               seed=0))
    obs, _ = env.reset()
    agent = PogemaAgent.load(guided / "policy.pt", greedy=True)
    views = agent._guidance(obs)  # (1, 4, 3, 3): up, down, left, right
    assert views.shape == (1, 4, 3, 3)
    assert views[0, :, 1, 1].tolist() == [0, 1, 0, 1]  # the agent's cell
    assert views[0, :, 1, 2].tolist() == [0, 0, 0, 1]  # (0, 1): distance 5, right gives 4
    assert views[0, :, 2, 1].tolist() == [0, 1, 0, 0]  # (1, 0): 5 moves, down gives 4
    assert views[0, :, 2, 2].tolist() == [0, 0, 0, 0]  # (1, 1): a wall
    assert not views[0, :, 0].any()  # the row above the map: outside, no guidance


def test_a_policy_of_other_channels_is_refused_saying_why(tmp_path):
    parts = tiny_parts("none", in_channels=5)
    with hard_gates(parts.gate):
        torch.save(parts.actor, tmp_path / "policy.pt")
    with pytest.raises(ValueError, match="reads 5-channel observations.*POGEMA's 3.*"
                                         "guidance channels \\(7.*step before \\(8"):
        PogemaAgent.load(tmp_path / "policy.pt", greedy=True)


def test_a_guided_policy_needs_the_global_obstacles(guided):
    agent = PogemaAgent.load(guided / "policy.pt", greedy=True)
    obs, _ = pogema_v0(GridConfig(**instance().to_pogema_kwargs(), obs_radius=R, seed=0,
                                  observation_type="MAPF")).reset()
    for o in obs:
        del o["global_obstacles"]
    with pytest.raises(ObservationTypeError, match="global_obstacles"):
        agent.act(obs)


def reference_inputs(observations):
    """The conversion PogemaAgent made before it built its views channels last from the
    episode's grids (issue 26): POGEMA's own local obstacles and agents, the clipped goal,
    and the guidance windows of :func:`ucmar.envs.guidance.guidance_views`, stacked
    ``(N, 7, S, S)`` C-contiguous."""
    from ucmar.envs.guidance import goal_distances, guidance, guidance_views

    side = observations[0]["obstacles"].shape[-1]
    r = (side - 1) // 2
    xy = np.array([o["global_xy"] for o in observations], dtype=np.int64)
    target = np.array([o["global_target_xy"] for o in observations], dtype=np.int64)
    n = len(observations)
    goal = np.zeros((n, side, side), dtype=np.float32)
    d = np.clip(xy - target, -r, r)
    goal[np.arange(n), r - d[:, 0], r - d[:, 1]] = 1.0
    local = [np.stack([np.asarray(o[k], dtype=np.float32) for o in observations])
             for k in ("obstacles", "agents")]
    guide = guidance(goal_distances(np.asarray(observations[0]["global_obstacles"]), target))
    views = np.concatenate([np.stack([*local, goal], 1), guidance_views(guide, xy, r)], 1)
    return np.ascontiguousarray(views), xy - r


def agents_td(obs, position):
    n = obs.shape[0]
    group = TensorDict({"observation": obs, "position": position,
                        "active": torch.ones(n, dtype=torch.bool)}, batch_size=[n])
    return TensorDict({keys.GROUP: group}, batch_size=[])


@pytest.fixture(scope="module")
def benchmark_shaped(tmp_path_factory):
    """A tiny actor of +experiment=pogema_benchmark_random's form: guided views, every
    agent within the radius a neighbour (top_k=None), sender offsets."""
    root = tmp_path_factory.mktemp("benchmark_shaped")
    parts = tiny_parts("ucmar", seed=2, in_channels=7, top_k=None, radius=3.0,
                       relative_position=3)  # seed 2: about half the gates open
    with hard_gates(parts.gate):
        torch.save(parts.actor, root / "policy.pt")
    export_policy(parts, root / "policy.pt2")
    return root


def test_fast_path_takes_the_reference_path_actions_logits_and_gates(benchmark_shaped):
    """Issue 26's faster PogemaAgent against the path it replaced, on a fixed 24-agent
    soft-collision episode: at every step the channels-last views hold the reference
    views' numbers, the actor's network on them gives bitwise the reference logits, and
    both files act as the whole pickled actor (ProbabilisticActor, DETERMINISTIC) does on
    the reference inputs, gates included."""
    from ucmar.integrations.pogema import _mapf_views

    actor = torch.load(benchmark_shaped / "policy.pt", weights_only=False)
    agents = {f: PogemaAgent.load(benchmark_shaped / f, greedy=True)
              for f in ("policy.pt", "policy.pt2")}
    assert agents["policy.pt"]._runner.network is not None  # the fast greedy path is taken
    inst = generate("random", 24, seed=3, size=12, density=0.2)
    env = pogema_v0(GridConfig(**inst.to_pogema_kwargs(), obs_radius=R, on_target="nothing",
                               collision_system="soft", max_episode_steps=T,
                               observation_type="MAPF", seed=0))
    obs, _ = env.reset()
    for agent in agents.values():
        agent.reset_states()
    gates, actions = [], []
    for _ in range(T):
        ref_obs, ref_pos = reference_inputs(obs)
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            want = actor(agents_td(torch.from_numpy(ref_obs), torch.from_numpy(ref_pos)))
        fast = agents["policy.pt"]
        views, position, _ = _mapf_views(obs, fast._guide)
        fast_obs = torch.from_numpy(views).permute(0, 3, 1, 2)
        assert fast_obs.is_contiguous(memory_format=torch.channels_last)
        assert torch.equal(fast_obs, torch.from_numpy(ref_obs))
        assert np.array_equal(position, ref_pos)
        with torch.inference_mode():
            got = fast._runner.network(agents_td(fast_obs, torch.from_numpy(position)))
        assert torch.equal(got.get(keys.LOGITS), want.get(keys.LOGITS))
        want_action = want.get(keys.ACTION).tolist()
        want_gate = want.get(keys.GATE).reshape(24).numpy()
        for agent in agents.values():
            assert agent.act(obs) == want_action
            assert np.array_equal(agent.last_gate, want_gate)
        gates.append(want_gate)
        actions.append(want_action)
        obs, _, terminated, truncated, _ = env.step(want_action)
        if all(terminated) or all(truncated):
            break
    assert len(gates) == T and 0 < np.mean(gates) < 1  # open and closed gates were checked
    assert len(np.unique(actions)) > 1
