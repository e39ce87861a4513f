"""What ``num_threads`` and ``algo.precision`` cost on this CPU: one cloning update of the
ucmar policy (forward and backward of a minibatch of 32-agent env steps with guided 11x11
views, Adam step) timed with 1 and 2 torch threads, in fp32 and under bf16 autocast, on
an idle machine and beside one busy process (a pure-Python loop on one core, as another
training job would be). Each cell: the median seconds per update over ``--updates``
updates after two of warm-up, each configuration in a fresh subprocess so that torch's
thread pool starts as a run's does. Prints the CPU, its bf16 support as
``ucmar.compute`` reads it, and what ``num_threads=null`` / ``algo.precision=auto`` choose.

    python benchmarks/threads_precision.py [--updates 10] [--minibatch 32]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time


def one_configuration(threads: int, precision: str, updates: int, minibatch: int) -> float:
    """Median seconds per cloning update in this process (``threads`` torch threads)."""
    import torch

    from ucmar.config import ModelConfig, comm_preset
    from ucmar.strategies import build_policy

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    comm = comm_preset("ucmar")
    policy = build_policy(comm, ModelConfig(), 11, 7)
    policy.parts.encoder.set_compute(precision)
    optimiser = torch.optim.Adam(policy.parameters(), lr=1e-3)
    from tensordict import TensorDict

    n = 32
    td = TensorDict({"agents": TensorDict({
        "observation": (torch.rand(minibatch, n, 7, 11, 11) < 0.2).float(),
        "position": torch.randint(0, 20, (minibatch, n, 2)),
        "goal": torch.randint(0, 20, (minibatch, n, 2)),
        "active": torch.ones(minibatch, n, dtype=torch.bool),
    }, batch_size=[minibatch, n])}, batch_size=[minibatch])
    target = torch.randint(0, 5, (minibatch, n))
    times = []
    for i in range(updates + 2):
        t0 = time.perf_counter()
        mb = td.clone()
        policy.parts.head(policy.parts.trunk(mb))
        logits = mb.get(("agents", "logits")).float()
        loss = torch.nn.functional.cross_entropy(logits.reshape(-1, 5), target.reshape(-1))
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _busy() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--updates", type=int, default=10)
    p.add_argument("--minibatch", type=int, default=32)
    p.add_argument("--child", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:  # one configuration, in its own process
        threads, precision = args.child.split(",")
        print(json.dumps(one_configuration(int(threads), precision, args.updates,
                                           args.minibatch)))
        return

    from ucmar import compute

    native, why = compute.native_bf16()
    model = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo")
                  if line.startswith("model name")), platform.processor())
    print(f"CPU: {model}, {os.cpu_count()} cores; bf16 native: {native} ({why})")
    print(compute.resolve_precision("auto").line("algo.precision=auto"))
    print(compute.choose_threads(None).line("num_threads=null (now)"))
    print(f"\nseconds per cloning update (minibatch {args.minibatch} x 32 agents, median of "
          f"{args.updates})\n")
    print("| load | threads | fp32 | bf16 | bf16 / fp32 |")
    print("|---|---:|---:|---:|---:|")
    for load in ("idle", "beside one busy process"):
        busy = _busy() if load != "idle" else None
        try:
            for threads in (1, 2):
                cell = {}
                for precision in ("fp32", "bf16"):
                    out = subprocess.run(
                        [sys.executable, __file__, "--child", f"{threads},{precision}",
                         "--updates", str(args.updates), "--minibatch", str(args.minibatch)],
                        check=True, capture_output=True, text=True)
                    cell[precision] = json.loads(out.stdout.strip().splitlines()[-1])
                print(f"| {load} | {threads} | {cell['fp32']:.3f} | {cell['bf16']:.3f} | "
                      f"{cell['bf16'] / cell['fp32']:.1f}x |", flush=True)
        finally:
            if busy is not None:
                busy.kill()
                busy.wait()


if __name__ == "__main__":
    main()
