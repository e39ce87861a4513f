"""Runs the Python example of docs/components.md, so the documentation cannot drift, and
checks that it does what its comments say."""

import re
from pathlib import Path

import torch

from ucmar import keys

DOC = Path(__file__).resolve().parents[2] / "docs" / "components.md"


def python_blocks():
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_components_example_runs_and_does_what_it_says():
    blocks = python_blocks()
    assert blocks, f"no python block in {DOC}"
    for block in blocks:
        namespace = {"__name__": "components_example"}
        exec(compile(block, str(DOC), "exec"), namespace)
    td, executed, gate = namespace["td"], namespace["executed"], namespace["gate"]
    # 4 envs of 8 agents, 5 actions, K = 16 quantiles: the shapes its comments promise
    assert td[keys.LOGITS].shape == (4, 8, 5)
    assert td[keys.ACTION].shape == (4, 8) and ((0 <= td[keys.ACTION]) & (td[keys.ACTION] < 5)).all()
    assert td[keys.QUANTILES].shape == (4, 8, 16)
    assert ((0 < td[keys.GATE_PROB]) & (td[keys.GATE_PROB] < 1)).all()  # a sigmoid
    # the gate loss (Eq. 31) is a finite scalar that reached the gate's own parameters
    loss_gate = namespace["losses"]["loss_gate"]
    assert loss_gate.shape == () and torch.isfinite(loss_gate)
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in gate.parameters())
    assert any(p.grad.abs().sum() > 0 for p in gate.parameters())
    # execution: the hard gate (Eq. 21) is 0/1 and equals 1[p > tau_g] of the same input
    hard = executed[keys.GATE]
    assert set(hard.unique().tolist()) <= {0.0, 1.0}
    assert torch.equal(hard, (executed[keys.GATE_PROB] > 0.5).to(hard.dtype))
