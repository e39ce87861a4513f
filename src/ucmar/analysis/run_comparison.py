"""Compare strategies over training seeds on the runs' own held-out evaluations.

Reads the ``results.json`` that ``python -m ucmar.run`` wrote in each run folder
(``runs=`` folders named ``<strategy>_s<seed>``, e.g. ``none_s0``, ``alwaysrel_s2``; the
name before ``_s`` is the label; a folder named otherwise, or without ``results.json``, is
skipped), and prints:

- each label's held-out metrics: the mean over seeds of the per-run means over the
  evaluation episodes, and a 95% Student-t interval over seeds
  (``ucmar.metrics.mean_and_interval``);
- each label's difference to ``baseline``, paired by training seed (seed ``s`` of every
  run trained on the same instance schedule and is evaluated on the same held-out
  instances): mean and 95% interval of the per-seed differences, and whether that interval
  excludes 0 (``ucmar.metrics.paired_difference``).

    python -m ucmar.analysis.run_comparison runs='runs/pbr/*' baseline=none
        [diff_metrics=success_rate,episode_success]
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from pathlib import Path

from ucmar.analysis.aggregate import paired_cells
from ucmar.analysis.cli import (
    add_runs,
    check_choices,
    csv_list,
    parse_args,
    plain_parser,
    run_folders,
)
from ucmar.metrics import METRICS, mean_and_interval
from ucmar.run_files import RESULTS_JSON

NAME = "run_comparison"
RUN_NAME = re.compile(r"(?P<label>.+)_s(?P<seed>\d+)$")
SHOWN = ("success_rate", "episode_success", "sum_of_costs", "gate_rate",
         "messages_per_agent_step")


def per_seed_means(runs: list[Path]) -> dict[str, dict[int, dict[str, float]]]:
    """``{label: {seed: {metric: mean over the run's held-out episodes}}}``."""
    table: dict = defaultdict(dict)
    for run in runs:
        m = RUN_NAME.match(run.name)
        if m is None or not (run / RESULTS_JSON).is_file():
            continue
        evaluation = json.loads((run / RESULTS_JSON).read_text())["eval"]
        table[m["label"]][int(m["seed"])] = {
            k: v[0] for k, v in evaluation.items() if k in SHOWN and v[0] is not None}
    return table


def main(argv=None) -> dict:
    """The command (see the module docstring); returns the per-seed table it printed."""
    p = plain_parser(NAME, __doc__)
    add_runs(p)
    p.add_argument("--baseline", default="none")
    p.add_argument("--diff_metrics", "--diff-metrics", type=csv_list,
                   default=["success_rate", "episode_success"],
                   help=f"a subset of {','.join(SHOWN)}")
    a = parse_args(p, argv)
    try:
        check_choices("diff_metrics", a.diff_metrics, SHOWN)
        runs = run_folders(a.runs)
    except ValueError as exc:
        p.error(str(exc))
    table = per_seed_means(runs)
    print("| label | seeds | " + " | ".join(SHOWN) + " |")
    print("|---|---:|" + "---|" * len(SHOWN))
    for label, seeds in sorted(table.items()):
        cells = []
        for metric in SHOWN:
            values = [v[metric] for v in seeds.values() if metric in v]
            if not values:
                cells.append("-")
                continue
            mean, low, high = mean_and_interval(values, bounds=METRICS[metric].bounds)
            cells.append(f"{mean:.3f} [{low:.3f}, {high:.3f}]")
        print(f"| {label} | {len(seeds)} | " + " | ".join(cells) + " |")
    base = table.get(a.baseline, {})
    print(f"\nDifference to {a.baseline}, paired by seed, mean [95% CI] | excludes 0\n")
    print("| label | seeds | " + " | ".join(a.diff_metrics) + " |")
    print("|---|---:|" + "---|" * len(a.diff_metrics))
    for label, seeds in sorted(table.items()):
        n_common, parts = paired_cells(seeds, base, a.diff_metrics, sep=" ")
        if label != a.baseline and n_common:
            print(f"| {label} | {n_common} | " + " | ".join(parts) + " |")
    return dict(table)


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
