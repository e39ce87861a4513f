"""Helpers shared by the test folders (importable: tests/ is on sys.path under pytest)."""

from dataclasses import replace

import torch
import yaml

from ucmar.config import (
    AlgoConfig,
    EnvConfig,
    EvalConfig,
    ExperimentConfig,
    LoggerConfig,
    ModelConfig,
)


def tiny_config(run_dir, **sections) -> ExperimentConfig:
    """A complete config with a tiny env, model and budget (4 iterations of 32 frames)."""
    cfg = ExperimentConfig(
        env=EnvConfig(family="random", num_agents=3, size=8, max_steps=16,
                      map_options={"density": 0.2}),
        model=ModelConfig(hidden=16, conv_channels=8, message_dim=16, quantiles=4),
        algo=AlgoConfig(total_frames=128, num_envs=2, rollout_steps=16, epochs=1, minibatches=2),
        logger=LoggerConfig(backend="none", mode="disabled", progress=False),
        eval=EvalConfig(episodes=4, num_envs=2, references=False),
        run_dir=str(run_dir), checkpoint_every=2, num_threads=1,
    )
    return replace(cfg, **sections)


def ppo_loss(policy, comm, **options):
    """:class:`~ucmar.losses.UcmarLoss` on ``policy`` as training builds it: its actor and
    critic, the teacher of ``comm`` (:func:`~ucmar.strategies.build_teacher`) and
    ``trunk -> critic`` as the value network; ``options`` are the loss's keywords."""
    from ucmar.losses import UcmarLoss
    from ucmar.strategies import build_teacher

    return UcmarLoss(policy.actor, policy.critic, teacher=build_teacher(comm, policy.parts),
                     value_network=policy.value, **options)


def untrained_checkpoint(folder, strategy):
    """``folder/checkpoint.pt`` (iteration 0) of :func:`tiny_config`'s ``strategy`` on a
    4-agent 9x9 env, with actor weights drawn wide (N(0, 0.6)) so that gates and actions
    vary with the view; returns the config. No training: for analyses of a checkpoint."""
    from ucmar.config import as_dict, comm_preset
    from ucmar.strategies import build_policy, observation_shape
    from ucmar.training.checkpoint import save_checkpoint

    cfg = tiny_config(folder)
    cfg = replace(cfg, comm=comm_preset(strategy),
                  env=replace(cfg.env, num_agents=4, size=9, max_steps=20),
                  eval=replace(cfg.eval, episodes=4, num_envs=2))
    torch.manual_seed(0)
    in_channels, side = observation_shape(cfg.env)
    policy = build_policy(cfg.comm, cfg.model, side, in_channels)
    with torch.no_grad():
        for p in policy.actor.parameters():
            p.normal_(0.0, 0.6)
    save_checkpoint(folder / "checkpoint.pt", policy=policy.state_dict(), config=as_dict(cfg),
                    iteration=0)
    return cfg


def tiny_benchmark_file(folder):
    """``folder/tiny.yaml``: a POGEMA-benchmark experiment file over two small maps
    (``room``, ``open``), seeds 0 and 1, 2 and 3 agents, 12 steps."""
    folder.mkdir()
    maps = {"room": ".........\n.........\n....#....\n.........\n.........",
            "open": "......\n......\n......\n......"}
    (folder / "maps.yaml").write_text(yaml.safe_dump(maps))
    environment = {"on_target": "nothing", "max_episode_steps": 12, "collision_system": "soft",
                   "seed": {"grid_search": [0, 1]}, "num_agents": {"grid_search": [2, 3]},
                   "map_name": {"grid_search": ["room", "open"]}}
    path = folder / "tiny.yaml"
    path.write_text(yaml.safe_dump({"environment": environment}))
    return path
