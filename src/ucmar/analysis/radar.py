"""Radar normalisation (:func:`radar_scores`): on every axis the methods shown are placed
between the worst (``RADAR_FLOOR``) and the best (1.0) among them, oriented by
``METRICS[m].higher_is_better``: ``score = floor + (1 - floor) * (v - worst) / (best -
worst)``, which for a lower-is-better metric is ``floor + (1 - floor) * (max - v) / (max -
min)``. A larger polygon is therefore better on every axis; the worst method sits on the
inner ring rather than at the centre, so its polygon stays visible; on a tie all methods
get 1.0; a missing value is drawn at the centre and listed in the markdown. The raw ranges
are written on the axis labels and the scores beside the raw means in the CSV.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ucmar.analysis.aggregate import finite
from ucmar.metrics import METRICS, TASK_METRICS

RADAR_METRICS = TASK_METRICS
RADAR_FLOOR = 0.15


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
