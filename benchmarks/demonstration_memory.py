"""Peak memory of planning demonstrations, against the size of the data (issue 25, item 7).

Plans ``--episodes`` LaCAM-solved episodes at ``--agents`` agents on the preset
``+experiment=pogema_benchmark_random``'s env (:func:`ucmar.training.imitation.collect_demonstrations`)
in this process, and prints the bytes the demonstrations hold and how far the process's
peak resident memory (``ru_maxrss``) rose above where it stood before planning. A peak
rise near one data size means the steps are gathered without a second copy; near two, the
final concatenation held every chunk and the result at once.

    python benchmarks/demonstration_memory.py                       # 200 episodes at 64 agents
    python benchmarks/demonstration_memory.py --episodes 100 --agents 32
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import torch


def resident_mib() -> float:
    """The process's resident memory now, from ``/proc/self/statm``."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--agents", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from ucmar.run import compose_config
    from ucmar.training.imitation import collect_demonstrations

    cfg = compose_config(["+experiment=pogema_benchmark_random", f"env.num_agents={args.agents}",
                          "run_dir=."])
    before = resident_mib()
    peak_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    start = time.perf_counter()
    demos, summary = collect_demonstrations(
        cfg.env, args.episodes, seed=args.seed, gamma=cfg.algo.gamma,
        attempts=cfg.algo.imitation.attempts, num_envs=cfg.algo.num_envs,
        expert=cfg.algo.imitation.expert)
    seconds = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    data = sum(t.numel() * t.element_size()
               for t in demos.values(include_nested=True, leaves_only=True)) / 2**20
    rise = peak - max(before, peak_before)
    print(f"{args.episodes} episodes at {args.agents} agents ({summary['env_steps']} env steps, "
          f"{seconds:.0f} s): data {data:.2f} MiB, resident before {before:.0f} MiB, "
          f"peak {peak:.0f} MiB, peak rise {rise:.0f} MiB = {rise / data:.2f} x the data")


if __name__ == "__main__":
    main()
