"""Precision and recall of a trained ucmar gate against the teacher's target, on held-out maps.

Loads ``checkpoint.pt`` and ``config.yaml`` of a run directory, rolls the policy out on the
evaluation split (``split="eval"``: instances never seen in training) under
``ExplorationType.DETERMINISTIC`` (the executed, hard gate), and prints, over the active
agents, the gate rate, the teacher target's positive rate and the gate's precision and
recall against it (:func:`ucmar.losses.teacher.message_statistics`), for the run's own
teacher target and for the ones named by ``--percentiles`` (``none``: ``1[dH > eps]``; a
percentile is taken over the informative agents of the whole rollout, not per minibatch).

    python benchmarks/gate_precision.py runs/comm_new --envs 16 --steps 64
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import torch
import yaml
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.config import to_dataclass
from ucmar.envs.factory import make_env_from_config
from ucmar.losses.teacher import TeacherGateLoss, message_statistics
from ucmar.strategies import build_policy
from ucmar.training.checkpoint import load_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=64)
    parser.add_argument("--percentiles", nargs="*", default=["none", "75"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = to_dataclass(yaml.safe_load((args.run_dir / "config.yaml").read_text()))
    env = make_env_from_config(cfg.env, num_envs=args.envs, seed=cfg.eval.seed, split="eval")
    policy = build_policy(cfg.comm, cfg.model, env.core.observation_side,
                          env.core.observation_channels)
    policy.load_state_dict(load_checkpoint(args.run_dir / "checkpoint.pt")["policy"])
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
    main()
