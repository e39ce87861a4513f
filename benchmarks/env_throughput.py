"""Environment throughput: agent-steps per second under uniform random actions.

Compares, interleaved in one run (so machine noise hits all alike):

- ``raw``: ``pogema_v0`` stepped directly (lists of numpy observations);
- ``ucmar``: ``ucmar.envs.make_env`` (TorchRL tensordicts, positions, collision counting,
  all keys), unbatched (``B=1``) and batched (``B=16``);
- ``pz-wrapper``: TorchRL's ``PettingZooWrapper`` over ``ucmar.envs.make_pettingzoo_env``.

Episodes auto-reset (time spent on resets is included). Peak memory is the peak of
Python allocations during the measured loop (``tracemalloc``).

    python benchmarks/env_throughput.py [--seconds 2] [--agents 8 16 32 64] [--sizes 16 32]
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np
import torch
from pogema import GridConfig, pogema_v0

from ucmar import keys
from ucmar.envs import make_env, make_pettingzoo_env

DENSITY, HORIZON = 0.3, 64


def bench_raw(n, size, seconds):
    env = pogema_v0(GridConfig(num_agents=n, size=size, density=DENSITY, seed=0,
                               max_episode_steps=HORIZON))
    env.reset()
    rng = np.random.default_rng(0)
    steps, t0, seed = 0, time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(rng.integers(0, 5, n).tolist())
        steps += 1
        if all(term) or all(trunc):
            seed += 1
            env.unwrapped.grid_config.seed = seed
            env.reset()
    return steps * n / (time.perf_counter() - t0)


def bench_ucmar(n, size, seconds, batch):
    env = make_env("random", n, size=size, max_steps=HORIZON, batch_size=batch, density=DENSITY)
    td = env.reset()
    shape = (batch, n) if batch else (n,)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        td.set(keys.ACTION, torch.randint(0, 5, shape))
        _, td = env.step_and_maybe_reset(td)
        steps += 1
    return steps * n * (batch or 1) / (time.perf_counter() - t0)


def bench_wrapper(n, size, seconds):
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    env = PettingZooWrapper(make_pettingzoo_env("random", n, size=size, max_steps=HORIZON,
                                                density=DENSITY),
                            use_mask=True, group_map={"agents": [
                                f"agent_{i}" for i in range(n)]})
    td = env.reset()
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        td.set(("agents", "action"), torch.randint(0, 5, (n,)))
        _, td = env.step_and_maybe_reset(td)
        steps += 1
    return steps * n / (time.perf_counter() - t0)


def measure(fn, *args):
    tracemalloc.start()
    rate = fn(*args)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return rate, peak / 2**20


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--agents", type=int, nargs="+", default=[8, 16, 32, 64])
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 32])
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    runners = {
        "raw": lambda n, s: bench_raw(n, s, args.seconds),
        "ucmar B=1": lambda n, s: bench_ucmar(n, s, args.seconds, None),
        "ucmar B=16": lambda n, s: bench_ucmar(n, s, args.seconds, 16),
        "pz-wrapper": lambda n, s: bench_wrapper(n, s, args.seconds),
    }
    print(f"agent-steps/s (best of {args.repeats}, interleaved), random actions, "
          f"density {DENSITY}, horizon {HORIZON}; peak MiB of Python allocations")
    header = f"{'map':>6} {'N':>4} " + " ".join(f"{k:>16}" for k in runners)
    header += f" {'B=1/raw':>8} {'B=16/raw':>9} {'B=1/pz':>7}"
    print(header)
    for size in args.sizes:
        for n in args.agents:
            best = {k: (0.0, 0.0) for k in runners}
            for _ in range(args.repeats):
                for name, fn in runners.items():
                    rate, mem = measure(fn, n, size)
                    if rate > best[name][0]:
                        best[name] = (rate, mem)
            cells = " ".join(f"{r:>9.0f} ({m:>4.1f})" for r, m in best.values())
            raw = best["raw"][0]
            print(f"{size:>3}x{size:<2} {n:>4} {cells} {best['ucmar B=1'][0] / raw:>8.2f} "
                  f"{best['ucmar B=16'][0] / raw:>9.2f} "
                  f"{best['ucmar B=1'][0] / best['pz-wrapper'][0]:>7.1f}", flush=True)


if __name__ == "__main__":
    main()
