"""Neighbour selection by radius and top-k (paper Eq. 13-14), and agent-gather helpers."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from ucmar import keys
from ucmar.config import DISTANCES, SelectorConfig
from ucmar.masking import active_mask


def gather_agents(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """Gather per-agent features of other agents without materialising an ``N x N`` copy.

    Args:
        x: ``(*B, N, F)`` per-agent features.
        index: ``(*B, N, k)`` int64 agent indices in ``[0, N)``.

    Returns:
        ``(*B, N, k, F)`` with ``out[..., i, s, :] = x[..., index[..., i, s], :]``.
    """
    *batch, n, f = x.shape
    k = index.shape[-1]
    flat_x = x.reshape(-1, f)
    n_batch = flat_x.shape[0] // max(n, 1)
    offset = torch.arange(n_batch, device=index.device).mul_(n).view(n_batch, 1, 1)
    flat_index = index.reshape(n_batch, n, k) + offset
    # index_select (backward: index_add_) is faster on CPU than advanced indexing (6x for
    # 64 agents' 63 slots), traced programs included; unflatten lets torch.export prove
    # the shapes for any N
    out = flat_x.index_select(0, flat_index.reshape(-1)).unflatten(0, flat_index.shape)
    return out.reshape(*batch, n, k, f)


def pairwise_distance(position: torch.Tensor, distance: str) -> torch.Tensor:
    """Exact integer pairwise distances ``(*B, N, N)`` between integer grid positions ``(*B, N, 2)``.

    ``"euclidean"`` returns the *squared* Euclidean distance, which orders pairs as the
    Euclidean distance does and stays exact in int64. Computed per coordinate (no
    ``(*B, N, N, 2)`` intermediate).
    """
    if distance not in DISTANCES:
        raise ValueError(f"distance={distance!r} is not one of {DISTANCES}")
    position = position.long()
    rows, cols = position[..., 0], position[..., 1]
    d_row = (rows.unsqueeze(-1) - rows.unsqueeze(-2)).abs_()
    d_col = (cols.unsqueeze(-1) - cols.unsqueeze(-2)).abs_()
    if distance == "chebyshev":
        return torch.maximum(d_row, d_col, out=d_row)
    if distance == "manhattan":
        return d_row.add_(d_col)
    return d_row.mul_(d_row).add_(d_col.mul_(d_col))


def someone_within(position: torch.Tensor, active: torch.Tensor, distance: int,
                   metric: str) -> torch.Tensor:
    """``(*B, N)`` bool: another active agent stands within ``distance`` cells of each agent
    by ``metric`` (:func:`pairwise_distance`; positions ``(*B, N, 2)``, ``active``
    ``(*B, N)``)."""
    bound = distance * distance if metric == "euclidean" else distance  # squared there
    near = pairwise_distance(position, metric) <= bound  # (*B, N, N)
    near &= active.unsqueeze(-2)  # the other agent is active
    near &= ~torch.eye(near.shape[-1], dtype=torch.bool, device=near.device)
    return near.any(-1)


class NeighbourSelector(TensorDictModuleBase):
    """Picks each agent's communication neighbours by radius and top-k (Eq. 13-14).

    ``C_i = {j != i : j active, d(i, j) <= radius}`` (Eq. 13); ``N_i`` keeps the ``top_k``
    nearest of ``C_i`` (Eq. 14), ties broken by the lower agent index. Slots are ordered by
    distance, then index. An inactive receiver gets an all-False mask. Empty slots hold
    index 0, so gathers with the indices never go out of range; only the mask says which
    slots are real.

    Keys:
        in: ``position`` int64 ``(*B, N, 2)``, ``active`` bool ``(*B, N)`` (optional, all
        active when absent).
        out: ``neighbours`` int64 ``(*B, N, k)``, ``neighbour_mask`` bool ``(*B, N, k)``,
        with ``k = max(1, min(top_k, N - 1))`` (``k = max(1, N - 1)`` when ``top_k`` is None).

    Args:
        radius: communication radius ``R_comm`` in grid cells (inclusive); None means every
            active agent is a candidate.
        top_k: number of neighbours kept; None keeps every candidate.
        distance: ``"chebyshev"`` (default), ``"manhattan"`` or ``"euclidean"``.
    """

    def __init__(
        self,
        radius: float | None = None,
        top_k: int | None = None,
        distance: str = SelectorConfig.distance,
        *,
        in_keys: Sequence[NestedKey] = (keys.POSITION, keys.ACTIVE),
        out_keys: Sequence[NestedKey] = (keys.NEIGHBOURS, keys.NEIGHBOUR_MASK),
    ) -> None:
        super().__init__()
        if radius is not None and (isinstance(radius, bool) or not radius >= 0):
            raise ValueError(f"radius must be None or >= 0, got radius={radius!r}")
        if top_k is not None and (isinstance(top_k, bool) or int(top_k) != top_k or top_k < 1):
            raise ValueError(f"top_k must be None or an integer >= 1, got top_k={top_k!r}")
        if distance not in DISTANCES:
            raise ValueError(f"distance={distance!r} is not one of {DISTANCES}")
        self.radius = radius
        self.top_k = None if top_k is None else int(top_k)
        self.distance = distance
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)

    def num_slots(self, n_agents: int) -> int:
        """Number of neighbour slots ``k`` for ``n_agents`` agents. A traced ``N``
        (``torch.export`` with a dynamic agent dim) and a ``top_k`` give the fixed
        ``k = top_k``: the exported program takes ``N > top_k`` only
        (:func:`ucmar.integrations.export.min_agents`), so no symbolic ``min`` reaches the
        shapes that follow."""
        if self.top_k is not None and not isinstance(n_agents, int):
            torch._check(n_agents > self.top_k)
            return self.top_k
        k = n_agents - 1 if self.top_k is None else min(self.top_k, n_agents - 1)
        return max(k, 1)

    def select(
        self, position: torch.Tensor, active: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Tensor version of :meth:`forward`: ``(*B, N, 2)``, ``(*B, N)`` -> indices, mask."""
        n = position.shape[-2]
        if active is None:
            active = torch.ones(position.shape[:-1], dtype=torch.bool, device=position.device)
        dist = pairwise_distance(position, self.distance)  # (*B, N, N) int64
        eye = torch.eye(n, dtype=torch.bool, device=position.device)
        invalid = ~(active.unsqueeze(-1) & active.unsqueeze(-2)) | eye
        if self.radius is not None:
            bound = self.radius**2 if self.distance == "euclidean" else self.radius
            invalid |= dist > bound
        # one exact int64 sort key per pair: distance first, then index (unique, no ties)
        sort_key = dist.mul_(n).add_(torch.arange(n, device=position.device))
        invalid_key = torch.iinfo(torch.int64).max
        sort_key.masked_fill_(invalid, invalid_key)
        k = self.num_slots(n)
        best, neighbours = sort_key.topk(k, dim=-1, largest=False, sorted=True)
        mask = best != invalid_key
        return neighbours.masked_fill(~mask, 0), mask

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        position = tensordict.get(self.in_keys[0])
        active = active_mask(tensordict, self.in_keys[1], position.shape[:-1])
        neighbours, mask = self.select(position, active)
        tensordict.set(self.out_keys[0], neighbours)
        tensordict.set(self.out_keys[1], mask)
        return tensordict
