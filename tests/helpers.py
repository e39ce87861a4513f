"""Helpers shared by the test folders (importable: tests/ is on sys.path under pytest)."""

import importlib.util
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np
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
from ucmar.envs.moves import ACTION_STEPS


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


def distances(grid, goal):
    """Breadth-first moves from every cell of ``grid`` to ``goal`` (10**6: a wall or cut off)."""
    h, w = grid.shape
    dist = np.full((h, w), 10**6)
    dist[goal] = 0
    queue = deque([goal])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ACTION_STEPS[1:]:
            nr, nc = r + dr, c + dc
            if 0 <= nr < h and 0 <= nc < w and not grid[nr, nc] and dist[nr, nc] > dist[r, c] + 1:
                dist[nr, nc] = dist[r, c] + 1
                queue.append((nr, nc))
    return dist


def views(grid, positions, goals, radius):
    """``(N, S, S)`` walls (off the map: walls) and ``(N, 4, S, S)`` guidance (1 where the
    move up/down/left/right from a cell enters a cell nearer the agent's goal)."""
    h, w = grid.shape
    s = 2 * radius + 1
    walls = np.ones((len(positions), s, s))
    guidance = np.zeros((len(positions), 4, s, s))
    for i, ((r, c), goal) in enumerate(zip(positions, goals)):
        dist = distances(grid, tuple(goal))
        for vr in range(s):
            for vc in range(s):
                y, x = r + vr - radius, c + vc - radius
                if not (0 <= y < h and 0 <= x < w) or grid[y, x]:
                    continue
                walls[i, vr, vc] = 0
                for m, (dr, dc) in enumerate(ACTION_STEPS[1:]):
                    ny, nx = y + dr, x + dc
                    if 0 <= ny < h and 0 <= nx < w and dist[ny, nx] < dist[y, x]:
                        guidance[i, m, vr, vc] = 1
    return walls, guidance


def load_example(filename: str):
    """The module ``examples/<filename>``, loaded from its file (examples are scripts, not
    a package)."""
    path = Path(__file__).resolve().parents[1] / "examples" / filename
    spec = importlib.util.spec_from_file_location(f"example_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
