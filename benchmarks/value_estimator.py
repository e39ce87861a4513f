"""Time per-agent GAE on one training rollout of the default config (16 envs x 64 steps).

Prints the median time of ``compute_advantages`` (the library's GAE outside a loss, a thin
call of ``OnePassGAE``) over ``--repeats`` calls, in two cases:

- ``reuse``: the rollout as training collects it (``Policy.collection_policy``: each step
  holds the critic's ``state_value``), so the critic runs only on the ``"next"`` of the
  episode ends and of each row's last step;
- ``full``: the same rollout without ``state_value`` (as the bare actor collects it), so
  the trunk and critic run over every step too (the estimator before issue 13).

and the largest difference between the two cases' advantages and value targets.

    python benchmarks/value_estimator.py --repeats 20 [--clock cpu]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.config import ExperimentConfig
from ucmar.envs.factory import make_env_from_config
from ucmar.strategies import build_policy
from ucmar.training.advantages import compute_advantages


def time_gae(rollout, policy, cfg, repeats: int, clock) -> tuple[list[float], object]:
    """``repeats`` timed calls (after 2 warm-up calls) on clones of ``rollout``; returns the
    times and the last estimated batch."""
    times = []
    for _ in range(repeats + 2):
        batch = rollout.clone()
        start = clock()
        compute_advantages(batch, policy.value, cfg.algo.gamma, cfg.algo.gae_lambda)
        times.append(clock() - start)
    return times[2:], batch


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="time by the wall clock or by this process's CPU time")
    args = parser.parse_args(argv)
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = ExperimentConfig()
    env = make_env_from_config(cfg.env, num_envs=cfg.algo.num_envs, seed=0, split="train")
    policy = build_policy(cfg.comm, cfg.model, env.core.observation_side,
                          env.core.observation_channels)
    collect = policy.collection_policy()
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        rollout = env.rollout(cfg.algo.rollout_steps, collect, break_when_any_done=False)
    cases = {"reuse": rollout, "full": rollout.exclude(keys.STATE_VALUE)}
    print(f"rollout {tuple(rollout.shape)} x {cfg.env.num_agents} agents, comm={cfg.comm.name}, "
          f"{int(rollout.get(('next', 'done')).sum())} episode ends; {args.clock} clock")
    results = {}
    for name, data in cases.items():
        times, results[name] = time_gae(data, policy, cfg, args.repeats, clock)
        print(f"  {name:>5}: GAE median {1e3 * statistics.median(times):.1f} ms, "
              f"min {1e3 * min(times):.1f} ms over {len(times)} calls")
    for key in (keys.ADVANTAGE, keys.VALUE_TARGET):
        diff = (results["reuse"].get(key) - results["full"].get(key)).abs().max()
        print(f"  reuse vs full, max |difference| of {key[-1]}: {float(diff):.2e}")


if __name__ == "__main__":
    main()
