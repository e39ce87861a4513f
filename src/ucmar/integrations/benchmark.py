"""POGEMA-benchmark experiment files: read them, run a checkpoint on their instances,
score with POGEMA's own metrics (ISR, CSR, SoC, makespan) next to the paper's.

``python -m ucmar.evaluate checkpoint=C benchmark=PATH [benchmark_agents=[8,32]]
[benchmark_maps=16] [references=true]`` (the Hydra hook in :mod:`ucmar.evaluate` calls
:func:`main`). The format read, written down in docs/environment.md ("POGEMA-benchmark
experiment files"), is the ``environment`` section of a pogema-toolbox experiment YAML::

    environment:
      on_target: nothing           # or finish ('restart' is refused)
      max_episode_steps: 128
      collision_system: soft       # priority | block_both | soft
      obs_radius: 5                # optional; must equal the checkpoint's
      seed: {grid_search: [0, 1]}  # optional, default [0]
      num_agents: {grid_search: [8, 16, 32]}
      map_name: {grid_search: [map-a, map-b]}
      scenarios:                   # optional: fixed tasks, (row, col) as POGEMA's xy
        map-a: {agents_xy: [[0, 1], ...], targets_xy: [[5, 3], ...]}   # every seed
        map-b: [{agents_xy: ..., targets_xy: ...}, ...]                # one per seed value

beside a ``maps.yaml`` (map name -> POGEMA map string) in the same folder. A grid is
``{grid_search: [...]}``, a list or a scalar. An instance is (map, N, seed): with a
scenario its first N ``agents_xy``/``targets_xy``; without one, the starts and goals that
``pogema_v0(GridConfig(map=..., num_agents=N, seed=seed))`` generates, so ucmar and a
plain POGEMA loop meet the same instance. Other keys of ``environment`` (``name``,
``observation_type``, ...) are listed as ignored. Maps of several shapes run in one call,
one batched env per (shape, N).

Metrics (POGEMA's ``infos[0]["metrics"]``, recomputed from ucmar's rollout; under
``on_target="nothing"``): ``ISR`` the fraction of agents on their goal at the last step,
``CSR`` 1 if all are, ``SoC = sum_i (s_i + 1)`` and ``makespan = max_i s_i + 1`` with
``s_i`` the step index from which agent ``i`` stays on its goal to the end (the last step
index if it is not on it then). Under ``on_target="finish"`` ISR/CSR count arrivals and
SoC/makespan use first arrivals (POGEMA reports none there).
"""

from __future__ import annotations

import math
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from ucmar import run_files
from ucmar.config import COLLISION_SYSTEMS, ON_TARGET, EnvConfig, EvalConfig
from ucmar.envs.maps import MapInstance, load_maps, pad_like_pogema
from ucmar.metrics import (
    POGEMA_METRIC_BOUNDS,
    POGEMA_METRICS,
    UNFINISHED_METRICS,
    mean_and_interval,
    pogema_metrics,
    unfinished_agents,
)

BENCHMARK_CSV = "benchmark_results.csv"
BENCHMARK_SUMMARY = "benchmark_summary.json"
BENCHMARK_TABLE = "benchmark_summary.md"
BENCHMARK_FIGURE = "benchmark.png"  # CSR and ISR against the number of agents
# ucmar's metric -> its column in benchmark_results.csv (POGEMA's makespan takes the name)
PAPER_COLUMNS = {"success_rate": "success_rate", "episode_success": "episode_success",
                 "sum_of_costs": "sum_of_costs", "makespan": "paper_makespan",
                 "collisions": "collisions", "obstacle_bumps": "obstacle_bumps",
                 "episode_length": "episode_length", "gate_rate": "gate_rate",
                 "messages_per_agent_step": "messages_per_agent_step"}
_READ_KEYS = ("on_target", "max_episode_steps", "collision_system", "obs_radius", "seed",
              "num_agents", "map_name", "scenarios")


class BenchmarkFileError(ValueError):
    """An experiment file or its maps.yaml cannot be read as a POGEMA benchmark."""


# --------------------------------------------------------------------------- the file


@dataclass(frozen=True)
class BenchmarkInstance:
    map_name: str
    num_agents: int
    seed: int
    instance: MapInstance


@dataclass
class BenchmarkSpec:
    """What an experiment file asks for (after the ``agents`` / ``maps`` limits)."""

    path: Path
    on_target: str
    max_episode_steps: int
    collision_system: str
    obs_radius: int | None
    seeds: list[int]
    num_agents: list[int]
    map_names: list[str]
    maps: dict[str, str] = field(repr=False)
    scenarios: dict = field(repr=False, default_factory=dict)
    ignored_keys: list[str] = field(default_factory=list)

    def describe(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k not in ("maps", "scenarios")}
        d["path"] = str(self.path)
        return d


def _grid(env: dict, key: str, default=None) -> list:
    value = env.get(key, default)
    if isinstance(value, dict):
        if set(value) != {"grid_search"}:
            raise BenchmarkFileError(f"environment.{key}={value!r} is not valid; expected a "
                                     f"value, a list or {{grid_search: [...]}}")
        value = value["grid_search"]
    if value is None:
        raise BenchmarkFileError(f"environment.{key} is missing; the benchmark needs it")
    values = list(value) if isinstance(value, list | tuple) else [value]
    if not values:
        raise BenchmarkFileError(f"environment.{key} is an empty grid")
    return values


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise BenchmarkFileError(f"{name}={value!r} is not valid; expected an integer "
                                 f">= {minimum}")
    return value


def _check_choice(name: str, value, choices) -> str:
    if value not in choices:
        raise BenchmarkFileError(f"{name}={value!r} is not supported; expected one of "
                                 f"{list(choices)}")
    return value


def load_benchmark(path: str | Path, agents: list[int] | None = None,
                   maps: int | None = None) -> BenchmarkSpec:
    """Read an experiment YAML and the ``maps.yaml`` beside it.

    Args:
        path: the experiment file.
        agents: keep these agent counts of its ``num_agents`` grid (each must be in it).
        maps: keep the first ``maps`` names of its ``map_name`` grid.
    """
    path = Path(path)
    if not path.is_file():
        raise BenchmarkFileError(f"benchmark file {str(path)!r} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise BenchmarkFileError(f"{path} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict) or not isinstance(data.get("environment"), dict):
        raise BenchmarkFileError(f"{path} has no 'environment' mapping; a POGEMA benchmark "
                                 f"experiment file has one")
    env = data["environment"]
    maps_path = path.parent / "maps.yaml"
    if not maps_path.is_file():
        raise BenchmarkFileError(f"{path} needs its maps.yaml beside it: {maps_path} does "
                                 f"not exist")
    try:
        map_strings = load_maps(maps_path)
    except ValueError as exc:
        raise BenchmarkFileError(str(exc)) from exc
    on_target = _check_choice("environment.on_target", env.get("on_target", "finish"),
                              ON_TARGET)
    collision = _check_choice("environment.collision_system",
                              env.get("collision_system", "priority"), COLLISION_SYSTEMS)
    steps = _check_int("environment.max_episode_steps", env.get("max_episode_steps", 64), 1)
    radius = env.get("obs_radius")
    if radius is not None:
        radius = _check_int("environment.obs_radius", radius, 1)
    seeds = [_check_int("environment.seed", s, 0) for s in _grid(env, "seed", 0)]
    counts = [_check_int("environment.num_agents", n, 1) for n in _grid(env, "num_agents")]
    names = [str(m) for m in _grid(env, "map_name")]
    unknown = [m for m in names if m not in map_strings]
    if unknown:
        raise BenchmarkFileError(f"map_name {unknown[:5]} not in {maps_path}; it holds "
                                 f"{sorted(map_strings)[:10]}{' ...' if len(map_strings) > 10 else ''}")
    if agents is not None:
        agents = [agents] if isinstance(agents, int) else list(agents)
        bad = [n for n in agents if n not in counts]
        if bad or not agents:
            raise BenchmarkFileError(f"benchmark_agents={agents!r} is not valid; expected a "
                                     f"non-empty subset of the file's num_agents {counts}")
        counts = [n for n in counts if n in agents]
    if maps is not None:
        maps = _check_int("benchmark_maps", maps, 1)
        names = names[:maps]
    scenarios = env.get("scenarios", data.get("scenarios")) or {}
    if not isinstance(scenarios, dict):
        raise BenchmarkFileError(f"scenarios must map a map name to its agents_xy/targets_xy, "
                                 f"got {type(scenarios).__name__}")
    ignored = sorted(set(env) - set(_READ_KEYS))
    return BenchmarkSpec(path, on_target, steps, collision, radius, seeds, counts, names,
                         map_strings, scenarios, ignored)


def _scenario(spec: BenchmarkSpec, name: str, seed: int) -> dict | None:
    entry = spec.scenarios.get(name)
    if entry is None:
        return None
    if isinstance(entry, list):
        if seed >= len(entry):
            raise BenchmarkFileError(f"scenarios[{name!r}] lists {len(entry)} scenarios (one "
                                     f"per seed value) but seed {seed} is asked for")
        entry = entry[seed]
    if not isinstance(entry, dict) or not {"agents_xy", "targets_xy"} <= set(entry):
        raise BenchmarkFileError(f"scenarios[{name!r}] must hold agents_xy and targets_xy")
    return entry


def make_instance(spec: BenchmarkSpec, name: str, num_agents: int, seed: int) -> MapInstance:
    """The instance (map, N, seed) exactly as ``pogema_v0`` builds it (see module doc)."""
    from pogema.grid import Grid
    from pogema.grid_config import GridConfig

    scenario = _scenario(spec, name, seed)
    fixed = {}
    if scenario is not None:
        xy, targets = scenario["agents_xy"], scenario["targets_xy"]
        if len(xy) < num_agents or len(targets) < num_agents:
            raise BenchmarkFileError(
                f"scenario of map {name!r} has {min(len(xy), len(targets))} agents; "
                f"num_agents={num_agents} needs at least that many")
        fixed = dict(agents_xy=[list(map(int, p)) for p in xy[:num_agents]],
                     targets_xy=[list(map(int, p)) for p in targets[:num_agents]])
    try:
        config = GridConfig(map=spec.maps[name], num_agents=num_agents, seed=seed,
                            obs_radius=1, **fixed)
        grid = Grid(grid_config=config)
    except Exception as exc:  # pogema raises assorted types for impossible tasks
        raise BenchmarkFileError(f"map {name!r} with num_agents={num_agents}, seed={seed}: "
                                 f"POGEMA cannot build it ({type(exc).__name__}: {exc})") from exc
    starts = np.asarray(grid.get_agents_xy(ignore_borders=True), dtype=np.int64)
    goals = np.asarray(grid.get_targets_xy(ignore_borders=True), dtype=np.int64)
    obstacles = np.asarray(grid.get_obstacles(ignore_borders=True)) > 0
    return MapInstance(obstacles, starts, goals, name=f"{name}-n{num_agents}-s{seed}")


def benchmark_instances(spec: BenchmarkSpec) -> list[BenchmarkInstance]:
    """Every (map, N, seed) of ``spec``, maps outermost, in the file's order."""
    return [BenchmarkInstance(m, n, s, make_instance(spec, m, n, s))
            for m in spec.map_names for n in spec.num_agents for s in spec.seeds]


# --------------------------------------------------------------------------- metrics


def rollout_pogema_metrics(rollout, on_target: str) -> list[dict]:
    """:func:`pogema_metrics` of the first episode of every row of a ``(B, T)`` rollout,
    with :func:`~ucmar.metrics.unfinished_agents` under ``on_target="nothing"``."""
    from ucmar import keys

    done = rollout.get(("next", keys.TEAM_DONE)).squeeze(-1).numpy()  # (B, T)
    pos = rollout.get(("next", keys.POSITION)).numpy()  # (B, T, N, 2)
    goal = rollout.get(keys.GOAL).numpy()
    arrived = rollout.get(("next", keys.ARRIVED)).numpy()
    out = []
    for b in range(done.shape[0]):
        end = int(np.flatnonzero(done[b])[0])
        on_goal = (pos[b, : end + 1] == goal[b, : end + 1]).all(-1)
        row = pogema_metrics(on_goal, arrived[b, end], on_target)
        if on_target == "nothing":
            row.update(unfinished_agents(on_goal, pos[b, end], goal[b, end]))
        out.append(row)
    return out


# --------------------------------------------------------------------------- running


@dataclass
class PolicyToRun:
    """A TensorDict policy and what it needs: the gate to harden, a recurrent core, the
    policy head whose logits a sampling temperature divides, and the executed gate
    (a :class:`~ucmar.execution.GateOverride`; None: the policy's own gate) and the
    shield that rewrites its actions (one of ``config.SHIELDS``)."""

    module: object
    hard_gate: object = None
    core: object = None
    head: object = None
    gate_override: object = None
    shield: str = EvalConfig.shield

    def execution(self, greedy: bool, temperature: float):
        """The :class:`~ucmar.execution.Execution` that runs this policy."""
        from ucmar.execution import OWN_GATE, Execution

        return Execution(self.module, gate=self.hard_gate, core=self.core, head=self.head,
                         greedy=greedy, temperature=temperature,
                         gate_override=self.gate_override or OWN_GATE, shield=self.shield)


def run_benchmark(policies: dict[str, PolicyToRun], spec: BenchmarkSpec, obs_radius: int, *,
                  num_envs: int = 8, greedy: bool = False, seed: int = 0,
                  pad: bool = False, observation: str = EnvConfig.observation,
                  temperature: float = EvalConfig.temperature,
                  progress: bool = False) -> list[dict]:
    """Every policy on every instance of ``spec``; one row per policy x instance with
    ``map_name, num_agents, seed``, POGEMA's metrics and the paper's (:data:`PAPER_COLUMNS`).

    Instances run in one batched env per (map shape, N). With ``pad=True`` every map is
    first padded to the largest height and width of the file the way POGEMA draws the
    outside of a map (:func:`~ucmar.envs.maps.pad_like_pogema`), so all maps of one N run
    in one batch: much faster with many shapes, the same moves and metrics, and views that
    differ from ``pogema_v0``'s only where they reach the ring around the padded grid.
    ``observation`` is the env's ``env.observation`` (``guided`` for a policy trained on the
    guidance channels, which ucmar's env computes from each map file's static grid).
    Sampled actions come from ``softmax(logits / temperature)`` of each policy's ``head``.
    Each policy runs as its :meth:`PolicyToRun.execution`, torch's RNG seeded with ``seed``
    once for all its instances. ``progress``: a ``benchmark`` bar over policies x instances."""
    from ucmar.progress import PhaseProgress

    instances = benchmark_instances(spec)
    if pad:
        shape = tuple(max(item.instance.shape[i] for item in instances) for i in (0, 1))
        instances = [replace(item, instance=pad_like_pogema(item.instance, shape))
                     for item in instances]
    groups: dict[tuple, list[BenchmarkInstance]] = {}
    for item in instances:
        groups.setdefault((item.instance.shape, item.num_agents), []).append(item)
    rows = []
    bar = PhaseProgress("benchmark", len(policies) * len(instances), unit="instance",
                        enabled=progress)
    for name, policy in policies.items():
        results: dict[int, dict] = {}
        execution = policy.execution(greedy, temperature)
        with execution.running(seed) as actor:
            for (_, n), items in groups.items():
                for item, metrics in zip(items, _run_group(execution, actor, items, n, spec,
                                                           obs_radius, num_envs, observation)):
                    results[id(item)] = metrics
                bar.update(len(items), policy=name, agents=n)
        for item in instances:
            rows.append({"policy": name, "map_name": item.map_name,
                         "num_agents": item.num_agents, "seed": item.seed,
                         **results[id(item)]})
    bar.close()
    return rows


def _run_group(execution, actor, items, n, spec, obs_radius, num_envs, observation):
    """The rows of ``items`` (one map shape, ``n`` agents), ``actor`` executing (inside
    ``execution.running()``)."""
    from ucmar.envs import PogemaEnv
    from ucmar.evaluation import first_episode_per_row
    from ucmar.metrics import episode_metrics

    batch = min(num_envs, len(items))
    env = PogemaEnv("file", n, max_steps=spec.max_episode_steps, on_target=spec.on_target,
                    collision_system=spec.collision_system, obs_radius=obs_radius,
                    batch_size=batch, split="eval", observation=observation,
                    map_str=items[0].instance.to_map_string())
    core = env.core
    env = execution.env(env)
    out = []
    for start in range(0, len(items), batch):
        chunk = [it.instance for it in items[start:start + batch]]
        core.fix_instances(chunk + [chunk[-1]] * (batch - len(chunk)))
        rollout = env.rollout(spec.max_episode_steps, actor, break_when_any_done=False)
        first = first_episode_per_row(rollout)
        paper = episode_metrics(first)
        ours = rollout_pogema_metrics(first, spec.on_target)
        for j in range(len(chunk)):
            row = dict(ours[j])
            row.update({PAPER_COLUMNS[k]: float(v[j]) for k, v in paper.items()
                        if k in PAPER_COLUMNS})
            out.append(row)
    core.fix_instances(None)
    return out


# --------------------------------------------------------------------------- outputs


def summarize_rows(rows: list[dict]) -> dict:
    """``{policy: {num_agents: {metric: (mean, low, high)}}}`` over maps and seeds, 95%
    Student-t intervals (POGEMA's metrics and the paper's)."""
    out: dict = {}
    metrics = [*POGEMA_METRICS, "success_rate", "gate_rate", "collisions", *UNFINISHED_METRICS]
    for policy in dict.fromkeys(r["policy"] for r in rows):
        out[policy] = {}
        for n in dict.fromkeys(r["num_agents"] for r in rows):
            sel = [r for r in rows if r["policy"] == policy and r["num_agents"] == n]
            out[policy][n] = {m: mean_and_interval([r[m] for r in sel], 0.95,
                                                   POGEMA_METRIC_BOUNDS.get(m, (0.0, math.inf)))
                              for m in metrics if all(m in r for r in sel)}
            out[policy][n]["instances"] = len(sel)
    return out


def summary_table(summary: dict) -> str:
    """A markdown table: one row per policy x agent count, mean [95% CI]."""
    lines = ["| policy | agents | instances | ISR | CSR | SoC | makespan |",
             "|---|---:|---:|---|---|---|---|"]
    for policy, by_n in summary.items():
        for n, s in by_n.items():
            cells = [f"{s[m][0]:.3f} [{s[m][1]:.3f}, {s[m][2]:.3f}]" if m in ("ISR", "CSR")
                     else f"{s[m][0]:.1f} [{s[m][1]:.1f}, {s[m][2]:.1f}]"
                     for m in POGEMA_METRICS]
            lines.append(f"| {policy} | {n} | {s['instances']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_outputs(out: Path, rows: list[dict], summary: dict, meta: dict, *,
                  published: str | None = None) -> None:
    """The CSV, JSON and markdown of a benchmark run, and :data:`BENCHMARK_FIGURE` (with
    ``published``: that set's published rows dashed beside them)."""
    from ucmar.integrations.benchmark_figure import plot_benchmark

    out.mkdir(parents=True, exist_ok=True)
    columns = ["policy", "map_name", "num_agents", "seed", *POGEMA_METRICS,
               *[c for c in (*PAPER_COLUMNS.values(), *UNFINISHED_METRICS)
                 if any(c in r for r in rows)]]
    run_files.write_csv(out / BENCHMARK_CSV, rows, columns)  # atomic, as every writer here
    run_files.write_text(out / BENCHMARK_TABLE, summary_table(summary) + "\n")
    run_files.write_json(out / BENCHMARK_SUMMARY,  # strict: NaN as null
                         {**meta, "summary": {p: {str(n): s for n, s in v.items()}
                                              for p, v in summary.items()}})
    path = Path(str(meta.get("benchmark", {}).get("path", "benchmark file")))
    where = f"{path.parent.name}/{path.name}" if path.parent.name else path.name
    plot_benchmark(summary, out / BENCHMARK_FIGURE, published=published,
                   title=f"{meta.get('strategy', 'policies')} on {where}")


def evaluate_benchmark(checkpoint: str | Path, path: str | Path, load, *,
                       agents: list[int] | None = None, maps: int | None = None,
                       references: bool = False, num_envs: int = 8, greedy: bool = False,
                       seed: int | None = None, out: str | Path | None = None,
                       pad: bool = False, temperature: float | None = None,
                       published: str | None = None, shield: str = EvalConfig.shield) -> dict:
    """Run a checkpoint's actor (and optionally A* and uniform random) on a benchmark file.

    ``load`` is :func:`ucmar.checkpoint_evaluation.load_for_evaluation` (passed in, so that this module
    does not import the CLI that calls it). Writes :data:`BENCHMARK_CSV`,
    :data:`BENCHMARK_SUMMARY`, :data:`BENCHMARK_TABLE` and :data:`BENCHMARK_FIGURE` to
    ``out`` (default ``<checkpoint's folder>/benchmark/<file stem>/``; ``published``: a set
    of :data:`~ucmar.integrations.published.PUBLISHED` drawn dashed in the figure); returns
    the summary with ``"rows"`` and ``"out"``. ``temperature`` ``None``: the checkpoint's
    ``eval.temperature``. ``shield``: what rewrites the checkpoint's actions (``pibt``,
    ``pibt_local``: :class:`~ucmar.modules.shield.CollisionShield`; the references run
    unshielded).
    """
    from ucmar.config import ConfigError, check_shield
    from ucmar.evaluation import AStarPolicy, UniformRandomPolicy
    from ucmar.integrations.benchmark_figure import check_published

    try:
        check_published(published)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc

    spec = load_benchmark(path, agents, maps)
    check_shield(shield, spec.collision_system)
    ckpt, trained, _, policy = load(checkpoint, None, num_envs=num_envs, temperature=temperature,
                                    shield=shield)
    check_shield(shield, spec.collision_system, trained.env.observation)
    radius = trained.env.obs_radius
    if spec.obs_radius is not None and spec.obs_radius != radius:
        raise BenchmarkFileError(
            f"{spec.path} asks for obs_radius={spec.obs_radius} but checkpoint "
            f"{str(checkpoint)!r} reads observations of radius {radius}")
    seed = trained.eval.seed if seed is None else seed
    temperature = trained.eval.temperature if temperature is None else temperature
    name = trained.comm.name
    policies = {name: PolicyToRun(policy.actor, policy.parts.gate, policy.parts.core,
                                  policy.parts.head, shield=shield)}
    if references:
        policies["uniform_random"] = PolicyToRun(UniformRandomPolicy())
        policies["astar"] = PolicyToRun(AStarPolicy(radius, seed=seed))
    rows = run_benchmark(policies, spec, radius, num_envs=num_envs, greedy=greedy, seed=seed,
                         pad=pad, observation=trained.env.observation, temperature=temperature,
                         progress=True)
    summary = summarize_rows(rows)
    out = (Path(checkpoint).resolve().parent / "benchmark" / spec.path.stem
           if out is None else Path(out))
    eval_env = replace(trained.env, max_steps=spec.max_episode_steps, on_target=spec.on_target,
                       collision_system=spec.collision_system)
    meta = {"checkpoint": str(checkpoint), "strategy": name,
            "iteration": ckpt.get("iteration"), "benchmark": spec.describe(),
            "trained_env": asdict(trained.env), "protocol": _protocol(eval_env),
            "greedy": greedy, "temperature": temperature, "shield": shield, "eval_seed": seed,
            "padded": pad}
    write_outputs(out, rows, summary, meta, published=published)
    return {**meta, "summary": summary, "rows": rows, "out": str(out)}


def _protocol(env: EnvConfig) -> dict:
    return {"max_episode_steps": env.max_steps, "on_target": env.on_target,
            "collision_system": env.collision_system, "obs_radius": env.obs_radius,
            "observation": env.observation}


def main(c: dict, load) -> float:
    """The ``benchmark=PATH`` branch of ``python -m ucmar.evaluate`` (``c``: its resolved
    config as a dict; ``load``: its checkpoint loader, see :func:`evaluate_benchmark`).
    Prints the summary table; exits 2 on a bad file or checkpoint."""
    from ucmar.config import ConfigError
    from ucmar.training.checkpoint import CheckpointError

    try:
        s = evaluate_benchmark(c["checkpoint"], c["benchmark"], load,
                               agents=c.get("benchmark_agents"), maps=c.get("benchmark_maps"),
                               references=c.get("references", False),
                               num_envs=c["eval"]["num_envs"], greedy=c["eval"]["greedy"],
                               seed=c["eval"]["seed"], out=c.get("out"),
                               pad=bool(c.get("benchmark_pad", False)),
                               temperature=c["eval"]["temperature"],
                               published=c.get("benchmark_published"),
                               shield=c["eval"]["shield"])
    except (BenchmarkFileError, ConfigError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    b = s["benchmark"]
    print(f"\n{s['strategy']} on {b['path']}: {len(b['map_names'])} maps x "
          f"{b['num_agents']} agents x {len(b['seeds'])} seeds; protocol {s['protocol']} "
          f"(mean [95% CI] over maps and seeds)")
    if b["ignored_keys"]:
        print(f"ignored environment keys: {b['ignored_keys']}")
    print(summary_table(s["summary"]))
    print(f"written to {s['out']}")
    first = next(iter(s["summary"][s["strategy"]].values()))
    return first["CSR"][0]
