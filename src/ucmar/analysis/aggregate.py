"""Aggregation over seeds (every analysis): the unit of replication is the training seed.
For each seed, the mean over its held-out episodes (all runs of that seed pooled, so a
run that two sweeps both wrote is not counted twice); then the mean of these per-seed
means and a two-sided 95% Student-t interval over seeds (:func:`ucmar.metrics.mean_and_interval`,
clipped to the metric's bounds). With one seed the interval is the mean alone, which the
tables flag with ``n=1``. Non-finite values are dropped before averaging; a seed with no
finite value is left out.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ucmar.analysis.runs import Run
from ucmar.metrics import METRICS, mean_and_interval, paired_difference
from ucmar.run_files import is_finite

finite = is_finite  # the one is-finite test (ucmar.run_files), under its analysis name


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


def paired_cells(seeds: dict, base: dict, metrics: Sequence[str],
                 sep: str = " | ") -> tuple[int, list[str]]:
    """Seed-paired differences of a policy against a baseline, ``{seed: {metric: value}}``
    each: the number of seeds both have, and per metric ``"+d [+lo, +hi]<sep>excludes-0"``
    (:func:`ucmar.metrics.paired_difference` over those seeds); ``(0, [])`` with none."""
    common = sorted(set(seeds) & set(base))
    if not common:
        return 0, []
    cells = []
    for metric in metrics:
        mean, low, high, excl = paired_difference(
            [seeds[k][metric] for k in common], [base[k][metric] for k in common])
        cells.append(f"{mean:+.3f} [{low:+.3f}, {high:+.3f}]{sep}{excl}")
    return len(common), cells
