"""Time and peak memory per agent of the full ucmar actor forward, as N grows.

Three forwards of the ``ucmar`` strategy (attention over the top-k within R_comm, student
gate), d = 64, 11x11 views:

- ``train``: a training forward (soft gate, autograd on), what the PPO loss recomputes;
- ``train+teacher``: the same plus the teacher path (``TeacherGateLoss``: head(z_obs),
  Fuse(z_obs, Msg), head(z_full), dH, targets, the gate loss), what a ucmar update runs;
- ``exec``: execution (``torch.no_grad``, ``ExplorationType.DETERMINISTIC``: hard gate).

Two layouts: one environment of N agents (``--layout env1``), and a fixed total of agents
split into ``total / N`` environments of N agents (``--layout fixed``), which keeps the
batch constant so that only the N-dependent parts (neighbour selection, attention) change.

Time: ``time.perf_counter`` around one forward, the minimum over ``--repeats`` rounds (the
three forwards interleaved in each round) after ``--warmup`` rounds, divided by the number
of agents (microseconds per agent). The minimum, not the mean, because the machine may be
shared: it is the least disturbed estimate. One torch thread by default (``--threads``):
on a loaded 2-core machine OpenMP's two threads turned a 0.1 ms conv into 15 ms.
Memory: peak tensor memory of one forward, from ``torch.profiler`` with
``profile_memory=True`` (a separate pass, not timed): allocations are counted at the op
that made them, frees at their time, and the peak of the running sum is reported per agent
(KiB). It counts tensor storage only (activations kept for backward included), not Python
objects nor allocator caching; the inputs are allocated before the pass and not counted.

    python benchmarks/actor_forward.py                     # both layouts, N = 8 64 256 1024
    python benchmarks/actor_forward.py --layout env1 --agents 8 256
"""

from __future__ import annotations

import argparse
import gc
import time

import torch
from tensordict import TensorDict
from torch.profiler import ProfilerActivity, profile
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar.losses import TeacherGateLoss
from ucmar.strategies import build_strategy


def make_batch(n_envs: int, n_agents: int, size: int = 11, seed: int = 0) -> TensorDict:
    """Random views; positions on a grid sized for a fixed density (about 1 agent in 8 cells)."""
    gen = torch.Generator().manual_seed(seed)
    side = max(8, int((8 * n_agents) ** 0.5))
    agents = TensorDict(
        {
            "observation": (
                torch.rand(n_envs, n_agents, 3, size, size, generator=gen) > 0.8
            ).float(),
            "position": torch.randint(0, side, (n_envs, n_agents, 2), generator=gen),
            "active": torch.ones(n_envs, n_agents, dtype=torch.bool),
        },
        batch_size=[n_envs, n_agents],
    )
    return TensorDict({"agents": agents}, batch_size=[n_envs])


def forwards(parts, teacher):
    def train(td):
        return parts.actor(td)

    def train_teacher(td):
        td = parts.actor(td)
        return teacher(td)

    def execute(td):
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return parts.actor(td)

    return {"train": train, "train+teacher": train_teacher, "exec": execute}


def time_per_agent_step(fns: dict, batch, warmup: int, repeats: int) -> dict[str, float]:
    """Seconds per call of each function: the minimum over ``repeats`` rounds, the functions
    interleaved within each round so that a burst of load elsewhere hits them alike."""
    for _ in range(warmup):
        for fn in fns.values():
            fn(batch.clone())
    samples = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            td = batch.clone()
            gc.collect()
            gc.disable()  # as timeit does: no collector pauses inside the timed call
            start = time.perf_counter()
            out = fn(td)
            samples[name].append(time.perf_counter() - start)
            gc.enable()
            del out, td
    return {name: min(values) for name, values in samples.items()}


def peak_memory(fn, batch) -> int:
    """Peak bytes of tensor storage alive during one call (see the module docstring)."""
    td = batch.clone()
    with profile(activities=[ProfilerActivity.CPU], profile_memory=True) as prof:
        fn(td)
    deltas = sorted(
        (event.time_range.start, event.self_cpu_memory_usage)
        for event in prof.events()
        if event.self_cpu_memory_usage
    )
    running = peak = 0
    for _, delta in deltas:
        running += delta
        peak = max(peak, running)
    return peak


def run(layout: str, agents: list[int], total: int, warmup: int, repeats: int) -> list[dict]:
    rows = []
    for n in agents:
        n_envs = 1 if layout == "env1" else max(1, total // n)
        torch.manual_seed(0)
        parts = build_strategy("ucmar")
        teacher = TeacherGateLoss(parts.head, parts.fusion)
        batch = make_batch(n_envs, n)
        row = {"N": n, "envs": n_envs}
        fns = forwards(parts, teacher)
        for name, seconds in time_per_agent_step(fns, batch, warmup, repeats).items():
            row[f"{name} us/agent"] = 1e6 * seconds / (n_envs * n)
        for name, fn in fns.items():
            row[f"{name} KiB/agent"] = peak_memory(fn, batch) / 1024 / (n_envs * n)
        rows.append(row)
    return rows


def print_table(title: str, rows: list[dict]) -> None:
    names = ["train", "train+teacher", "exec"]
    header = ["N", "envs"] + [f"{n} us/agent" for n in names] + [f"{n} KiB/agent" for n in names]
    print(f"\n{title}")
    print("| " + " | ".join(header) + " | teacher/train |")
    print("|" + "---|" * (len(header) + 1))
    for row in rows:
        cells = [str(row["N"]), str(row["envs"])]
        cells += [f"{row[h]:.1f}" for h in header[2:]]
        ratio = row["train+teacher us/agent"] / row["train us/agent"]
        print("| " + " | ".join(cells) + f" | {ratio:.2f}x |")
    first, last256 = rows[0], next((r for r in rows if r["N"] == 256), None)
    if last256 is not None and first["N"] == 8:
        for name in names:
            growth = last256[f"{name} us/agent"] / first[f"{name} us/agent"]
            mem = last256[f"{name} KiB/agent"] / first[f"{name} KiB/agent"]
            print(f"{name}: per-agent time N=256 / N=8 = {growth:.2f}x, memory {mem:.2f}x")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[8, 64, 256, 1024])
    parser.add_argument("--layout", choices=["env1", "fixed", "both"], default="both")
    parser.add_argument("--total", type=int, default=1024, help="agents in all for --layout fixed")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    args = parser.parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, strategy ucmar, d=64, S=11"
    )
    layouts = ["env1", "fixed"] if args.layout == "both" else [args.layout]
    for layout in layouts:
        rows = run(layout, args.agents, args.total, args.warmup, args.repeats)
        title = "one environment of N agents" if layout == "env1" else f"{args.total} agents in all"
        print_table(title, rows)


if __name__ == "__main__":
    main()
