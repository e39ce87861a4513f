"""One experiment end to end: train, evaluate (with the references), export, plot."""

from __future__ import annotations

import io
from pathlib import Path

import torch

from ucmar import run_files
from ucmar.config import as_dict
from ucmar.envs.factory import make_env_from_config
from ucmar.evaluation import AStarPolicy, UniformRandomPolicy, evaluate_execution, evaluate_policy
from ucmar.execution import Execution
from ucmar.figures import plot_training_curves
from ucmar.preflight import finished_run_summary
from ucmar.summary_table import print_summary_table
from ucmar.training.loop import setup, train_prepared


def export_actor(policy, path: Path) -> None:
    """Save the decentralised actor alone (no teacher, no critic), in execution mode: its
    gate as :class:`~ucmar.execution.Execution` hardens it (the exploration type, a
    setting of the caller, is not saved).

    Load it with plain torch: ``actor = torch.load(path, weights_only=False)``; it maps a
    tensordict with the env's keys to ``("agents", "action")``.
    """
    buffer = io.BytesIO()
    with Execution.of(policy).running() as actor:
        torch.save(actor, buffer)
    run_files.write_bytes(path, buffer.getvalue())


def write_episodes_csv(path: Path, results: dict) -> None:
    """One row per (policy, episode) with every metric."""
    rows = []
    for name, res in results.items():
        n = len(next(iter(res.episodes.values())))
        for j in range(n):
            rows.append({"policy": name, "episode": j,
                         **{k: float(v[j]) for k, v in res.episodes.items()}})
    run_files.write_csv(path, rows)


def run_experiment(cfg, *, checked: bool = False) -> dict:
    """Train, evaluate (with the references), export and plot one experiment; ``checked``:
    ``cfg`` is what :func:`ucmar.preflight.check_experiment` returned, not checked again."""
    cfg, run_dir = setup(cfg, checked=checked)
    finished = finished_run_summary(cfg)
    if finished is not None:  # resuming a finished run: nothing to redo, nothing rewritten
        _print_summary(finished)
        return finished
    policy, last_row = train_prepared(cfg, run_dir)
    ev = cfg.eval
    execution = Execution.of(policy, greedy=ev.greedy, temperature=ev.temperature)
    results = {cfg.comm.name: evaluate_execution(
        execution, cfg.env, episodes=ev.episodes, num_envs=ev.num_envs, seed=ev.seed,
        progress=cfg.logger.progress)}
    if ev.references:
        results["uniform_random"] = evaluate_policy(UniformRandomPolicy(), cfg.env,
                                                    episodes=ev.episodes, num_envs=ev.num_envs,
                                                    seed=ev.seed)
        results["astar"] = evaluate_policy(AStarPolicy(cfg.env.obs_radius), cfg.env,
                                           episodes=ev.episodes, num_envs=ev.num_envs,
                                           seed=ev.seed, progress=cfg.logger.progress)
    write_episodes_csv(run_dir / run_files.EVAL_EPISODES_CSV, results)
    export_actor(policy, run_dir / run_files.POLICY)
    summary = {
        "strategy": cfg.comm.name, "env": as_dict(cfg)["env"], "seed": cfg.seed,
        "eval_episodes": ev.episodes, "eval_seed": ev.seed, "train_last": last_row,
        "eval": results[cfg.comm.name].summary,
        "references": {k: v.summary for k, v in results.items() if k != cfg.comm.name},
    }
    run_files.write_json(run_dir / run_files.RESULTS_JSON, summary)
    from ucmar.envs.render import render_map_instance

    sample = make_env_from_config(cfg.env, num_envs=None, seed=ev.seed, split="eval")
    sample.reset()
    (run_dir / run_files.FIGURES).mkdir(exist_ok=True)
    render_map_instance(sample.instance(), run_dir / run_files.MAP_PNG,
                        title=f"a held-out {cfg.env.family} instance")
    if (run_dir / run_files.METRICS_CSV).is_file():  # none after imitation alone
        plot_training_curves(run_dir / run_files.METRICS_CSV, run_dir / run_files.CURVES_PNG,
                             title=f"{cfg.comm.name} on {cfg.env.family} "
                                   f"({cfg.env.num_agents} agents)")
    from ucmar.integrations.run_outputs import write_run_outputs

    write_run_outputs(policy, cfg, run_dir)  # policy.pt2 and figures/episode.gif
    _print_summary(summary)
    return summary


def _print_summary(summary: dict) -> None:
    print_summary_table(f"{summary['strategy']} on {summary['env']['family']}: "
                        f"{summary['eval_episodes']} held-out episodes (mean [95% CI])",
                        {summary["strategy"]: summary["eval"], **summary["references"]})
