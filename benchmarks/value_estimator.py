"""Time per-agent GAE on one training rollout (the default config: 8 envs x 32 steps).

Prints the median wall time of ``compute_advantages`` (the library's GAE outside a loss;
since issue 8 a thin call of ``OnePassGAE``, ucmar's ``MultiAgentGAE``) over ``--repeats``
calls. Run it against another checkout with ``PYTHONPATH=<checkout>/src`` to compare.

    python benchmarks/value_estimator.py --repeats 20
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar.config import ExperimentConfig
from ucmar.envs.factory import make_env_from_config
from ucmar.strategies import build_policy
from ucmar.training.advantages import compute_advantages


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = ExperimentConfig()
    env = make_env_from_config(cfg.env, num_envs=cfg.algo.num_envs, seed=0, split="train")
    policy = build_policy(cfg.comm, cfg.model, env.core.observation_side,
                          env.core.observation_channels)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        rollout = env.rollout(cfg.algo.rollout_steps, policy.actor, break_when_any_done=False)
    times = []
    for _ in range(args.repeats + 2):
        batch = rollout.clone()
        start = time.perf_counter()
        compute_advantages(batch, policy.value, cfg.algo.gamma, cfg.algo.gae_lambda)
        times.append(time.perf_counter() - start)
    times = times[2:]  # warm-up
    print(f"rollout {tuple(rollout.shape)} x {cfg.env.num_agents} agents, comm={cfg.comm.name}: "
          f"GAE median {1e3 * statistics.median(times):.1f} ms, "
          f"min {1e3 * min(times):.1f} ms over {len(times)} calls")


if __name__ == "__main__":
    main()
