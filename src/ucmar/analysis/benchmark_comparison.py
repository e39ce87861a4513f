"""Compare strategies over training seeds on POGEMA-benchmark results.

Reads the ``benchmark_results.csv`` that ``python -m ucmar.evaluate checkpoint=C
benchmark=FILE`` wrote for each run (``runs=`` folders named ``<label>_s<seed>_<set>``,
e.g. ``none_s0_random``; the label is the strategy or a name for a variant of it, such as
``gvnone`` for ``none`` with another observation), and prints, per map set and agent count:

- each strategy's metrics: the mean over seeds of the per-seed mean over the file's
  instances, and a 95% Student-t interval over seeds (``ucmar.metrics.mean_and_interval``);
- each strategy's difference to ``baseline``, paired by training seed (seed ``s`` of both
  trained on the same instance schedule and is evaluated on the same maps): mean and 95%
  interval of the per-seed differences, and whether that interval excludes 0 (``n/a``
  with one seed, or when every seed gives the same difference: a zero-width interval).

``interval=seeds_and_maps`` takes the intervals over training seeds *and* maps instead (the
POGEMA benchmark's protocol, issue 26): a bootstrap over the seeds, then over the maps
within each drawn seed (``ucmar.metrics.seed_map_bootstrap``), of the per-map values for
the levels and of the per-map differences (paired by map and seed: the same instance played
by both) for the differences; "excludes 0" then reads that interval.

A policy row of a results file other than the run's own strategy (the references, e.g.
``astar``) is reported once, from the first run that holds it.

    python -m ucmar.analysis.benchmark_comparison runs='benchres/*_random' \
        runs='benchres/*_mazes' [baseline=none] [diff_metrics=ISR,CSR] [differences_only=true]
        [interval=seeds|seeds_and_maps]
"""

from __future__ import annotations

import csv
import json
import re
from collections import defaultdict
from pathlib import Path

from ucmar.analysis.aggregate import paired_cells
from ucmar.analysis.cli import (
    add_runs,
    boolean,
    check_choices,
    csv_list,
    parse_args,
    plain_parser,
    run_folders,
)
from ucmar.integrations.benchmark import BENCHMARK_SUMMARY
from ucmar.metrics import POGEMA_METRIC_BOUNDS, mean_and_interval, seed_map_bootstrap

NAME = "benchmark_comparison"
RUN_NAME = re.compile(r"(?P<strategy>.+)_s(?P<seed>\d+)_(?P<set>[a-z]+)$")
METRICS = ("ISR", "CSR", "SoC", "makespan", "success_rate", "gate_rate")
BOUNDS = {**POGEMA_METRIC_BOUNDS, "success_rate": (0.0, 1.0), "gate_rate": (0.0, 1.0)}
INTERVALS = ("seeds", "seeds_and_maps")


def per_seed_means(runs: list[Path]) -> tuple[dict, dict]:
    """``{(set, N, strategy): {seed: {metric: mean}}}`` and the references'
    ``{(set, N, policy): {metric: [values]}}``."""
    means, refs, _ = per_seed_values(runs)
    return means, refs


def per_seed_values(runs: list[Path]) -> tuple[dict, dict, dict]:
    """:func:`per_seed_means` and the per-map values behind them:
    ``{(set, N, strategy): {seed: {metric: {(map_name, episode seed): value}}}}``."""
    means: dict = defaultdict(dict)
    per_map: dict = defaultdict(dict)
    refs: dict = {}
    for run in runs:
        m = RUN_NAME.match(run.name)
        if m is None or not (run / "benchmark_results.csv").is_file():
            continue
        strategy, seed, map_set = m["strategy"], int(m["seed"]), m["set"]
        own = own_policy(run, strategy)
        with open(run / "benchmark_results.csv") as f:
            rows = list(csv.DictReader(f))
        by_key: dict = defaultdict(lambda: defaultdict(list))
        maps: dict = defaultdict(lambda: defaultdict(dict))
        for i, r in enumerate(rows):
            instance = (r.get("map_name", str(i)), r.get("seed", ""))
            for metric in METRICS:
                if r.get(metric, "") not in ("", "nan"):  # e.g. the references: no gate rate
                    key = (r["policy"], int(r["num_agents"]))
                    by_key[key][metric].append(float(r[metric]))
                    maps[key][metric][instance] = float(r[metric])
        for (policy, n), values in by_key.items():
            if policy == own:
                means[(map_set, n, strategy)][seed] = {k: sum(v) / len(v) for k, v in values.items()}
                per_map[(map_set, n, strategy)][seed] = dict(maps[(policy, n)])
            else:
                refs.setdefault((map_set, n, policy), values)
    return means, refs, per_map


def own_policy(run: Path, label: str) -> str:
    """The policy name of the run's own rows: the checkpoint's strategy recorded in the
    summary (so a folder label such as ``gvnone`` can name a variant of ``none``)."""
    summary = run / BENCHMARK_SUMMARY
    if summary.is_file():
        return json.loads(summary.read_text()).get("strategy", label)
    return label


def cell(values, metric: str, groups=None) -> str:
    """``mean [low, high]`` of per-seed ``values`` (a Student-t interval), or with
    ``groups`` (per-map values, one list per seed) of their seed-and-map bootstrap."""
    if not values and not groups:
        return "-"
    if groups is not None:
        mean, low, high = seed_map_bootstrap(groups)
    else:
        mean, low, high = mean_and_interval(values, bounds=BOUNDS[metric])
    digits = 1 if metric in ("SoC", "makespan") else 3
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def map_paired_cells(seeds: dict, base: dict, metrics) -> tuple[int, list[str]]:
    """Differences paired by seed and map (``{seed: {metric: {instance: value}}}`` each):
    the seeds both have, and per metric ``"+d [+lo, +hi] | excludes-0"`` of the
    seed-and-map bootstrap of the per-instance differences."""
    common = sorted(set(seeds) & set(base))
    cells = []
    for metric in metrics:
        groups = []
        for k in common:
            mine, theirs = seeds[k].get(metric, {}), base[k].get(metric, {})
            groups.append([mine[i] - theirs[i] for i in sorted(set(mine) & set(theirs))])
        mean, low, high = seed_map_bootstrap(groups)
        excludes = "n/a" if high == low else ("yes" if low > 0 or high < 0 else "no")
        cells.append(f"{mean:+.3f} [{low:+.3f}, {high:+.3f}] | {excludes}")
    return len(common), cells


def print_levels(map_set: str, counts, strategies, means: dict, refs: dict,
                 per_map: dict | None = None) -> None:
    over = "training seeds and maps" if per_map is not None else "training seeds"
    print(f"\n### {map_set}: mean [95% CI] over {over}\n")
    print("| policy | agents | seeds | " + " | ".join(METRICS) + " |")
    print("|---|---:|---:|" + "---|" * len(METRICS))
    for n in counts:
        for s in strategies:
            seeds = means.get((map_set, n, s), {})
            if seeds:
                maps = None if per_map is None else per_map[(map_set, n, s)]
                print(f"| {s} | {n} | {len(seeds)} | " + " | ".join(
                    cell([v[m] for v in seeds.values() if m in v], m, None if maps is None else
                         [list(v.get(m, {}).values()) for v in maps.values()])
                    for m in METRICS) + " |")
        for (ref_set, ref_n, policy), values in sorted(refs.items()):
            if (ref_set, ref_n) == (map_set, n):
                print(f"| {policy} (reference; over maps) | {n} | - | " + " | ".join(
                    cell(values.get(m, []), m, None if per_map is None or m not in values
                         else [values[m]]) for m in METRICS) + " |")


def main(argv=None) -> tuple[dict, dict]:
    """The command (see the module docstring); returns the per-seed means and the
    references it printed."""
    p = plain_parser(NAME, __doc__)
    add_runs(p)
    p.add_argument("--baseline", default="none")
    p.add_argument("--diff_metrics", "--diff-metrics", type=csv_list, default=["ISR", "CSR"],
                   help=f"a subset of {','.join(METRICS)}")
    p.add_argument("--differences_only", "--differences-only", type=boolean, default=False,
                   help="skip the levels tables")
    p.add_argument("--interval", default="seeds", help=f"one of {', '.join(INTERVALS)}")
    a = parse_args(p, argv)
    try:
        check_choices("diff_metrics", a.diff_metrics, METRICS)
        check_choices("interval", [a.interval], INTERVALS)
        runs = run_folders(a.runs)
    except ValueError as exc:
        p.error(str(exc))
    means, refs, values = per_seed_values(runs)
    per_map = values if a.interval == "seeds_and_maps" else None
    sets = sorted({k[0] for k in means})
    for map_set in sets:
        counts = sorted({k[1] for k in means if k[0] == map_set})
        strategies = sorted({k[2] for k in means if k[0] == map_set})
        if not a.differences_only:
            print_levels(map_set, counts, strategies, means, refs, per_map)
        paired = "seed and map" if per_map is not None else "seed"
        print(f"\n### {map_set}: difference to {a.baseline}, paired by {paired}, "
              "mean [95% CI]\n")
        print("| policy | agents | seeds | " + " | ".join(
            f"{m} diff | excludes 0" for m in a.diff_metrics) + " |")
        print("|---|---:|---:|" + "---|---|" * len(a.diff_metrics))
        for n in counts:
            base = means.get((map_set, n, a.baseline), {})
            for s in strategies:
                if s == a.baseline:
                    continue
                if per_map is not None:
                    n_common, parts = map_paired_cells(per_map.get((map_set, n, s), {}),
                                                       per_map.get((map_set, n, a.baseline), {}),
                                                       a.diff_metrics)
                else:
                    n_common, parts = paired_cells(means.get((map_set, n, s), {}), base,
                                                   a.diff_metrics)
                if n_common:
                    print(f"| {s} | {n} | {n_common} | " + " | ".join(parts) + " |")
    return means, refs


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
