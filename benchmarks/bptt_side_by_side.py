"""Recurrent core, one-step backpropagation against truncated BPTT: a table of finished runs.

Each RUN_DIR is a finished ``python -m ucmar.run`` run (its ``config.yaml``, ``results.json``
and ``metrics.csv``). Prints, per run: the core and ``algo.bptt_length``, the held-out
success rate and episode success (mean and 95% interval over the evaluation episodes, from
``results.json``), the training's last-iteration SR / ES, and the iteration time (median
over iterations after the first of ``iteration_s`` and of the update alone, ``iteration_s -
collect_s``, from ``metrics.csv``). The runs of ``docs/experiment-log.md`` ("Memory: truncated
BPTT"):

    for L in 1 16 64; do nice -n 19 python -m ucmar.run comm=none model.recurrent=gru seed=0 \\
        algo.total_frames=30000 algo.bptt_length=$L eval.episodes=32 eval.references=false \\
        logger.progress=false num_threads=1 hydra.run.dir=runs/bptt/gru_L$L; done
    python benchmarks/bptt_side_by_side.py runs/bptt/gru_L1 runs/bptt/gru_L16 runs/bptt/gru_L64
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from pathlib import Path

import yaml


def summary(run_dir: Path) -> dict:
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    results = json.loads((run_dir / "results.json").read_text())
    with open(run_dir / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    later = rows[1:] or rows  # the first iteration also pays the start-up
    iteration = [float(r["iteration_s"]) for r in later]
    update = [float(r["iteration_s"]) - float(r["collect_s"]) for r in later]
    return {
        "run": run_dir.name,
        "strategy": config["comm"]["name"],
        "core": config["model"]["recurrent"],
        "bptt_length": config["algo"]["bptt_length"],
        "frames": int(rows[-1]["frames"]),
        "iterations": len(rows),
        "sr": results["eval"]["success_rate"],
        "es": results["eval"]["episode_success"],
        "train_sr": float(rows[-1]["success_rate"]),
        "train_es": float(rows[-1]["episode_success"]),
        "iteration_s": statistics.median(iteration),
        "update_s": statistics.median(update),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR")
    args = parser.parse_args()
    print("| run | strategy | core | bptt_length | frames | held-out SR [95%] | held-out ES [95%] "
          "| train SR / ES (last it.) | iteration s (median) | update s (median) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for run_dir in args.runs:
        s = summary(run_dir)
        sr, es = s["sr"], s["es"]
        print(f"| {s['run']} | {s['strategy']} | {s['core']} | {s['bptt_length']} | {s['frames']} "
              f"| {sr[0]:.3f} [{sr[1]:.3f}, {sr[2]:.3f}] | {es[0]:.3f} [{es[1]:.3f}, {es[2]:.3f}] "
              f"| {s['train_sr']:.3f} / {s['train_es']:.3f} | {s['iteration_s']:.2f} "
              f"| {s['update_s']:.2f} |")


if __name__ == "__main__":
    main()
