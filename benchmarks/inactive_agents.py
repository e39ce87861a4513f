"""Would skipping finished agents in the update pay? (issue 13, "no work on inactive agents")

Under ``env.on_target=finish`` an agent that reached its goal stays in the batch as padding
until its episode ends: the loss masks it, but the encoder, the messenger, the critic and
the backward run over it. This measures, on one training batch of a given policy:

- the share of inactive agent-steps in the batch (it grows with the success rate);
- the time of one epoch of the update (the loss's forward and backward over each
  minibatch, no optimiser step, so both variants see the same parameters) with the
  encoder over every agent (``all``: the encoder's ``in_keys`` without ``active``, what
  training did before) and over the active agents only (``active``, the encoder's default:
  see :class:`~ucmar.modules.encoder.ObservationEncoder`); interleaved repeats, best of each;
- the largest difference of the loss terms and of the gradients between the two (the
  inactive agents are masked out of every term, and never senders or neighbours, so only
  rounding may differ).

    python benchmarks/inactive_agents.py [--checkpoint run/checkpoint.pt] [--clock cpu]

Without ``--checkpoint`` the policy is the default config's untrained one (few agents
finish); with one, its config and weights (e.g. a trained run's: a realistic success rate).
"""

from __future__ import annotations

import argparse
import time

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.config import ExperimentConfig, to_dataclass
from ucmar.envs.factory import make_env_from_config, with_policy_transforms
from ucmar.losses import UcmarLoss
from ucmar.strategies import build_policy, build_teacher, observation_shape
from ucmar.training.checkpoint import load_checkpoint


def load(checkpoint: str | None):
    """The config and policy (trained weights from ``checkpoint`` when given)."""
    if checkpoint is None:
        cfg = ExperimentConfig()
        state = None
    else:
        ckpt = load_checkpoint(checkpoint)
        cfg, state = to_dataclass(ckpt["config"]), ckpt["policy"]
    channels, side = observation_shape(cfg.env)
    policy = build_policy(cfg.comm, cfg.model, side, channels)
    if state is not None:
        policy.load_state_dict(state)
    return cfg, policy


def update_epoch(loss_fn, minibatches, clock) -> tuple[float, torch.Tensor]:
    """Seconds of the loss's forward and backward over ``minibatches`` (gradients summed
    into the parameters); the loss terms, then the gradients, as one vector."""
    terms = []
    start = clock()
    for mb in minibatches:
        losses = loss_fn(mb.clone())
        UcmarLoss.total(losses).backward()
        terms.append(torch.stack([v.detach() for k, v in sorted(losses.items())
                                  if k.startswith("loss_")]))
    seconds = clock() - start
    grads = [p.grad.flatten() for p in loss_fn.parameters() if p.grad is not None]
    return seconds, torch.cat([*terms, *grads])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="a run's checkpoint.pt (default: untrained)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    args = parser.parse_args(argv)
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg, policy = load(args.checkpoint)
    algo = cfg.algo
    base = make_env_from_config(cfg.env, num_envs=algo.num_envs, seed=cfg.seed, split="train")
    env = with_policy_transforms(base, policy.parts.core)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        batch = env.rollout(algo.rollout_steps, policy.collection_policy(),
                            break_when_any_done=False)
    loss_fn = UcmarLoss(policy.actor, policy.critic, teacher=build_teacher(cfg.comm, policy.parts),
                        value_network=policy.value, clip_epsilon=algo.clip_epsilon,
                        beta_v=algo.beta_v, beta_g=algo.beta_g, beta_c=algo.beta_c, beta_e=algo.beta_e,
                        kappa=algo.kappa, normalize_advantage=algo.normalize_advantage)
    loss_fn.make_value_estimator(gamma=algo.gamma, lmbda=algo.gae_lambda)
    with torch.no_grad():
        loss_fn.value_estimator(batch)
    reward_key = ("next", *keys.REWARD)
    flat = batch.exclude("next").reshape(-1)
    flat.set(reward_key, batch.get(reward_key).flatten(0, batch.ndim - 1))
    minibatches = [flat[idx] for idx in torch.randperm(flat.shape[0]).chunk(algo.minibatches)]
    inactive = 1.0 - batch.get(keys.ACTIVE).float().mean().item()
    episodes = batch.get(("next", "done")).sum().item()
    print(f"{args.checkpoint or 'untrained default policy'}: comm={cfg.comm.name}, "
          f"N={cfg.env.num_agents}, batch {tuple(batch.shape)}, {episodes} episode ends; "
          f"inactive agent-steps {inactive:.1%}; one epoch of {algo.minibatches} minibatches, "
          f"{args.clock} clock, {args.threads} thread(s), best of {args.repeats}")

    encoder = policy.parts.encoder
    variants = {"all": [keys.OBSERVATION], "active": list(encoder.in_keys)}
    best = {name: float("inf") for name in variants}
    out = {}
    for round_ in range(args.repeats + 1):  # round 0 is a warm-up
        for name, in_keys in variants.items():
            encoder.in_keys = in_keys
            policy.zero_grad(set_to_none=True)
            seconds, out[name] = update_epoch(loss_fn, minibatches, clock)
            if round_ > 0:
                best[name] = min(best[name], seconds)
    encoder.in_keys = variants["active"]
    diff = float((out["all"] - out["active"]).abs().max())
    scale = float(out["all"].abs().max())
    for name in variants:
        print(f"  encoder over {name:>6} agents: {best[name]:.2f} s per epoch")
    print(f"  active / all = {best['active'] / best['all']:.2f}; largest difference of a loss "
          f"term or gradient entry {diff:.1e} (largest entry {scale:.1e})")


if __name__ == "__main__":
    main()
