"""Run directories: finding them (a folder holding ``results.json``), reading one
(:class:`Run`), grouping them."""

from __future__ import annotations

import glob
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ucmar import run_files
from ucmar.analysis.methods import method_id
from ucmar.config import env_name
from ucmar.csv_rows import read_csv_rows

# the run directory's file names, from their one home
RESULTS_JSON = run_files.RESULTS_JSON
EVAL_CSV = run_files.EVAL_EPISODES_CSV
METRICS_CSV = run_files.METRICS_CSV
EVAL_SUMMARY = run_files.EVAL_SUMMARY_JSON
FAMILIES = ("random", "mazes", "warehouse")


@dataclass
class Run:
    """One run directory (it holds ``results.json``)."""

    path: Path
    config: dict
    results: dict
    _cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def load(cls, path: str | Path) -> Run:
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
        return env_name(self.env)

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
