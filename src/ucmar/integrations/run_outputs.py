"""What every training run writes for the POGEMA ecosystem, after its evaluation:
``policy.pt2`` (:mod:`ucmar.integrations.export`) and ``figures/episode.gif``, an animated
held-out episode (:func:`animate_policy`)."""

from __future__ import annotations

import os
from pathlib import Path

from ucmar.envs.factory import make_env_from_config
from ucmar.envs.render import MAX_FRAMES, animate_episode, episode_trace
from ucmar.execution import Execution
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


def write_run_outputs(policy, cfg, run_dir: Path) -> dict:
    """``run_dir/policy.pt2`` and ``run_dir/figures/episode.gif`` (the first held-out
    instance of ``cfg.eval.seed``, as ``figures/map.png``). A recurrent actor gets no
    ``policy.pt2``: the reason is printed and returned under ``"export_refused"``."""
    out: dict = {}
    try:
        export_policy(policy.parts, run_dir / EXPORT_FILE)
        out["export"] = str(run_dir / EXPORT_FILE)
    except ExportError as exc:
        print(f"note: no {EXPORT_FILE}: {exc}")
        out["export_refused"] = str(exc)
    env = make_env_from_config(cfg.env, num_envs=1, seed=cfg.eval.seed, split="eval")
    gif = run_dir / "figures" / EPISODE_GIF
    gif.parent.mkdir(exist_ok=True)
    out["frames"] = animate_policy(
        policy, env, gif, greedy=cfg.eval.greedy, seed=cfg.eval.seed,
        title=f"{cfg.comm.name}: a held-out {cfg.env.family} episode")
    out["animation"] = str(gif)
    return out
