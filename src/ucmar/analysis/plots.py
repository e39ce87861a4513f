"""The analyses' figures: radar charts. The matplotlib setup, :func:`save_figure` and the
training curves of one run live in :mod:`ucmar.figures` (re-exported here)."""

from __future__ import annotations

import math
from pathlib import Path

from ucmar.figures import plot_training_curves, plt, save_figure

__all__ = ["plot_training_curves", "plt", "radar", "radar_figure", "save_figure"]


def radar(ax, axis_labels, series: dict, styles: dict | None = None, title: str = "",
          fill_alpha: float = 0.08):
    """One radar chart on a polar ``ax``: ``series`` maps a legend label to one value in
    ``[0, 1]`` per axis (NaN drawn at the centre), larger = better (see
    :func:`ucmar.analysis.radar.radar_scores`)."""
    import numpy as np

    n = len(axis_labels)
    angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False).tolist()
    closed = angles + angles[:1]
    styles = styles or {}
    for label, values in series.items():
        vals = [v if isinstance(v, float) and math.isfinite(v) else 0.0 for v in values]
        st = dict(styles.get(label, {}))
        color = st.pop("color", None)
        ls = st.pop("ls", "-")
        marker = st.pop("marker", "o")
        line, = ax.plot(closed, vals + vals[:1], ls=ls, marker=marker, color=color, lw=1.8,
                        ms=4, label=label)
        ax.fill(closed, vals + vals[:1], color=line.get_color(), alpha=fill_alpha)
    ax.set_xticks(angles)
    ax.set_xticklabels(axis_labels, fontsize=7)
    ax.tick_params(axis="x", pad=10)
    for text, angle in zip(ax.get_xticklabels(), angles):  # keep labels off the circle
        c = np.cos(angle)
        text.set_horizontalalignment("left" if c > 0.1 else "right" if c < -0.1 else "center")
    ax.set_ylim(0.0, 1.05)
    ax.set_yticks([0.25, 0.5, 0.75, 1.0])
    ax.set_yticklabels([])
    ax.grid(alpha=0.4)
    if title:
        ax.set_title(title, fontsize=9, pad=18)
    return ax


def radar_figure(panels: list[dict], out_png: str | Path, suptitle: str = "",
                 caption: str = "", ncols: int = 3) -> Path:
    """Radar charts, ``ncols`` to a row; each panel is ``dict(axis_labels=..., series=...,
    styles=..., title=...)``. Returns the PNG path."""
    import textwrap

    n = max(1, len(panels))
    cols = min(n, ncols)
    rows = math.ceil(n / cols)
    width = max(4.8 * cols, 7.0)
    fig = plt.figure(figsize=(width, 6.0 * rows + 0.6))
    chars = int(width * 13)
    for j, panel in enumerate(panels):
        ax = fig.add_subplot(rows, cols, j + 1, projection="polar")
        radar(ax, panel["axis_labels"], panel["series"], panel.get("styles"),
              "\n".join(textwrap.wrap(panel.get("title", ""), 48)))
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=7, frameon=False)
    if suptitle:
        fig.suptitle("\n".join(textwrap.wrap(suptitle, chars)), fontsize=10)
    if caption:
        fig.text(0.5, 0.01, "\n".join(textwrap.wrap(caption, int(chars * 1.3))), ha="center",
                 va="bottom", fontsize=7)
    fig.tight_layout(rect=(0, 0.06 / rows, 1, 1 - 0.07 / rows))
    out_png = Path(out_png)
    return save_figure(fig, out_png)
