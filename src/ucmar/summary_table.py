"""The one summary table that ``ucmar.run`` and ``ucmar.evaluate`` print after evaluating."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ucmar.metrics import TASK_METRICS

# the metrics of the table, in this order
SUMMARY_METRICS = (*TASK_METRICS, "gate_rate", "messages_per_agent_step")


def print_summary_table(title: str, table: Mapping[str, Mapping[str, Any]],
                        footer: str | None = None) -> None:
    """``title``, then one line per policy: ``metric=mean [low, high]`` for each of
    :data:`SUMMARY_METRICS` it has (``table``: ``{policy: {metric: (mean, low, high)}}``; a
    ``None``, i.e. a NaN read back from JSON, prints as ``nan``)."""
    print(f"\n{title}")
    for policy, summary in table.items():
        cells = [f"{n}={_num(summary[n][0])} [{_num(summary[n][1])}, {_num(summary[n][2])}]"
                 for n in SUMMARY_METRICS if n in summary]
        print(f"  {policy:>15}: " + "  ".join(cells))
    if footer:
        print(footer)


def _num(x) -> str:
    return "nan" if x is None else f"{x:.3f}"
