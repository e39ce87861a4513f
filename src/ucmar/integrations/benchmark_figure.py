"""``benchmark.png``: CSR and ISR against the number of agents, one line per policy, as the
POGEMA benchmark's paper draws its MAPF results; optionally the published rows of one set
(:mod:`ucmar.integrations.published`), dashed."""

from __future__ import annotations

from pathlib import Path

from ucmar.figures import plt, save_figure
from ucmar.integrations.published import PUBLISHED, PUBLISHED_SETS, SOURCE

PANELS = (("CSR", "CSR (every agent on its goal)"), ("ISR", "ISR (share of agents on goal)"))


def check_published(published: str | None) -> str | None:
    """``published`` if it names a set of :data:`PUBLISHED` (or is None), else a
    ``ValueError`` naming it and the valid choices."""
    if published is not None and published not in PUBLISHED_SETS:
        raise ValueError(f"benchmark_published={published!r} is not valid; expected null or "
                         f"one of {PUBLISHED_SETS}")
    return published


def plot_benchmark(summary: dict, out_png: str | Path, *, published: str | None = None,
                   title: str = "") -> Path:
    """Draw ``summary`` (``{policy: {num_agents: {metric: (mean, low, high)}}}``, as
    :func:`ucmar.integrations.benchmark.summarize_rows` returns it) to ``out_png``: a
    panel per metric of :data:`PANELS`, each policy a solid line with its 95% interval
    shaded, and with ``published`` the published methods of that set dashed."""
    check_published(published)
    fig, axes = plt.subplots(1, len(PANELS), figsize=(5.2 * len(PANELS), 4.0), squeeze=False)
    for ax, (metric, label) in zip(axes[0], PANELS):
        for policy, by_n in summary.items():
            ns = sorted(int(n) for n, s in by_n.items() if metric in s)
            if not ns:
                continue
            stats = {int(n): s[metric] for n, s in by_n.items() if metric in s}
            mean = [stats[n][0] for n in ns]
            line, = ax.plot(ns, mean, marker="o", lw=2, label=policy)
            ax.fill_between(ns, [stats[n][1] for n in ns], [stats[n][2] for n in ns],
                            color=line.get_color(), alpha=0.15, lw=0)
        if published is not None:
            column = [m for m, _ in PANELS].index(metric)
            for method, by_n in PUBLISHED[published].items():
                ns = sorted(by_n)
                ax.plot(ns, [by_n[n][column] for n in ns], ls="--", lw=1.2, marker=".",
                        alpha=0.8, label=f"{method} (published)")
        ax.set_xlabel("agents")
        ax.set_ylabel(label)
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, loc="lower left")
    if published is not None:
        fig.text(0.5, 0.005, f"dashed: {SOURCE} ({published}); other instances than ours",
                 ha="center", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return save_figure(fig, out_png)
