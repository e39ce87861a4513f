"""What a training run writes after its evaluation, each in one place: the actor's exports
(:func:`export_run`: ``policy.pt``, :func:`export_actor`, and ``policy.pt2``,
:mod:`ucmar.integrations.export`) and the figures (:func:`draw_run_figures`: the training
curves, a held-out map and its animated episode ``figures/episode.gif``,
:func:`animate_policy`)."""

from __future__ import annotations

import io
import os
from pathlib import Path

import torch

from ucmar import run_files
from ucmar.envs.factory import make_env_from_config
from ucmar.envs.render import MAX_FRAMES, animate_episode, episode_trace, render_map_instance
from ucmar.execution import Execution
from ucmar.figures import plot_training_curves
from ucmar.integrations.export import EXPORT_FILE, ExportError, export_policy

EPISODE_GIF = "episode.gif"


def animate_policy(policy, env, path: str | os.PathLike, *, greedy: bool = True, seed: int = 0,
                   max_frames: int = MAX_FRAMES, title: str | None = None) -> int:
    """One episode of ``policy`` (a :class:`~ucmar.modules.Policy`) on ``env`` (one
    instance, ``batch_size=1``), for at most ``max_frames - 1`` steps, run as its
    :class:`~ucmar.execution.Execution` (hard gate; greedy or sampled actions, torch's RNG
    seeded with ``seed``) and written as a GIF by
    :func:`~ucmar.envs.render.animate_episode`; returns the number of frames. The command
    line that draws a map or animates a checkpoint is :mod:`ucmar.render_command`."""
    if max_frames < 2:
        raise ValueError(f"max_frames={max_frames!r} is not valid; expected an integer >= 2")
    execution = Execution.of(policy, greedy=greedy)
    env = execution.env(env)
    with execution.running(seed) as actor:
        rollout = env.rollout(max_frames - 1, actor, break_when_any_done=True)[0]  # (T,)
    return animate_episode(episode_trace(env, rollout), path, title=title)


def export_actor(policy, path: str | os.PathLike) -> None:
    """Save the decentralised actor alone (no teacher, no critic) to ``path``
    (``policy.pt``), in execution mode: its gate as :class:`~ucmar.execution.Execution`
    hardens it (the exploration type, a setting of the caller, is not saved).

    Load it with plain torch: ``actor = torch.load(path, weights_only=False)``; it maps a
    tensordict with the env's keys to ``("agents", "action")``.
    """
    buffer = io.BytesIO()
    with Execution.of(policy).running() as actor:
        torch.save(actor, buffer)
    run_files.write_bytes(path, buffer.getvalue())


def export_run(policy, run_dir: Path) -> dict:
    """``run_dir/policy.pt`` (:func:`export_actor`) and
    ``run_dir/policy.pt2`` (:func:`~ucmar.integrations.export.export_policy`). A recurrent
    actor gets no ``policy.pt2``: the reason is printed and returned under
    ``"export_refused"``."""
    out: dict = {}
    export_actor(policy, run_dir / run_files.POLICY)
    out["policy"] = str(run_dir / run_files.POLICY)
    try:
        export_policy(policy.parts, run_dir / EXPORT_FILE)
        out["export"] = str(run_dir / EXPORT_FILE)
    except ExportError as exc:
        print(f"note: no {EXPORT_FILE}: {exc}")
        out["export_refused"] = str(exc)
    return out


def draw_run_figures(policy, cfg, run_dir: Path) -> dict:
    """``run_dir/figures/``: ``map.png``, the first held-out instance of ``cfg.eval.seed``;
    ``training_curves.png`` (when there is a ``metrics.csv``: none after imitation alone);
    ``episode.gif``, ``policy``'s episode on that instance. The map and the episode share
    one env."""
    figures = run_dir / run_files.FIGURES
    figures.mkdir(exist_ok=True)
    env = make_env_from_config(cfg.env, num_envs=1, seed=cfg.eval.seed, split="eval")
    env.reset()
    render_map_instance(env.instance(), run_dir / run_files.MAP_PNG,
                        title=f"a held-out {cfg.env.family} instance")
    out: dict = {"map": str(run_dir / run_files.MAP_PNG)}
    if (run_dir / run_files.METRICS_CSV).is_file():
        plot_training_curves(run_dir / run_files.METRICS_CSV, run_dir / run_files.CURVES_PNG,
                             title=f"{cfg.comm.name} on {cfg.env.family} "
                                   f"({cfg.env.num_agents} agents)")
        out["curves"] = str(run_dir / run_files.CURVES_PNG)
    env.set_seed(cfg.eval.seed)  # the schedule from its start: the episode plays the map's instance
    gif = figures / EPISODE_GIF
    out["frames"] = animate_policy(
        policy, env, gif, greedy=cfg.eval.greedy, seed=cfg.eval.seed,
        title=f"{cfg.comm.name}: a held-out {cfg.env.family} episode")
    out["animation"] = str(gif)
    return out
