"""The same POGEMA env as a real ``pettingzoo.ParallelEnv``, for PettingZoo tools.

POGEMA 1.4.0's own ``PogemaParallel`` is duck-typed (TorchRL's ``PettingZooWrapper``
rejects it) and carries nested infos; this adapter subclasses ``ParallelEnv``, has flat
(empty) infos, and shares its dynamics with :class:`ucmar.envs.PogemaEnv` through
:class:`ucmar.envs.pogema.PogemaBatch`. Agents are named ``agent_0 .. agent_{N-1}``; an
agent leaves ``env.agents`` once it is terminated or truncated.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ucmar.config import EnvConfig
from ucmar.envs.pogema import PogemaBatch


class PogemaParallelEnv(ParallelEnv):
    """A single POGEMA instance behind the PettingZoo parallel API.

    Observations are float32 ``(C, 2R+1, 2R+1)`` (``C`` = 3, 7 with
    ``observation="guided"``, 8 with ``"guided_history"``, 26 with ``"guided_priority"``); actions ``Discrete(5)``.
    Arguments are those of :class:`ucmar.envs.PogemaEnv` (without ``batch_size``).
    """

    metadata = {"render_modes": [], "name": "ucmar_pogema_v0"}

    def __init__(self, family=EnvConfig.family, num_agents=EnvConfig.num_agents, size=None,
                 seed=0, max_steps=EnvConfig.max_steps, on_target=EnvConfig.on_target,
                 collision_system=EnvConfig.collision_system, obs_radius=EnvConfig.obs_radius,
                 reward=None, split="train", **map_options):
        self.core = PogemaBatch(family, num_agents, size, seed, max_steps, on_target,
                                collision_system, obs_radius, 1, reward, split, **map_options)
        self.possible_agents = [f"agent_{i}" for i in range(num_agents)]
        self.agents = []
        self.render_mode = None
        self._index = {a: i for i, a in enumerate(self.possible_agents)}

    @functools.cache  # noqa: B019 - PettingZoo asks for the same space object
    def observation_space(self, agent):
        s = self.core.observation_side
        c = self.core.observation_channels
        return spaces.Box(0.0, 1.0, shape=(c, s, s), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent):
        return spaces.Discrete(5)

    def reset(self, seed=None, options=None):
        if seed is not None:
            self.core.set_seed(seed)
        state = self.core.reset()
        self.agents = list(self.possible_agents)
        obs = state["observation"][0]
        return {a: obs[i] for i, a in enumerate(self.agents)}, {a: {} for a in self.agents}

    def step(self, actions):
        acting = np.zeros(self.core.num_agents, dtype=np.int64)
        for agent, action in actions.items():
            acting[self._index[agent]] = int(action)
        out = self.core.step(acting[None])
        obs, rew = out["observation"][0], out["reward"][0]
        term, trunc = out["agent_terminated"][0], out["agent_truncated"][0]
        live = list(self.agents)
        observations = {a: obs[self._index[a]] for a in live}
        rewards = {a: float(rew[self._index[a]]) for a in live}
        terminations = {a: bool(term[self._index[a]]) for a in live}
        truncations = {a: bool(trunc[self._index[a]]) for a in live}
        infos = {a: {} for a in live}
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def close(self):
        pass


def make_pettingzoo_env(family: str = EnvConfig.family, num_agents: int = EnvConfig.num_agents,
                        **kwargs) -> PogemaParallelEnv:
    """Build a :class:`PogemaParallelEnv`; keyword arguments as for :func:`ucmar.envs.make_env`."""
    return PogemaParallelEnv(family=family, num_agents=num_agents, **kwargs)
