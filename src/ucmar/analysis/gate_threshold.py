"""A student gate's cost-utility curve: held-out success against the share of open gates,
as the execution threshold ``tau_g`` (Eq. 21) moves.

For each run folder, the final ``checkpoint.pt`` is evaluated on the same held-out
instances of its own env (the eval split, the run's ``eval.seed``, sampled actions) once
per threshold, with the gate ``g = 1[g_hat > tau_g]``: ``tau_g = 0`` opens every gate of an
active agent (always-on execution), ``tau_g = 1`` closes them all, and the run's own
execution threshold (``comm.tau_exec``, else ``comm.tau_g``) repeats its
``results.json``. Only the executed threshold changes; the weights are the trained ones. A gate whose ``g_hat`` ranks the steps by how much a message
is worth traces a curve above the random gate's (``random`` at ``p``, a line of separate
runs) at the same rate. Prints one row per run and threshold, then the mean over runs with
a 95% Student-t interval.

    python -m ucmar.analysis.gate_threshold runs='runs/learn/wh100k_ucmarrel_s*' \
        [thresholds=0.3,0.4,0.5,0.6] [episodes=64] [seed=S] [num_threads=1]
"""

from __future__ import annotations

from pathlib import Path

import torch

from ucmar.analysis.cli import checkpoint_folders, float_list, parse_args, plain_parser
from ucmar.checkpoint_evaluation import load_for_evaluation
from ucmar.compute import resolve_precision
from ucmar.evaluation import evaluate_policy
from ucmar.metrics import mean_and_interval
from ucmar.modules.gates import StudentGate
from ucmar.training.checkpoint import CHECKPOINT_NAME

NAME = "gate_threshold"
SHOWN = ("gate_rate", "messages_per_agent_step", "success_rate", "episode_success")


def sweep(run: Path, thresholds: list[float], episodes: int,
          seed: int | None = None) -> dict[float, dict[str, float]]:
    """``{tau_g: {metric: mean over episodes}}`` for ``run``'s checkpoint."""
    _, trained, env_cfg, policy = load_for_evaluation(run / CHECKPOINT_NAME, episodes=episodes)
    gate = policy.parts.gate
    if not isinstance(gate, StudentGate):
        raise ValueError(f"{run}: the gate is {type(gate).__name__}, not a student gate "
                         "(comm.gate=student): it has no threshold to move")
    policy.parts.encoder.set_compute(resolve_precision(trained.algo.precision).value)  # as the run's own evaluation
    extra = {"core": policy.parts.core} if policy.parts.core is not None else {}
    seed = trained.eval.seed if seed is None else seed
    kwargs = dict(episodes=episodes, num_envs=trained.eval.num_envs, seed=seed,
                  hard_gate=gate, head=policy.parts.head, **extra)
    out = {}
    for tau in thresholds:
        gate.threshold = gate.execution_threshold = tau  # the executed one, inside hard_gates
        result = evaluate_policy(policy.actor, env_cfg, **kwargs)
        out[tau] = {m: float(result.episodes[m].float().mean()) for m in SHOWN}
    return out


def main(argv=None) -> None:
    parser = plain_parser(NAME, __doc__)
    parser.add_argument("--runs", action="extend", nargs="+", required=True,
                        help="run folder(s) or glob(s), each holding checkpoint.pt")
    parser.add_argument("--thresholds", type=float_list, default=[0.3, 0.4, 0.5, 0.6],
                        help="comma-separated, each in [0, 1]")
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--num_threads", "--threads", dest="threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=None,
                        help="the eval split's seed (default: the run's eval.seed); choose a "
                             "threshold on another seed than the one it is reported on")
    args = parse_args(parser, argv)
    bad = [tau for tau in args.thresholds if not 0.0 <= tau <= 1.0]
    if bad or not args.thresholds:
        parser.error(f"thresholds={bad[0] if bad else ''!r} is not valid; expected "
                     "comma-separated numbers in [0, 1]")
    if args.episodes < 1:
        parser.error(f"episodes={args.episodes!r} is not valid; expected an integer >= 1")
    try:
        runs = checkpoint_folders(args.runs, CHECKPOINT_NAME)
    except ValueError as exc:
        parser.error(str(exc))
    torch.set_num_threads(args.threads)
    print("| run | tau_g | " + " | ".join(SHOWN) + " |")
    print("|" + "---|" * (len(SHOWN) + 2))
    rows = {tau: [] for tau in args.thresholds}
    for run in runs:
        for tau, values in sweep(run, args.thresholds, args.episodes, args.seed).items():
            rows[tau].append(values)
            print(f"| {run.name} | {tau:g} | "
                  + " | ".join(f"{values[m]:.3f}" for m in SHOWN) + " |", flush=True)
    print(f"\nmean over {len(runs)} runs [95% interval]:\n")
    print("| tau_g | " + " | ".join(SHOWN) + " |")
    print("|" + "---|" * (len(SHOWN) + 1))
    for tau, values in rows.items():
        cells = []
        for m in SHOWN:
            mean, low, high = mean_and_interval([v[m] for v in values])
            cells.append(f"{mean:.3f} [{low:.3f}, {high:.3f}]")
        print(f"| {tau:g} | " + " | ".join(cells) + " |")
    where = "the run's eval.seed" if args.seed is None else f"seed {args.seed}"
    print(f"\n{args.episodes} held-out episodes per run and threshold (the eval split at "
          f"{where}, sampled actions)")


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
