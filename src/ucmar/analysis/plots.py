"""Figures shared by the run and the analyses (matplotlib, Agg, no display)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

CURVES = (
    ("reward", "reward / agent-step"),
    ("success_rate", "success rate (train episodes)"),
    ("gate_rate", "gate rate"),
    ("entropy_reduction", "mean dH (teacher)"),
    ("value_uncertainty", "value uncertainty (z_K - z_1)"),
    ("loss_critic", "critic loss (weighted)"),
)


def read_csv(path: str | Path) -> list[dict]:
    with open(path, newline="") as fh:
        return [{k: _num(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def _num(v):
    try:
        return float(v) if v != "" else math.nan
    except ValueError:
        return v


def plot_training_curves(csv_path: str | Path, out_png: str | Path, title: str = "") -> Path:
    """A grid of training curves against frames; metrics a run lacks are left out."""
    rows = read_csv(csv_path)
    present = [(k, label) for k, label in CURVES if any(_finite(r.get(k)) for r in rows)]
    cols = 3
    nrows = max(1, math.ceil(len(present) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(4 * cols, 2.8 * nrows), squeeze=False)
    frames = [r["frames"] for r in rows]
    for ax, (key, label) in zip(axes.flat, present):
        ys = [r.get(key, math.nan) for r in rows]
        ax.plot(frames, ys, lw=1.5)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("frames")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(present):]:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def _finite(v) -> bool:
    return isinstance(v, float) and math.isfinite(v)
