"""The paired random-gate control: does a checkpoint's gate open where a message is worth it?

    python -m ucmar.analysis.gate_control checkpoint=runs/RUN/checkpoint.pt
        [episodes=32] [num_envs=8] [seed=<the checkpoint's eval.seed>]
        [actions=sampled,greedy] [modes=own,random,open] [temperature=1.0] [tau_exec=0.7]
        [shield=none|pibt|pibt_local] [num_agents=N] [env.KEY=VALUE ...]
        [near=D [near_metric=chebyshev]]
        [out=<run_dir>/gate_control/<env>]
        [num_threads=1]
    python -m ucmar.analysis.gate_control checkpoint=... benchmark=EXPERIMENT.yaml
        [benchmark_agents=8,32] [benchmark_maps=16] [benchmark_pad=false] [...]

One checkpoint runs on the same episodes with the same seeds three ways
(:class:`ucmar.execution.GateOverride`), everything but the gate held fixed:

- ``own``: its own executed gate (what ``python -m ucmar.evaluate`` reports);
- ``random``: a Bernoulli gate ``g ~ Bernoulli(p)`` independently per agent-step, at the
  checkpoint's own gate rate ``p`` measured in mode ``own`` on these same episodes (the
  mean over episodes of the per-episode ``gate_rate``, :mod:`ucmar.metrics`); its draws
  come from a generator of their own seeded with ``seed``, so the env's instances and the
  actions' random stream are those of ``own``;
- ``open``: every gate of an active agent open.

With ``near=D`` the gate tested in place of ``own`` is a proximity rule
(``GateOverride.near``): open where another agent stands within ``D`` cells
(``near_metric``: Chebyshev by default, or ``manhattan`` / ``euclidean``; ``D`` at most the
view's radius, so the agent could compute it from its own view), and
``random`` takes that rule's rate. It asks whether *where* agents meet is what decides
when a message matters, a rule a learned gate would have to beat (beyond the paper).

With ``shield=pibt`` every mode's actions go through the collision shield of
``eval.shield=pibt`` (:class:`~ucmar.modules.shield.CollisionShield`; beyond the paper,
centralised; ``pibt_local``: each agent's step over its view): whether the gate still
matters once the conflicts between agents are resolved.

A selective gate spends its messages where they help: ``own`` beats ``random`` at the same
rate (own-minus-random > 0 on SR), and gives up little against ``open``. Without a
difference to ``random`` the gate's rate, not its choice of when to open, is what matters.

Episodes: without ``benchmark``, ``episodes`` held-out instances of the checkpoint's env
(``num_agents`` and ``env.KEY=VALUE`` change it as ``python -m ucmar.evaluate`` does:
``env.family=mazes env.map_options={}``, ``env.max_steps=128``; the instances of
:func:`ucmar.evaluation.evaluate_execution`); the metrics are SR and ES. With
``benchmark`` (a POGEMA-benchmark experiment file, :mod:`ucmar.integrations.benchmark`),
every instance of the file, scored with POGEMA's ISR and CSR. Both report the gate rate
and the messages per agent-step, with greedy and sampled actions (``actions``; both by
default, each with its own measured ``p``).

Paired differences: for each episode the same instance is played in every mode, so
own-minus-random and own-minus-open are taken per episode; the summary gives their mean
and a 95% paired Student-t interval over the episodes (the t interval of the per-episode
differences, :func:`ucmar.metrics.paired_difference`; not a bootstrap). Identical columns
give a difference of exactly 0 with a zero-width interval. ``identical episodes`` counts
the episodes whose two plays ended alike in every recorded number but the gate's own
(:func:`same_outcome`): a gate that closes only where the message would not change an
action plays the ``open`` mode's episodes exactly.

Output, in ``out`` (default ``<run_dir>/gate_control/<family>_n<N>``, or
``<run_dir>/gate_control/benchmark-<the file's folder>_<file stem>``):
``gate_control_episodes.csv`` (one row per actions, mode and episode, every metric),
``gate_control.json`` (each mode's mean and 95% interval, the rate ``p``, the paired
differences; strict JSON) and ``gate_control.md`` (the two tables). Bad input (an unknown mode, actions value or env
key, a missing checkpoint, a bad benchmark file) is refused in one line naming the value
and the valid choices, before any episode runs.
"""

from __future__ import annotations

import math
import sys
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch
import yaml

from ucmar import run_files
from ucmar.analysis.cli import boolean, command_line, csv_list, int_list, parse_args
from ucmar.analysis.report import md_table, write_markdown
from ucmar.checkpoint_evaluation import load_for_evaluation
from ucmar.cli import ArgumentParser
from ucmar.config import (
    DISTANCES,
    SHIELDS,
    ConfigError,
    EnvConfig,
    EvalConfig,
    check_shield,
    env_label,
)
from ucmar.evaluation import evaluate_execution
from ucmar.execution import OPEN_GATE, OWN_GATE, Execution, GateOverride
from ucmar.metrics import METRICS, mean_and_interval, paired_difference

NAME = "gate_control"
MODES = ("own", "random", "open")
ACTIONS = ("sampled", "greedy")
COMPARISONS = (("own", "random"), ("own", "open"))
ENV_METRICS = ("success_rate", "episode_success", "gate_rate", "messages_per_agent_step")
BENCHMARK_METRICS = ("ISR", "CSR", "gate_rate", "messages_per_agent_step")
LABELS = {"success_rate": "SR", "episode_success": "ES", "ISR": "ISR", "CSR": "CSR",
          "gate_rate": "gate rate", "messages_per_agent_step": "messages / agent-step"}
EPISODES_CSV = f"{NAME}_episodes.csv"
SUMMARY_JSON = f"{NAME}.json"
TABLE_MD = f"{NAME}.md"
CONFIDENCE = 0.95
_BOUNDS = {"ISR": (0.0, 1.0), "CSR": (0.0, 1.0)}


def _choices(name: str, values, valid) -> list[str]:
    """``values`` (a list), each one of ``valid``, none twice, at least one."""
    values = list(values)
    bad = [v for v in values if v not in valid]
    if bad or not values or len(set(values)) != len(values):
        raise ConfigError(f"{name}={','.join(map(str, values))!r} is not valid"
                          f"{f' ({bad[0]!r} is not one)' if bad else ''}; expected a "
                          f"comma-separated subset of {list(valid)}, each once")
    return values


def check_modes(modes) -> list[str]:
    """``modes`` checked: a subset of :data:`MODES` holding ``own`` (the baseline of both
    differences and the source of ``random``'s rate), in the order of :data:`MODES`."""
    modes = _choices("modes", modes, MODES)
    if "own" not in modes:
        raise ConfigError(f"modes={','.join(modes)!r} is not valid; it must hold 'own' (the "
                          "baseline of the differences and the rate of 'random')")
    return [m for m in MODES if m in modes]


def check_actions(actions) -> list[str]:
    """``actions`` checked: a subset of :data:`ACTIONS`, in that order."""
    actions = _choices("actions", actions, ACTIONS)
    return [a for a in ACTIONS if a in actions]


def env_overrides(env: EnvConfig, overrides: dict[str, object]) -> dict:
    """The dict of ``env`` with ``overrides`` (``{"family": "mazes", "map_options.density":
    0.3}``, dotted keys below ``env.``) set; an unknown first key is refused naming the
    valid ones. The values are checked where the env is built (:func:`load_for_evaluation`)."""
    out = asdict(env)
    valid = [f.name for f in fields(EnvConfig)]
    for dotted, value in overrides.items():
        path = dotted.split(".")
        if path[0] not in valid or any(not p for p in path):
            raise ConfigError(f"env.{dotted} is not an env setting; expected env.KEY with KEY "
                              f"one of {valid}")
        node = out
        for key in path[:-1]:
            if not isinstance(node.get(key), dict):
                node[key] = {}
            node = node[key]
        node[path[-1]] = value
    return out


@dataclass
class ControlRun:
    """What :func:`gate_control` runs: the policy, its settings and the episodes."""

    checkpoint: Path
    trained: object  # the checkpoint's ExperimentConfig
    policy: object
    env: EnvConfig
    episodes: int
    num_envs: int
    seed: int
    temperature: float
    benchmark: object = None  # a BenchmarkSpec
    benchmark_pad: bool = False
    iteration: int | None = None
    # the gate of mode ``own``: the checkpoint's, or the proximity rule of ``near=D``
    tested_gate: GateOverride = OWN_GATE
    shield: str = EvalConfig.shield  # what rewrites every mode's actions (config.SHIELDS)

    @property
    def metrics(self) -> tuple[str, ...]:
        return BENCHMARK_METRICS if self.benchmark is not None else ENV_METRICS


def prepare(checkpoint, *, benchmark=None, benchmark_agents=None, benchmark_maps=None,
            benchmark_pad: bool = False, episodes: int | None = None, num_envs: int = 8,
            seed: int | None = None, temperature: float = EvalConfig.temperature,
            num_agents: int | None = None, env: dict[str, object] | None = None,
            tau_exec: float | None = None, modes=None, near: int | None = None,
            near_metric: str = "chebyshev", shield: str = EvalConfig.shield) -> ControlRun:
    """Load and check everything before any episode runs (see the module docstring);
    raises :class:`~ucmar.config.ConfigError`,
    :class:`~ucmar.training.checkpoint.CheckpointError` or
    :class:`~ucmar.integrations.benchmark.BenchmarkFileError` naming the bad value."""
    from ucmar.integrations.benchmark import BenchmarkFileError, load_benchmark

    if benchmark is not None and (episodes is not None or num_agents is not None or env):
        given = [k for k, v in (("episodes", episodes), ("num_agents", num_agents),
                                ("env.*", env)) if v]
        raise ConfigError(f"{', '.join(given)} do not apply with benchmark={benchmark!r}: "
                          "its instances are the file's (limit them with benchmark_agents "
                          "and benchmark_maps)")
    if benchmark is None and (benchmark_agents is not None or benchmark_maps is not None
                              or benchmark_pad):
        raise ConfigError("benchmark_agents, benchmark_maps and benchmark_pad need "
                          "benchmark=<experiment.yaml>")
    episodes = 32 if episodes is None else episodes
    for name, value in (("episodes", episodes), ("num_envs", num_envs)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{name}={value!r} is not valid; expected an integer >= 1")
    if near is not None and tau_exec is not None:
        raise ConfigError(f"near={near!r} and tau_exec={tau_exec!r} do not go together: the "
                          "proximity rule replaces the student gate that tau_exec thresholds")
    ckpt, trained, env_cfg, policy = load_for_evaluation(
        checkpoint, None, num_agents=num_agents, episodes=episodes, num_envs=num_envs,
        seed=seed, temperature=temperature)
    if env:
        ckpt, trained, env_cfg, policy = load_for_evaluation(
            checkpoint, env_overrides(env_cfg, env), episodes=episodes, num_envs=num_envs,
            seed=seed, temperature=temperature)
    if tau_exec is not None:  # another operating point of the student gate (Eq. 21)
        gate = policy.parts.gate
        if not hasattr(gate, "execution_threshold"):
            raise ConfigError(f"tau_exec={tau_exec!r} needs a checkpoint whose gate is the "
                              f"student gate (comm.gate='student'); this one's is "
                              f"{trained.comm.gate!r}")
        if not 0.0 <= tau_exec <= 1.0:
            raise ConfigError(f"tau_exec={tau_exec!r} is not valid; expected null or a number "
                              "in [0, 1]")
        gate.execution_threshold = float(tau_exec)
    radius = trained.env.obs_radius
    if near is not None and (isinstance(near, bool) or not isinstance(near, int)
                             or not 1 <= near <= radius):
        raise ConfigError(f"near={near!r} is not valid; expected an integer in [1, {radius}] "
                          "(cells, at most the checkpoint's view radius env.obs_radius)")
    if near is None and near_metric != "chebyshev":
        raise ConfigError(f"near_metric={near_metric!r} needs near=D (the proximity rule's "
                          "distance)")
    if near_metric not in DISTANCES:
        raise ConfigError(f"near_metric={near_metric!r} is not valid; expected one of "
                          f"{list(DISTANCES)}")
    spec = None
    if benchmark is not None:
        spec = load_benchmark(benchmark, benchmark_agents, benchmark_maps)
        if spec.obs_radius is not None and spec.obs_radius != radius:
            raise BenchmarkFileError(
                f"{spec.path} asks for obs_radius={spec.obs_radius} but checkpoint "
                f"{str(checkpoint)!r} reads observations of radius {radius}")
    # the collisions the episodes run under: the file's, or the (overridden) env's
    check_shield(shield, env_cfg.collision_system if spec is None else spec.collision_system,
                 env_cfg.observation)
    if spec is not None and len(spec.num_agents) > 1 and "random" in (modes or MODES):
        raise ConfigError(f"benchmark_agents={spec.num_agents} holds several agent counts: the "
                          "random gate matches the own gate's rate, which differs by count; "
                          "give one count per call (benchmark_agents=32)")
    return ControlRun(Path(checkpoint), trained, policy, env_cfg, episodes, num_envs,
                      trained.eval.seed if seed is None else seed, temperature, spec,
                      bool(benchmark_pad), ckpt.get("iteration"),
                      OWN_GATE if near is None else GateOverride.near(near, near_metric),
                      shield)


def play(run: ControlRun, execution: Execution) -> list[dict]:
    """One row of metrics per episode (in the same order for every execution): the
    env's held-out episodes, or the benchmark file's instances."""
    if run.benchmark is None:
        result = evaluate_execution(execution, run.env, episodes=run.episodes,
                                    num_envs=run.num_envs, seed=run.seed)
        names = list(result.episodes)
        count = len(result.episodes[names[0]])
        return [{"episode": j, **{k: float(result.episodes[k][j]) for k in names}}
                for j in range(count)]
    from ucmar.integrations.benchmark import PolicyToRun, run_benchmark

    e = execution
    rows = run_benchmark({"policy": PolicyToRun(e.actor, e.gate, e.core, e.head,
                                                e.gate_override, e.shield)},
                         run.benchmark, run.trained.env.obs_radius, num_envs=run.num_envs,
                         greedy=e.greedy, seed=run.seed, pad=run.benchmark_pad,
                         observation=run.trained.env.observation, temperature=e.temperature)
    return [{"episode": j, **{k: v for k, v in r.items() if k != "policy"}}
            for j, r in enumerate(rows)]


def measured_rate(rows: list[dict]) -> float:
    """The mean over episodes of the per-episode gate rate, in [0, 1]."""
    rates = [r["gate_rate"] for r in rows]
    return min(max(sum(rates) / len(rates), 0.0), 1.0)


def gate_control(run: ControlRun, *, actions=ACTIONS, modes=MODES) -> dict:
    """Every (actions, mode) of ``run``: ``{"rows": per-episode rows (with ``actions``,
    ``mode``, ``gate``), "summary": {actions: {"rate", "modes", "differences"}}}``."""
    actions, modes = check_actions(actions), check_modes(modes)
    rows, summary = [], {}
    for kind in actions:
        base = Execution.of(run.policy, greedy=kind == "greedy", temperature=run.temperature,
                            shield=run.shield)
        played, gates = {}, {}
        for mode in modes:
            if mode == "own":
                gates[mode] = run.tested_gate
            elif mode == "random":
                gates[mode] = GateOverride.bernoulli(measured_rate(played["own"]), run.seed)
            else:
                gates[mode] = OPEN_GATE
            played[mode] = play(run, base.with_options(gate_override=gates[mode]))
            rows += [{"actions": kind, "mode": mode, "gate": gates[mode].label, **r}
                     for r in played[mode]]
        summary[kind] = {
            "rate": measured_rate(played["own"]),
            "modes": {m: {"gate": gates[m].label, "episodes": len(played[m]),
                          **{k: mean_and_interval([r[k] for r in played[m]], CONFIDENCE,
                                                  _bounds(k)) for k in run.metrics}}
                      for m in modes},
            "differences": {f"{a}-{b}": {k: paired_difference([r[k] for r in played[a]],
                                                              [r[k] for r in played[b]],
                                                              CONFIDENCE)
                                         for k in run.metrics}
                            for a, b in COMPARISONS if a in played and b in played},
            "identical_episodes": {f"{a}-{b}": sum(map(same_outcome, played[a], played[b]))
                                   for a, b in COMPARISONS if a in played and b in played},
        }
    return {"rows": rows, "summary": summary}


def same_outcome(row: dict, other: dict) -> bool:
    """Whether two plays of one episode ended alike in every recorded number but the gate's
    own (``gate_rate``, ``messages_per_agent_step``; the labels ``mode`` and ``gate`` of
    :data:`EPISODES_CSV` rows aside): the same successes, costs, collisions and lengths,
    i.e. (with the same seeds) in all likelihood the same actions."""
    return all(row[k] == other[k] for k in row if k not in _NOT_OUTCOME)


_NOT_OUTCOME = ("mode", "gate", "gate_rate", "messages_per_agent_step")


def _bounds(metric: str) -> tuple[float, float]:
    if metric in METRICS:
        return METRICS[metric].bounds
    return _BOUNDS.get(metric, (-math.inf, math.inf))


def _interval(value, digits: int = 3) -> str:
    mean, low, high = value[:3]
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def markdown_tables(summary: dict, metrics) -> tuple[str, str]:
    """The modes table (mean [95% CI] per mode) and the paired differences table."""
    labels = [LABELS.get(m, m) for m in metrics]
    modes = md_table(["actions", "mode", "gate", "episodes", *labels],
                     [[kind, mode, s["gate"], s["episodes"], *(_interval(s[m]) for m in metrics)]
                      for kind, by in summary.items() for mode, s in by["modes"].items()])
    diffs = md_table(["actions", "difference", *(f"d {label}" for label in labels),
                      "identical episodes"],
                     [[kind, name, *(_interval(d[m]) for m in metrics),
                       f"{by['identical_episodes'][name]} of {by['modes']['own']['episodes']}"]
                      for kind, by in summary.items() for name, d in by["differences"].items()])
    return modes, diffs


def default_out(run: ControlRun) -> Path:
    path = run.benchmark.path if run.benchmark is not None else None
    folder = (f"benchmark-{path.resolve().parent.name}_{path.stem}" if path is not None
              else env_label(run.env))
    return run.checkpoint.resolve().parent / NAME / folder


def write(out: Path, run: ControlRun, result: dict, argv=None) -> dict:
    """The three files of the module docstring; returns what ``gate_control.json`` holds."""
    out.mkdir(parents=True, exist_ok=True)
    meta = {"checkpoint": str(run.checkpoint), "strategy": run.trained.comm.name,
            "iteration": run.iteration, "eval_seed": run.seed, "temperature": run.temperature,
            "tested_gate": run.tested_gate.label, "shield": run.shield,
            "interval": f"{CONFIDENCE:.0%} paired Student-t over episodes "
                        "(ucmar.metrics.paired_difference)"}
    if run.benchmark is not None:
        meta.update(benchmark=run.benchmark.describe(), padded=run.benchmark_pad)
    else:
        meta.update(env=asdict(run.env), episodes=run.episodes)
    saved = {**meta, "summary": result["summary"]}
    run_files.write_csv(out / EPISODES_CSV, result["rows"])
    run_files.write_json(out / SUMMARY_JSON, saved)
    modes, diffs = markdown_tables(result["summary"], run.metrics)
    first = next(iter(result["summary"].values()))["modes"]["own"]
    where = (f"the {first['episodes']} instances of `{run.benchmark.path.name}`"
             if run.benchmark is not None
             else f"{run.episodes} held-out episodes of {env_label(run.env)}")
    rates = ", ".join(f"{k} {v['rate']:.3f}" for k, v in result["summary"].items())
    tested = ("the checkpoint's own gate" if run.tested_gate == OWN_GATE
              else f"the proximity rule {run.tested_gate.label} in place of its own gate")
    write_markdown(out / TABLE_MD, "Paired random-gate control",
                   [f"Checkpoint `{run.checkpoint}` ({run.trained.comm.name}), {where}, eval "
                    f"seed {run.seed}. Modes: own: {tested}; a Bernoulli gate at its "
                    f"measured rate ({rates}); every gate open. Mean [95% CI].", modes,
                    "Paired by episode (own minus the other mode), 95% paired Student-t "
                    "interval over episodes.", diffs], [], command_line(NAME, argv))
    return saved


def _parse_env(items: list[str]) -> dict[str, object]:
    """``env.KEY=VALUE`` arguments (YAML values) as ``{KEY: value}``."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.startswith("env.") or len(key) == 4:
            raise ConfigError(f"argument {item!r} is not valid; expected key=value options "
                              "(see --help) or env.KEY=VALUE")
        try:
            out[key[4:]] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"argument {item!r}: the value does not parse ({exc})") from exc
    return out


def main(argv=None) -> dict:
    """The command (see the module docstring); returns the summary with ``"rows"`` and
    ``"out"``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    env = _parse_env([a for a in argv if a.startswith("env.")])
    p = ArgumentParser(prog=f"python -m ucmar.analysis.{NAME}",
                       description=__doc__.strip().splitlines()[0],
                       epilog="Arguments may be given as key=value or --key value; "
                              "env.KEY=VALUE (a YAML value) changes the checkpoint's env.")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--benchmark", default=None, help="a POGEMA-benchmark experiment file")
    p.add_argument("--benchmark_agents", type=int_list, default=None)
    p.add_argument("--benchmark_maps", type=int, default=None)
    p.add_argument("--benchmark_pad", type=boolean, default=False)
    p.add_argument("--episodes", type=int, default=None, help="default 32 (env evaluation)")
    p.add_argument("--num_envs", type=int, default=8)
    p.add_argument("--num_agents", type=int, default=None)
    p.add_argument("--seed", type=int, default=None, help="default: the checkpoint's eval.seed")
    p.add_argument("--actions", type=csv_list, default=list(ACTIONS),
                   help=f"a subset of {','.join(ACTIONS)}")
    p.add_argument("--modes", type=csv_list, default=list(MODES),
                   help=f"a subset of {','.join(MODES)} holding own")
    p.add_argument("--temperature", type=float, default=EvalConfig.temperature)
    p.add_argument("--tau_exec", type=float, default=None,
                   help="the student gate's execution threshold (default: the checkpoint's)")
    p.add_argument("--near", type=int, default=None,
                   help="test the proximity rule 'open where another agent is within NEAR "
                        "cells' in place of the checkpoint's own gate")
    p.add_argument("--near_metric", default="chebyshev", help=f"one of {','.join(DISTANCES)}")
    p.add_argument("--shield", default=EvalConfig.shield,
                   help=f"one of {','.join(SHIELDS)}: pibt (or pibt_local) shields every "
                        "mode's actions")
    p.add_argument("--out", default=None, help="default: <run_dir>/gate_control/<env>")
    p.add_argument("--num_threads", type=int, default=None)
    args = parse_args(p, [a for a in argv if not a.startswith("env.")])
    actions, modes = check_actions(args.actions), check_modes(args.modes)
    if args.num_threads:
        torch.set_num_threads(args.num_threads)
    run = prepare(args.checkpoint, benchmark=args.benchmark,
                  benchmark_agents=args.benchmark_agents, benchmark_maps=args.benchmark_maps,
                  benchmark_pad=args.benchmark_pad, episodes=args.episodes,
                  num_envs=args.num_envs, seed=args.seed, temperature=args.temperature,
                  num_agents=args.num_agents, env=env, tau_exec=args.tau_exec, modes=modes,
                  near=args.near, near_metric=args.near_metric, shield=args.shield)
    result = gate_control(run, actions=actions, modes=modes)
    out = Path(args.out) if args.out else default_out(run)
    saved = write(out, run, result, argv)
    for table in markdown_tables(result["summary"], run.metrics):
        print(table, end="\n\n")
    print(f"written to {out}")
    return {**saved, "rows": result["rows"], "out": str(out)}


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
