"""The training loop: collect, penalise, estimate advantages, optimise, log, checkpoint.

It reads top to bottom. Every strategy goes through it unchanged; what differs is the
policy that :func:`ucmar.strategies.build_policy` builds from the config.
"""

from __future__ import annotations

import random
import time
from pathlib import Path

import numpy as np
import torch
import yaml
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType

from ucmar import keys, run_files
from ucmar.compute import apply_threads, resolve_precision
from ucmar.config import (
    ExperimentConfig,
    as_dict,
    planned_iterations,
    sequence_length,
    to_dataclass,
    validate,
)
from ucmar.envs.factory import make_env_from_config, with_policy_transforms
from ucmar.errors import DivergedError
from ucmar.losses import KickstartLoss, UcmarLoss
from ucmar.masking import masked_mean
from ucmar.metrics import TASK_METRICS, episode_metrics, message_degree, message_statistics
from ucmar.modules.policy import Policy
from ucmar.strategies import build_policy, build_teacher
from ucmar.training import imitation, minibatches
from ucmar.training.advantages import penalise_communication
from ucmar.training.checkpoint import (
    CHECKPOINT_NAME,
    CheckpointError,
    non_finite_entries,
    resume_state,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from ucmar.training.divergence import DivergenceReport
from ucmar.training.logging import RunLogger, check_backend
from ucmar.training.schedules import schedule_factor


class NonFiniteLossError(DivergedError):
    """A loss, a gradient or a parameter became NaN or infinite; the last good checkpoint
    is kept and no bad one is written."""


def check_training(cfg) -> tuple[ExperimentConfig, dict | None]:
    """What :func:`train` checks before any work: the config
    (:func:`ucmar.config.validate`), the logger backend and the run folder with the
    checkpoint it resumes (:func:`~ucmar.training.checkpoint.resume_state`). Returns the
    validated config and that checkpoint (``None``: a fresh run). ``python -m ucmar.run``
    checks all of this, and the env and the policy, once in
    :func:`ucmar.preflight.check_experiment` and then calls :func:`train_checked`."""
    cfg = validate(to_dataclass(cfg))
    check_backend(cfg.logger)
    return cfg, resume_state(cfg)


def train(cfg) -> tuple[Policy, dict]:
    """Train one strategy; returns the policy and the last logged row.

    Checks ``cfg`` first (:func:`check_training`), then :func:`train_checked`. Writes into
    ``cfg.run_dir``: ``config.yaml``, ``metrics.csv`` (one row per iteration) and
    ``checkpoint.pt`` (every ``checkpoint_every`` iterations and at the end).
    """
    cfg, resumed = check_training(cfg)
    return train_checked(cfg, resumed=resumed)


def train_checked(cfg: ExperimentConfig, *, resumed: dict | None) -> tuple[Policy, dict]:
    """:func:`train` on a config that was checked (:func:`check_training` or
    :func:`ucmar.preflight.check_experiment`), with the checkpoint that check loaded
    (``resumed``; ``None``: a fresh run). Nothing is checked or loaded again."""
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    algo = cfg.algo
    say = print if cfg.logger.progress else None
    apply_threads(cfg.num_threads, say=say)
    precision = resolve_precision(algo.precision, cfg.device,
                                  resumed=None if resumed is None else resumed.get("precision"))
    if say is not None:
        say(precision.line("precision"))
    random.seed(cfg.seed), np.random.seed(cfg.seed), torch.manual_seed(cfg.seed)

    # --- environment, policy, loss, optimiser: all built before any work starts
    base_env = make_env_from_config(cfg.env, num_envs=algo.num_envs, seed=cfg.seed,
                                    split="train")
    policy = build_policy(cfg.comm, cfg.model, base_env.core.observation_side,
                          base_env.core.observation_channels).to(cfg.device)
    policy.parts.encoder.set_compute(precision.value, algo.compile)
    env = with_policy_transforms(base_env, policy.parts.core)
    teacher = build_teacher(cfg.comm, policy.parts)  # the student gate's, a part of the loss
    loss_fn = UcmarLoss(policy.actor, policy.critic, teacher=teacher, value_network=policy.value,
                        clip_epsilon=algo.clip_epsilon, beta_v=algo.beta_v,
                        beta_g=algo.beta_g, beta_c=algo.beta_c, beta_e=algo.beta_e,
                        kappa=algo.kappa, normalize_advantage=algo.normalize_advantage,
                        beta_g_half_life=cfg.comm.teacher.weight_half_life)
    loss_fn.make_value_estimator(gamma=algo.gamma, lmbda=algo.gae_lambda)
    optimiser = torch.optim.Adam(policy.parameters(), lr=algo.lr)

    frames_per_batch = algo.num_envs * algo.rollout_steps
    iterations = planned_iterations(algo)
    start, checkpoint_path = 0, run_dir / CHECKPOINT_NAME
    state = resumed
    if state is not None:
        policy.load_state_dict(state["policy"])
        optimiser.load_state_dict(state["optimiser"])
        start = state["iteration"]
    cloning = imitation.CloningState.from_checkpoint(state)
    if start >= iterations and (cloning.done or not algo.imitation.episodes):
        return policy, {"iteration": start - 1, "frames": state["frames"]}  # had finished
    run_files.remove_stale_temporaries(run_dir)
    divergence = DivergenceReport(run_dir, start)
    run_files.write_text(run_dir / run_files.CONFIG_YAML,
                         yaml.safe_dump(as_dict(cfg), sort_keys=False))

    def checkpoint(iterations_done: int, frames: int, cloned: imitation.CloningState) -> None:
        reference = ({"reference": loss_fn.kickstart.reference.state_dict()}
                     if loss_fn.kickstart is not None else {})
        save_checkpoint(checkpoint_path, policy=policy.state_dict(),
                        optimiser=optimiser.state_dict(), iteration=iterations_done,
                        frames=frames, config=as_dict(cfg), imitation=cloned.as_dict(),
                        env_schedule=base_env.core.schedule(), env=base_env.describe(),
                        precision=precision.value, **reference)

    logger = RunLogger(cfg.logger, run_dir, as_dict(cfg), start_iteration=start,
                       total_frames=iterations * frames_per_batch,
                       start_frames=start * frames_per_batch)
    collector = None
    row = {}
    try:
        if algo.imitation.episodes and not cloning.done:  # behaviour cloning of the planner
            if state is not None:  # a cloning cut by a kill: on from its last epoch
                set_rng_state(state["rng"])

            def cloned_epoch(cloned: imitation.CloningState) -> None:  # each epoch survives
                run_files.write_csv(run_dir / run_files.IMITATION_CSV, cloned.rows)
                checkpoint(0, 0, cloned)

            imitation.pretrain(policy, cfg, start=cloning, on_epoch=cloned_epoch,
                               sink=logger.log_phase)
            state = None  # the RNGs are now those of the uninterrupted run: nothing to restore
            if iterations == 0:  # algo.total_frames=0: the cloned policy is the result
                return policy, {"iteration": -1, "frames": 0}
        finished_cloning = imitation.CloningState(done=True)
        if algo.beta_clone:  # kickstarting: PPO stays near the policy as cloning left it
            loss_fn.kickstart = KickstartLoss(policy.actor, algo.beta_clone)
            if state is not None and "reference" in state:  # a resumed PPO: the same one
                loss_fn.kickstart.reference.load_state_dict(state["reference"])
        # the RNGs PPO starts from: a checkpoint's, or after cloning the ones it left (so
        # that a run resumed from the cloning's last checkpoint goes on identically)
        resume_rng = state["rng"] if state is not None else (
            rng_state() if algo.imitation.episodes else None)

        # the actor and then the critic: each step carries its V_wc, which GAE reuses
        collector = Collector(
            env, policy.collection_policy(), frames_per_batch=frames_per_batch,
            total_frames=(iterations - start) * frames_per_batch, reset_at_each_iter=True,
            exploration_type=ExplorationType.RANDOM, device=cfg.device,
            auto_register_policy_transforms=False,
        )
        if state is not None:
            base_env.core.restore_schedule(state["env_schedule"])
        if resume_rng is not None:  # after the collector's own reset: nothing is consumed
            set_rng_state(resume_rng)
        logger.begin_training()

        t0 = time.perf_counter()
        for iteration, batch in enumerate(collector, start=start):
            t_collect = time.perf_counter() - t0
            # --- returns: communication penalty (Eq. 12), then per-agent GAE on V_wc (the
            # collected values; the critic runs only on what follows each episode end and row end)
            penalise_communication(batch, algo.comm_penalty, cfg.env.reward.team)
            # --- this iteration's weights: beta_g (half-life), the learning rate and beta_e
            # (algo.lr_schedule, algo.entropy_schedule; constant by default)
            lr = algo.lr * schedule_factor(algo.lr_schedule, iteration, iterations)
            for group in optimiser.param_groups:
                group["lr"] = lr
            beta_e = algo.beta_e * schedule_factor(algo.entropy_schedule, iteration, iterations)
            loss_fn.entropy_coeff.fill_(beta_e)
            weights_row = {"beta_g": loss_fn.set_frames(iteration * frames_per_batch),
                           "lr": lr, "beta_e": beta_e}
            with torch.no_grad():
                loss_fn.value_estimator(batch)
            # value normalisation (model.value_norm): this rollout's targets join the return
            # statistics before the critic trains on them (a no-op without it)
            policy.critic.observe_returns(batch.get(keys.VALUE_TARGET), batch.get(keys.ACTIVE))
            # the message's effect and dH on this rollout, before the update trains on it
            message_row = message_statistics(batch, policy.parts.head.logits,
                                             policy.parts.fusion.fuse, eps=cfg.comm.teacher.eps,
                                             teacher=teacher)

            # --- PPO epochs over shuffled minibatches: transitions, or for a recurrent core
            # chunks of bptt_length consecutive steps (truncated BPTT, ucmar.training.minibatches)
            data = (minibatches.transitions(batch) if policy.parts.core is None else
                    minibatches.sequences(batch, sequence_length(algo)))
            sums: dict[str, float] = {}
            updates = 0
            for _ in range(algo.epochs):
                for minibatch in minibatches.shuffled(data, algo.minibatches):
                    losses = loss_fn(minibatch)
                    loss = UcmarLoss.total(losses)
                    if not torch.isfinite(loss):
                        raise NonFiniteLossError(divergence.record(
                            iteration, f"non-finite loss {loss.item()} "
                            f"({ {k: float(v.detach()) for k, v in losses.items()} })"))
                    optimiser.zero_grad()
                    loss.backward()
                    grad_norm = torch.nn.utils.clip_grad_norm_(policy.parameters(),
                                                               algo.max_grad_norm)
                    if not torch.isfinite(grad_norm):  # stop before the weights are touched
                        raise NonFiniteLossError(divergence.record(
                            iteration, f"non-finite gradient (norm {grad_norm.item()}) with a "
                            f"finite loss {loss.item():.6g}"))
                    optimiser.step()
                    for k, v in losses.items():
                        sums[k] = sums.get(k, 0.0) + float(v.detach())
                    updates += 1
            collector.update_policy_weights_()

            # --- log what this iteration saw and did
            frames = (iteration + 1) * frames_per_batch
            row = {"iteration": iteration, "frames": frames,
                   "agent_steps": frames * cfg.env.num_agents}
            row.update(rollout_stats(batch))
            row.update(message_row)
            row.update(weights_row)
            row.update({k: v / updates for k, v in sums.items()})
            elapsed = time.perf_counter() - t0
            row.update(fps=frames_per_batch / elapsed, collect_s=t_collect, iteration_s=elapsed)
            logger.log(row)

            final_iteration = iteration + 1 == iterations
            if (iteration + 1) % cfg.checkpoint_every == 0 or final_iteration:
                bad = non_finite_entries({"policy": policy.state_dict(),
                                          "optimiser": optimiser.state_dict()})
                if bad:
                    raise NonFiniteLossError(divergence.record(
                        iteration, f"non-finite parameters or optimiser state ({bad[0]})"))
                checkpoint(iteration + 1, frames, finished_cloning)
            t0 = time.perf_counter()
    finally:
        logger.close()
        if collector is not None:
            collector.shutdown()
    return policy, row


@torch.no_grad()
def rollout_stats(batch) -> dict[str, float]:
    """Means over a training batch: reward per active agent-step, the gate, and the
    episode metrics of the episodes that ended in it (NaN when none did)."""
    active = batch.get(keys.ACTIVE)
    out = {"reward": float(masked_mean(batch.get(("next", *keys.REWARD)).squeeze(-1), active))}
    if keys.GATE in batch.keys(True):
        gate = batch.get(keys.GATE).squeeze(-1)
        out["gate_rate"] = float(masked_mean(gate, active))
        out["messages_per_agent_step"] = float(masked_mean(gate * message_degree(batch), active))
    episodes = episode_metrics(batch)
    n = len(episodes["success_rate"])
    out["episodes"] = n
    for name in TASK_METRICS:
        out[name] = float(episodes[name].mean()) if n else float("nan")
    return out


__all__ = ["CheckpointError", "NonFiniteLossError", "check_training", "rollout_stats", "train",
           "train_checked"]
