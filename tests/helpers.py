"""Helpers shared by the test folders (importable: tests/ is on sys.path under pytest)."""

from dataclasses import replace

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
