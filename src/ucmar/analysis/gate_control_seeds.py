"""``python -m ucmar.analysis.gate_control_seeds DIR [DIR ...] [reference=FOLDER ...]
[out=FILE.md]``: the paired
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

``reference=FOLDER`` (once per ``DIR``, in the same order: the first reference belongs to
the first ``DIR``'s training seed) adds a third difference, own-minus-reference, paired by
seed and instance (map, agent count, episode seed): each ``FOLDER`` is what ``python -m
ucmar.evaluate checkpoint=C benchmark=FILE`` wrote for another checkpoint of that seed on
the same file (its ``benchmark_results.csv``, the checkpoint's own rows, and
``benchmark_summary.json``, whose ``greedy`` says which actions it pairs with). It is how a
gated checkpoint is held against a separately trained always-on clone, e.g. the
non-inferiority test of issue 23.
"""

from __future__ import annotations

import csv
import json
import sys
from argparse import ArgumentParser
from pathlib import Path

from ucmar.analysis.benchmark_comparison import own_policy
from ucmar.analysis.gate_control import EPISODES_CSV, same_outcome
from ucmar.integrations.benchmark import BENCHMARK_SUMMARY
from ucmar.metrics import seed_map_bootstrap

METRICS = ("ISR", "CSR", "gate_rate", "messages_per_agent_step")
ENV_METRICS = ("success_rate", "episode_success", "gate_rate", "messages_per_agent_step")
DIFFERENCES = (("own", "random"), ("own", "open"))
REFERENCE = "own-reference"


def read_seed(folder: Path) -> list[dict]:
    path = Path(folder) / EPISODES_CSV
    if not path.is_file():
        raise ValueError(f"{str(folder)!r} holds no {EPISODES_CSV} (an output of "
                         "python -m ucmar.analysis.gate_control)")
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _instance(row: dict) -> tuple:
    return (row.get("map_name"), row.get("num_agents"), row.get("seed"), row["episode"])


def _benchmark_instance(row: dict) -> tuple:
    return (row["map_name"], int(row["num_agents"]), row["seed"])


def read_reference(folder: Path) -> tuple[str, dict]:
    """A reference folder's actions (``"greedy"`` or ``"sampled"``) and its checkpoint's
    own rows by benchmark instance ``(map_name, num_agents, seed)``."""
    folder = Path(folder)
    results, summary = folder / "benchmark_results.csv", folder / BENCHMARK_SUMMARY
    if not (results.is_file() and summary.is_file()):
        raise ValueError(f"reference={str(folder)!r} holds no benchmark_results.csv and "
                         f"{BENCHMARK_SUMMARY} (an output of python -m ucmar.evaluate "
                         "checkpoint=C benchmark=FILE)")
    actions = "greedy" if json.loads(summary.read_text()).get("greedy") else "sampled"
    policy = own_policy(folder, "")
    with open(results, newline="") as fh:
        rows = {_benchmark_instance(r): r for r in csv.DictReader(fh) if r["policy"] == policy}
    return actions, rows


def summarise(seeds: list[list[dict]], references: list[tuple[str, dict]] | None = None
              ) -> list[dict]:
    """One row per (actions, agent count, metric): each mode's mean [interval] and the
    paired differences, as ``(mean, low, high)`` tuples; with ``references`` (one
    :func:`read_reference` per seed, in order) also ``own-reference`` where the actions
    match."""
    if references is not None and len(references) != len(seeds):
        raise ValueError(f"{len(references)} reference folders for {len(seeds)} seeds: give "
                         "one reference=FOLDER per DIR, in the same order")
    if references is not None and len({actions for actions, _ in references}) > 1:
        raise ValueError("the reference folders mix greedy and sampled actions: give "
                         "folders of one kind")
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
            if not by_mode:
                raise ValueError(f"DIR {len(per_seed) + 1} of {len(seeds)} holds no {actions} "
                                 f"rows at {n} agents: every DIR must hold the same "
                                 "instances (one agent count per call)")
            per_seed.append(by_mode)
        modes = [m for m in ("own", "random", "open") if all(m in s for s in per_seed)]
        identical = {f"{a}-{b}": sum(same_outcome(s[a][k], s[b][k]) for s in per_seed
                                     for k in s[a])
                     for a, b in DIFFERENCES if a in modes and b in modes}
        paired = (_reference_pairs(per_seed, references)
                  if references is not None and references[0][0] == actions and benchmark
                  and "own" in modes else None)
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
            if paired is not None:
                row[REFERENCE] = seed_map_bootstrap(
                    [[float(o[metric]) - float(f[metric]) for o, f in pairs] for pairs in paired])
            out.append(row)
    return out


def _reference_pairs(per_seed: list[dict], references) -> list[list[tuple[dict, dict]]]:
    """Per seed, the (own row, reference row) of every instance of mode ``own``."""
    paired = []
    for by_mode, (_, ref) in zip(per_seed, references):
        own = {_benchmark_instance(r): r for r in by_mode["own"].values()}
        missing = sorted(set(own) - set(ref))
        if missing:
            raise ValueError(f"the reference lacks {len(missing)} of the {len(own)} "
                             f"instances, e.g. {missing[0]}: it must be evaluated on the "
                             "same benchmark file")
        paired.append([(row, ref[k]) for k, row in own.items()])
    return paired


def markdown(rows: list[dict]) -> str:
    def cell(v):
        return "" if v is None else f"{v[0]:.3f} [{v[1]:.3f}, {v[2]:.3f}]"

    columns = ["own", "random", "open", "own-random", "own-open"]
    if any(REFERENCE in r for r in rows):
        columns.append(REFERENCE)
    lines = ["| actions | agents | metric | " + " | ".join(c.replace("-", " - ") for c in columns)
             + " |", "|---|---:|---|" + "---|" * len(columns)]
    for r in rows:
        lines.append(f"| {r['actions']} | {r['agents']} | {r['metric']} | " + " | ".join(
            cell(r.get(k)) for k in columns) + " |")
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
                       description=__doc__.strip().split("\n\n")[0])
    p.add_argument("dirs", nargs="+")
    p.add_argument("--out", default=None)
    p.add_argument("--reference", action="append", default=None)
    args = p.parse_args([f"--{a}" if a.startswith(("out=", "reference=")) else a
                         for a in argv])
    seeds = [read_seed(Path(d)) for d in args.dirs]
    references = ([read_reference(Path(f)) for f in args.reference]
                  if args.reference else None)
    text = markdown(summarise(seeds, references))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    print(text)
    return text


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))
