"""Behaviour cloning of prioritised planning, before PPO (``algo.imitation``; beyond the paper).

PPO on local views learns to follow the guidance but not to resolve conflicts between many
agents (``docs/results.md``). A centralised planner resolves them: prioritised planning
(:mod:`ucmar.envs.prioritised_planning`) solves most instances, and its actions, seen through
each agent's own view, are demonstrations of waiting, yielding and detouring. As PRIMAL and
SCRIMP do with their planners, the policy first imitates them; PPO then trains from there.

- :func:`collect_demonstrations` plays the planner's actions in the training env on
  instances of their own seed stream (the same family and distribution as training, not
  the same instances) and keeps the episodes the planner solved: every agent-step's
  observation, the planner's action and the discounted return that followed.
- :func:`clone` fits the actor to the actions (cross-entropy over active agents) and, with
  ``critic=True``, the critic to the returns (the quantile Huber loss of Eq. 37), so that PPO
  does not start from a critic that knows nothing of the cloned policy.

The demonstrations hold whole env steps ``(M, N)``: the communication strategies read the
other agents of the same step (positions, encodings), as they do in PPO.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from ucmar import keys
from ucmar.config import EnvConfig, ExperimentConfig, ImitationConfig
from ucmar.envs.factory import make_env_from_config
from ucmar.envs.prioritised_planning import plan_prioritised
from ucmar.losses.quantile import quantile_huber_elementwise
from ucmar.masking import masked_mean
from ucmar.modules.policy import Policy

DEMONSTRATION_STREAM = 0x494D  # mixed into the run seed: the demonstrations' own instances
_KEPT = (keys.OBSERVATION, keys.POSITION, keys.GOAL, keys.ACTIVE)


def demonstration_seed(seed: int) -> int:
    """The env seed of the demonstration instances of run seed ``seed``: a train-split stream
    of its own, so that PPO's instances are not the ones imitated."""
    state = np.random.SeedSequence([seed, DEMONSTRATION_STREAM]).generate_state(1)
    return int(state[0] & 0x7FFFFFFF)


@torch.no_grad()
def collect_demonstrations(env_cfg: EnvConfig, episodes: int, *, seed: int, gamma: float,
                           attempts: int = 10, num_envs: int = 8) -> tuple[TensorDict, dict]:
    """``episodes`` planner-solved episodes as one TensorDict of env steps ``(M, N)``.

    Entries: the env's ``observation`` (uint8, the channels are 0/1), ``position``, ``goal``,
    ``active``, the planner's action (:data:`~ucmar.keys.EXPERT_ACTION`) and the discounted
    return ``sum_s gamma^s r_{t+s}`` of each agent to the end of its episode
    (:data:`~ucmar.keys.VALUE_TARGET`, ``(M, N, 1)``). An episode ends when every agent
    stands on its goal (``on_target="nothing"``) or has left the map (``"finish"``).
    Returns the demonstrations and a summary (instances tried and solved, steps kept).
    """
    env = make_env_from_config(env_cfg, num_envs=num_envs, seed=demonstration_seed(seed),
                               split="train")
    following = env_cfg.collision_system == "soft"  # see plan_prioritised
    horizon = env_cfg.max_steps
    chunks, tried, kept = [], 0, 0
    while kept < episodes:
        td = env.reset()
        plans = [plan_prioritised(env.instance(b), horizon, seed=tried + b, attempts=attempts,
                                  following=following) for b in range(num_envs)]
        tried += num_envs
        solved = np.array([p.all_solved for p in plans])
        solved &= np.cumsum(solved) <= episodes - kept  # no more than asked for
        kept += int(solved.sum())
        if not solved.any():
            continue
        actions = torch.from_numpy(np.stack([p.actions() for p in plans]))  # (B, N, T)
        live = torch.from_numpy(solved)  # (B,): the slot's episode is still running
        steps, rewards, lives = [], [], []
        for t in range(horizon):
            step = td.select(*_KEPT).clone()
            step.set(keys.EXPERT_ACTION, actions[:, :, t])
            steps.append(step)
            lives.append(live.clone())
            td.set(keys.ACTION, actions[:, :, t])
            nxt = env.step(td).get("next")
            rewards.append(nxt.get(keys.REWARD).squeeze(-1))
            live &= ~nxt.get(keys.TEAM_DONE).squeeze(-1)
            td = nxt
            if not live.any():
                break
        reward = torch.stack(rewards)  # (T, B, N)
        valid = torch.stack(lives)  # (T, B)
        returns = torch.zeros_like(reward)
        following_return = torch.zeros_like(reward[0])
        for t in reversed(range(len(rewards))):  # zero past each episode's end
            following_return = (reward[t] + gamma * following_return) * valid[t, :, None]
            returns[t] = following_return
        block = torch.stack(steps)  # (T, B, N)
        block.set(keys.VALUE_TARGET, returns.unsqueeze(-1))
        block = block[valid]
        block.set(keys.OBSERVATION, block.get(keys.OBSERVATION).to(torch.uint8))  # 4x smaller
        chunks.append(block)
    demos = torch.cat(chunks)
    summary = {"instances": tried, "solved_kept": kept, "env_steps": demos.shape[0],
               "agent_steps": int(demos.get(keys.ACTIVE).sum())}
    return demos, summary


def clone(policy: Policy, demos: TensorDict, cfg: ImitationConfig, *, kappa: float,
          beta_v: float, max_grad_norm: float) -> list[dict]:
    """Fit ``policy`` to ``demos`` (:func:`collect_demonstrations`) for ``cfg.epochs`` passes
    of shuffled minibatches of ``cfg.minibatch`` env steps, with its own Adam (``cfg.lr``).

    Loss per minibatch: the mean over active agents of ``-log pi(a_expert | o)`` plus, with
    ``cfg.critic``, ``beta_v`` times the quantile Huber loss of the critic's quantiles
    against the returns. Returns one row per epoch: the mean losses and the accuracy (the
    share of active agent-steps whose most likely action is the planner's)."""
    params = list(policy.parameters())
    optimiser = torch.optim.Adam(params, lr=cfg.lr)
    critic = policy.critic
    if cfg.critic:
        critic.observe_returns(demos.get(keys.VALUE_TARGET), demos.get(keys.ACTIVE))
    normalise = getattr(critic, "normalise_returns", lambda x: x)
    rows = []
    for epoch in range(cfg.epochs):
        sums = {"loss_bc": 0.0, "accuracy": 0.0, "loss_critic": 0.0}
        batches = torch.randperm(demos.shape[0]).split(cfg.minibatch)
        for index in batches:
            mb = demos[index]
            mb.set(keys.OBSERVATION, mb.get(keys.OBSERVATION).float())
            policy.parts.head(policy.parts.trunk(mb))
            active = mb.get(keys.ACTIVE)
            logits, expert = mb.get(keys.LOGITS).float(), mb.get(keys.EXPERT_ACTION)
            loss_bc = F.cross_entropy(logits[active], expert[active])
            loss = loss_bc
            if cfg.critic:
                critic(mb)
                per_step = quantile_huber_elementwise(
                    normalise(mb.get(keys.QUANTILES)), normalise(mb.get(keys.VALUE_TARGET)),
                    kappa=kappa)
                loss_critic = masked_mean(per_step, active)
                loss = loss + beta_v * loss_critic
                sums["loss_critic"] += float(loss_critic.detach())
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
            optimiser.step()
            sums["loss_bc"] += float(loss_bc.detach())
            sums["accuracy"] += float((logits.argmax(-1) == expert)[active].float().mean())
        rows.append({"epoch": epoch, **{k: v / len(batches) for k, v in sums.items()}})
    return rows


def pretrain(policy: Policy, cfg: ExperimentConfig) -> list[dict]:
    """:func:`collect_demonstrations` then :func:`clone` with ``cfg.algo.imitation``: what
    the training loop runs before its first PPO iteration. Returns the rows of
    ``imitation.csv`` (one per epoch, each with the demonstrations' summary)."""
    algo, icfg = cfg.algo, cfg.algo.imitation
    demos, summary = collect_demonstrations(cfg.env, icfg.episodes, seed=cfg.seed,
                                            gamma=algo.gamma, attempts=icfg.attempts,
                                            num_envs=algo.num_envs)
    rows = clone(policy, demos, icfg, kappa=algo.kappa, beta_v=algo.beta_v,
                 max_grad_norm=algo.max_grad_norm)
    return [{**summary, **row} for row in rows]
