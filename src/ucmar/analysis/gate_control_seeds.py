"""``python -m ucmar.analysis.gate_control_seeds DIR [DIR ...] [out=FILE.md]``: the paired
random-gate control of several training seeds in one table, per kind of actions and agent
count.

Each ``DIR`` is one output of :mod:`ucmar.analysis.gate_control` (its
``gate_control_episodes.csv``), one training seed each, all on the same instances: a
benchmark file's (metrics ISR and CSR, per agent count) or the held-out episodes of the
checkpoints' env (SR and ES; the agent count is then shown as ``-``). For every metric the
table gives each mode's mean and the differences own-minus-random and own-minus-open,
paired by instance within each seed; every interval is the 95% bootstrap over seeds and
instances of :func:`ucmar.metrics.seed_map_bootstrap` (seeds drawn with replacement, then
each seed's instances).
"""

from __future__ import annotations

import csv
import sys
from argparse import ArgumentParser
from pathlib import Path

from ucmar.analysis.gate_control import EPISODES_CSV, same_outcome
from ucmar.metrics import seed_map_bootstrap

METRICS = ("ISR", "CSR", "gate_rate", "messages_per_agent_step")
ENV_METRICS = ("success_rate", "episode_success", "gate_rate", "messages_per_agent_step")
DIFFERENCES = (("own", "random"), ("own", "open"))


def read_seed(folder: Path) -> list[dict]:
    path = Path(folder) / EPISODES_CSV
    if not path.is_file():
        raise ValueError(f"{str(folder)!r} holds no {EPISODES_CSV} (an output of "
                         "python -m ucmar.analysis.gate_control)")
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _instance(row: dict) -> tuple:
    return (row.get("map_name"), row.get("num_agents"), row.get("seed"), row["episode"])


def summarise(seeds: list[list[dict]]) -> list[dict]:
    """One row per (actions, agent count, metric): each mode's mean [interval] and the
    paired differences, as ``(mean, low, high)`` tuples."""
    out = []
    benchmark = all("ISR" in r for rows in seeds for r in rows)
    metrics = METRICS if benchmark else ENV_METRICS
    count = (lambda r: int(r["num_agents"])) if benchmark else (lambda r: "-")
    cells = sorted({(r["actions"], count(r)) for rows in seeds for r in rows})
    for actions, n in cells:
        per_seed = []
        for rows in seeds:
            by_mode: dict[str, dict] = {}
            for r in rows:
                if r["actions"] == actions and count(r) == n:
                    by_mode.setdefault(r["mode"], {})[_instance(r)] = r
            per_seed.append(by_mode)
        modes = [m for m in ("own", "random", "open") if all(m in s for s in per_seed)]
        identical = {f"{a}-{b}": sum(same_outcome(s[a][k], s[b][k]) for s in per_seed
                                     for k in s[a])
                     for a, b in DIFFERENCES if a in modes and b in modes}
        for metric in metrics:
            row = {"actions": actions, "agents": n, "metric": metric,
                   "instances": len(per_seed[0].get("own", {})), "seeds": len(per_seed),
                   "identical": identical}
            for m in modes:
                row[m] = seed_map_bootstrap([[float(r[metric]) for r in s[m].values()]
                                             for s in per_seed])
            for a, b in DIFFERENCES:
                if a in modes and b in modes:
                    row[f"{a}-{b}"] = seed_map_bootstrap(
                        [[float(s[a][k][metric]) - float(s[b][k][metric]) for k in s[a]]
                         for s in per_seed])
            out.append(row)
    return out


def markdown(rows: list[dict]) -> str:
    def cell(v):
        return "" if v is None else f"{v[0]:.3f} [{v[1]:.3f}, {v[2]:.3f}]"

    lines = ["| actions | agents | metric | own | random | open | own - random | own - open |",
             "|---|---:|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['actions']} | {r['agents']} | {r['metric']} | " + " | ".join(
            cell(r.get(k)) for k in ("own", "random", "open", "own-random", "own-open")) + " |")
    seeds = rows[0]["seeds"] if rows else 0
    instances = rows[0]["instances"] if rows else 0
    lines.append(f"\n{seeds} training seeds x {instances} instances per cell; mean of the "
                 "seeds' means [95% bootstrap over seeds and instances].")
    cells = {(r["actions"], r["agents"]): r["identical"] for r in rows}
    lines += ["", "Episodes that ended alike in every number but the gate's (all seeds):", "",
              "| actions | agents | own = random | own = open |", "|---|---:|---|---|"]
    for (actions, n), same in cells.items():
        lines.append(f"| {actions} | {n} | " + " | ".join(
            f"{same[k]} of {seeds * instances}" if k in same else ""
            for k in ("own-random", "own-open")) + " |")
    return "\n".join(lines)


def main(argv=None) -> str:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = ArgumentParser(prog="python -m ucmar.analysis.gate_control_seeds",
                       description=__doc__.strip().splitlines()[0])
    p.add_argument("dirs", nargs="+")
    p.add_argument("--out", default=None)
    args = p.parse_args([a if not a.startswith("out=") else f"--out={a[4:]}" for a in argv])
    text = markdown(summarise([read_seed(Path(d)) for d in args.dirs]))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    print(text)
    return text


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))
