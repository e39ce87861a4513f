"""The native POGEMA env: specs, agreement with pogema_v0, hand-worked scenarios."""

import numpy as np
import pytest
import torch
from pogema import GridConfig, pogema_v0
from torchrl.envs.utils import check_env_specs

from ucmar import keys
from ucmar.envs import PogemaEnv, episode_seed, make_env
from ucmar.envs.pogema import PogemaBatch
from ucmar.metrics import episode_metrics

WAIT, UP, DOWN, LEFT, RIGHT = range(5)


def scripted(env, actions):
    """Roll ``env`` (unbatched) with a fixed list of per-step joint actions."""
    td = env.reset()
    steps = []
    for a in actions:
        td.set(keys.ACTION, torch.tensor(a))
        td = env.step(td)
        steps.append(td.clone())
        td = env.step_mdp(td) if hasattr(env, "step_mdp") else td.get("next")
        if steps[-1].get(("next", "done")).all():
            break
    return torch.stack(steps)


def scripted_views(env, actions) -> np.ndarray:
    """The ``(T + 1, N, C, S, S)`` views of ``env`` (unbatched) at its reset and after each
    of the per-step joint ``actions``."""
    td = env.reset()
    out = [td.get(keys.OBSERVATION).numpy()]
    for a in actions:
        td.set(keys.ACTION, torch.tensor(a))
        td = env.step(td).get("next")
        out.append(td.get(keys.OBSERVATION).numpy())
    return np.stack(out)


@pytest.mark.parametrize("family", ["random", "mazes", "warehouse"])
@pytest.mark.parametrize("batch_size", [None, 3])
def test_check_env_specs(family, batch_size):
    opts = {"preset": "small"} if family == "warehouse" else {}
    env = make_env(family, num_agents=4, batch_size=batch_size, max_steps=8, **opts)
    check_env_specs(env)
    td = env.rollout(20, break_when_any_done=False)
    n = 4
    lead = (3, 20) if batch_size else (20,)
    assert td.get(keys.OBSERVATION).shape == (*lead, n, 3, 11, 11)
    assert td.get(keys.POSITION).dtype == torch.int64
    assert td.get(("next", *keys.REWARD)).shape == (*lead, n, 1)
    assert td.get(("next", "done")).shape == (*lead, 1)


@pytest.mark.parametrize("collision_system", ["priority", "block_both"])
@pytest.mark.parametrize("on_target", ["finish", "nothing"])
def test_agrees_with_pogema_v0_step_by_step(collision_system, on_target):
    """Same instance and actions: observations, positions and activity match pogema_v0."""
    n, size, density, seed, steps = 6, 10, 0.3, 3, 40
    core = PogemaBatch("random", n, size=size, seed=seed, max_steps=steps, on_target=on_target,
                       collision_system=collision_system, density=density)
    ours = core.reset()
    ref = pogema_v0(GridConfig(num_agents=n, size=size, density=density, obs_radius=5,
                               seed=episode_seed(seed, "train", 0, 0), max_episode_steps=steps,
                               on_target=on_target, collision_system=collision_system))
    obs, _ = ref.reset()
    rng = np.random.default_rng(0)
    for _ in range(steps):
        np.testing.assert_array_equal(ours["observation"][0], np.stack(obs))
        xy = np.array(ref.unwrapped.grid.positions_xy) - 5
        np.testing.assert_array_equal(ours["position"][0], xy)
        actions = rng.integers(0, 5, size=n)
        ours = core.step(actions[None])
        obs, rew, term, trunc, _ = ref.step(actions.tolist())
        active = np.array([ref.unwrapped.grid.is_active[i] for i in range(n)])
        np.testing.assert_array_equal(ours["active"][0], active)
        if all(term) or all(trunc):
            assert ours["terminated"][0] or ours["truncated"][0]
            break


def corridor_env(map_str, n, collision_system="priority", max_steps=3, on_target="finish"):
    return make_env("file", num_agents=n, map_str=map_str, collision_system=collision_system,
                    max_steps=max_steps, on_target=on_target)


def test_head_on_corridor_priority_collisions_by_hand():
    # cols: 0 . | 1 a | 2 B | 3 . | 4 A | 5 b | 6 .   a walks right, b walks left.
    # step 1: a 1->2, b 5->4.  step 2: a 2->3, b blocked by a (3 taken first): b +1.
    # step 3: a blocked by b at 4: a +1; b blocked by a at 3: b +1.  total 3, nobody arrives.
    env = corridor_env(".aB.Ab.", 2)
    roll = scripted(env, [[RIGHT, LEFT]] * 3)
    assert roll.get(("next", *keys.POSITION))[-1].tolist() == [[0, 3], [0, 4]]
    assert roll.get(("next", *keys.COLLISIONS))[-1].tolist() == [1, 2]
    m = episode_metrics(roll)
    assert m["collisions"].tolist() == [3.0]
    assert m["success_rate"].tolist() == [0.0] and m["episode_success"].tolist() == [0.0]
    assert m["sum_of_costs"].tolist() == [6.0]  # 3 + 3, L for both
    assert m["makespan"].tolist() == [3.0]  # nobody arrived: L


def test_head_on_corridor_block_both_by_hand():
    # step 1 both move; steps 2 and 3 both want cell 3: block_both refuses both -> 2 + 2.
    env = corridor_env(".aB.Ab.", 2, collision_system="block_both")
    roll = scripted(env, [[RIGHT, LEFT]] * 3)
    assert roll.get(("next", *keys.COLLISIONS))[-1].tolist() == [2, 2]


def test_arrival_and_a_never_arriving_agent_by_hand():
    # a at col 0 reaches its goal at col 3 on step 3 and leaves the map; b, in a 1-row map,
    # pushes up into the border every step: 5 bumps, never arrives, episode truncated at 5.
    env = corridor_env("a..A.b.B", 2, max_steps=5)
    roll = scripted(env, [[RIGHT, UP]] * 3 + [[WAIT, UP]] * 2)
    assert roll.shape[0] == 5
    nxt = roll.get("next")
    assert nxt.get(keys.ACTIVE)[2].tolist() == [False, True]  # a left the map at step 3
    assert nxt.get(keys.TERMINATED)[2, 0].item() and not nxt.get("done")[2].item()
    assert nxt.get("truncated")[-1].item() and not nxt.get("terminated")[-1].item()
    assert nxt.get(keys.REWARD)[:, 0, 0].tolist() == [0, 0, 1, 0, 0]
    m = episode_metrics(roll)
    assert m["success_rate"].tolist() == [0.5]
    assert m["episode_success"].tolist() == [0.0]
    assert m["sum_of_costs"].tolist() == [8.0]  # 3 + L=5
    assert m["makespan"].tolist() == [3.0]
    assert m["obstacle_bumps"].tolist() == [5.0]
    assert m["collisions"].tolist() == [0.0]


def test_metrics_agree_with_pogema_under_nothing():
    # Both agents walk straight to their goals and stay: t_a = 2, t_b = 3.
    # pogema (on_target="nothing"): SoC = sum of solve steps + N, makespan = last + 1.
    map_str = "a.A.\nb..B"
    actions = [[RIGHT, RIGHT], [RIGHT, RIGHT], [WAIT, RIGHT]]
    env = corridor_env(map_str, 2, max_steps=8, on_target="nothing")
    roll = scripted(env, actions)
    m = episode_metrics(roll)
    inst = env.instance()
    ref = pogema_v0(GridConfig(**inst.to_pogema_kwargs(), obs_radius=5, max_episode_steps=8,
                               on_target="nothing", seed=0))
    ref.reset()
    for a in actions:
        *_, infos = ref.step(a)
    ref_m = infos[0]["metrics"]
    assert m["success_rate"].item() == ref_m["ISR"] == 1.0
    assert m["episode_success"].item() == ref_m["CSR"] == 1.0
    assert m["sum_of_costs"].item() == ref_m["SoC"] == 5.0
    assert m["makespan"].item() == ref_m["makespan"] == 3.0


def test_soft_collisions_keep_every_agent_visible():
    # a follows b to the right. POGEMA 1.4.0's soft system drops a from its agents
    # channel after this move; ucmar rebuilds it, so both agents see themselves.
    env = corridor_env("ab...BA", 2, collision_system="soft", max_steps=4)
    roll = scripted(env, [[RIGHT, RIGHT]])
    nxt = roll.get("next")
    assert nxt.get(keys.POSITION)[0].tolist() == [[0, 1], [0, 2]]
    centre = nxt.get(keys.OBSERVATION)[0, :, 1, 5, 5]
    assert centre.tolist() == [1.0, 1.0]
    # and raw pogema shows the bug this guards against
    ref = pogema_v0(GridConfig(**env.instance().to_pogema_kwargs(), obs_radius=5,
                               collision_system="soft", seed=0))
    ref.reset()
    obs, *_ = ref.step([RIGHT, RIGHT])
    assert obs[0][1, 5, 5] == 0.0


def test_seeding_same_seed_same_instance_and_splits_disjoint():
    a = make_env("random", 8, seed=5)
    b = make_env("random", 8, seed=5)
    c = make_env("random", 8, seed=6)
    a.reset(), b.reset(), c.reset()
    assert a.instance() == b.instance()
    assert a.instance() != c.instance()
    train = {episode_seed(s, "train", b, e) for s in range(3) for b in range(4) for e in range(5)}
    held = {episode_seed(s, "eval", b, e) for s in range(3) for b in range(4) for e in range(5)}
    assert max(train) < 2**31 <= min(held)


def test_batched_env_resets_each_slot_on_its_own():
    env = make_env("random", 2, size=6, batch_size=2, max_steps=4, seed=1)
    roll = env.rollout(10, break_when_any_done=False)
    done = roll.get(("next", "done"))[..., 0]
    steps = roll.get("step_count")[..., 0]
    # step counters restart after each done, per slot
    for b in range(2):
        for t in range(1, 10):
            expected = 0 if done[b, t - 1] else steps[b, t - 1] + 1
            assert steps[b, t] == expected
    assert done.any()


def test_shaping_reward_is_distance_progress():
    # a walks 1 step toward its goal 3 cells away: shaping 0.5 * (3 - 2) = 0.5, minus 0.1 cost
    env = make_env("file", num_agents=1, map_str="a..A", max_steps=5,
                   reward={"shaping": 0.5, "step_cost": 0.1})
    roll = scripted(env, [[RIGHT], [LEFT]])
    r = roll.get(("next", *keys.REWARD))[:, 0, 0]
    assert r.tolist() == pytest.approx([0.4, -0.6])


def test_team_reward_is_the_mean():
    env = make_env("file", num_agents=2, map_str="aA.\nb.B", max_steps=3, reward={"team": True})
    roll = scripted(env, [[RIGHT, WAIT]])
    assert roll.get(("next", *keys.REWARD))[0, :, 0].tolist() == [0.5, 0.5]


@pytest.mark.parametrize("kwargs, name", [
    ({"family": "forest"}, "family"),
    ({"obs_radius": 0}, "obs_radius"),
    ({"num_agents": 0}, "num_agents"),
    ({"on_target": "restart"}, "on_target"),
    ({"collision_system": "bounce"}, "collision_system"),
    ({"batch_size": 0}, "batch_size"),
    ({"num_agents": 500, "size": 8}, "500"),
])
def test_bad_requests_name_the_value(kwargs, name):
    with pytest.raises(ValueError, match=name):
        PogemaEnv(**{"family": "random", "num_agents": 4, **kwargs})


def test_bad_map_string_is_refused():
    with pytest.raises(ValueError, match="%"):
        make_env("file", num_agents=1, map_str="a.%A")


def test_torchrl_parallel_env_over_it():
    from functools import partial

    from torchrl.envs import ParallelEnv

    env = ParallelEnv(2, partial(make_env, "random", 3, size=8, max_steps=5))
    try:
        td = env.rollout(6, break_when_any_done=False)
        assert td.get(keys.OBSERVATION).shape == (2, 6, 3, 3, 11, 11)
    finally:
        env.close()
