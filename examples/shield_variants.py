"""Your own collision shield: variants of the local shield's rankings and priorities, run on
a POGEMA-benchmark file beside the shield as it is.

The library's pieces of ``eval.shield=pibt_local`` (:mod:`ucmar.envs.collision_shield`) are
public: the walls around each agent (``walls_around``), PIBT's priorities carried over an
episode (``ShieldPriorities``) and the PIBT step of each agent over its view
(``local_shield_actions``). A shield of your own is a TensorDict module that composes them
after the actor; here :class:`VariantShield` changes what the step is handed: the action an
agent puts first, the order of its others, or the priorities. Every variant uses what the
agent has of its own: its cell, its goal, its logits and the guidance channels of its view
(``env.observation=guided``: which moves bring it nearer its goal).

- ``base``: the shield as it is;
- ``goal_fallback``: after its chosen action an agent ranks the moves that bring it nearer
  its goal first, then waiting, then the others (each group by logit);
- ``takeover:K``: an agent off its goal for ``K`` steps or more (PIBT's priority) ranks its
  actions as PIBT alone would (the nearer moves first), ignoring its choice;
- ``park``: an agent on its goal puts waiting first (it leaves only when pushed);
- ``park_mode``: an agent on its goal puts its most probable action first;
- ``park_temperature:T``: an agent on its goal draws its first action at temperature ``T``
  (from a generator of its own, seed 0);
- ``near_priority:D``: an agent 1 to ``D`` cells (Manhattan) from its goal goes first in
  its view, the nearer the earlier;
- ``near_mode:D``: an agent 1 to ``D`` cells from its goal puts its most probable action
  first.

    python examples/shield_variants.py CHECKPOINT BENCHMARK_YAML OUT VARIANT [AGENTS ...]

e.g. ``python examples/shield_variants.py runs/RUN/checkpoint.pt
runs/bench/val26_random/experiment.yaml runs/variants/park park 64``: 128 maps, padded, 32
envs, sampled at the checkpoint's ``eval.temperature`` and seed, as ``python -m
ucmar.evaluate checkpoint=... benchmark=... benchmark_pad=true eval.num_envs=32
eval.shield=pibt_local`` runs them (``base`` gives its numbers). What the variants measured:
``docs/results/pogema_benchmark/where_agents_fail_2026-12-25.md``.
"""
import sys
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase, TensorDictSequential

from ucmar import keys
from ucmar.checkpoint_evaluation import load_for_evaluation
from ucmar.envs.collision_shield import (
    ShieldPriorities,
    action_preferences,
    local_shield_actions,
    walls_around,
)
from ucmar.envs.guidance import GUIDANCE_SLICE as GUIDANCE  # up, down, left, right
from ucmar.integrations.benchmark import (
    PolicyToRun,
    load_benchmark,
    run_benchmark,
    summarize_rows,
    summary_table,
    write_outputs,
)

VARIANTS = ("base", "goal_fallback", "takeover", "park", "park_mode", "park_temperature",
            "near_priority", "near_mode")


def ranked(first, logits, nearer=None):
    """``(B, N, 5)``: the library's ranking (:func:`action_preferences`: ``first``
    ``(B, N)`` ahead of all, then by decreasing logit); with ``nearer`` ``(B, N, 5)``, by
    groups first: the nearer moves, then waiting, then the rest. ``first`` None: the top
    of that order."""
    score = logits.astype(np.float64)
    if nearer is not None:
        tier = np.where(nearer, 0.0, 2.0)
        tier[..., 0] = 1.0
        score = score - tier * 1e6
    return action_preferences(score.argmax(-1) if first is None else first, score)


class VariantShield(TensorDictModuleBase):
    """The local shield with one variant (module docstring). Reads the actor's ``action``
    and ``logits``, ``position``, ``goal``, ``active``, ``observation`` and ``step_count``;
    writes ``action``."""

    def __init__(self, variant: str, parameter: float | None = None):
        super().__init__()
        self.variant, self.parameter = variant, parameter
        self.in_keys = [keys.ACTION, keys.LOGITS, keys.POSITION, keys.GOAL, keys.ACTIVE,
                        keys.OBSERVATION, keys.STEP_COUNT]
        self.out_keys = [keys.ACTION]
        self.priorities = ShieldPriorities()
        self.rng = np.random.default_rng(0)

    def forward(self, tensordict):
        action, logits, position, goal, active, observation, steps = (
            tensordict.get(k) for k in self.in_keys)
        shape, n = action.shape, action.shape[-1]
        views = observation.reshape(-1, n, *observation.shape[-3:]).numpy()
        r = views.shape[-1] // 2
        chosen = action.reshape(-1, n).numpy().astype(np.int64)
        logits = logits.reshape(-1, n, 5).float().numpy()
        position, goal = position.reshape(-1, n, 2).numpy(), goal.reshape(-1, n, 2).numpy()
        priorities = self.priorities.advance(position, goal, steps.reshape(-1).numpy() == 0)
        preferences, priorities = self.rankings(views, chosen, logits, position, goal,
                                                priorities)
        actions = local_shield_actions(position, active.reshape(-1, n).numpy(),
                                       walls_around(views[:, :, 0]), preferences, priorities,
                                       radius=r)
        tensordict.set(self.out_keys[0],
                       torch.from_numpy(actions).reshape(shape).to(action.dtype))
        return tensordict

    def rankings(self, views, chosen, logits, position, goal, priorities):
        """The ``(B, N, 5)`` rankings and ``(B, N)`` priorities the PIBT step is handed."""
        v, p = self.variant, self.parameter
        r = views.shape[-1] // 2
        nearer = np.zeros(views.shape[:2] + (5,), dtype=bool)
        nearer[..., 1:] = views[:, :, GUIDANCE, r, r] > 0.5
        on_goal = (position == goal).all(-1)
        distance = np.abs(position - goal).sum(-1)
        near = (distance >= 1) & (distance <= (p or 0))
        if v == "goal_fallback":
            return ranked(chosen, logits, nearer), priorities
        if v == "takeover":
            late = (np.floor(priorities) >= p)[..., None]
            return np.where(late, ranked(None, logits, nearer), ranked(chosen, logits)), priorities
        if v in ("park", "park_mode", "park_temperature"):
            if v == "park":
                first = np.zeros_like(chosen)
            elif v == "park_mode":
                first = logits.argmax(-1)
            else:
                z = np.exp((logits - logits.max(-1, keepdims=True)) / p)
                z /= z.sum(-1, keepdims=True)
                first = (z.cumsum(-1) < self.rng.random(chosen.shape + (1,))).sum(-1).clip(0, 4)
            return ranked(np.where(on_goal, first, chosen), logits), priorities
        if v == "near_priority":
            return ranked(chosen, logits), np.where(near, priorities + 1000.0 * (p + 1 - distance),
                                                    priorities)
        if v == "near_mode":
            return ranked(np.where(near, logits.argmax(-1), chosen), logits), priorities
        return ranked(chosen, logits), priorities  # base


def main(argv):
    if len(argv) < 4:
        raise SystemExit("usage: shield_variants.py CHECKPOINT BENCHMARK_YAML OUT VARIANT "
                         "[AGENTS ...]")
    checkpoint, benchmark, out, variant, *agents = argv
    name, _, value = variant.partition(":")
    if name not in VARIANTS:
        raise SystemExit(f"variant {name!r} is not valid; expected one of {list(VARIANTS)}")
    spec = load_benchmark(benchmark, [int(a) for a in agents] or None, 128)
    _, trained, _, policy = load_for_evaluation(checkpoint, None, num_envs=32)
    shielded = TensorDictSequential(policy.actor,
                                    VariantShield(name, float(value) if value else None))
    runner = PolicyToRun(shielded, policy.parts.gate, policy.parts.core, policy.parts.head)
    rows = run_benchmark({variant: runner}, spec, trained.env.obs_radius, num_envs=32,
                         seed=trained.eval.seed, pad=True, observation=trained.env.observation,
                         temperature=trained.eval.temperature, progress=True)
    summary = summarize_rows(rows)
    write_outputs(Path(out), rows, summary, {"checkpoint": checkpoint, "strategy": variant,
                                            "benchmark": spec.describe(), "variant": variant})
    print(summary_table(summary))


if __name__ == "__main__":
    main(sys.argv[1:])
