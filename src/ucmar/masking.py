"""The active mask and the means over it: the one home of both.

Finished agents stay in the tensors as padding (TorchRL keeps the agent dim fixed), so
every per-agent statistic and loss term is a mean over the agents that were active at that
step. :func:`active_mask` reads the mask, :func:`masked_mean` averages over it.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey


def active_mask(
    tensordict: TensorDictBase, key: NestedKey, batch_shape: torch.Size
) -> torch.Tensor:
    """The boolean ``(*B, N)`` active mask stored under ``key``, all-True when it is absent.

    A trailing singleton dim (``(*B, N, 1)``) is accepted and squeezed.
    """
    active = tensordict.get(key, None)
    if active is None:
        return torch.ones(batch_shape, dtype=torch.bool, device=tensordict.device)
    if active.dim() == len(batch_shape) + 1 and active.shape[-1] == 1:
        active = active.squeeze(-1)
    return active.to(torch.bool).expand(batch_shape)


def masked_mean(x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean of ``x`` over the True entries of ``mask``; 0 if there are none.

    ``mask`` broadcasts to ``x`` (e.g. ``(*B, N, 1)`` against ``(*B, N, 1)``, or ``(*B, N)``
    against ``(*B, N)``); ``None`` is the plain mean. Masked-out entries are selected away,
    not multiplied by 0, so a NaN in a finished agent's slot cannot leak into the mean.
    """
    if mask is None:
        return x.mean()
    mask = mask.to(torch.bool).expand_as(x)
    return torch.where(mask, x, torch.zeros_like(x)).sum() / mask.sum().clamp_min(1)
