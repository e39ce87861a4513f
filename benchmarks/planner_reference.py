"""Prioritised planning (the planner ``algo.imitation`` clones) on a POGEMA-benchmark file.

Plans every instance of the file centrally (``ucmar.envs.prioritised_planning``, the
file's horizon; no following moves unless its collision system is ``soft``), plays the
plans' actions in ucmar's env under the file's protocol, and prints POGEMA's ISR and CSR
per agent count (mean over the file's instances): what the demonstrations' planner reaches
with the whole map and every agent known, against the policies' local views.

    python benchmarks/planner_reference.py /work/runs/bench/random/experiment.yaml
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ucmar.envs.pogema import PogemaBatch
from ucmar.envs.prioritised_planning import plan_prioritised
from ucmar.integrations.benchmark import benchmark_instances, load_benchmark
from ucmar.metrics import pogema_metrics


def play(item, spec) -> dict:
    """POGEMA's metrics of the planned actions of one instance, played in the env."""
    inst = item.instance
    env = PogemaBatch("file", item.num_agents, max_steps=spec.max_episode_steps,
                      on_target=spec.on_target, collision_system=spec.collision_system,
                      split="eval", map_str=inst.to_map_string())
    env.fix_instances([inst])
    env.reset()
    plan = plan_prioritised(inst, spec.max_episode_steps, seed=item.seed,
                            following=spec.collision_system == "soft")
    on_goal = []
    for action in plan.actions().T:
        out = env.step(action[None])
        on_goal.append((out["position"][0] == out["goal"][0]).all(-1))
        if out["terminated"][0] or out["truncated"][0]:
            break
    return {**pogema_metrics(np.array(on_goal), out["arrived"][0], spec.on_target),
            "planned": float(plan.solved.mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("benchmark", help="a POGEMA-benchmark experiment YAML")
    args = parser.parse_args()
    spec = load_benchmark(args.benchmark)
    rows: dict[int, list[dict]] = {}
    start = time.perf_counter()
    for item in benchmark_instances(spec):
        rows.setdefault(item.num_agents, []).append(play(item, spec))
    print(f"prioritised planning on {args.benchmark} ({spec.on_target}, "
          f"{spec.collision_system}, {spec.max_episode_steps} steps)")
    for n, results in sorted(rows.items()):
        mean = {k: float(np.mean([r[k] for r in results])) for k in ("ISR", "CSR", "planned")}
        print(f"N={n:3d}  instances={len(results)}  ISR={mean['ISR']:.3f}  "
              f"CSR={mean['CSR']:.3f}  agents planned={mean['planned']:.3f}")
    print(f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
