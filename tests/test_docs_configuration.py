"""docs/configuration.md states every default; these tests hold it to the dataclasses."""

import re
from dataclasses import asdict
from pathlib import Path

import pytest
import yaml

from ucmar.config import ExperimentConfig, env_preset

DOC = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"
SECTIONS = {"Top level": None, "`comm` (`CommConfig`)": "comm", "`model` (`ModelConfig`)": "model",
            "`algo` (`AlgoConfig`)": "algo", "`logger` (`LoggerConfig`)": "logger",
            "`eval` (`EvalConfig`)": "eval"}


def table_rows(heading: str) -> list[list[str]]:
    """The body rows of the first table after the ``## heading...`` line, as cells."""
    text = DOC.read_text()
    start = text.index(f"## {heading}")
    rows = []
    for line in text[start:].splitlines()[1:]:
        if line.startswith("## "):
            break
        if line.startswith("| `"):
            rows.append([c.strip() for c in line.strip("|").split("|")])
    assert rows, f"no table under {heading!r} in {DOC}"
    return rows


def cell_value(cell: str):
    """A documented value: ``null (derived)`` -> None, ``3e-4`` -> 0.0003, ``{}`` -> {}."""
    cell = re.sub(r"\s*\(.*\)$", "", cell.replace("`", "").strip())
    value = yaml.safe_load(cell)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def flat_defaults(section: str | None) -> dict:
    data = asdict(ExperimentConfig())
    if section is None:  # the top-level keys; the sections have tables of their own
        return {k: v for k, v in data.items() if not isinstance(v, dict)}
    data = data[section]
    out = {}
    for key, value in data.items():
        if isinstance(value, dict) and key != "map_options":
            out.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            out[key] = value
    return out


@pytest.mark.parametrize("heading", list(SECTIONS))
def test_documented_defaults_are_the_dataclass_defaults(heading):
    defaults = flat_defaults(SECTIONS[heading])
    documented = set()
    for key_cell, default_cell, *_ in table_rows(heading):
        keys = re.findall(r"`([\w.]+)`", key_cell)
        values = [default_cell] if len(keys) == 1 else default_cell.split(", ")
        for key, cell in zip(keys, values, strict=True):
            documented.add(key)
            if key == "run_dir":  # set by Hydra to its output folder
                continue
            assert cell_value(cell) == defaults[key], (heading, key, cell)
    assert documented == set(defaults), f"undocumented in {heading!r}: {set(defaults) - documented}"


def test_documented_env_presets_are_what_the_presets_compose_to():
    rows = table_rows("`env` (`EnvConfig`)")
    families = ("random", "mazes", "warehouse")
    presets = {f: asdict(env_preset(f)) for f in families}
    documented = set()
    for key_cell, *cells in rows:
        key = re.findall(r"`([\w.]+)`", key_cell)[0]
        documented.add(key)
        for family, cell in zip(families, cells[:3], strict=True):
            value = presets[family]
            for part in key.split("."):
                value = value[part]
            assert cell_value(cell) == value, (family, key, cell)
    assert documented == set(flat_defaults("env"))
