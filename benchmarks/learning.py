"""Learning benchmark: does training reach the paper's success rate on Random-8?

Trains ``none`` (MAPPO) and ``ucmar`` on the default Random env of ``ExperimentConfig()``
(8 agents, 12x12, density 0.2, 64 steps, shaping 0.1) for a fixed frame budget, several seeds each, through the real
pipeline (``ucmar.pipeline.run_experiment``), and evaluates each on held-out instances
(the eval split) beside a uniform random policy and POGEMA's A* on the same instances.
Prints per-seed results, the mean over seeds with a 95% interval, and the wall time.

    python benchmarks/learning.py [--frames 100000] [--seeds 0 1 2] [--episodes 64] \
        [--strategies none ucmar] [--out runs/learning] [--set algo.kappa=1.0 ...]

``--set`` changes any config key of every run (dotted path, YAML value), for side-by-side
checks of one option against the defaults.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
import yaml

from ucmar.config import (
    AlgoConfig,
    EvalConfig,
    ExperimentConfig,
    LoggerConfig,
    as_dict,
    comm_preset,
    to_dataclass,
)
from ucmar.metrics import mean_and_interval
from ucmar.pipeline import run_experiment


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--strategies", nargs="+", default=["none", "ucmar"])
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--out", default="runs/learning")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="config overrides applied to every run, e.g. algo.kappa=1.0")
    args = parser.parse_args()
    table: dict[str, dict[str, list[float]]] = {}
    first = True
    for name in args.strategies:
        for seed in args.seeds:
            run_dir = Path(args.out) / f"{name}_s{seed}"
            cfg = ExperimentConfig(
                comm=comm_preset(name), seed=seed, run_dir=str(run_dir),
                algo=AlgoConfig(total_frames=args.frames),
                # the references meet the same held-out instances in every run: once is enough
                eval=EvalConfig(episodes=args.episodes, seed=0, references=first),
                logger=LoggerConfig(backend="none", mode="disabled", progress=False),
                num_threads=args.threads,
            )
            cfg = with_overrides(cfg, args.set)
            t0 = time.perf_counter()
            summary = run_experiment(cfg)
            minutes = (time.perf_counter() - t0) / 60
            first = False
            for policy, s in {name: summary["eval"], **summary["references"]}.items():
                entry = table.setdefault(policy, {"sr": [], "es": [], "minutes": []})
                entry["sr"].append(s["success_rate"][0])
                entry["es"].append(s["episode_success"][0])
                if policy == name:
                    entry["minutes"].append(minutes)
            print(f"[{name} seed {seed}] SR {summary['eval']['success_rate'][0]:.3f}  "
                  f"ES {summary['eval']['episode_success'][0]:.3f}  ({minutes:.1f} min, "
                  f"{args.threads} threads)", flush=True)
    print(f"\nRandom 12x12, 8 agents, {args.frames} frames, {args.episodes} held-out episodes "
          f"per run; mean over {len(args.seeds)} seeds [95% CI]; references: one evaluation "
          f"of the same instances (interval over its episodes: see the run's results.json)")
    for policy, entry in table.items():
        sr, es = mean_and_interval(entry["sr"], bounds=(0, 1)), mean_and_interval(entry["es"], bounds=(0, 1))
        mins = f"{sum(entry['minutes']) / len(entry['minutes']):.1f} min/run" if entry["minutes"] else ""
        print(f"  {policy:>15}: SR {sr[0]:.3f} [{sr[1]:.3f}, {sr[2]:.3f}]  "
              f"ES {es[0]:.3f} [{es[1]:.3f}, {es[2]:.3f}]  {mins}")


def with_overrides(cfg: ExperimentConfig, overrides: list[str]) -> ExperimentConfig:
    """``cfg`` with each ``dotted.key=value`` (the value read as YAML) replaced."""
    data = as_dict(cfg)
    for item in overrides:
        path, sep, text = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE")
        *parents, leaf = path.split(".")
        node = data
        for part in parents:
            node = node[part]
        node[leaf] = yaml.safe_load(text)
    return to_dataclass(data)


if __name__ == "__main__":
    main()
