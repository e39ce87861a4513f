"""Reading back the CSV files a run writes (``metrics.csv``, ``eval_episodes.csv``)."""

from __future__ import annotations

import csv
import math
from pathlib import Path


def parse_cell(text: str | None) -> float | str:
    """A CSV cell as a float; empty or missing -> NaN; other text as it is."""
    if text is None or text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        return text


def read_csv_rows(path: str | Path) -> list[dict]:
    """Rows of a CSV, numbers as floats (empty -> NaN), other text as it is."""
    with open(path, newline="") as fh:
        return [{k: parse_cell(v) for k, v in row.items()} for row in csv.DictReader(fh)]
