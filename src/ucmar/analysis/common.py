"""What every analysis shares: finding run directories, naming methods, aggregating over
seeds, radar normalisation, and writing CSV / markdown / the command line.

Aggregation over seeds (every analysis): the unit of replication is the training seed.
For each seed, the mean over its held-out episodes (all runs of that seed pooled, so a
run that two sweeps both wrote is not counted twice); then the mean of these per-seed
means and a two-sided 95% Student-t interval over seeds (:func:`ucmar.metrics.mean_and_interval`,
clipped to the metric's bounds). With one seed the interval is the mean alone, which the
tables flag with ``n=1``. Non-finite values are dropped before averaging; a seed with no
finite value is left out.

Radar normalisation (:func:`radar_scores`): on every axis the methods shown are placed
between the worst (``RADAR_FLOOR``) and the best (1.0) among them, oriented by
``METRICS[m].higher_is_better``: ``score = floor + (1 - floor) * (v - worst) / (best -
worst)``, which for a lower-is-better metric is ``floor + (1 - floor) * (max - v) / (max -
min)``. A larger polygon is therefore better on every axis; the worst method sits on the
inner ring rather than at the centre, so its polygon stays visible; on a tie all methods
get 1.0; a missing value is drawn at the centre and listed in the markdown. The raw ranges
are written on the axis labels and the scores beside the raw means in the CSV.
"""

from __future__ import annotations

import argparse
import csv
import glob
import math
import shlex
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ucmar import run_files
from ucmar.metrics import METRICS, mean_and_interval
from ucmar.run_files import is_finite

# the run directory's file names, from their one home
RESULTS_JSON = run_files.RESULTS_JSON
EVAL_CSV = run_files.EVAL_EPISODES_CSV
METRICS_CSV = run_files.METRICS_CSV
EVAL_SUMMARY = run_files.EVAL_SUMMARY_JSON
FAMILIES = ("random", "mazes", "warehouse")
RADAR_METRICS = ("success_rate", "episode_success", "sum_of_costs", "makespan", "collisions")
RADAR_FLOOR = 0.15
CONF_DIR = Path(__file__).resolve().parent.parent / "conf"

STYLES = {  # the paper's colours where it names them (ours blue dashed, always orange, ...)
    "ucmar": dict(color="tab:blue", ls="--", marker="o"),
    "always": dict(color="tab:orange", ls="-", marker="s"),
    "none": dict(color="tab:green", ls="-", marker="*"),
    "random@0.25": dict(color="#b39ddb", ls="-", marker="v"),
    "random@0.5": dict(color="tab:purple", ls="-", marker="^"),
    "random@0.75": dict(color="#4a148c", ls="-", marker="<"),
    "nearest": dict(color="tab:pink", ls="-", marker="D"),
    "ic3net": dict(color="tab:red", ls="-", marker="P"),
    "tarmac": dict(color="tab:brown", ls="-", marker="X"),
}
METHOD_ORDER = ("ucmar", "always", "random@0.25", "random@0.5", "random@0.75", "nearest",
                "none", "ic3net", "tarmac")


# --------------------------------------------------------------------------- methods


def method_id(strategy: str, gate_p: float | None = None) -> str:
    """``random@<p>`` for the random gate (its rate matters), the strategy name otherwise."""
    if strategy == "random":
        return f"random@{float(0.5 if gate_p is None else gate_p):g}"
    return strategy


def parse_method(text: str) -> str:
    """Accept ``random@0.5``, ``random(0.5)``, ``random`` (= p 0.5) and plain names."""
    text = text.strip()
    if text.startswith("random"):
        rest = text[len("random"):].strip("@()= p")
        return method_id("random", float(rest) if rest else 0.5)
    return text


def method_label(method: str, mappo: bool = False) -> str:
    if method.startswith("random@"):
        return f"random (p={method.split('@', 1)[1]})"
    if method == "none":
        return "none (MAPPO)" if mappo else "none (no comm)"
    if method == "ucmar":
        return "ucmar (ours)"
    return method


def style(method: str) -> dict:
    return dict(STYLES.get(method, dict(color="gray", ls=":", marker=".")))


def order_methods(methods: Iterable[str]) -> list[str]:
    methods = list(dict.fromkeys(methods))
    rank = {m: i for i, m in enumerate(METHOD_ORDER)}
    return sorted(methods, key=lambda m: (rank.get(m, len(rank)), m))


# --------------------------------------------------------------------------- runs


def _num(v):
    if v is None:
        return math.nan
    try:
        return float(v) if v != "" else math.nan
    except ValueError:
        return v


def read_csv_rows(path: str | Path) -> list[dict]:
    """Rows of a CSV, numbers as floats (empty -> NaN), other text as it is."""
    with open(path, newline="") as fh:
        return [{k: _num(v) for k, v in row.items()} for row in csv.DictReader(fh)]


finite = is_finite  # the one is-finite test (ucmar.run_files), under its analysis name


def env_family(env: dict) -> str:
    """The family, with the map's name for the file family (``file:room-8x8``)."""
    family = env.get("family", "?")
    name = (env.get("map_options") or {}).get("map_name")
    return f"file:{name}" if family == "file" and name else family


@dataclass
class Run:
    """One run directory (it holds ``results.json``)."""

    path: Path
    config: dict
    results: dict
    _cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def load(cls, path: str | Path) -> Run:
        import json

        path = Path(path)
        with open(path / RESULTS_JSON) as fh:
            results = json.load(fh)
        config = {}
        if (path / "config.yaml").is_file():
            with open(path / "config.yaml") as fh:
                config = yaml.safe_load(fh) or {}
        config.setdefault("env", results.get("env", {}))
        config.setdefault("comm", {"name": results.get("strategy", "?")})
        config.setdefault("seed", results.get("seed", 0))
        return cls(path, config, results)

    @property
    def strategy(self) -> str:
        return self.config["comm"].get("name", self.results.get("strategy", "?"))

    @property
    def gate_p(self) -> float | None:
        return self.config["comm"].get("gate_p")

    @property
    def method(self) -> str:
        return method_id(self.strategy, self.gate_p)

    @property
    def env(self) -> dict:
        return self.config["env"]

    @property
    def family(self) -> str:
        return env_family(self.env)

    @property
    def seed(self) -> int:
        return int(self.config.get("seed", 0))

    @property
    def num_agents(self) -> int:
        return int(self.env.get("num_agents", 0))

    @property
    def checkpoint(self) -> Path:
        return self.path / "checkpoint.pt"

    def eval_rows(self, policy: str | None = None) -> list[dict]:
        """The held-out episodes of ``policy`` (default: the run's own strategy) from
        ``eval_episodes.csv``; [] when the file is missing."""
        if "eval" not in self._cache:
            f = self.path / EVAL_CSV
            self._cache["eval"] = read_csv_rows(f) if f.is_file() else []
        policy = self.strategy if policy is None else policy
        return [r for r in self._cache["eval"] if str(r.get("policy")) == policy]

    def training_rows(self) -> list[dict]:
        if "train" not in self._cache:
            f = self.path / METRICS_CSV
            self._cache["train"] = read_csv_rows(f) if f.is_file() else []
        return self._cache["train"]


def find_runs(specs: str | Sequence[str]) -> list[Run]:
    """Run directories under ``specs`` (folders searched recursively, glob patterns
    expanded, ``results.json`` files accepted), sorted by path, each once. Folders inside a
    run (``eval/`` written by :mod:`ucmar.evaluate`) hold no ``results.json`` and are
    never taken for runs."""
    specs = [specs] if isinstance(specs, str | Path) else list(specs)
    found: dict[Path, None] = {}
    for spec in specs:
        spec = str(spec)
        matches = glob.glob(spec, recursive=True) if glob.has_magic(spec) else [spec]
        for m in matches:
            p = Path(m)
            if p.is_file() and p.name == RESULTS_JSON:
                found[p.parent.resolve()] = None
            elif p.is_dir():
                for f in sorted(p.rglob(RESULTS_JSON)):
                    found[f.parent.resolve()] = None
    return [Run.load(p) for p in sorted(found)]


def order_families(families: Iterable[str]) -> list[str]:
    """The paper's families first (random, mazes, warehouse), then the others sorted."""
    fams = list(dict.fromkeys(families))
    rank = {f: i for i, f in enumerate(FAMILIES)}
    return sorted(fams, key=lambda f: (rank.get(f, len(rank)), f))


def group_runs(runs: Iterable[Run], key) -> dict:
    out: dict = {}
    for r in runs:
        out.setdefault(key(r), []).append(r)
    return out


# --------------------------------------------------------------------------- aggregation


@dataclass(frozen=True)
class Agg:
    """Mean of per-seed means and its 95% interval across seeds."""

    mean: float
    low: float
    high: float
    n_seeds: int
    episodes: int  # held-out episodes pooled over the seeds
    seeds: tuple = ()

    @property
    def episodes_per_seed(self) -> str:
        return _per_seed(self.episodes, self.n_seeds)


def _per_seed(episodes: int, n_seeds: int) -> str:
    if not n_seeds:
        return "0"
    per = episodes / n_seeds
    return f"{per:g}" if per == int(per) else f"~{per:.1f}"


NAN_AGG = Agg(math.nan, math.nan, math.nan, 0, 0)


def metric_bounds(metric: str) -> tuple[float, float]:
    return METRICS[metric].bounds if metric in METRICS else (-math.inf, math.inf)


def aggregate_seed_values(per_seed: dict, metric: str, episodes: int = 0,
                          confidence: float = 0.95) -> Agg:
    """:class:`Agg` over ``{seed: per-seed mean}`` (non-finite entries dropped)."""
    vals = {s: v for s, v in per_seed.items() if finite(v)}
    if not vals:
        return NAN_AGG
    mean, low, high = mean_and_interval(list(vals.values()), confidence, metric_bounds(metric))
    return Agg(mean, low, high, len(vals), episodes, tuple(sorted(vals)))


def seed_means(episodes_by_seed: dict, metric: str) -> tuple[dict, int]:
    """``({seed: mean of the finite per-episode values}, episodes used)`` from
    ``{seed: [row, ...]}``."""
    means, used = {}, 0
    for seed, rows in episodes_by_seed.items():
        xs = [r.get(metric) for r in rows]
        xs = [x for x in xs if finite(x)]
        if xs:
            means[seed] = sum(xs) / len(xs)
            used += len(xs)
    return means, used


def episodes_by_seed(runs: Iterable[Run], policy: str | None = None) -> dict:
    out: dict = {}
    for r in runs:
        out.setdefault(r.seed, []).extend(r.eval_rows(policy))
    return out


def aggregate_eval(runs: Sequence[Run], metrics: Sequence[str],
                   policy: str | None = None) -> dict[str, Agg]:
    """Per metric: per-seed means of the held-out episodes of ``runs`` (pooled per seed),
    then mean and 95% interval across seeds. Runs without ``eval_episodes.csv`` contribute
    their ``results.json`` mean as their seed's value."""
    by_seed = episodes_by_seed(runs, policy)
    out = {}
    for m in metrics:
        means, used = seed_means(by_seed, m)
        for r in runs:  # fall back to results.json where the CSV is missing
            if r.seed not in means and not r.eval_rows(policy):
                summ = r.results.get("eval", {}) if policy in (None, r.strategy) else \
                    r.results.get("references", {}).get(policy, {})
                v = summ.get(m, [math.nan])[0] if isinstance(summ.get(m), list) else math.nan
                if finite(v):
                    means[r.seed] = v
                    used += int(r.results.get("eval_episodes", 0))
        out[m] = aggregate_seed_values(means, m, used)
    return out


def aggregate_rows(rows_by_seed: dict, metrics: Sequence[str]) -> dict[str, Agg]:
    """As :func:`aggregate_eval`, from ``{seed: [episode row, ...]}`` directly."""
    out = {}
    for m in metrics:
        means, used = seed_means(rows_by_seed, m)
        out[m] = aggregate_seed_values(means, m, used)
    return out


# --------------------------------------------------------------------------- radar


def radar_scores(values: dict[str, dict[str, float]], metrics: Sequence[str],
                 floor: float = RADAR_FLOOR) -> dict[str, dict[str, float]]:
    """Axis positions in ``[floor, 1]`` (NaN where a value is missing), larger = better
    on every axis: see the module docstring."""
    out = {k: {} for k in values}
    for m in metrics:
        hib = METRICS[m].higher_is_better if m in METRICS else True
        vals = {k: v.get(m, math.nan) for k, v in values.items()}
        ok = {k: v for k, v in vals.items() if finite(v)}
        best = (max if hib else min)(ok.values()) if ok else math.nan
        worst = (min if hib else max)(ok.values()) if ok else math.nan
        for k, v in vals.items():
            if not finite(v):
                out[k][m] = math.nan
            elif v == best:  # also a tie: every method on the outer ring
                out[k][m] = 1.0
            elif v == worst:
                out[k][m] = floor
            else:
                out[k][m] = floor + (1.0 - floor) * (v - worst) / (best - worst)
    return out


def radar_axis_labels(values: dict[str, dict[str, float]], metrics: Sequence[str]) -> list[str]:
    """``"SR (higher better)\\nworst 0.12 -> best 0.80"`` per axis."""
    labels = []
    for m in metrics:
        meta = METRICS.get(m)
        name = meta.label if meta else m
        ok = [v.get(m) for v in values.values() if finite(v.get(m))]
        if ok and meta is not None:
            worst, best = (min(ok), max(ok)) if meta.higher_is_better else (max(ok), min(ok))
            labels.append(f"{name}\n{_short(worst)} -> {_short(best)}")
        else:
            labels.append(name)
    return labels


def _short(x: float) -> str:
    return f"{x:.3g}" if abs(x) < 1000 else f"{x:.0f}"


# --------------------------------------------------------------------------- output


def fmt(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}f}" if finite(x) else "n/a"


def fmt_agg(a: Agg, digits: int = 3) -> str:
    if not a.n_seeds:
        return "n/a"
    return f"{fmt(a.mean, digits)} [{fmt(a.low, digits)}, {fmt(a.high, digits)}]"


def metric_label(m: str) -> str:
    return METRICS[m].label if m in METRICS else m


def md_table(headers: Sequence[str], rows: Iterable[Sequence]) -> str:
    lines = ["| " + " | ".join(map(str, headers)) + " |",
             "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def write_csv(path: Path, rows: list[dict]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = list(dict.fromkeys(k for r in rows for k in r)) or ["empty"]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, restval="")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if isinstance(v, float) and not math.isfinite(v) else v)
                        for k, v in r.items()})
    return path


AGGREGATION_NOTE = (
    "Aggregation: for each training seed, the mean over its held-out episodes; then the "
    "mean of these per-seed means and a two-sided 95% Student-t interval across seeds "
    "(`ucmar.metrics.mean_and_interval`, clipped to the metric's bounds), written "
    "`mean [low, high]`. `n` is the number of seeds (with n=1 the interval is the mean "
    "alone); `ep/seed` the held-out episodes per seed.")


def write_markdown(path: Path, title: str, sections: Sequence[str], notes: Sequence[str],
                   argv: Sequence[str] | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    parts = [f"# {title}", ""]
    if argv is not None:
        parts += ["Made by:", "", "```bash", " ".join(shlex.quote(a) for a in argv), "```", ""]
    parts += [s.rstrip() + "\n" for s in sections]
    if notes:
        parts += ["## Notes", ""] + [f"- {n}" for n in dict.fromkeys(notes)] + [""]
    path.write_text("\n".join(parts))
    return path


def seeds_episodes_caption(aggs: Iterable[Agg]) -> str:
    """``"seeds: 3, episodes/seed: 32"`` over several aggregates (ranges when they differ)."""
    aggs = [a for a in aggs if a.n_seeds]
    if not aggs:
        return "no data"
    seeds = sorted({a.n_seeds for a in aggs})
    eps = sorted({a.episodes_per_seed for a in aggs})
    s = str(seeds[0]) if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
    return f"seeds: {s}, episodes/seed: {'/'.join(eps)}"


# --------------------------------------------------------------------------- command line


def csv_list(text: str) -> list[str]:
    return [t.strip() for t in str(text).split(",") if t.strip()]


def int_list(text: str) -> list[int]:
    return [int(t) for t in csv_list(text)]


def boolean(text: str) -> bool:
    t = str(text).strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"{text!r} is not a boolean (true/false)")


def make_parser(name: str, doc: str | None) -> argparse.ArgumentParser:
    """The options every analysis takes. Arguments are written ``key=value`` (as for the
    Hydra apps) or ``--key value``."""
    from ucmar.cli import ArgumentParser  # one-line errors

    p = ArgumentParser(
        prog=f"python -m ucmar.analysis.{name}",
        description=(doc or "").strip().splitlines()[0] if doc else None,
        epilog="Arguments may be given as key=value (runs=multirun/reduced out=figs) or as "
               "--key value. runs= may repeat; each is a folder (searched recursively for "
               "run directories, i.e. folders holding results.json) or a glob.")
    p.add_argument("--runs", action="append", required=True,
                   help="folder(s) or glob(s) holding run directories")
    p.add_argument("--out", default=f"docs/results/{name}", help="output folder")
    return p


def parse_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None):
    argv = list(sys.argv[1:] if argv is None else argv)
    converted = []
    for a in argv:
        key = a.split("=", 1)[0]
        if not a.startswith("-") and "=" in a and key.isidentifier():
            converted.append(f"--{a}")
        else:
            converted.append(a)
    return parser.parse_args(converted)


def command_line(name: str, argv: Sequence[str] | None) -> list[str]:
    argv = list(sys.argv[1:] if argv is None else argv)
    return ["python", "-m", f"ucmar.analysis.{name}", *argv]


def load_env_preset(family: str) -> dict:
    """``conf/env/<family>.yaml`` as a dict (the presets the runs were trained with)."""
    path = CONF_DIR / "env" / f"{family}.yaml"
    if not path.is_file():
        presets = sorted(p.stem for p in (CONF_DIR / "env").glob("*.yaml"))
        raise ValueError(f"no env preset {family!r}; expected one of {presets}")
    with open(path) as fh:
        return yaml.safe_load(fh)
