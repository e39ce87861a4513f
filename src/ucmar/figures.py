"""Figures of one run, and the matplotlib setup every figure shares (Agg, no display).

The training pipeline draws ``figures/training_curves.png`` with
:func:`plot_training_curves`; the analyses (:mod:`ucmar.analysis.plots`) build on
:func:`save_figure` and ``plt`` from here, so that the pipeline never imports the
analyses.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

from ucmar.csv_rows import read_csv_rows
from ucmar.run_files import is_finite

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


def save_figure(fig, out_png: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` to ``out_png`` (folders made as needed) and close it."""
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi)
    plt.close(fig)
    return out_png


def plot_training_curves(csv_path: str | Path, out_png: str | Path, title: str = "") -> Path:
    """A grid of training curves (:data:`CURVES`) against frames from a run's
    ``metrics.csv``; metrics a run lacks are left out."""
    rows = read_csv_rows(csv_path)
    present = [(k, label) for k, label in CURVES if any(is_finite(r.get(k)) for r in rows)]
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
    return save_figure(fig, out_png)
