"""Training throughput: agent-steps per second of collection plus PPO updates.

Every ucmar strategy runs through ``ucmar.training.loop.train`` (the real loop: batched
env, collector, GAE, 4 epochs x 4 minibatches); its per-iteration wall time is read from
the run's ``metrics.csv``. Beside them runs the plain TorchRL multi-agent PPO recipe of
TorchRL's MARL tutorial: ``PettingZooWrapper`` over the same POGEMA env, ``MultiAgentMLP``
actor (shared, decentralised) and critic (shared, centralised), ``ClipPPOLoss`` and
``GAE``, with the same frames per batch, epochs and minibatches. The first iteration of
each is warm-up and is not counted. ``none-mlp`` / ``ucmar-mlp`` run ucmar's pipeline with
the recipe's own network (``model.encoder=mlp``), which separates the pipeline's speed
from the cost of the paper's CNN.

    python benchmarks/train_throughput.py [--agents 8 32] [--iterations 3] [--frames 1024]

The comparisons of the training loop against older commits (the side-by-side tables of
``docs/performance.md``) were measured with a ``--side-by-side`` mode that was removed
after its numbers were recorded.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import tempfile
import time
from pathlib import Path

import torch

from ucmar.config import (
    AlgoConfig,
    EnvConfig,
    ExperimentConfig,
    LoggerConfig,
    ModelConfig,
    RewardConfig,
    comm_preset,
)
from ucmar.training.loop import train

STRATEGIES = ("none", "always", "random", "nearest", "ic3net", "tarmac", "ucmar")
SIZE, DENSITY, HORIZON = 16, 0.3, 64


def bench_config(name: str, n: int, iterations: int, frames: int, num_envs: int, tmp: str,
                 encoder: str = "cnn", threads: int | None = None,
                 algo_overrides: dict | None = None) -> ExperimentConfig:
    """The benchmark's training config (plus ``algo_overrides``)."""
    return ExperimentConfig(
        env=EnvConfig(family="random", num_agents=n, size=SIZE, max_steps=HORIZON,
                      reward=RewardConfig(shaping=0.1), map_options={"density": DENSITY}),
        comm=comm_preset(name), model=ModelConfig(encoder=encoder),
        algo=AlgoConfig(total_frames=frames * (iterations + 1), num_envs=num_envs,
                        rollout_steps=frames // num_envs, **(algo_overrides or {})),
        logger=LoggerConfig(backend="none", mode="disabled", progress=False),
        run_dir=tmp, checkpoint_every=10**6, num_threads=threads,
    )


def ucmar_run(name: str, n: int, iterations: int, frames: int, num_envs: int,
              encoder: str = "cnn", threads: int | None = None,
              algo_overrides: dict | None = None) -> dict:
    """Train ``iterations + 1`` iterations; rate over all but the first (the warm-up),
    read from ``metrics.csv``'s ``frames`` and ``iteration_s`` columns."""
    with tempfile.TemporaryDirectory() as tmp:
        train(bench_config(name, n, iterations, frames, num_envs, tmp, encoder, threads,
                           algo_overrides))
        with open(Path(tmp) / "metrics.csv") as fh:
            rows = list(csv.DictReader(fh))
    counted = rows[1:]
    seconds = sum(float(r["iteration_s"]) for r in counted)
    steps = (int(counted[-1]["frames"]) - int(rows[0]["frames"])) * n
    out = {"rate": steps / seconds, "first_s": float(rows[0]["iteration_s"]),
           "collect_s": statistics.mean(float(r["collect_s"]) for r in counted),
           "iteration_s": seconds / len(counted)}
    return out


def ucmar_rate(name: str, n: int, iterations: int, frames: int, num_envs: int,
               encoder: str = "cnn") -> float:
    return ucmar_run(name, n, iterations, frames, num_envs, encoder)["rate"]


def plain_torchrl_rate(n: int, iterations: int, frames: int) -> float:
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    from ucmar.envs import make_pettingzoo_env

    group = {"agents": [f"agent_{i}" for i in range(n)]}
    env = PettingZooWrapper(make_pettingzoo_env("random", n, size=SIZE, max_steps=HORIZON,
                                                density=DENSITY,
                                                reward={"shaping": 0.1}),
                            use_mask=True, group_map=group)
    obs_dim = 3 * 11 * 11
    flatten = TensorDictModule(lambda o: o.flatten(-3), in_keys=[("agents", "observation")],
                               out_keys=[("agents", "flat")])
    actor_net = TensorDictModule(
        MultiAgentMLP(obs_dim, 5, n_agents=n, centralised=False, share_params=True,
                      depth=2, num_cells=64, activation_class=nn.Tanh),
        in_keys=[("agents", "flat")], out_keys=[("agents", "logits")])
    actor = ProbabilisticActor(
        TensorDictSequential(flatten, actor_net),
        in_keys=[("agents", "logits")], out_keys=[("agents", "action")],
        distribution_class=torch.distributions.Categorical, return_log_prob=True,
        log_prob_key=("agents", "sample_log_prob"))
    critic = TensorDictSequential(flatten, TensorDictModule(
        MultiAgentMLP(obs_dim, 1, n_agents=n, centralised=True, share_params=True, depth=2,
                      num_cells=64, activation_class=nn.Tanh),
        in_keys=[("agents", "flat")], out_keys=[("agents", "state_value")]))
    loss = ClipPPOLoss(actor, critic, entropy_coeff=0.01, normalize_advantage=True)
    loss.set_keys(reward=("agents", "reward"), action=("agents", "action"),
                  sample_log_prob=("agents", "sample_log_prob"),
                  value=("agents", "state_value"), done=("agents", "done"),
                  terminated=("agents", "terminated"), advantage=("agents", "advantage"),
                  value_target=("agents", "value_target"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss.parameters(), 3e-4)
    collector = Collector(env, actor, frames_per_batch=frames,
                          total_frames=frames * (iterations + 1))
    times = []
    t0 = time.perf_counter()
    for batch in collector:
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        flat = batch.reshape(-1)
        for _ in range(4):
            for idx in torch.randperm(flat.shape[0]).chunk(4):
                out = loss(flat[idx])
                total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                optim.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 0.5)
                optim.step()
        collector.update_policy_weights_()
        times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
    collector.shutdown()
    return iterations * frames * n / sum(times[1:])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[8, 32])
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--frames", type=int, default=1024, help="env steps per iteration")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"training agent-steps/s (collection + 4x4 PPO updates), random {SIZE}x{SIZE} "
          f"maps, {args.frames} env steps per iteration, mean over {args.iterations} "
          f"iterations after one warm-up; torch threads {torch.get_num_threads()}")
    for n in args.agents:
        plain = plain_torchrl_rate(n, args.iterations, args.frames)
        print(f"N={n:>3}  plain TorchRL recipe (PettingZooWrapper + MultiAgentMLP + "
              f"ClipPPOLoss): {plain:>8.0f}", flush=True)
        rates = {}
        for name in STRATEGIES:
            rates[name] = ucmar_rate(name, n, args.iterations, args.frames, args.num_envs)
            print(f"N={n:>3}  {name:>8}: {rates[name]:>8.0f}  ({rates[name] / plain:5.1f}x plain)",
                  flush=True)
        for name in ("none", "ucmar"):  # the recipe's own network in ucmar's pipeline
            rates[f"{name}-mlp"] = ucmar_rate(name, n, args.iterations, args.frames,
                                              args.num_envs, encoder="mlp")
            print(f"N={n:>3}  {name + '-mlp':>9}: {rates[name + '-mlp']:>8.0f}  "
                  f"({rates[name + '-mlp'] / plain:5.1f}x plain)", flush=True)
        print(f"N={n:>3}  none / plain = {rates['none'] / plain:.1f}x, none-mlp / plain = "
              f"{rates['none-mlp'] / plain:.1f}x (target >= 5);  ucmar / none = "
              f"{rates['ucmar'] / rates['none']:.2f} (target >= 0.6)", flush=True)


if __name__ == "__main__":
    main()
