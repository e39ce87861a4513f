"""The PPO update of a recurrent policy against ``algo.bptt_length``: seconds per update.

Collects one rollout of the default config (16 envs x 64 steps, 8 agents, Random 12x12)
with a ``none`` policy and a GRU core (``model.recurrent=gru``), then times what the
training loop does with it per iteration: ``algo.epochs`` passes of ``algo.minibatches``
minibatches (loss, backward, clipping, Adam step), cut as the loop cuts them
(:mod:`ucmar.training.minibatches`) for each ``bptt_length`` (1 = one-step
backpropagation). Lengths are interleaved over the repeats so that a change of machine
load hits all of them; prints the median and the range per length, and the ratio to the
first length.

    python benchmarks/bptt_update_time.py [--lengths 1 16 64] [--repeats 5] [--threads 1]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType

from ucmar.config import AlgoConfig, ExperimentConfig, ModelConfig, comm_preset, sequence_length
from ucmar.envs.factory import make_env_from_config, with_policy_transforms
from ucmar.losses import UcmarLoss
from ucmar.strategies import build_policy
from ucmar.training import minibatches


def rollout(cfg: ExperimentConfig):
    base = make_env_from_config(cfg.env, num_envs=cfg.algo.num_envs, seed=0, split="train")
    policy = build_policy(cfg.comm, cfg.model, base.core.observation_side,
                          base.core.observation_channels)
    env = with_policy_transforms(base, policy.parts.core)
    frames = cfg.algo.num_envs * cfg.algo.rollout_steps
    collector = Collector(env, policy.actor, frames_per_batch=frames, total_frames=frames,
                          reset_at_each_iter=True, exploration_type=ExplorationType.RANDOM,
                          auto_register_policy_transforms=False)
    batch = next(iter(collector))
    collector.shutdown()
    return policy, batch


def update_seconds(policy, batch, algo: AlgoConfig) -> float:
    """One iteration's PPO update on ``batch``, from a fresh copy of the policy."""
    policy = copy.deepcopy(policy)
    # comm=none: no student gate, so no teacher
    loss_fn = UcmarLoss(policy.actor, policy.critic, value_network=policy.value,
                        clip_epsilon=algo.clip_epsilon, beta_v=algo.beta_v,
                        beta_e=algo.beta_e, kappa=algo.kappa)
    loss_fn.make_value_estimator(gamma=algo.gamma, lmbda=algo.gae_lambda)
    batch = batch.clone()
    with torch.no_grad():
        loss_fn.value_estimator(batch)
    optimiser = torch.optim.Adam(policy.parameters(), lr=algo.lr)
    t0 = time.perf_counter()
    data = minibatches.sequences(batch, sequence_length(algo))
    for _ in range(algo.epochs):
        for minibatch in minibatches.shuffled(data, algo.minibatches):
            loss = UcmarLoss.total(loss_fn(minibatch))
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), algo.max_grad_norm)
            optimiser.step()
    return time.perf_counter() - t0


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", type=int, nargs="+", default=[1, 16, 64])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = ExperimentConfig(comm=comm_preset("none"), model=ModelConfig(recurrent="gru"))
    policy, batch = rollout(cfg)
    algos = {n: AlgoConfig(bptt_length=n) for n in args.lengths}
    times: dict[int, list[float]] = {n: [] for n in args.lengths}
    update_seconds(policy, batch, algos[args.lengths[0]])  # warm-up
    for _ in range(args.repeats):
        for n in args.lengths:
            times[n].append(update_seconds(policy, batch, algos[n]))
    base = statistics.median(times[args.lengths[0]])
    print(f"PPO update of one iteration ({cfg.algo.epochs} epochs x {cfg.algo.minibatches} "
          f"minibatches, {cfg.algo.num_envs} x {cfg.algo.rollout_steps} steps, "
          f"{cfg.env.num_agents} agents, GRU d={cfg.model.hidden}), {args.threads} thread(s), "
          f"{args.repeats} repeats")
    for n in args.lengths:
        med = statistics.median(times[n])
        print(f"bptt_length={n:>3}: median {med:.3f} s  (min {min(times[n]):.3f}, "
              f"max {max(times[n]):.3f})  x{med / base:.2f} of bptt_length={args.lengths[0]}")


if __name__ == "__main__":
    main()
