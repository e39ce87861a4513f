"""The analyses' outputs: number formats, markdown tables and files, CSV files."""

from __future__ import annotations

import shlex
from collections.abc import Iterable, Sequence
from pathlib import Path

from ucmar import run_files
from ucmar.analysis.aggregate import Agg, finite
from ucmar.metrics import METRICS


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
    """``rows`` to ``path`` with :func:`ucmar.run_files.write_csv` (atomic; a NaN is
    ``nan``, a missing key an empty cell), its folder created; no rows: one column
    ``empty``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = list(dict.fromkeys(k for r in rows for k in r)) or ["empty"]
    run_files.write_csv(path, rows, columns)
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
    run_files.write_text(path, "\n".join(parts))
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
