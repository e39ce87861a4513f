"""How long a trained gate stays shut: closed-run lengths on held-out maps, against a coin.

For each run folder, the final ``checkpoint.pt`` rolls out on the evaluation split (the
run's ``eval.seed``, ``--envs`` instances for ``--steps`` steps, sampled actions, the
executed gate). Over the agent-steps where the agent is active and has a neighbour, a
*closed run* is a maximal stretch of consecutive such steps with the gate closed (a step
without a neighbour, or a finished agent, ends no run and extends none: it is skipped).
Prints the open rate, the mean, median and 90th percentile of the closed runs, and what a
gate drawn independently at each step at the same open rate ``r`` would give on average,
``1 / r`` (the mean of a geometric run length). A gate whose mean run is well above
``1 / r`` keeps an agent without messages for long stretches, as a gate that reads only
the agent's own, slowly changing view may.

    python -m ucmar.analysis.gate_persistence runs='runs/learn/wh100k_ucmarrel_s*' \
        [envs=16] [steps=64] [num_threads=1]
"""

from __future__ import annotations

import torch

from ucmar import keys
from ucmar.analysis.cli import checkpoint_folders, parse_args, plain_parser
from ucmar.checkpoint_evaluation import load_for_evaluation
from ucmar.compute import resolve_precision
from ucmar.envs.factory import make_env_from_config
from ucmar.execution import Execution
from ucmar.training.checkpoint import CHECKPOINT_NAME

NAME = "gate_persistence"


def closed_runs(gate: torch.Tensor, informative: torch.Tensor) -> torch.Tensor:
    """Lengths of the closed runs (float, 1-d) of ``gate`` ``(B, T, N)`` in {0, 1} over the
    steps where ``informative`` ``(B, T, N)`` is True (the others are skipped)."""
    lengths, current = [], torch.zeros(gate.shape[0], gate.shape[2])
    for t in range(gate.shape[1]):
        closed = informative[:, t] & (gate[:, t] == 0)
        opened = informative[:, t] & (gate[:, t] != 0)
        lengths.append(current[opened & (current > 0)])
        current = torch.where(closed, current + 1, torch.where(opened, 0.0, current))
    lengths.append(current[current > 0])
    return torch.cat(lengths)


def main(argv=None) -> None:
    parser = plain_parser(NAME, __doc__)
    parser.add_argument("--runs", action="extend", nargs="+", required=True,
                        help="run folder(s) or glob(s), each holding checkpoint.pt")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=64)
    parser.add_argument("--num_threads", "--threads", dest="threads", type=int, default=1)
    args = parse_args(parser, argv)
    for key in ("envs", "steps"):
        if getattr(args, key) < 1:
            parser.error(f"{key}={getattr(args, key)!r} is not valid; expected an integer >= 1")
    try:
        runs = checkpoint_folders(args.runs, CHECKPOINT_NAME)
    except ValueError as exc:
        parser.error(str(exc))
    torch.set_num_threads(args.threads)
    print("| run | open rate | closed run mean | median | q90 | a coin's mean (1 / rate) |")
    print("|---|---|---|---|---|---|")
    for run in runs:
        _, trained, env_cfg, policy = load_for_evaluation(run / CHECKPOINT_NAME)
        policy.parts.encoder.set_compute(resolve_precision(trained.algo.precision).value)
        execution = Execution.of(policy, greedy=False)  # sampled actions, the executed gate
        env = execution.env(make_env_from_config(env_cfg, num_envs=args.envs,
                                                 seed=trained.eval.seed, split="eval"))
        with execution.running(trained.eval.seed) as actor:
            rollout = env.rollout(args.steps, actor, break_when_any_done=False)
        gate = rollout.get(keys.GATE).squeeze(-1)
        informative = rollout.get(keys.ACTIVE) & rollout.get(keys.NEIGHBOUR_MASK).any(-1)
        rate = float(gate[informative].mean())
        runs = closed_runs(gate, informative)
        if runs.numel() == 0:
            print(f"| {run.name} | {rate:.3f} | - | - | - | - |")
            continue
        print(f"| {run.name} | {rate:.3f} | {runs.mean():.2f} | {runs.median():.0f} | "
              f"{runs.quantile(0.9):.0f} | {1 / rate:.2f} |", flush=True)
    print(f"\n{args.envs} held-out instances x {args.steps} steps per run (the eval split at "
          "the run's eval.seed, sampled actions, the executed gate), over the agent-steps "
          "active with a neighbour")


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
