"""The collision shield with no policy: each agent ranks its actions by its own guidance
channels (a move nearer its goal first, then waiting, then the rest; ties at random), and
the shield's PIBT step (``ucmar.envs.collision_shield.shield_step``) makes them a joint
step. This is what a shield (``eval.shield=...``) does on its own, the reference a shielded
policy is measured against.

    python examples/shield_reference.py BENCH_YAML AGENTS [MAPS] [SHIELD,...]
    python examples/shield_reference.py bench/val26_random/experiment.yaml 64 128 pibt,pibt_swap

Prints, per shield (one of ``config.SHIELDS`` but none), POGEMA's CSR and ISR over the
first MAPS maps of the file at AGENTS agents (default: 128 maps, every shield), played in
ucmar's env under the file's protocol (the guided observation, which the swap reads).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ucmar.config import LOCAL_SHIELDS, SHIELDS, SWAP_SHIELDS
from ucmar.envs.collision_shield import ShieldPriorities, shield_step
from ucmar.envs.guidance import GUIDANCE_SLICE as GUIDANCE  # up, down, left, right
from ucmar.envs.pogema import PogemaBatch
from ucmar.integrations.benchmark import benchmark_instances, load_benchmark
from ucmar.metrics import pogema_metrics


def nearest_first_logits(observation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``(N, 5)`` logits from the ``(N, C, S, S)`` views: 2 for a move nearer the goal, 1
    for waiting, 0 for the others, plus a draw in [0, 0.4) that breaks ties."""
    r = observation.shape[-1] // 2
    nearer = observation[:, GUIDANCE, r, r]  # (N, 4)
    logits = np.concatenate([np.ones((len(nearer), 1)), 2.0 * nearer], axis=1)
    return logits + 0.4 * rng.random(logits.shape)


def play(item, spec, shield: str) -> dict:
    """POGEMA's metrics of one instance played with ``shield`` over the guidance ranking."""
    env = PogemaBatch("file", item.num_agents, max_steps=spec.max_episode_steps,
                      on_target=spec.on_target, collision_system=spec.collision_system,
                      split="eval", map_str=item.instance.to_map_string(),
                      observation="guided")
    env.fix_instances([item.instance])
    out = env.reset()
    rng, priorities, on_goal = np.random.default_rng(item.seed), ShieldPriorities(), []
    for t in range(spec.max_episode_steps):
        views = out["observation"][0]
        logits = nearest_first_logits(views, rng)
        actions = shield_step(priorities, logits.argmax(-1)[None], logits[None],
                              views[None, :, 0], out["position"], out["goal"], out["active"],
                              np.array([t == 0]), local=shield in LOCAL_SHIELDS,
                              guidance=views[None, :, GUIDANCE] if shield in SWAP_SHIELDS
                              else None)
        out = env.step(actions)
        on_goal.append((out["position"][0] == out["goal"][0]).all(-1))
        if out["terminated"][0] or out["truncated"][0]:
            break
    return pogema_metrics(np.array(on_goal), out["arrived"][0], spec.on_target)


def main(argv=None) -> None:
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 2:
        raise SystemExit(__doc__)
    path, agents = args[0], int(args[1])
    maps = int(args[2]) if len(args) > 2 else 128
    shields = args[3].split(",") if len(args) > 3 else [s for s in SHIELDS if s != "none"]
    for shield in shields:
        if shield not in SHIELDS or shield == "none":
            raise SystemExit(f"shield {shield!r} is not valid; expected some of "
                             f"{[s for s in SHIELDS if s != 'none']}")
    spec = load_benchmark(path, agents=[agents], maps=maps)
    items = benchmark_instances(spec)
    print(f"{'shield':16s} {'instances':>9s} {'CSR':>6s} {'ISR':>6s} {'s':>5s}")
    for shield in shields:
        start = time.perf_counter()
        rows = [play(item, spec, shield) for item in items]
        print(f"{shield:16s} {len(rows):9d} {np.mean([r['CSR'] for r in rows]):6.3f} "
              f"{np.mean([r['ISR'] for r in rows]):6.3f} {time.perf_counter() - start:5.0f}",
              flush=True)


if __name__ == "__main__":
    main()
