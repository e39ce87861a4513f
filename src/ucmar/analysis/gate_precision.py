"""Precision and recall of a trained ucmar gate against the teacher's target, on held-out maps.

Loads ``checkpoint.pt`` and ``config.yaml`` of a run directory, rolls the policy out on the
evaluation split (``split="eval"``: instances never seen in training) under
``ExplorationType.DETERMINISTIC`` (the executed, hard gate), and prints, over the active
agents, the gate rate, the teacher target's positive rate and the gate's precision and
recall against it (:func:`ucmar.metrics.message_statistics`), for the run's own
teacher target and for the ones named by ``percentiles`` (``none``: ``1[dH > eps]``; a
percentile is taken over the informative agents of the whole rollout, not per minibatch).

    python -m ucmar.analysis.gate_precision run=runs/comm_new [envs=16] [steps=64] \
        [percentiles=none,75]
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import torch
import yaml
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.analysis.cli import csv_list, parse_args, plain_parser
from ucmar.config import to_dataclass
from ucmar.envs.factory import make_env_from_config
from ucmar.losses.teacher import TeacherGateLoss
from ucmar.metrics import message_statistics
from ucmar.strategies import build_policy
from ucmar.training.checkpoint import CHECKPOINT_NAME, load_checkpoint

NAME = "gate_precision"


def check_percentiles(values: list[str]) -> list[str]:
    """``values`` if each is ``none`` or a number in (0, 100); else ``ValueError``."""
    for v in values:
        try:
            ok = v == "none" or 0.0 < float(v) < 100.0
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(f"percentiles={v!r} is not valid; expected none or a number in "
                             "(0, 100), comma-separated")
    return values


def main(argv=None) -> None:
    parser = plain_parser(NAME, __doc__)
    parser.add_argument("--run", "--run_dir", dest="run_dir", type=Path, required=True,
                        help="a run directory (config.yaml, checkpoint.pt)")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=64)
    parser.add_argument("--percentiles", type=csv_list, default=["none", "75"],
                        help="none (dH > eps) and/or percentiles of dH, comma-separated")
    args = parse_args(parser, argv)
    for name in ("config.yaml", CHECKPOINT_NAME):
        if not (args.run_dir / name).is_file():
            parser.error(f"run={str(args.run_dir)!r} is not valid: it holds no {name}")
    for key in ("envs", "steps"):
        if getattr(args, key) < 1:
            parser.error(f"{key}={getattr(args, key)!r} is not valid; expected an integer >= 1")
    try:
        check_percentiles(args.percentiles)
    except ValueError as exc:
        parser.error(str(exc))
    torch.set_num_threads(1)
    cfg = to_dataclass(yaml.safe_load((args.run_dir / "config.yaml").read_text()))
    env = make_env_from_config(cfg.env, num_envs=args.envs, seed=cfg.eval.seed, split="eval")
    policy = build_policy(cfg.comm, cfg.model, env.core.observation_side,
                          env.core.observation_channels)
    policy.load_state_dict(load_checkpoint(args.run_dir / CHECKPOINT_NAME)["policy"])
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        batch = env.rollout(args.steps, policy.actor, break_when_any_done=False)
    active = batch.get(keys.ACTIVE)
    gate_rate = float(batch.get(keys.GATE).squeeze(-1)[active].mean())
    teacher_cfg = cfg.comm.teacher
    for percentile in args.percentiles:
        settings = replace(teacher_cfg, percentile=None if percentile == "none"
                           else float(percentile))
        teacher = TeacherGateLoss(policy.parts.head, policy.parts.fusion, target=settings.target,
                                  eps=settings.eps, percentile=settings.percentile)
        stats = message_statistics(batch, policy.parts.head.logits, policy.parts.fusion.fuse,
                                   eps=settings.eps, teacher=teacher)
        teacher.compute_targets(batch)
        positive = float(batch.get(keys.GATE_TARGET).squeeze(-1)[active].mean())
        target = (f"dH > {settings.eps}" if settings.percentile is None
                  else f"dH above its {settings.percentile:g}th percentile")
        print(f"{args.run_dir} held-out {tuple(batch.shape)} x {cfg.env.num_agents} agents, "
              f"target {target}: gate rate {gate_rate:.3f}, target rate {positive:.3f}, "
              f"precision {stats['gate_precision']:.3f}, recall {stats['gate_recall']:.3f}, "
              f"dH q10/q50/q90 {stats['dh_q10']:.3g}/{stats['dh_q50']:.3g}/{stats['dh_q90']:.3g}")


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
