"""The centralised planners (``algo.imitation.expert``) on POGEMA-benchmark files.

Plans every instance of each file centrally with each expert (``ucmar.envs.experts``:
prioritised planning, LaCAM with PIBT, PIBT alone; the file's horizon; prioritised
planning without following moves unless the file's collision system is ``soft``, LaCAM and
PIBT under ``soft`` only), plays the plans' actions unchanged in ucmar's env under the
file's protocol, and prints POGEMA's CSR, ISR, SoC and makespan (mean over the file's
instances) and the planning seconds per instance, per expert and agent count: what the
demonstrations' planner reaches with the whole map and every agent known, against the
policies' local views. A plan the env does not carry out move for move is counted
(``refused``: agent-steps where the env's position differs from the plan's).

    python -m ucmar.integrations.benchmark_files --out bench/random --maps 32 \\
        --agents 8 16 24 32 48 64
    python -m ucmar.integrations.benchmark_files --out bench/mazes --maps 32 \\
        --family benchmark_mazes --agents 8 16 24 32 48 64
    python -m ucmar.analysis.planner_reference files=bench/random/experiment.yaml \\
        files=bench/mazes/experiment.yaml [experts=prioritised,lacam,pibt] [agents=8,16] \\
        [maps=8] [attempts=10] [out=DIR]

``out=DIR`` also writes every instance's row to ``DIR/<expert>/benchmark_results.csv``
(``policy`` the expert; the columns of ``python -m ucmar.evaluate benchmark=...``'s file
that a planner has, and ``seconds`` and ``refused``), so that
``ucmar.analysis.benchmark_comparison`` can pair a policy with a planner map by map.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ucmar import run_files
from ucmar.analysis.cli import check_choices, csv_list, int_list, parse_args, plain_parser
from ucmar.config import EXPERTS
from ucmar.envs.experts import plan_expert
from ucmar.envs.pogema import PogemaBatch
from ucmar.integrations.benchmark import BENCHMARK_CSV, benchmark_instances, load_benchmark
from ucmar.metrics import pogema_metrics

NAME = "planner_reference"
METRICS = ("CSR", "ISR", "SoC", "makespan", "seconds", "refused")


def play(item, spec, expert: str, attempts: int) -> dict:
    """POGEMA's metrics of ``expert``'s plan of one instance, played in the env."""
    inst = item.instance
    env = PogemaBatch("file", item.num_agents, max_steps=spec.max_episode_steps,
                      on_target=spec.on_target, collision_system=spec.collision_system,
                      split="eval", map_str=inst.to_map_string())
    env.fix_instances([inst])
    env.reset()
    start = time.perf_counter()
    plan = plan_expert(expert, inst, spec.max_episode_steps, seed=item.seed, attempts=attempts,
                       following=spec.collision_system == "soft")
    seconds = time.perf_counter() - start
    on_goal, refused = [], 0
    for t, action in enumerate(plan.actions().T):
        out = env.step(action[None])
        refused += int((out["position"][0] != plan.paths[:, t + 1]).any(-1).sum())
        on_goal.append((out["position"][0] == out["goal"][0]).all(-1))
        if out["terminated"][0] or out["truncated"][0]:
            break
    return {**pogema_metrics(np.array(on_goal), out["arrived"][0], spec.on_target),
            "seconds": seconds, "refused": refused}


def main(argv=None) -> None:
    parser = plain_parser(NAME, __doc__)
    parser.add_argument("--files", "--benchmarks", dest="benchmarks", action="extend",
                        nargs="+", required=True,
                        help="POGEMA-benchmark experiment YAMLs (files= may repeat)")
    parser.add_argument("--experts", type=csv_list, default=list(EXPERTS),
                        help=f"a subset of {','.join(EXPERTS)}")
    parser.add_argument("--agents", type=int_list, default=None,
                        help="agent counts of the files' grids to run (default: all)")
    parser.add_argument("--maps", type=int, default=None, help="the first MAPS maps only")
    parser.add_argument("--attempts", type=int, default=10,
                        help="orders / searches / rollouts per instance (algo.imitation.attempts)")
    parser.add_argument("--out", default=None,
                        help="a folder: every instance's row in <out>/<expert>/benchmark_results.csv")
    args = parse_args(parser, argv)
    try:
        check_choices("experts", args.experts, EXPERTS)
        specs = {path: load_benchmark(path, agents=args.agents, maps=args.maps)
                 for path in args.benchmarks}  # every file read and checked before any plan
    except ValueError as exc:
        parser.error(str(exc).splitlines()[0])
    start = time.perf_counter()
    print(f"{'file':28s} {'expert':11s} {'N':>3s} {'maps':>4s} "
          + " ".join(f"{m:>8s}" for m in METRICS))
    instance_rows: dict[str, list[dict]] = {expert: [] for expert in args.experts}
    for path in args.benchmarks:
        spec = specs[path]
        items = benchmark_instances(spec)
        for n in spec.num_agents:
            for expert in args.experts:
                played = [(item, play(item, spec, expert, args.attempts))
                          for item in items if item.num_agents == n]
                rows = [r for _, r in played]
                instance_rows[expert] += [
                    {"policy": expert, "map_name": item.map_name, "num_agents": n,
                     "seed": item.seed, **{k: r[k] for k in METRICS}} for item, r in played]
                mean = {k: float(np.mean([r[k] for r in rows])) for k in METRICS}
                print(f"{path[-28:]:28s} {expert:11s} {n:3d} {len(rows):4d} "
                      + " ".join(f"{mean[k]:8.3f}" if k in ("CSR", "ISR", "seconds")
                                 else f"{mean[k]:8.1f}" for k in METRICS), flush=True)
    print(f"protocol: on_target={spec.on_target}, {spec.collision_system}, "
          f"{spec.max_episode_steps} steps; {time.perf_counter() - start:.0f} s in all")
    if args.out is not None:
        for expert, rows in instance_rows.items():
            folder = Path(args.out) / expert
            folder.mkdir(parents=True, exist_ok=True)
            run_files.write_csv(folder / BENCHMARK_CSV, rows)
        print(f"written to {args.out}")


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
