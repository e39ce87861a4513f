"""What every training run writes for the POGEMA ecosystem, after its evaluation:
``policy.pt2`` (:mod:`ucmar.integrations.export`) and ``figures/episode.gif``, an animated
held-out episode (:func:`ucmar.envs.render.animate_policy`)."""

from __future__ import annotations

from pathlib import Path

from ucmar.envs.render import animate_policy
from ucmar.integrations.export import EXPORT_FILE, ExportError, export_policy

EPISODE_GIF = "episode.gif"


def write_run_outputs(policy, cfg, run_dir: Path) -> dict:
    """``run_dir/policy.pt2`` and ``run_dir/figures/episode.gif`` (the first held-out
    instance of ``cfg.eval.seed``, as ``figures/map.png``). A recurrent actor gets no
    ``policy.pt2``: the reason is printed and returned under ``"export_refused"``."""
    from ucmar.evaluation import make_env_from_config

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
