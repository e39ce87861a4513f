"""``python -m ucmar.evaluate``: evaluate a trained checkpoint on any env, decentralised.

Hydra app; its config is ``conf/evaluate.yaml``. Examples::

    # the checkpoint's own env (env omitted), 64 held-out episodes
    python -m ucmar.evaluate checkpoint=runs/RUN/checkpoint.pt episodes=64
    # out of distribution: another map family (a preset of conf/env)
    python -m ucmar.evaluate checkpoint=.../checkpoint.pt env=mazes episodes=32
    # zero-shot scaling: 32 agents on the checkpoint's env, with the two references
    python -m ucmar.evaluate checkpoint=.../checkpoint.pt num_agents=32 references=true
    # a map of a maps.yaml file (default file: the shipped example maps)
    python -m ucmar.evaluate checkpoint=.../checkpoint.pt env=file \
        env.map_options.path=maps.yaml env.map_options.map_name=room-8x8 num_agents=4

A path holding ``=`` or ``,`` (reserved by Hydra's override grammar) is quoted inside the
override: ``"checkpoint='runs/lr=3e-4,seed=0/checkpoint.pt'"``.

What may differ from the training env, the checks made before any work and the files
written are described in :mod:`ucmar.checkpoint_evaluation`. Failures end in one line and
an exit code (:mod:`ucmar.errors`: 2 bad input, 4 I/O); ``debug=true`` shows the traceback.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from ucmar import hydra_app
from ucmar.checkpoint_evaluation import evaluate_checkpoint, load_for_evaluation
from ucmar.cli import run_command
from ucmar.compute import apply_threads
from ucmar.config import ConfigError, EnvConfig, EvalConfig, env_label
from ucmar.summary_table import print_summary_table


@dataclass
class EvalOptions:
    seed: int | None = None  # null: the checkpoint's eval.seed
    num_envs: int = 8
    greedy: bool = False
    temperature: float | None = None  # null: the checkpoint's eval.temperature
    shield: str = EvalConfig.shield  # pibt: CS-PIBT rewrites the actions (ucmar.modules.shield)


@dataclass
class EvaluateConfig:
    checkpoint: str = MISSING
    env: EnvConfig | None = None  # null: the checkpoint's own env
    episodes: int = 32
    num_agents: int | None = None
    references: bool = False
    out: str | None = None
    eval: EvalOptions = field(default_factory=EvalOptions)
    num_threads: int | None = None
    # a POGEMA-benchmark experiment file and its limits (ucmar.integrations.benchmark)
    benchmark: str | None = None
    benchmark_agents: list[int] | None = None
    benchmark_maps: int | None = None
    benchmark_pad: bool = False
    benchmark_published: str | None = None  # random | mazes: their published rows, dashed


# absolute, so that the app also finds it when called in-process (not as __main__)
CONF_DIR = str(Path(__file__).resolve().parent / "conf")
_cs = ConfigStore.instance()
_cs.store(name="base_evaluate", node=EvaluateConfig)


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="evaluate")
def main(cfg: DictConfig) -> float:
    debug = hydra_app.mark_entered()
    c = OmegaConf.to_container(cfg, resolve=True)
    if c.get("benchmark"):
        from ucmar.integrations.benchmark import main as benchmark_main

        return run_command(lambda: benchmark_main(_with_threads(c), load_for_evaluation),
                           debug=debug)
    summary = run_command(lambda: _evaluate(c), debug=debug)
    _print(summary)
    return summary["eval"]["success_rate"][0]


def _with_threads(c: dict) -> dict:
    """``c`` after applying its ``num_threads`` (null: the cores other processes leave
    free, :func:`ucmar.compute.choose_threads`; else an integer >= 1)."""
    threads = c.get("num_threads")
    if threads is not None and (not isinstance(threads, int) or isinstance(threads, bool)
                                or threads < 1):
        raise ConfigError(f"num_threads={threads!r} is not valid; expected null (the free "
                          "cores) or an integer >= 1")
    apply_threads(threads, say=None)  # quiet: a refused evaluation prints its one line only
    return c


def _evaluate(c: dict) -> dict:
    _with_threads(c)
    return evaluate_checkpoint(
        c["checkpoint"], c.get("env"), c["episodes"], num_agents=c.get("num_agents"),
        seed=c["eval"]["seed"], num_envs=c["eval"]["num_envs"], greedy=c["eval"]["greedy"],
        temperature=c["eval"]["temperature"], references=c["references"],
        out=c.get("out") or True, shield=c["eval"]["shield"])


def _print(s: dict) -> None:
    diffs = s["env_differences"]
    shift = ", ".join(f"{k} {a!r}->{b!r}" for k, (a, b) in diffs.items()) or "none"
    print_summary_table(
        f"{s['strategy']} (seed {s['train_seed']}, iteration {s['iteration']}) on "
        f"{env_label(s['eval_env'])}: {s['episodes']} held-out episodes, eval seed "
        f"{s['eval_seed']} (mean [95% CI]); trained -> evaluated: {shift}",
        {s["strategy"]: s["eval"], **s["references"]}, footer=f"written to {s['out']}")


def command() -> None:
    """The command line's entry: ``python -m ucmar.evaluate checkpoint=... [debug=true]``."""
    hydra_app.command(main)


if __name__ == "__main__":
    command()
