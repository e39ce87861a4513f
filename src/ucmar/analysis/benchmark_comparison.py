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

A policy row of a results file other than the run's own strategy (the references, e.g.
``astar``) is reported once, from the first run that holds it.

    python -m ucmar.analysis.benchmark_comparison runs='benchres/*_random' \
        runs='benchres/*_mazes' [baseline=none] [diff_metrics=ISR,CSR] [differences_only=true]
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
from ucmar.metrics import POGEMA_METRIC_BOUNDS, mean_and_interval

NAME = "benchmark_comparison"
RUN_NAME = re.compile(r"(?P<strategy>.+)_s(?P<seed>\d+)_(?P<set>[a-z]+)$")
METRICS = ("ISR", "CSR", "SoC", "success_rate", "gate_rate")
BOUNDS = {**POGEMA_METRIC_BOUNDS, "success_rate": (0.0, 1.0), "gate_rate": (0.0, 1.0)}


def per_seed_means(runs: list[Path]) -> tuple[dict, dict]:
    """``{(set, N, strategy): {seed: {metric: mean}}}`` and the references'
    ``{(set, N, policy): {metric: [values]}}``."""
    means: dict = defaultdict(dict)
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
        for r in rows:
            for metric in METRICS:
                if r[metric] not in ("", "nan"):  # e.g. the references have no gate rate
                    by_key[(r["policy"], int(r["num_agents"]))][metric].append(float(r[metric]))
        for (policy, n), values in by_key.items():
            if policy == own:
                means[(map_set, n, strategy)][seed] = {k: sum(v) / len(v) for k, v in values.items()}
            else:
                refs.setdefault((map_set, n, policy), values)
    return means, refs


def own_policy(run: Path, label: str) -> str:
    """The policy name of the run's own rows: the checkpoint's strategy recorded in the
    summary (so a folder label such as ``gvnone`` can name a variant of ``none``)."""
    summary = run / BENCHMARK_SUMMARY
    if summary.is_file():
        return json.loads(summary.read_text()).get("strategy", label)
    return label


def cell(values, metric: str) -> str:
    if not values:
        return "-"
    mean, low, high = mean_and_interval(values, bounds=BOUNDS[metric])
    digits = 1 if metric == "SoC" else 3
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def print_levels(map_set: str, counts, strategies, means: dict, refs: dict) -> None:
    print(f"\n### {map_set}: mean [95% CI] over training seeds\n")
    print("| policy | agents | seeds | " + " | ".join(METRICS) + " |")
    print("|---|---:|---:|" + "---|" * len(METRICS))
    for n in counts:
        for s in strategies:
            seeds = means.get((map_set, n, s), {})
            if seeds:
                print(f"| {s} | {n} | {len(seeds)} | " + " | ".join(
                    cell([v[m] for v in seeds.values()], m) for m in METRICS) + " |")
        for (ref_set, ref_n, policy), values in sorted(refs.items()):
            if (ref_set, ref_n) == (map_set, n):
                print(f"| {policy} (reference; over maps) | {n} | - | " + " | ".join(
                    cell(values.get(m, []), m) for m in METRICS) + " |")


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
    a = parse_args(p, argv)
    try:
        check_choices("diff_metrics", a.diff_metrics, METRICS)
        runs = run_folders(a.runs)
    except ValueError as exc:
        p.error(str(exc))
    means, refs = per_seed_means(runs)
    sets = sorted({k[0] for k in means})
    for map_set in sets:
        counts = sorted({k[1] for k in means if k[0] == map_set})
        strategies = sorted({k[2] for k in means if k[0] == map_set})
        if not a.differences_only:
            print_levels(map_set, counts, strategies, means, refs)
        print(f"\n### {map_set}: difference to {a.baseline}, paired by seed, mean [95% CI]\n")
        print("| policy | agents | seeds | " + " | ".join(
            f"{m} diff | excludes 0" for m in a.diff_metrics) + " |")
        print("|---|---:|---:|" + "---|---|" * len(a.diff_metrics))
        for n in counts:
            base = means.get((map_set, n, a.baseline), {})
            for s in strategies:
                if s == a.baseline:
                    continue
                n_common, parts = paired_cells(means.get((map_set, n, s), {}), base,
                                               a.diff_metrics)
                if n_common:
                    print(f"| {s} | {n} | {n_common} | " + " | ".join(parts) + " |")
    return means, refs


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
