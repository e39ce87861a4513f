"""Why agents fail: every agent that misses its goal on held-out episodes, in one class.

    python -m ucmar.analysis.failures checkpoint=runs/RUN/checkpoint.pt episodes=64
        [out=<run_dir>/failures] [horizons=64,128,256] [references=true] [num_envs=16]
        [seed=<the checkpoint's eval.seed>] [num_threads=1]

The checkpoint is loaded and checked by :func:`ucmar.checkpoint_evaluation.load_for_evaluation` and runs
decentralised as there (actor only, hard student gate), on the ``eval`` split's instances
of its own env, round ``r`` seeded ``seed * 1_000_003 + r`` like
:func:`ucmar.evaluation.evaluate_policy`. Each episode is played once, up to the *probe
horizon* ``P = 2 * max(horizons)`` steps; the policy never sees the step count, so the
first ``H`` steps of that episode are exactly the episode of horizon ``H`` (torch's RNG is
re-seeded at every round, so sampled actions repeat too). Conditions: the policy's
greedy actions and its sampled actions; the two references (deterministic, reported
once): :class:`ucmar.view_planner.ViewAStarPolicy` (the policy's information: the goal
clipped to the view, no memory), deterministic and with 10% random actions (which break
the head-on blocks a deterministic memoryless planner cannot), and POGEMA's A* (:class:`ucmar.evaluation.AStarPolicy`:
the true goal, a memory of the obstacles seen).

Classes (for one agent that has not reached its goal within ``H`` steps; ``d`` the
shortest-path distance to its goal on the static map, ``R`` the view radius, ``p_t`` its
cell after ``t`` steps, the *window* the last ``W = 16`` steps ``[max(0, H - W), H]``,
*no progress*: ``d(p_H) >= d(p_{H-W})``). The first class that applies, in this order:

1. ``goal_never_in_view``: the goal was outside the ``(2R+1)^2`` view at every step
   ``0..H`` (Chebyshev distance ``> R``): the agent only ever saw the clipped goal.
2. ``oscillating`` (oscillates or revisits cells): no progress, and at most ``W / 4 = 4``
   distinct cells among the window's ``W + 1`` positions (two cells alternated, a short
   loop, or standing still) while at least half the window's steps were *free*, i.e. not
   blocked (3.).
3. ``blocked`` (deadlock or mutual block): no progress, and at least half the window's
   steps were *blocked*: the agent's move was refused because of another agent (a
   collision), or every neighbouring cell that shortens ``d`` was held by another active
   agent when the step began.
4. ``too_slow``: it arrives when the horizon grows, i.e. between step ``H`` and ``P``.
5. ``other``: none of these (it wanders: no progress over many cells, and does not arrive
   by ``P``).

Output, in ``out`` (default ``<run_dir>/failures``): ``failures.csv`` (one row per policy,
actions and horizon: agents, success rate, and each class as a fraction of all agents, so
that the classes sum to ``1 - SR``), ``failures.json`` (the same with counts) and
``failures.md`` (the table). ``docs/experiment-log.md`` explains how to read it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from ucmar import keys, run_files
from ucmar.analysis.cli import boolean, command_line, int_list, parse_args
from ucmar.analysis.report import md_table, write_markdown
from ucmar.checkpoint_evaluation import load_for_evaluation
from ucmar.cli import ArgumentParser
from ucmar.envs.factory import make_env_from_config
from ucmar.envs.guidance import goal_distances
from ucmar.evaluation import AStarPolicy
from ucmar.execution import Execution
from ucmar.view_planner import ViewAStarPolicy

NAME = "failures"
CLASSES = ("goal_never_in_view", "oscillating", "blocked", "too_slow", "other")
HORIZONS = (64, 128, 256)
WINDOW = 16
VIEW_EXPLORE = 0.1  # the second information-limited reference: 10% random actions


@dataclass
class Episode:
    """One played episode, in map coordinates (``L`` steps taken, ``N`` agents).

    ``positions`` ``(L+1, N, 2)`` (``p_0`` the start), ``active`` ``(L+1, N)`` (before each
    step), ``refused`` ``(L, N)`` bool (the step's move refused because of another agent),
    ``arrival`` ``(N,)`` (first step on the goal, 0 = not within ``L``), ``goals``
    ``(N, 2)``, ``obstacles`` ``(H, W)`` bool, ``obs_radius`` R.
    """

    positions: np.ndarray
    active: np.ndarray
    refused: np.ndarray
    arrival: np.ndarray
    goals: np.ndarray
    obstacles: np.ndarray
    obs_radius: int

    def distances(self) -> np.ndarray:
        """``(N, H, W)`` shortest-path distance of every cell to each agent's goal."""
        return goal_distances(self.obstacles, self.goals)


# --------------------------------------------------------------------------- classes


def classify(ep: Episode, horizon: int, window: int = WINDOW) -> list[str | None]:
    """The class of each agent at ``horizon`` (see the module docstring); ``None`` for an
    agent that reached its goal within ``horizon`` steps."""
    dist = ep.distances()
    length = ep.positions.shape[0] - 1
    h = min(horizon, length)
    out: list[str | None] = []
    for i in range(ep.positions.shape[1]):
        a = int(ep.arrival[i])
        if 0 < a <= horizon:
            out.append(None)
            continue
        out.append(_failure_class(ep, dist, i, h, a, window))
    return out


def _failure_class(ep, dist, i, h, arrival, window) -> str:
    pos, goal = ep.positions[:, i], ep.goals[i]
    if (np.abs(pos[: h + 1] - goal).max(-1) > ep.obs_radius).all():
        return "goal_never_in_view"
    start = max(0, h - window)
    d_i = dist[i]
    no_progress = d_i[tuple(pos[h])] >= d_i[tuple(pos[start])]
    steps = h - start
    blocked = sum(_blocked_step(ep, d_i, i, t) for t in range(start + 1, h + 1))
    if no_progress and steps > 0:
        distinct = len({tuple(p) for p in pos[start: h + 1].tolist()})
        if distinct <= max(1, window // 4) and 2 * blocked < steps:
            return "oscillating"
        if 2 * blocked >= steps:
            return "blocked"
    if arrival > h:
        return "too_slow"
    return "other"


def _blocked_step(ep: Episode, d_i: np.ndarray, i: int, t: int) -> bool:
    """Step ``t`` (from ``p_{t-1}`` to ``p_t``) of agent ``i`` was blocked by an agent."""
    if ep.refused[t - 1, i]:
        return True
    here = ep.positions[t - 1, i]
    others = {tuple(p) for j, p in enumerate(ep.positions[t - 1].tolist())
              if j != i and ep.active[t - 1, j]}
    rows, cols = d_i.shape
    better = []
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        r, c = int(here[0] + dr), int(here[1] + dc)
        if 0 <= r < rows and 0 <= c < cols and d_i[r, c] == d_i[tuple(here)] - 1:
            better.append((r, c))
    return bool(better) and all(cell in others for cell in better)


def count_classes(episodes: list[Episode], horizon: int) -> dict[str, int]:
    """``{"agents", "arrived", class: count}`` over ``episodes`` at ``horizon``."""
    counts = {"agents": 0, "arrived": 0, **{c: 0 for c in CLASSES}}
    for ep in episodes:
        for label in classify(ep, horizon):
            counts["agents"] += 1
            counts["arrived" if label is None else label] += 1
    return counts


# --------------------------------------------------------------------------- rollouts


def play(policy, env_cfg, *, episodes: int, num_envs: int, seed: int, probe: int,
         greedy: bool = True, hard_gate=None, core=None) -> list[Episode]:
    """Play ``episodes`` held-out episodes of ``env_cfg`` with ``policy`` up to ``probe``
    steps each (the instances of :func:`ucmar.evaluation.evaluate_policy`), as the
    :class:`~ucmar.execution.Execution` of ``policy`` with ``hard_gate`` and ``core``."""
    execution = Execution(policy, gate=hard_gate, core=core, greedy=greedy)
    num_envs = min(num_envs, episodes)
    cfg = replace(env_cfg, max_steps=probe)
    base = make_env_from_config(cfg, num_envs=num_envs, seed=0, split="eval")
    env = execution.env(base)
    out: list[Episode] = []
    with execution.running() as actor:
        for r in range(math.ceil(episodes / num_envs)):
            env.set_seed(seed * 1_000_003 + r)
            torch.manual_seed(seed * 1_000_003 + r)
            out.extend(_play_round(env, base, actor, probe))
    return out[:episodes]


def _play_round(env, base, policy, probe) -> list[Episode]:
    td = env.reset()
    num_envs = base.core.num_envs
    obstacles = [base.instance(b).obstacles.astype(bool) for b in range(num_envs)]
    goals = td.get(keys.GOAL).numpy().copy()
    positions = [td.get(keys.POSITION).numpy().copy()]
    active = [td.get(keys.ACTIVE).numpy().copy()]
    collisions = [td.get(keys.COLLISIONS).numpy().copy()]
    length = np.full(num_envs, probe)
    arrival = np.zeros(goals.shape[:2], dtype=np.int64)
    finished = np.zeros(num_envs, dtype=bool)
    for t in range(probe):
        td = policy(td)
        step, td = env.step_and_maybe_reset(td)
        nxt = step.get("next")
        positions.append(nxt.get(keys.POSITION).numpy().copy())
        active.append(nxt.get(keys.ACTIVE).numpy().copy())
        collisions.append(nxt.get(keys.COLLISIONS).numpy().copy())
        done = nxt.get("done").reshape(num_envs).numpy() & ~finished
        arrival[done] = nxt.get(keys.ARRIVAL_STEP).numpy()[done]
        length[done] = t + 1
        finished |= done
        if finished.all():
            break
    pos, act, coll = np.stack(positions), np.stack(active), np.stack(collisions)
    refused = np.diff(coll, axis=0) > 0
    return [Episode(positions=pos[: length[b] + 1, b], active=act[: length[b] + 1, b],
                    refused=refused[: length[b], b], arrival=arrival[b], goals=goals[b],
                    obstacles=obstacles[b], obs_radius=base.core.obs_radius)
            for b in range(num_envs)]


# --------------------------------------------------------------------------- command


def analyse(checkpoint, *, episodes: int = 64, horizons=HORIZONS, references: bool = True,
            num_envs: int = 16, seed: int | None = None) -> list[dict]:
    """One row per (policy, actions, horizon): agents, SR and the class counts."""
    _, trained, env_cfg, policy = load_for_evaluation(
        checkpoint, None, episodes=episodes, num_envs=num_envs, seed=seed)
    seed = trained.eval.seed if seed is None else seed
    probe = 2 * max(horizons)
    common = dict(episodes=episodes, num_envs=num_envs, seed=seed, probe=probe)
    extra = {"core": policy.parts.core} if policy.parts.core is not None else {}
    played = {(trained.comm.name, actions): play(policy.actor, env_cfg, greedy=greedy,
                                                 hard_gate=policy.parts.gate, **common, **extra)
              for actions, greedy in (("greedy", True), ("sampled", False))}
    if references:
        played["astar_view", "-"] = play(ViewAStarPolicy(), env_cfg, **common)
        played["astar_view", f"explore {VIEW_EXPLORE:g}"] = play(
            ViewAStarPolicy(VIEW_EXPLORE, seed=seed), env_cfg, **common)
        played["astar", "-"] = play(AStarPolicy(env_cfg.obs_radius, seed=seed), env_cfg,
                                    **common)
    rows = []
    for (name, actions), eps in played.items():
        for h in horizons:
            counts = count_classes(eps, h)
            n = max(counts["agents"], 1)
            row = {"policy": name, "actions": actions, "horizon": h, "episodes": len(eps),
                   "agents": counts["agents"], "success_rate": counts["arrived"] / n}
            row.update({c: counts[c] / n for c in CLASSES})
            row.update({f"n_{c}": counts[c] for c in CLASSES})
            rows.append(row)
    return rows


def markdown_table(rows: list[dict]) -> str:
    headers = ["policy", "actions", "horizon", "SR", *CLASSES]
    body = [[r["policy"], r["actions"], r["horizon"], f"{r['success_rate']:.3f}",
             *(f"{r[c]:.3f}" for c in CLASSES)] for r in rows]
    return md_table(headers, body)


def main(argv=None):
    p = ArgumentParser(prog=f"python -m ucmar.analysis.{NAME}",
                                  description=__doc__.strip().splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--horizons", type=int_list, default=list(HORIZONS))
    p.add_argument("--references", type=boolean, default=True)
    p.add_argument("--num_envs", type=int, default=16)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--out", default=None, help="default: <run_dir>/failures")
    p.add_argument("--num_threads", type=int, default=None)
    args = parse_args(p, argv)
    if not args.horizons or min(args.horizons) < 1:
        p.error(f"horizons={args.horizons!r} is not valid; expected integers >= 1")
    if args.episodes < 1:
        p.error(f"episodes={args.episodes!r} is not valid; expected an integer >= 1")
    if args.num_threads:
        torch.set_num_threads(args.num_threads)
    rows = analyse(args.checkpoint, episodes=args.episodes, horizons=args.horizons,
                   references=args.references, num_envs=args.num_envs, seed=args.seed)
    out = Path(args.out) if args.out else Path(args.checkpoint).resolve().parent / NAME
    out.mkdir(parents=True, exist_ok=True)
    run_files.write_csv(out / f"{NAME}.csv", rows)
    run_files.write_json(out / f"{NAME}.json", rows)
    table = markdown_table(rows)
    write_markdown(out / f"{NAME}.md", "Failure classes",
                     [f"Checkpoint `{args.checkpoint}`, {args.episodes} held-out episodes; "
                      "each class as a fraction of all agents (classes sum to 1 - SR).",
                      table], [], command_line(NAME, argv))
    print(table)
    print(f"written to {out}")
    return rows


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
