"""Runs the Python example of docs/components.md, so the documentation cannot drift."""

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "components.md"


def python_blocks():
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_components_example_runs():
    blocks = python_blocks()
    assert blocks, f"no python block in {DOC}"
    for block in blocks:
        namespace = {"__name__": "components_example"}
        exec(compile(block, str(DOC), "exec"), namespace)
        assert "loss_gate" in namespace["losses"].keys()
