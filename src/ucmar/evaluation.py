"""Decentralised evaluation on held-out instances, and the two reference policies.

Execution follows paper Section 5.8: the actor alone runs (no teacher, no critic), the
student gate is thresholded (Eq. 21-22), and each agent sees only its observation and the
messages of its selected neighbours. Actions are sampled from the policy (``greedy=False``,
the default) or taken as its mode. The actor runs as :class:`ucmar.execution.Execution`
sets it up (:func:`evaluate_execution`; :func:`evaluate_policy` builds one from its
arguments).

The instances are fixed by the evaluation seed alone, so every method meets the same
ones: evaluation round ``r`` re-seeds the env with ``seed * 1_000_003 + r`` on the
``eval`` split (disjoint from training, see :func:`ucmar.envs.episode_seed`) and keeps the
first episode of each of its ``num_envs`` slots. Since every round re-seeds it, one env
(:func:`evaluation_env`, passed as ``env=``) serves several methods and gives each the same
instances as an env of its own would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from pogema.a_star_policy import AStarAgent
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ucmar import keys
from ucmar.config import EnvConfig, EvalConfig
from ucmar.envs.factory import make_env_from_config
from ucmar.envs.pogema import PogemaEnv
from ucmar.execution import OWN_GATE, Execution, GateOverride
from ucmar.metrics import episode_metrics, summarize
from ucmar.progress import PhaseProgress


class UniformRandomPolicy(TensorDictModuleBase):
    """Reference: every agent picks one of the 5 actions uniformly at random."""

    def __init__(self):
        super().__init__()
        self.in_keys = [keys.ACTIVE]
        self.out_keys = [keys.ACTION]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set(keys.ACTION, torch.randint(0, 5, td.get(keys.ACTIVE).shape))
        return td


class AStarPolicy(TensorDictModuleBase):
    """Reference: POGEMA's ``AStarAgent`` for every agent (it plans on the obstacles it has
    seen, ignores other agents and steps randomly when blocked). Not learned."""

    def __init__(self, obs_radius: int = EnvConfig.obs_radius, seed: int = 0):
        super().__init__()
        self.in_keys = [keys.OBSERVATION, keys.POSITION, keys.GOAL, keys.ACTIVE, keys.STEP_COUNT]
        self.out_keys = [keys.ACTION]
        self.seed = seed
        self._agents: dict[tuple[int, int], AStarAgent] = {}

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        active = td.get(keys.ACTIVE)
        lead = active.shape[:-1]
        flat = td.reshape(-1) if len(lead) else td.unsqueeze(0)
        obs = flat.get(keys.OBSERVATION).numpy()
        pos, goal = flat.get(keys.POSITION).numpy(), flat.get(keys.GOAL).numpy()
        live, steps = flat.get(keys.ACTIVE).numpy(), flat.get(keys.STEP_COUNT).numpy()
        actions = np.zeros(live.shape, dtype=np.int64)
        for b in range(live.shape[0]):
            for i in range(live.shape[1]):
                if steps[b, 0] == 0 or (b, i) not in self._agents:
                    self._agents[b, i] = AStarAgent(seed=self.seed + 7919 * b + i)
                if live[b, i]:
                    actions[b, i] = self._agents[b, i].act({
                        "xy": tuple(pos[b, i].tolist()), "target_xy": tuple(goal[b, i].tolist()),
                        "obstacles": obs[b, i, 0], "agents": obs[b, i, 1]})
        td.set(keys.ACTION, torch.from_numpy(actions).reshape(active.shape))
        return td


@dataclass
class EvalResult:
    """Per-episode metrics (1-D tensors, one entry per episode) and their summary
    ``{metric: (mean, low, high)}`` with 95% Student-t intervals."""

    episodes: dict[str, torch.Tensor]
    summary: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    @classmethod
    def from_episodes(cls, episodes):
        return cls(episodes, summarize(episodes))


def first_episode_per_row(rollout: TensorDictBase) -> TensorDictBase:
    """Mark only the first done of each row, so that episodes started by an auto-reset in
    the rollout are left out (a ``(B, T)`` rollout from a reset)."""
    done = rollout.get(("next", "done")).squeeze(-1)
    first = (torch.cumsum(done.long(), -1) == 1) & done
    rollout = rollout.clone(False)
    rollout.set(("next", "done"), first.unsqueeze(-1))
    return rollout


def evaluate_policy(policy, env_cfg: EnvConfig, *, episodes: int = EvalConfig.episodes,
                    num_envs: int = EvalConfig.num_envs, seed: int = EvalConfig.seed,
                    num_agents: int | None = None, greedy: bool = EvalConfig.greedy,
                    hard_gate=None, core=None, head=None,
                    temperature: float = EvalConfig.temperature,
                    gate_override: GateOverride = OWN_GATE,
                    progress: bool = False, env: PogemaEnv | None = None) -> EvalResult:
    """Run ``policy`` (any TensorDict module writing ``("agents", "action")``) on
    ``episodes`` held-out instances; ``num_agents`` overrides the trained agent count
    (zero-shot scaling). ``hard_gate`` is the student gate to switch to execution mode;
    ``core`` the policy's recurrent core, if any; ``head`` its policy head, whose logits
    are divided by ``temperature`` while sampling (:func:`ucmar.modules.sampling_temperature`);
    ``gate_override`` the executed gate. These make the :class:`~ucmar.execution.Execution`
    that :func:`evaluate_execution` runs (on ``env``, as there)."""
    execution = Execution(policy, gate=hard_gate, core=core, head=head, greedy=greedy,
                          temperature=temperature, gate_override=gate_override)
    return evaluate_execution(execution, env_cfg, episodes=episodes, num_envs=num_envs,
                              seed=seed, num_agents=num_agents, progress=progress, env=env)


def evaluation_env(env_cfg: EnvConfig, *, episodes: int = EvalConfig.episodes,
                   num_envs: int = EvalConfig.num_envs,
                   num_agents: int | None = None) -> PogemaEnv:
    """The held-out env that :func:`evaluate_execution` runs ``episodes`` episodes on:
    ``min(num_envs, episodes)`` slots of ``env_cfg``'s eval split (each round re-seeds it).
    Build it once and pass it as ``env=`` to evaluate several methods on it."""
    return make_env_from_config(env_cfg, num_envs=min(num_envs, episodes), seed=0,
                                split="eval", num_agents=num_agents)


def evaluate_execution(execution: Execution, env_cfg: EnvConfig, *,
                       episodes: int = EvalConfig.episodes, num_envs: int = EvalConfig.num_envs,
                       seed: int = EvalConfig.seed, num_agents: int | None = None,
                       progress: bool = False, env: PogemaEnv | None = None) -> EvalResult:
    """Run ``execution`` (:class:`~ucmar.execution.Execution`) on ``episodes`` held-out
    instances of ``env_cfg`` (round ``r`` seeded ``seed * 1_000_003 + r``, see the module
    docstring); ``num_agents`` overrides the env's agent count (zero-shot scaling). Torch's
    RNG is seeded with ``seed`` inside a fork, so sampled actions and gates repeat and the
    caller's RNG is kept. ``progress``: an ``evaluation`` bar over the episodes. ``env``:
    the :func:`evaluation_env` of these arguments, built by the caller (once, for several
    methods); built here when ``None``."""
    num_envs = min(num_envs, episodes)
    if env is None:
        env = evaluation_env(env_cfg, episodes=episodes, num_envs=num_envs,
                             num_agents=num_agents)
    elif (tuple(env.batch_size), env.core.split, env.num_agents) != (
            (num_envs,), "eval", num_agents or env_cfg.num_agents):
        raise ValueError(f"env has batch size {tuple(env.batch_size)}, split "
                         f"{env.core.split!r} and {env.num_agents} agents; this evaluation "
                         f"needs ({num_envs},), 'eval' and {num_agents or env_cfg.num_agents} "
                         "(build it with evaluation_env)")
    env = execution.env(env)
    collected: dict[str, list[torch.Tensor]] = {}
    with execution.running(seed) as actor, PhaseProgress(
            "evaluation", episodes, unit="episode", enabled=progress) as bar:
        for r in range(math.ceil(episodes / num_envs)):
            env.set_seed(seed * 1_000_003 + r)
            rollout = env.rollout(env_cfg.max_steps, actor, break_when_any_done=False)
            for k, v in episode_metrics(first_episode_per_row(rollout)).items():
                collected.setdefault(k, []).append(v)
            done = torch.cat(collected["success_rate"])[:episodes]
            bar.update(min(num_envs, episodes - r * num_envs), SR=float(done.mean()))
    per_episode = {k: torch.cat(v)[:episodes] for k, v in collected.items()}
    return EvalResult.from_episodes(per_episode)
