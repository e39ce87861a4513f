"""An MLP shared by all agents, as TorchRL's ``MultiAgentMLP(share_params=True)``, for any N."""

from __future__ import annotations

import torch
from torch import nn
from torchrl.modules import MultiAgentMLP


class SharedAgentMLP(nn.Module):
    """TorchRL's :class:`~torchrl.modules.MultiAgentMLP` (``share_params=True``,
    ``centralized=False``) that runs on any number of agents.

    ``MultiAgentMLP`` checks that the agent dim of its input equals the ``n_agents`` it was
    built with, while ucmar's team size changes between training and evaluation (a policy
    trained at N = 8 is evaluated at N = 32) and its parameters do not depend on N. With
    shared parameters and no centralisation every agent's output depends on its own input
    only, so the agents are folded into the batch: ``(*B, N, F)`` runs as ``(B*N, 1, F)``
    through a one-agent ``MultiAgentMLP``, which is the same function for every N.

    ``Linear(F, h) -> act -> ... -> Linear(h, out)`` with ``depth`` hidden layers of
    ``num_cells`` units (:class:`~torchrl.modules.MLP`); ``activate_last_layer`` adds ``act``
    after the last one.

    Args:
        n_inputs, n_outputs: per-agent feature sizes ``F`` and ``out``.
        depth, num_cells: hidden layers and their width.
        activation_class: the activation (ucmar uses ``nn.ELU``).
        activate_last_layer: apply the activation to the output too.
    """

    def __init__(self, n_inputs: int, n_outputs: int, *, depth: int, num_cells: int,
                 activation_class: type[nn.Module] = nn.ELU,
                 activate_last_layer: bool = False) -> None:
        super().__init__()
        self.n_outputs = n_outputs
        self.mlp = MultiAgentMLP(n_inputs, n_outputs, n_agents=1, centralized=False,
                                 share_params=True, depth=depth, num_cells=num_cells,
                                 activation_class=activation_class,
                                 activate_last_layer=activate_last_layer)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(*B, F)`` (any leading dims, agents among them) -> ``(*B, out)``."""
        lead = x.shape[:-1]
        return self.mlp(x.reshape(-1, 1, x.shape[-1])).reshape(*lead, self.n_outputs)
