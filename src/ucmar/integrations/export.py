"""A standalone ``policy.pt2``: the decentralised actor as a ``torch.export`` program.

``policy.pt`` (:func:`ucmar.integrations.run_outputs.export_actor`) is a pickled actor and
needs ucmar, torchrl and tensordict to load. ``policy.pt2`` needs torch alone::

    import torch
    policy = torch.export.load("policy.pt2").module()
    action, gate = policy(observation, position, active)

Signature (``B`` teams, ``N`` agents, ``S = 2R + 1``, ``C`` = 3 for ``env.observation=pogema``
or 7 for ``guided``; see docs/deployment.md):

=============  =======  ==============  ================================================
input          dtype    shape           meaning
=============  =======  ==============  ================================================
observation    float32  (B, N, C, S, S)  obstacles, agents, goal (POGEMA's local view),
                                        then the 4 guidance channels if guided
position       int64    (B, N, 2)        (row, col) of every agent, any common origin
active         bool     (B, N)           the agent acts this step (False: padding)
=============  =======  ==============  ================================================

outputs: ``action`` int64 ``(B, N)``, the greedy action (the policy's mode; 0 = wait for
inactive agents), and ``gate`` float32 ``(B, N)``, the hard gate ``g`` of Eq. 21 (1 where
the agent fuses its neighbours' message, 0 for inactive agents).

This is execution mode (paper Section 5.8): the student gate is thresholded (Eq. 21-22);
random gates (``random`` strategy) still sample. ``B`` and ``N`` are dynamic, with
``N >= min_agents`` (:func:`min_agents`: ``max(top_k + 1, 3)`` for a top-k selector, so
that the number of neighbour slots does not depend on ``N``, and 3 otherwise). A smaller team pads
with inactive agents, which change nobody's action: inactive agents are never neighbours,
senders or counted as alive. Recurrent actors (``model.recurrent``) are refused
(:class:`ExportError`): their hidden state would be a fourth input and a third output,
which this signature does not have.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn

from ucmar import keys
from ucmar.execution import Execution

EXPORT_FILE = "policy.pt2"
META_FILE = "ucmar.json"  # metadata saved inside policy.pt2 (torch.export extra_files)
MAX_DIM = 1 << 16  # the upper bound of the dynamic batch and agent dims


class ExportError(ValueError):
    """The actor cannot be exported with the standalone signature."""


class ExecutionActor(nn.Module):
    """The actor's trunk and head on plain tensors: ``(observation, position, active) ->
    (action, gate)``, shapes in the module docstring. Greedy: ``action = argmax logits``."""

    def __init__(self, parts):
        super().__init__()
        self.trunk = parts.trunk
        self.head = parts.head

    def forward(self, observation: torch.Tensor, position: torch.Tensor,
                active: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        td = TensorDict({keys.OBSERVATION: observation, keys.POSITION: position,
                         keys.ACTIVE: active}, batch_size=observation.shape[:2])
        td = self.head(self.trunk(td))
        action = torch.where(active, td.get(keys.LOGITS).argmax(-1), 0)
        return action, td.get(keys.GATE).squeeze(-1)


def min_agents(parts) -> int:
    """The smallest ``N`` the exported program takes (see the module docstring)."""
    top_k = getattr(parts.selector, "top_k", None)
    return max(top_k + 1, 3) if top_k is not None else 3


def export_policy(parts, path: str | Path | None = None) -> torch.export.ExportedProgram:
    """Export the actor of ``parts`` (an :class:`~ucmar.modules.actor.ActorParts`) with
    ``torch.export``, in execution mode; saved to ``path`` when given.

    Raises:
        ExportError: a recurrent actor (its state is not part of the signature).
    """
    if parts.core is not None:
        raise ExportError(
            f"a recurrent actor (model.recurrent={parts.core.cell_type!r}) cannot be exported "
            "to policy.pt2: its hidden state is not an input of the standalone signature "
            "(observation, position, active); deploy policy.pt with ucmar instead")
    side = parts.encoder.obs_size
    n = min_agents(parts)
    example = (torch.zeros(2, n, parts.encoder.in_channels, side, side),
               torch.zeros(2, n, 2, dtype=torch.int64), torch.ones(2, n, dtype=torch.bool))
    batch = torch.export.Dim("batch", min=1, max=MAX_DIM)
    agents = torch.export.Dim("agents", min=n, max=MAX_DIM)
    dims = ({0: batch, 1: agents},) * 3
    module = ExecutionActor(parts)
    was_training = module.training
    module.eval()
    try:
        with Execution.of(parts, greedy=True).running():  # the gate hardened, no grad
            program = torch.export.export(module, example, dynamic_shapes=dims)
    finally:
        module.train(was_training)
    if path is not None:
        meta = {"format": "ucmar-policy-pt2/1", "min_agents": n, "obs_size": side,
                "in_channels": parts.encoder.in_channels,
                "inputs": ["observation", "position", "active"], "outputs": ["action", "gate"]}
        torch.export.save(program, str(path), extra_files={META_FILE: json.dumps(meta)})
    return program
