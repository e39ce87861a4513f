"""A native, batched TorchRL environment over POGEMA 1.4.0.

POGEMA's own collision rules move the agents (``Pogema.move_agents``, exactly as
``pogema_v0`` does); everything around them (observations, rewards, termination, time
limit, collision counting, the episode statistics the metrics read) is computed here,
vectorised over all agents and all instances of the batch. This skips POGEMA's per-agent
Python observation code and its gymnasium wrappers, and TorchRL's per-agent dict
conversion that makes ``PettingZooWrapper`` slow.

Keys (see :mod:`ucmar.keys`; ``B`` is the env batch, ``N`` agents, ``S = 2R+1``)::

    ("agents", "observation")    float32 (B, N, C, S, S)  obstacles, agents, goal
                                 (C = 3); observation="guided" adds 4 guidance channels,
                                 "guided_history" those and the agents a step before,
                                 "guided_priority" those and the priority bits
    ("agents", "position")       int64   (B, N, 2)        (row, col), no padding
    ("agents", "goal")           int64   (B, N, 2)
    ("agents", "active")         bool    (B, N)           on the map, acting this step
    ("agents", "arrived")        bool    (B, N)           reached its goal this episode
    ("agents", "arrival_step")   int64   (B, N)           first arrival, 0 = not yet
    ("agents", "collisions")     int64   (B, N)           agent-agent blocked moves so far
    ("agents", "obstacle_bumps") int64   (B, N)           moves into walls so far
    "step_count"                 int64   (B, 1)
    ("agents", "action")         int64   (B, N)           0 wait, 1 up, 2 down, 3 left, 4 right
    ("agents", "reward")         float32 (B, N, 1)
    ("agents", "done" | "terminated" | "truncated")   bool (B, N, 1)
    "done" | "terminated" | "truncated"               bool (B, 1)

Guidance (``observation="guided"``, as in DHC and DCC; not in the paper): channels 3-6
are the 4 guidance channels of :mod:`ucmar.envs.guidance` (per move up, down, left, right:
does it bring the agent nearer to its goal on the static map), seen through the view.
History (``observation="guided_history"``, beyond the paper): channel 7 is the agents
channel of the step before (1 where an agent active then stood; at an episode's first step
the agents channel itself), so a view shows which neighbours moved, and from where.
Priority (``observation="guided_priority"``, beyond the paper): channels 7 on are the
agent's own priority bits (:func:`ucmar.envs.guidance.priority_bits`: its steps off its
goal and its start-to-goal distance, the two parts of PIBT's and LaCAM's priority), each a
constant plane of its view.

A collision is a move into a free cell that the collision system refused because of
another agent (the cell is held or also entered, or the two agents swap); a move into a
wall or the border is an obstacle bump. Each refused move counts once, for the agent
that made it.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import torch
from numpy.lib.stride_tricks import sliding_window_view
from pogema.envs import Pogema
from pogema.grid import Grid
from pogema.grid_config import GridConfig
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ucmar import keys
from ucmar.config import (
    COLLISION_SYSTEMS,
    OBSERVATION_CHANNELS,
    OBSERVATIONS,
    ON_TARGET,
    EnvConfig,
    RewardConfig,
)
from ucmar.envs.guidance import (
    FAR,
    GUIDANCE_CHANNELS,
    goal_distances,
    guidance,
    next_off_goal_steps,
    priority_bits,
)
from ucmar.envs.maps import MAP_FAMILIES, MapInstance, generate
from ucmar.envs.moves import MOVES

SPLITS = ("train", "eval")
_SPLIT_OFFSET = {"train": 0, "eval": 2**31}


def episode_seed(seed: int, split: str, slot: int, episode: int) -> int:
    """The POGEMA seed of one instance: train seeds lie in [0, 2^31), eval seeds in
    [2^31, 2^32), so the two splits never share an instance."""
    state = np.random.SeedSequence([seed, slot, episode]).generate_state(1, dtype=np.uint32)[0]
    return int(state & 0x7FFFFFFF) + _SPLIT_OFFSET[split]


class PogemaBatch:
    """B POGEMA instances stepped together; plain numpy, no TorchRL.

    This is the one implementation of the dynamics around POGEMA: :class:`PogemaEnv`
    (TorchRL) and :class:`ucmar.envs.pettingzoo.PogemaParallelEnv` (PettingZoo) are thin
    views of it. Arrays use POGEMA's padded coordinates internally; :meth:`state` returns
    map coordinates. Arguments are those of :class:`PogemaEnv`.
    """

    def __init__(self, family=EnvConfig.family, num_agents=EnvConfig.num_agents, size=None,
                 seed=0, max_steps=EnvConfig.max_steps, on_target=EnvConfig.on_target,
                 collision_system=EnvConfig.collision_system, obs_radius=EnvConfig.obs_radius,
                 num_envs=1, reward=None, split="train", observation=EnvConfig.observation,
                 **map_options):
        _validate(family, num_agents, size, max_steps, on_target, collision_system, obs_radius,
                  num_envs, split, observation)
        self.observation_kind = observation
        self.family, self.num_agents, self.size = family, int(num_agents), size
        self.max_steps, self.on_target = int(max_steps), on_target
        self.collision_system, self.obs_radius, self.split = collision_system, int(obs_radius), split
        self.map_options = dict(map_options)
        if reward is None:
            reward = RewardConfig()
        elif isinstance(reward, dict):
            reward = RewardConfig(**reward)
        self.reward_config = reward
        self.num_envs = num_envs = int(num_envs)
        self.seed, self._episode = int(seed), np.zeros(num_envs, dtype=np.int64)
        self._pogema: list[Pogema | None] = [None] * num_envs
        self._instances: list[MapInstance | None] = [None] * num_envs
        self._fixed: list[MapInstance] | None = None  # see fix_instances
        # generate one instance now, so that a bad map option fails here, before any work
        probe = generate(family, self.num_agents, seed=episode_seed(self.seed, split, 0, 0),
                         size=size, **self.map_options)
        self._shape = probe.obstacles.shape
        n, r = self.num_agents, self.obs_radius
        padded_h, padded_w = (np.array(self._shape) + 2 * r).tolist()
        self._obst = np.zeros((num_envs, padded_h, padded_w), dtype=np.float32)
        self._occupancy = np.zeros((num_envs, padded_h, padded_w), dtype=np.float32)
        history = observation == "guided_history"
        # the agents channel of the step before (observation="guided_history")
        self._before = np.zeros_like(self._occupancy) if history else None
        self._pos = np.zeros((num_envs, n, 2), dtype=np.int64)
        self._goal = np.zeros((num_envs, n, 2), dtype=np.int64)
        self._active = np.zeros((num_envs, n), dtype=bool)
        self._on_goal = np.zeros((num_envs, n), dtype=bool)
        self._arrived = np.zeros((num_envs, n), dtype=bool)
        self._arrival = np.zeros((num_envs, n), dtype=np.int64)
        self._collisions = np.zeros((num_envs, n), dtype=np.int64)
        self._bumps = np.zeros((num_envs, n), dtype=np.int64)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        # observation="guided_priority": each agent's steps off its goal and its
        # start-to-goal distance (the parts of PIBT's priority, ucmar.envs.guidance)
        priority = observation == "guided_priority"
        self._off_goal = np.zeros((num_envs, n), dtype=np.int64) if priority else None
        self._start_distance = np.zeros((num_envs, n), dtype=np.int64) if priority else None
        guided = observation in ("guided", "guided_history", "guided_priority")
        self._dist = np.zeros((num_envs, n, padded_h, padded_w), dtype=np.int64) \
            if reward.shaping or guided else None
        self._guide = np.zeros((num_envs, n, padded_h, padded_w, GUIDANCE_CHANNELS),
                               dtype=np.float32) if guided else None
        # (B, H', W', S, S) windows over the padded grids: views, updated in place
        s = self.observation_side
        self._obst_windows = sliding_window_view(self._obst, (s, s), axis=(1, 2))
        self._occupancy_windows = sliding_window_view(self._occupancy, (s, s), axis=(1, 2))
        if guided:  # (B, N, H', W', 4, S, S)
            self._guide_windows = sliding_window_view(self._guide, (s, s), axis=(2, 3))
        if history:
            self._before_windows = sliding_window_view(self._before, (s, s), axis=(1, 2))

    @property
    def observation_side(self) -> int:
        return 2 * self.obs_radius + 1

    @property
    def observation_channels(self) -> int:
        """C: 3 (obstacles, agents, goal), plus 4 guidance channels when guided, plus the
        agents of the step before with ``guided_history`` or the priority bits with
        ``guided_priority``."""
        return OBSERVATION_CHANNELS[self.observation_kind]

    def set_seed(self, seed: int):
        """Restart the instance schedule from ``seed`` (episode counters back to 0)."""
        self.seed = int(seed)
        self._episode[:] = 0

    def fix_instances(self, instances: list[MapInstance] | None) -> None:
        """From the next reset on, slot ``b`` plays ``instances[b]`` at every reset (the
        map family is not drawn); ``None`` returns to the seeded schedule. Every instance
        must have this batch's map shape and agent count, and there must be one per slot."""
        if instances is not None:
            instances = list(instances)
            if len(instances) != self.num_envs:
                raise ValueError(f"fix_instances got {len(instances)} instances for "
                                 f"{self.num_envs} slots; expected one per slot")
            for inst in instances:
                if inst.obstacles.shape != self._shape or inst.num_agents != self.num_agents:
                    raise ValueError(
                        f"instance {inst.name!r} is {inst.obstacles.shape} with "
                        f"{inst.num_agents} agents; this batch needs {self._shape} with "
                        f"{self.num_agents}")
        self._fixed = instances

    def schedule(self) -> dict:
        """Where the instance schedule stands (saved in checkpoints)."""
        return {"seed": self.seed, "episode": self._episode.copy()}

    def restore_schedule(self, schedule: dict) -> None:
        self.seed = int(schedule["seed"])
        self._episode[:] = schedule["episode"]

    # ------------------------------------------------------------------ reset
    def reset(self, slots=None) -> dict[str, np.ndarray]:
        """Start a new episode in ``slots`` (all if ``None``); returns :meth:`state`."""
        slots = range(self.num_envs) if slots is None else [int(b) for b in slots]
        for b in slots:
            self._load(b)
        self._refresh_occupancy()
        if self._before is not None:  # no step before the first: the agents as they stand
            self._before[slots] = self._occupancy[slots]
        return self.state()

    def _load(self, b: int):
        seed = episode_seed(self.seed, self.split, b, int(self._episode[b]))
        self._episode[b] += 1
        if self._fixed is not None:
            inst = self._fixed[b]
        else:
            inst = generate(self.family, self.num_agents, seed=seed, size=self.size,
                            **self.map_options)
        if inst.obstacles.shape != self._shape:
            raise ValueError(f"map family {self.family!r} produced maps of shapes {self._shape} "
                             f"and {inst.obstacles.shape}; a batched env needs one shape")
        config = GridConfig(
            map=inst.obstacles.astype(int).tolist(), agents_xy=inst.starts.tolist(),
            targets_xy=inst.goals.tolist(), num_agents=self.num_agents,
            obs_radius=self.obs_radius, collision_system=self.collision_system,
            on_target=self.on_target, max_episode_steps=self.max_steps, seed=seed,
        )
        core = Pogema(grid_config=config)
        core.grid = grid = Grid(grid_config=config)  # what Pogema.reset does, minus the obs
        self._pogema[b], self._instances[b] = core, inst
        self._obst[b] = grid.obstacles
        self._pos[b] = np.asarray(grid.positions_xy, dtype=np.int64)
        self._goal[b] = np.asarray(grid.finishes_xy, dtype=np.int64)
        for stat in (self._on_goal, self._arrived, self._arrival, self._collisions, self._bumps):
            stat[b] = 0
        self._active[b] = True
        self._steps[b] = 0
        if self._dist is not None:
            self._dist[b] = goal_distances(grid.obstacles, self._goal[b])
        if self._guide is not None:
            self._guide[b] = guidance(self._dist[b])
        if self._off_goal is not None:
            self._off_goal[b] = 0
            agents = np.arange(self.num_agents)
            self._start_distance[b] = self._dist[b, agents, self._pos[b, :, 0], self._pos[b, :, 1]]

    def _refresh_occupancy(self):
        """The agents channel: 1 where an active agent stands."""
        self._occupancy[:] = 0.0
        b, i = np.nonzero(self._active)
        self._occupancy[b, self._pos[b, i, 0], self._pos[b, i, 1]] = 1.0

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        """Apply ``actions`` (int, (B, N)) in every instance; returns :meth:`state` plus
        ``reward`` (B, N), ``agent_terminated``/``agent_truncated`` (B, N) and
        ``terminated``/``truncated`` (B,)."""
        actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs, self.num_agents)
        pos_before, active_before = self._pos.copy(), self._active.copy()
        for b, core in enumerate(self._pogema):
            core.move_agents(actions[b].tolist())  # POGEMA's own collision rules
            self._pos[b] = core.grid.positions_xy
        bidx = np.arange(self.num_envs)[:, None]

        # refused moves: into a wall (bump), or into a free cell because of another agent
        attempted = active_before & (actions != 0)
        target = pos_before + MOVES[actions]
        wall = self._obst[bidx, target[..., 0], target[..., 1]] > 0
        moved = (self._pos != pos_before).any(-1)
        self._bumps += attempted & wall
        self._collisions += attempted & ~wall & ~moved

        self._steps += 1
        at_goal = (self._pos == self._goal).all(-1)
        on_goal = at_goal & active_before
        newly = on_goal & ~self._arrived
        self._arrival[newly] = np.broadcast_to(self._steps[:, None], newly.shape)[newly]
        self._arrived |= on_goal
        if self._off_goal is not None:
            self._off_goal = next_off_goal_steps(self._off_goal, at_goal)
        reward = self._reward(pos_before, active_before, on_goal)
        self._on_goal = on_goal

        if self.on_target == "finish":
            for b, i in zip(*np.nonzero(on_goal)):
                self._pogema[b].grid.hide_agent(int(i))
            self._active = active_before & ~on_goal
            agent_term = ~self._active
            team_term = agent_term.all(-1)
        else:
            team_term = on_goal.all(-1)
            agent_term = np.repeat(team_term[:, None], self.num_agents, 1)
        if self._before is not None:
            self._before[:] = self._occupancy  # the agents active at t-1, where they stood
        self._refresh_occupancy()
        if self.collision_system == "soft":
            # POGEMA 1.4.0's `soft` system can drop an agent from its occupancy grid after a
            # following move (agent j frees the cell that agent i < j just entered), so a
            # later move could enter i's cell. Rebuild that grid from the positions.
            for b, core in enumerate(self._pogema):
                core.grid.positions[:] = self._occupancy[b]
        team_trunc = (self._steps >= self.max_steps) & ~team_term
        out = self.state()
        out.update(reward=reward, agent_terminated=agent_term,
                   agent_truncated=team_trunc[:, None] & ~agent_term,
                   terminated=team_term, truncated=team_trunc)
        return out

    def _reward(self, pos_before, active_before, on_goal):
        cfg = self.reward_config
        r = cfg.goal * (on_goal.astype(np.float32) - self._on_goal.astype(np.float32))
        if self._dist is not None:
            b = np.arange(self.num_envs)[:, None]
            a = np.arange(self.num_agents)[None, :]
            d0 = self._dist[b, a, pos_before[..., 0], pos_before[..., 1]]
            d1 = self._dist[b, a, self._pos[..., 0], self._pos[..., 1]]
            gamma = 1.0 if cfg.gamma is None else cfg.gamma  # null here: undiscounted
            reachable = (d0 < FAR) & (d1 < FAR)
            potential = cfg.shaping * (d0 - gamma * d1)  # gamma Phi(s') - Phi(s), Phi = -shaping d
            r = r + np.where(reachable, potential, 0.0).astype(np.float32)
        r = (r - cfg.step_cost) * active_before
        if cfg.neighbour_weight:
            r = r + cfg.neighbour_weight * self._neighbour_mean(r, active_before)
        if cfg.team:
            r = np.repeat(r.mean(-1, keepdims=True), self.num_agents, -1)
        return r.astype(np.float32)

    def _neighbour_mean(self, r, active_before):
        """(B, N): the mean of ``r`` over the other agents active at ``t-1`` that stand
        within agent i's view (Chebyshev distance <= obs_radius) after the move; 0 where
        there are none."""
        offset = np.abs(self._pos[:, :, None, :] - self._pos[:, None, :, :]).max(-1)
        near = (offset <= self.obs_radius) & active_before[:, None, :] & active_before[:, :, None]
        near &= ~np.eye(self.num_agents, dtype=bool)
        count = near.sum(-1)
        return np.where(count > 0, (near * r[:, None, :]).sum(-1) / np.maximum(count, 1), 0.0)

    # ------------------------------------------------------------------ views
    def observation(self) -> np.ndarray:
        """(B, N, C, S, S) float32: channels 0-2 identical to POGEMA's ``_get_agents_obs``,
        then the 4 guidance channels when guided (C = 7), then the agents channel of the
        step before with ``guided_history`` (C = 8) or the priority bits, constant planes,
        with ``guided_priority``."""
        r, s = self.obs_radius, self.observation_side
        b = np.arange(self.num_envs)[:, None]
        x, y = self._pos[..., 0] - r, self._pos[..., 1] - r  # window corners, padded grid
        obs = np.zeros((self.num_envs, self.num_agents, self.observation_channels, s, s),
                       dtype=np.float32)
        obs[:, :, 0] = self._obst_windows[b, x, y]
        obs[:, :, 1] = self._occupancy_windows[b, x, y]
        d = np.clip(self._pos - self._goal, -r, r)  # goal clipped onto the view border
        agents = np.arange(self.num_agents)[None, :]
        obs[b, agents, 2, r - d[..., 0], r - d[..., 1]] = 1.0
        if self._guide is not None:
            obs[:, :, 3:3 + GUIDANCE_CHANNELS] = self._guide_windows[b, agents, x, y]
        if self._before is not None:
            obs[:, :, 3 + GUIDANCE_CHANNELS] = self._before_windows[b, x, y]
        if self._off_goal is not None:
            bits = priority_bits(self._off_goal, self._start_distance)  # (B, N, K)
            obs[:, :, 3 + GUIDANCE_CHANNELS:] = bits[..., None, None]
        return obs

    def state(self) -> dict[str, np.ndarray]:
        """Observation, map-coordinate positions and goals, and the episode statistics."""
        r = self.obs_radius
        return dict(
            observation=self.observation(), position=self._pos - r, goal=self._goal - r,
            active=self._active.copy(), arrived=self._arrived.copy(),
            arrival_step=self._arrival.copy(), collisions=self._collisions.copy(),
            obstacle_bumps=self._bumps.copy(), step_count=self._steps.copy(),
        )

    def instance(self, slot: int = 0) -> MapInstance:
        """The map instance that slot ``slot`` is playing."""
        return self._instances[slot]

    def describe(self) -> dict:
        """The settings that define these instances (stored with checkpoints and results)."""
        return dict(family=self.family, num_agents=self.num_agents, size=self.size,
                    max_steps=self.max_steps, on_target=self.on_target,
                    collision_system=self.collision_system, obs_radius=self.obs_radius,
                    reward=asdict(self.reward_config), split=self.split,
                    observation=self.observation_kind, **self.map_options)


class PogemaEnv(EnvBase):
    """POGEMA multi-agent pathfinding as a batched TorchRL env with one agent group.

    Args:
        family: map family, one of :data:`ucmar.envs.maps.MAP_FAMILIES`.
        num_agents: agents per instance.
        size: map side (family default if ``None``).
        seed: base seed; episode ``e`` of batch slot ``b`` plays the instance of
            :func:`episode_seed` ``(seed, split, b, e)``.
        max_steps: episode horizon; reaching it truncates the episode.
        on_target: ``"finish"`` (an agent leaves the map on its goal) or ``"nothing"``
            (agents stay; the episode terminates when all stand on their goals).
        collision_system: POGEMA's ``"priority"``, ``"block_both"`` or ``"soft"``.
        obs_radius: R; observations are ``(C, 2R+1, 2R+1)``, ``C`` = 3 (7 when guided, 8
            with ``guided_history``, 26 with ``guided_priority``).
        batch_size: ``None`` for one instance, ``B`` for B independent instances, each
            reset on its own when its episode ends.
        reward: a :class:`RewardConfig` or a dict of its fields.
        observation: ``"pogema"`` (the paper's 3 channels), ``"guided"`` (plus the 4
            guidance channels of the module docstring), ``"guided_history"`` (plus the
            agents channel of the step before) or ``"guided_priority"`` (the guided 7 plus
            the agent's priority bits).
        split: ``"train"`` or ``"eval"``: disjoint seed ranges.
        **map_options: passed to the family's generator (e.g. ``density``).

    The defaults are those of :class:`~ucmar.config.EnvConfig`, except ``size=None`` (the
    family's own size; the experiments' default is ``EnvConfig.size``) and ``reward=None``
    (POGEMA's own reward, :class:`RewardConfig`'s defaults; the experiments shape it).
    """

    batch_locked = True

    def __init__(self, family=EnvConfig.family, num_agents=EnvConfig.num_agents, size=None,
                 seed=0, max_steps=EnvConfig.max_steps, on_target=EnvConfig.on_target,
                 collision_system=EnvConfig.collision_system, obs_radius=EnvConfig.obs_radius,
                 batch_size=None, reward=None, split="train", observation=EnvConfig.observation,
                 device="cpu", **map_options):
        if batch_size is not None and (not isinstance(batch_size, int | np.integer) or batch_size < 1):
            raise ValueError(f"batch_size={batch_size!r} is not valid; expected None or an integer >= 1")
        self.core = PogemaBatch(family, num_agents, size, seed, max_steps, on_target,
                                collision_system, obs_radius, batch_size or 1, reward, split,
                                observation, **map_options)
        self._batched = batch_size is not None
        super().__init__(device=device, batch_size=torch.Size([batch_size] if self._batched else []))
        self.num_agents = self.core.num_agents
        self._make_specs()

    def _make_specs(self):
        batch_dims = tuple(self.batch_size)
        n, s, c = self.num_agents, self.core.observation_side, self.core.observation_channels
        agent_dims = (*batch_dims, n)

        def flag(shape):
            return Categorical(2, shape=shape, dtype=torch.bool, device=self.device)

        def count(shape):
            return Unbounded(shape=shape, dtype=torch.int64, device=self.device)

        self.observation_spec = Composite(
            agents=Composite(
                observation=Bounded(0.0, 1.0, shape=(*agent_dims, c, s, s), dtype=torch.float32,
                                    device=self.device),
                position=count((*agent_dims, 2)), goal=count((*agent_dims, 2)), active=flag(agent_dims),
                arrived=flag(agent_dims), arrival_step=count(agent_dims), collisions=count(agent_dims),
                obstacle_bumps=count(agent_dims), shape=agent_dims,
            ),
            step_count=count((*batch_dims, 1)),
            shape=batch_dims,
        )
        self.action_spec = Composite(
            agents=Composite(action=Categorical(5, shape=agent_dims, device=self.device), shape=agent_dims),
            shape=batch_dims,
        )
        self.reward_spec = Composite(
            agents=Composite(reward=Unbounded(shape=(*agent_dims, 1), device=self.device), shape=agent_dims),
            shape=batch_dims,
        )
        self.done_spec = Composite(
            done=flag((*batch_dims, 1)), terminated=flag((*batch_dims, 1)), truncated=flag((*batch_dims, 1)),
            agents=Composite(done=flag((*agent_dims, 1)), terminated=flag((*agent_dims, 1)),
                             truncated=flag((*agent_dims, 1)), shape=agent_dims),
            shape=batch_dims,
        )

    def _set_seed(self, seed: int | None):
        self.core.set_seed(0 if seed is None else seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        slots = None
        if tensordict is not None and "_reset" in tensordict.keys():
            slots = np.flatnonzero(tensordict.get("_reset").reshape(-1).cpu().numpy())
        state = self.core.reset(slots)
        zeros = np.zeros((self.core.num_envs, self.num_agents), dtype=bool)
        return self._to_tensordict(state, zeros, zeros, zeros[:, 0], zeros[:, 0])

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.core.step(tensordict.get(keys.ACTION).cpu().numpy())
        return self._to_tensordict(out, out["agent_terminated"], out["agent_truncated"],
                                   out["terminated"], out["truncated"], reward=out["reward"])

    def _to_tensordict(self, state, agent_term, agent_trunc, team_term, team_trunc, reward=None):
        as_tensor = torch.from_numpy  # shares the numpy memory, no copy
        if not self._batched:  # drop the slot dim in numpy: cheaper than squeezing a td
            state = {k: v[0] for k, v in state.items()}
            agent_term, agent_trunc = agent_term[0], agent_trunc[0]
            team_term, team_trunc = team_term[0], team_trunc[0]
            reward = None if reward is None else reward[0]
        group = {name: as_tensor(state[name]) for name in (
            "observation", "position", "goal", "active", "arrived", "arrival_step",
            "collisions", "obstacle_bumps")}
        group.update(done=as_tensor((agent_term | agent_trunc)[..., None]),
                     terminated=as_tensor(agent_term[..., None]), truncated=as_tensor(agent_trunc[..., None]))
        if reward is not None:
            group["reward"] = as_tensor(reward[..., None])
        root = self.batch_size
        return TensorDict(
            {keys.GROUP: TensorDict(group, batch_size=(*root, self.num_agents)),
             "step_count": as_tensor(np.asarray(state["step_count"])[..., None]),
             "done": as_tensor(np.asarray(team_term | team_trunc)[..., None]),
             "terminated": as_tensor(np.asarray(team_term)[..., None]),
             "truncated": as_tensor(np.asarray(team_trunc)[..., None])},
            batch_size=root, device=self.device,
        )

    def instance(self, slot: int = 0) -> MapInstance:
        return self.core.instance(slot)

    def describe(self) -> dict:
        return self.core.describe()


def _validate(family, num_agents, size, max_steps, on_target, collision_system, obs_radius,
              num_envs, split, observation="pogema"):
    def bad(name, value, allowed):
        raise ValueError(f"{name}={value!r} is not valid; expected {allowed}")

    if family not in MAP_FAMILIES:
        bad("family", family, f"one of {sorted(MAP_FAMILIES)}")
    if not isinstance(num_agents, int | np.integer) or num_agents < 1:
        bad("num_agents", num_agents, "an integer >= 1")
    if size is not None and (not isinstance(size, int | np.integer) or size < 2):
        bad("size", size, "None or an integer >= 2")
    if not isinstance(max_steps, int | np.integer) or max_steps < 1:
        bad("max_steps", max_steps, "an integer >= 1")
    if on_target not in ON_TARGET:
        bad("on_target", on_target, f"one of {list(ON_TARGET)} ('restart' is not supported)")
    if collision_system not in COLLISION_SYSTEMS:
        bad("collision_system", collision_system, f"one of {list(COLLISION_SYSTEMS)}")
    if not isinstance(obs_radius, int | np.integer) or obs_radius < 1:
        bad("obs_radius", obs_radius, "an integer >= 1")
    if not isinstance(num_envs, int | np.integer) or num_envs < 1:
        bad("num_envs", num_envs, "an integer >= 1")
    if split not in SPLITS:
        bad("split", split, f"one of {list(SPLITS)}")
    if observation not in OBSERVATIONS:
        bad("observation", observation, f"one of {list(OBSERVATIONS)}")


def make_env(
    family: str = EnvConfig.family,
    num_agents: int = EnvConfig.num_agents,
    size: int | None = None,
    seed: int = 0,
    max_steps: int = EnvConfig.max_steps,
    on_target: str = EnvConfig.on_target,
    collision_system: str = EnvConfig.collision_system,
    obs_radius: int = EnvConfig.obs_radius,
    batch_size: int | None = None,
    **map_options,
) -> PogemaEnv:
    """Build a :class:`PogemaEnv` (the public entry point; see its docstring)."""
    return PogemaEnv(family=family, num_agents=num_agents, size=size, seed=seed,
                     max_steps=max_steps, on_target=on_target, collision_system=collision_system,
                     obs_radius=obs_radius, batch_size=batch_size, **map_options)
