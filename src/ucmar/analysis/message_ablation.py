"""Does a trained policy use its messages? Its held-out success with messages on and off.

For each run folder, the final ``checkpoint.pt`` is evaluated twice on the same held-out
instances of its own env (the eval split, the run's ``eval.seed``, sampled actions):
once as trained, once with every receiver's gate held closed (``gate_weight = 0`` after
the gate, so ``z_fuse = Fuse(z_obs, 0) = z_obs``: the policy acts on its own view alone).
A policy that has learned to rely on its messages loses success without them; one that
ignores them does not. Prints SR and ES both ways and the difference, paired by episode
(the same instance, 95% Student-t interval over episodes). With the run's own episode
count and ``eval.num_envs`` (the defaults) and its ``algo.precision``, "on" repeats the
run's ``results.json``.

    python -m ucmar.analysis.message_ablation runs='runs/gv_always_s*' [episodes=64] \
        [temperature=1.0] [held=closed] [num_envs=N] [num_threads=1]

``temperature=T`` samples both ways from ``softmax(logits / T)`` (T > 1: more random
actions), to see how much of a difference is the policy's randomness. ``held=open``
holds every active receiver's gate open instead (``gate_weight = 1``: every message fused,
the always-on execution of a gated policy), to see whether a learned gate closes on
messages the policy would act on well.

    python -m ucmar.analysis.message_ablation runs='runs/learn/wh100k_ucmarrel_s*' held=open
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import torch

from ucmar import keys
from ucmar.analysis.cli import checkpoint_folders, parse_args, plain_parser
from ucmar.checkpoint_evaluation import load_for_evaluation
from ucmar.compute import resolve_precision
from ucmar.evaluation import evaluate_policy
from ucmar.metrics import paired_difference
from ucmar.training.checkpoint import CHECKPOINT_NAME

NAME = "message_ablation"
HELD = ("closed", "open")
SHOWN = ("success_rate", "episode_success")


@contextmanager
def gates_held(gate, held: str = "closed"):
    """Every gate output ``gate_weight`` replaced after ``gate`` runs: 0 (``"closed"``: no
    message fused) or 1 for each active agent (``"open"``: every message fused)."""
    forward = gate.forward

    def closed(tensordict):
        tensordict = forward(tensordict)
        weight = tensordict.get(keys.GATE_WEIGHT)
        if held == "closed":
            tensordict.set(keys.GATE_WEIGHT, torch.zeros_like(weight))
        else:
            active = tensordict.get(keys.ACTIVE).unsqueeze(-1)
            tensordict.set(keys.GATE_WEIGHT, active.to(weight.dtype).expand_as(weight))
        return tensordict

    gate.forward = closed
    try:
        yield
    finally:
        gate.forward = forward


def ablate(run: Path, episodes: int, num_envs: int | None = None, t: float = 1.0,
           held: str = "closed") -> dict[str, dict[str, torch.Tensor]]:
    """``{"on": per-episode metrics, "off": ...}`` of ``run``'s checkpoint, "off" with the
    gates ``held`` (:func:`gates_held`); ``num_envs``
    None = the run's ``eval.num_envs`` (with its episodes, the instances and sampled
    actions of its ``results.json``)."""
    _, trained, env_cfg, policy = load_for_evaluation(run / CHECKPOINT_NAME, episodes=episodes)
    num_envs = trained.eval.num_envs if num_envs is None else num_envs
    policy.parts.encoder.set_compute(resolve_precision(trained.algo.precision).value)  # as the run's own evaluation
    extra = {"core": policy.parts.core} if policy.parts.core is not None else {}
    kwargs = dict(episodes=episodes, num_envs=num_envs, seed=trained.eval.seed,
                  hard_gate=policy.parts.gate, head=policy.parts.head, temperature=t, **extra)
    out = {"on": evaluate_policy(policy.actor, env_cfg, **kwargs).episodes}
    with gates_held(policy.parts.gate, held):
        out["off"] = evaluate_policy(policy.actor, env_cfg, **kwargs).episodes
    return out


def main(argv=None) -> None:
    parser = plain_parser(NAME, __doc__)
    parser.add_argument("--runs", action="extend", nargs="+", required=True,
                        help="run folder(s) or glob(s), each holding checkpoint.pt")
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--num_envs", "--num-envs", type=int, default=None,
                        help="instances stepped together (default: the run's eval.num_envs)")
    parser.add_argument("--num_threads", "--threads", dest="threads", type=int, default=1)
    parser.add_argument("--temperature", type=float, default=1.0)
    parser.add_argument("--held", default="closed",
                        help="the 'off' evaluation: every gate held closed, or held open "
                             f"(one of {', '.join(HELD)})")
    args = parse_args(parser, argv)
    if args.held not in HELD:
        parser.error(f"held={args.held!r} is not valid; expected one of {', '.join(HELD)}")
    if args.episodes < 1:
        parser.error(f"episodes={args.episodes!r} is not valid; expected an integer >= 1")
    if not args.temperature > 0:
        parser.error(f"temperature={args.temperature!r} is not valid; expected a number > 0")
    try:
        runs = checkpoint_folders(args.runs, CHECKPOINT_NAME)
    except ValueError as exc:
        parser.error(str(exc))
    held = "off" if args.held == "closed" else "open"
    torch.set_num_threads(args.threads)
    header = ["run"] + [f"{m} {w}" for m in SHOWN for w in ("on", held, f"{held} - on")]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for run in runs:
        res = ablate(run, args.episodes, args.num_envs, args.temperature, args.held)
        cells = [run.name]
        for m in SHOWN:
            on, off = res["on"][m].tolist(), res["off"][m].tolist()
            mean, low, high, excl = paired_difference(off, on)
            cells += [f"{sum(on) / len(on):.3f}", f"{sum(off) / len(off):.3f}",
                      f"{mean:+.3f} [{low:+.3f}, {high:+.3f}] {excl}"]
        print("| " + " | ".join(cells) + " |", flush=True)
    print(f"\n{args.episodes} held-out episodes per run (the eval split at the run's "
          f"eval.seed, actions sampled at temperature {args.temperature}); '{held} - on' "
          "paired by episode, 95% interval; "
          "'yes': the interval excludes 0")


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
