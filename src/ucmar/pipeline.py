"""One experiment end to end: train, evaluate (with the references), export, plot.

:func:`run_experiment` checks the config as ``python -m ucmar.run`` does
(:func:`ucmar.preflight.check_experiment`) and runs :func:`run_checked`, which the command
calls itself after its checks: every check of a run happens once, before any work. The
run then builds each env once where its consumers need the same one: training its own, one
held-out env for the policy's and the references' evaluation (:func:`evaluate_run`), one
for the map and the animated episode (:func:`~ucmar.integrations.run_outputs.draw_run_figures`).
"""

from __future__ import annotations

from pathlib import Path

from ucmar import run_files
from ucmar.config import as_dict
from ucmar.evaluation import (
    AStarPolicy,
    EvalResult,
    UniformRandomPolicy,
    evaluate_execution,
    evaluate_policy,
    evaluation_env,
)
from ucmar.execution import Execution
from ucmar.integrations.run_outputs import draw_run_figures, export_run
from ucmar.preflight import CheckedRun, check_experiment, finished_run_summary
from ucmar.summary_table import print_summary_table
from ucmar.training.loop import train_checked


def write_episodes_csv(path: Path, results: dict) -> None:
    """One row per (policy, episode) with every metric."""
    rows = []
    for name, res in results.items():
        n = len(next(iter(res.episodes.values())))
        for j in range(n):
            rows.append({"policy": name, "episode": j,
                         **{k: float(v[j]) for k, v in res.episodes.items()}})
    run_files.write_csv(path, rows)


def run_experiment(cfg) -> dict:
    """Check ``cfg`` (:func:`~ucmar.preflight.check_experiment`), then train, evaluate
    (with the references), export and plot it (:func:`run_checked`)."""
    return run_checked(check_experiment(cfg))


def run_checked(run: CheckedRun) -> dict:
    """Train, evaluate (with the references), export and plot the experiment that
    :func:`~ucmar.preflight.check_experiment` passed; nothing is checked again."""
    cfg, run_dir = run.cfg, Path(run.cfg.run_dir)
    finished = finished_run_summary(run)
    if finished is not None:  # resuming a finished run: nothing to redo, nothing rewritten
        _print_summary(finished)
        return finished
    policy, last_row = train_checked(cfg, resumed=run.resumed)
    results = evaluate_run(policy, cfg)
    write_episodes_csv(run_dir / run_files.EVAL_EPISODES_CSV, results)
    export_run(policy, run_dir)  # policy.pt and policy.pt2
    ev = cfg.eval
    summary = {
        "strategy": cfg.comm.name, "env": as_dict(cfg)["env"], "seed": cfg.seed,
        "eval_episodes": ev.episodes, "eval_seed": ev.seed, "train_last": last_row,
        "eval": results[cfg.comm.name].summary,
        "references": {k: v.summary for k, v in results.items() if k != cfg.comm.name},
    }
    run_files.write_json(run_dir / run_files.RESULTS_JSON, summary)
    draw_run_figures(policy, cfg, run_dir)  # figures/: map, training curves, episode.gif
    _print_summary(summary)
    return summary


def evaluate_run(policy, cfg) -> dict[str, EvalResult]:
    """The trained ``policy`` on ``cfg.eval``'s held-out instances, and with
    ``eval.references`` the uniform-random and A* references on the same instances: one
    env for all three (each evaluation re-seeds it per round)."""
    ev = cfg.eval
    held_out = {"episodes": ev.episodes, "num_envs": ev.num_envs, "seed": ev.seed,
                "env": evaluation_env(cfg.env, episodes=ev.episodes, num_envs=ev.num_envs)}
    execution = Execution.of(policy, greedy=ev.greedy, temperature=ev.temperature,
                             shield=ev.shield)
    results = {cfg.comm.name: evaluate_execution(execution, cfg.env, **held_out,
                                                 progress=cfg.logger.progress)}
    if ev.references:
        results["uniform_random"] = evaluate_policy(UniformRandomPolicy(), cfg.env, **held_out)
        results["astar"] = evaluate_policy(AStarPolicy(cfg.env.obs_radius), cfg.env,
                                           **held_out, progress=cfg.logger.progress)
    return results


def _print_summary(summary: dict) -> None:
    print_summary_table(f"{summary['strategy']} on {summary['env']['family']}: "
                        f"{summary['eval_episodes']} held-out episodes (mean [95% CI])",
                        {summary["strategy"]: summary["eval"], **summary["references"]})
