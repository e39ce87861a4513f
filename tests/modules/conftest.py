"""Fixtures for the module tests: random agent tensordicts and a tiny multi-agent env."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Binary, Composite, Unbounded
from torchrl.data import Categorical as CategoricalSpec
from torchrl.envs import EnvBase


def _agent_td(batch=(2,), n=5, size=11, active=None, positions=None, seed=0, grid=8):
    gen = torch.Generator().manual_seed(seed)
    obs = (torch.rand(*batch, n, 3, size, size, generator=gen) > 0.7).float()
    if positions is None:
        positions = torch.randint(0, grid, (*batch, n, 2), generator=gen)
    if active is None:
        active = torch.ones(*batch, n, dtype=torch.bool)
    agents = TensorDict(
        {"observation": obs, "position": positions, "active": active}, batch_size=[*batch, n]
    )
    return TensorDict({"agents": agents}, batch_size=list(batch))


@pytest.fixture
def agent_td():
    """Factory ``agent_td(batch=(2,), n=5, size=11, active=None, positions=None, seed=0)``."""
    return _agent_td


class ToyGridEnv(EnvBase):
    """A stand-in multi-agent env with ucmar's observation keys; episodes of ``max_steps``."""

    def __init__(self, n_agents: int = 3, size: int = 11, max_steps: int = 4) -> None:
        super().__init__(batch_size=())
        self.n, self.size, self.max_steps = n_agents, size, max_steps
        n = n_agents
        self.observation_spec = Composite(
            agents=Composite(
                observation=Unbounded(shape=(n, 3, size, size)),
                position=Unbounded(shape=(n, 2), dtype=torch.int64),
                active=Binary(n=n, shape=(n,), dtype=torch.bool),
                shape=(n,),
            ),
        )
        self.action_spec = Composite(
            agents=Composite(action=CategoricalSpec(5, shape=(n,)), shape=(n,))
        )
        self.reward_spec = Composite(agents=Composite(reward=Unbounded(shape=(n, 1)), shape=(n,)))
        self.done_spec = Composite(
            done=Binary(1, shape=(1,), dtype=torch.bool),
            terminated=Binary(1, shape=(1,), dtype=torch.bool),
            truncated=Binary(1, shape=(1,), dtype=torch.bool),
        )
        self.t = 0

    def _agents(self) -> TensorDict:
        n = self.n
        return TensorDict(
            {
                "observation": torch.rand(n, 3, self.size, self.size),
                "position": torch.randint(0, 6, (n, 2)),
                "active": torch.ones(n, dtype=torch.bool),
            },
            batch_size=[n],
        )

    def _flags(self, done: bool) -> dict:
        flag = torch.tensor([done])
        return {
            "done": flag,
            "terminated": flag.clone(),
            "truncated": torch.zeros(1, dtype=torch.bool),
        }

    def _reset(self, tensordict):
        self.t = 0
        return TensorDict({"agents": self._agents(), **self._flags(False)}, batch_size=[])

    def _step(self, tensordict):
        self.t += 1
        agents = self._agents()
        agents.set("reward", torch.zeros(self.n, 1))
        return TensorDict(
            {"agents": agents, **self._flags(self.t >= self.max_steps)}, batch_size=[]
        )

    def _set_seed(self, seed):
        torch.manual_seed(seed)


@pytest.fixture
def toy_env_cls():
    return ToyGridEnv
