"""Learning benchmark: does training reach the paper's success rate on Random-8?

Trains ``none`` (MAPPO) and ``ucmar`` on the default Random env of ``ExperimentConfig()``
(8 agents, 12x12, density 0.2, 64 steps, shaping 0.1) for a fixed frame budget, several seeds each, through the real
pipeline (``ucmar.pipeline.run_experiment``), and evaluates each on held-out instances
(the eval split) beside a uniform random policy and POGEMA's A* on the same instances.
Prints per-seed results, the mean over seeds with a 95% interval, and the wall time.

    python -m ucmar.analysis.learning [frames=100000] [seeds=0,1,2] [episodes=64] \
        [strategies=none,ucmar] [out=runs/learning] [num_threads=N] [set=algo.kappa=1.0 ...]

``set=KEY=VALUE`` (it may repeat) changes any config key of every run (dotted path, YAML
value), for side-by-side checks of one option against the defaults. A bad strategy or
key is refused in one line before any training.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
import yaml

from ucmar.analysis.cli import csv_list, int_list, parse_args, plain_parser
from ucmar.config import (
    AlgoConfig,
    EvalConfig,
    ExperimentConfig,
    LoggerConfig,
    as_dict,
    comm_preset,
    to_dataclass,
    validate,
)
from ucmar.metrics import mean_and_interval
from ucmar.pipeline import run_experiment

NAME = "learning"


def main(argv=None) -> dict:
    """The command (see the module docstring); returns ``{policy: {"sr", "es",
    "minutes"}}``, the per-seed values it averaged."""
    parser = plain_parser(NAME, __doc__)
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--seeds", type=int_list, default=[0, 1, 2])
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--strategies", type=csv_list, default=["none", "ucmar"],
                        help="comm presets (conf/comm), comma-separated")
    parser.add_argument("--num_threads", "--threads", dest="threads", type=int,
                        default=torch.get_num_threads())
    parser.add_argument("--out", default="runs/learning")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config override applied to every run, e.g. algo.kappa=1.0 "
                             "(may repeat)")
    args = parse_args(parser, argv)
    try:
        for name in args.strategies:
            comm_preset(name)  # an unknown preset: one line naming the valid ones
        validate(with_overrides(ExperimentConfig(), args.set))  # checked before any run
    except (ValueError, KeyError, TypeError) as exc:
        parser.error(str(exc).strip("'\""))
    if args.frames < 1 or args.episodes < 1 or not args.seeds:
        parser.error(f"frames={args.frames!r}, episodes={args.episodes!r}, "
                     f"seeds={args.seeds!r}: expected integers >= 1 and at least one seed")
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
    return table


def with_overrides(cfg: ExperimentConfig, overrides: list[str]) -> ExperimentConfig:
    """``cfg`` with each ``dotted.key=value`` (the value read as YAML) replaced."""
    data = as_dict(cfg)
    for item in overrides:
        path, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"set={item!r} is not valid: expected KEY=VALUE")
        *parents, leaf = path.split(".")
        node = data
        for part in parents:
            if not isinstance(node, dict) or part not in node:
                raise ValueError(f"set={item!r} is not valid: {path!r} is no config key")
            node = node[part]
        if not isinstance(node, dict) or (leaf not in node and parents[-1:] != ["map_options"]):
            raise ValueError(f"set={item!r} is not valid: {path!r} is no config key")
        node[leaf] = yaml.safe_load(text)
    return to_dataclass(data)


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
