"""The seed-paired difference cells shared by ``benchmark_comparison.py`` and
``run_comparison.py``: ``{seed: {metric: value}}`` of a policy against a baseline's."""

from __future__ import annotations

from ucmar.metrics import paired_difference


def paired_cells(seeds: dict, base: dict, metrics, sep: str = " | ") -> tuple[int, list[str]]:
    """The number of seeds both have, and per metric ``"+d [+lo, +hi]<sep>excludes-0"``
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
