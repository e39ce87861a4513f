"""CUDA check: train and evaluate a small config on the GPU against the same seed on CPU.

Three checks, each printed with its numbers and PASS/FAIL:

1. Same loss on both devices: one collected batch (CPU, seed 0) with its advantages; the
   loss of Eq. 36 and the gradient norm of a copy of the same policy on CUDA must match the
   CPU's within ``LOSS_RTOL`` (relative; TF32 is switched off so the GPU computes in fp32).
2. End to end: ``ucmar.pipeline.run_experiment`` (train, evaluate, export) of a small config
   with ``device=cuda`` and with ``device=cpu``, same seed. Action sampling draws from each
   device's own random generator, so the trajectories differ after the first step: the
   check is that every logged loss is finite on CUDA and that the held-out success rate of
   the two runs differs by at most ``SR_ATOL``.
3. The training throughput table (``benchmarks/train_throughput.py``'s measurement) of
   ``none`` and ``ucmar`` at N=8 and N=32 on CUDA beside CPU.

Without a CUDA device it prints ``no CUDA device; not run`` and exits with status 0;
nothing else in the project needs a GPU.

    python benchmarks/device_check.py [--device cuda:0]
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import torch

LOSS_RTOL = 1e-3
SR_ATOL = 0.25


def small_config(run_dir: str, device: str, name: str = "ucmar"):
    from ucmar.config import AlgoConfig, EnvConfig, EvalConfig, ExperimentConfig, LoggerConfig
    from ucmar.strategies import comm_preset

    return ExperimentConfig(
        env=EnvConfig(family="random", num_agents=4, size=10, max_steps=32,
                      map_options={"density": 0.2}),
        comm=comm_preset(name),
        algo=AlgoConfig(total_frames=4096, num_envs=8, rollout_steps=32),
        logger=LoggerConfig(backend="none", mode="disabled", progress=False),
        eval=EvalConfig(episodes=32, num_envs=8, references=False),
        run_dir=run_dir, device=device, checkpoint_every=10**6, num_threads=1,
    )


def loss_on_both(device: str) -> bool:
    """Check 1: the same batch and parameters give the same loss and gradient norm."""
    from torchrl.collectors import Collector
    from torchrl.envs.utils import ExplorationType

    from ucmar.envs.factory import make_env_from_config, with_policy_transforms
    from ucmar.losses.objective import UcmarLoss
    from ucmar.strategies import build_policy, build_teacher
    from ucmar.training.advantages import compute_advantages

    cfg = small_config("unused", "cpu")
    torch.manual_seed(0)
    base_env = make_env_from_config(cfg.env, num_envs=cfg.algo.num_envs, seed=0, split="train")
    policy = build_policy(cfg.comm, cfg.model, base_env.core.observation_side,
                          base_env.core.observation_channels)
    env = with_policy_transforms(base_env, policy.parts.core)
    collector = Collector(env, policy.actor, frames_per_batch=256, total_frames=256,
                          reset_at_each_iter=True, exploration_type=ExplorationType.RANDOM,
                          auto_register_policy_transforms=False)
    batch = next(iter(collector))
    collector.shutdown()
    compute_advantages(batch, policy.value, cfg.algo.gamma, cfg.algo.gae_lambda)
    flat = batch.exclude("next").reshape(-1)
    results = {}
    for where, pol in (("cpu", policy), (device, copy.deepcopy(policy).to(device))):
        loss_fn = UcmarLoss(pol.actor, pol.critic, teacher=build_teacher(cfg.comm, pol.parts),
                            value_network=pol.value)
        pol.zero_grad()
        losses = loss_fn(flat.to(where))
        UcmarLoss.total(losses).backward()
        grad = torch.sqrt(sum((p.grad.double() ** 2).sum() for p in pol.parameters()
                              if p.grad is not None))
        results[where] = {k: float(v) for k, v in losses.items() if k.startswith("loss_")}
        results[where]["grad_norm"] = float(grad)
    ok = True
    for key, cpu_value in results["cpu"].items():
        gpu_value = results[device][key]
        close = math.isclose(gpu_value, cpu_value, rel_tol=LOSS_RTOL, abs_tol=1e-6)
        ok &= close
        print(f"  {key:>15}: cpu {cpu_value:+.6f}  {device} {gpu_value:+.6f}  "
              f"{'ok' if close else 'DIFFERS'}")
    print(f"check 1 (same loss and gradient norm within rel {LOSS_RTOL}): "
          f"{'PASS' if ok else 'FAIL'}")
    return ok


def end_to_end(device: str) -> bool:
    """Check 2: train + evaluate on both devices, compare held-out success rates."""
    from ucmar.pipeline import run_experiment

    summaries, finite = {}, True
    for where in ("cpu", device):
        with tempfile.TemporaryDirectory() as tmp:
            summaries[where] = run_experiment(small_config(tmp, where))
            with open(Path(tmp) / "metrics.csv") as fh:
                rows = list(csv.DictReader(fh))
            if where != "cpu":
                finite = all(math.isfinite(float(v)) for r in rows for k, v in r.items()
                             if k.startswith("loss_") and v != "")
    sr = {k: s["eval"]["success_rate"][0] for k, s in summaries.items()}
    ok = finite and abs(sr[device] - sr["cpu"]) <= SR_ATOL
    print(f"check 2: losses finite on {device}: {finite}; held-out SR cpu {sr['cpu']:.3f}, "
          f"{device} {sr[device]:.3f} (|diff| <= {SR_ATOL}): {'PASS' if ok else 'FAIL'}")
    print("  " + json.dumps({k: s["eval"] for k, s in summaries.items()}, default=float)[:2000])
    return ok


def throughput_table(device: str) -> None:
    """Check 3: agent-steps/s of the training loop on CUDA beside CPU."""
    sys.path.insert(0, str(Path(__file__).parent))
    from train_throughput import bench_config  # noqa: E402 - the benchmark's own config

    from ucmar.training.loop import train

    print("| strategy | N | cpu agent-steps/s | "
          f"{device} agent-steps/s | {device} / cpu |")
    print("|---|---|---|---|---|")
    for n in (8, 32):
        for name in ("none", "ucmar"):
            rates = {}
            for where in ("cpu", device):
                with tempfile.TemporaryDirectory() as tmp:
                    cfg = replace(bench_config(name, n, 3, 1024, 16, tmp), device=where)
                    train(cfg)
                    with open(Path(tmp) / "metrics.csv") as fh:
                        rows = list(csv.DictReader(fh))[1:]
                rates[where] = len(rows) * 1024 * n / sum(float(r["iteration_s"]) for r in rows)
            print(f"| {name} | {n} | {rates['cpu']:.0f} | {rates[device]:.0f} | "
                  f"{rates[device] / rates['cpu']:.2f} |", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda")
    args = parser.parse_args(argv)
    if not torch.cuda.is_available():
        print("no CUDA device; not run")
        return 0
    torch.backends.cuda.matmul.allow_tf32 = False
    torch.backends.cudnn.allow_tf32 = False
    print(f"device: {torch.cuda.get_device_name(args.device)}")
    ok = loss_on_both(args.device)
    ok &= end_to_end(args.device)
    throughput_table(args.device)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
