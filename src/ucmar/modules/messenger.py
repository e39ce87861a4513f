"""Message aggregation: ucmar's neighbour attention (Eq. 15-18) and the baselines' messengers.

All messengers write ``message`` ``(*B, N, d_msg)``, the incoming message ``Msg_i``, and
give an inactive receiver exactly 0. The gate is applied later, by the fusion (Eq. 20/22),
except for :class:`IC3NetAggregator`, whose sender mask is part of the aggregation.

``relative_position=c`` (beyond all three papers) embeds each sender's clipped offset
``clip(p_j - p_i, -c, c)`` in what it sends, with learned tables of the ``(2c + 1)^2``
offsets; the module-level helpers (:func:`offset_row`, :func:`pairwise_offset_row`,
:func:`offset_scores`, :func:`binned_offset_values`) are shared by the three messengers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn

from ucmar import keys
from ucmar.config import CommConfig, ModelConfig
from ucmar.masking import active_mask
from ucmar.modules.message_init import init_message_layers
from ucmar.modules.neighbours import gather_agents
from ucmar.modules.tracing import traced

DENSE_MAX_AGENTS = 256
"""Up to this many agents :meth:`AttentionMessenger.attend` works on ``(N, N)`` matrices:
measured faster on CPU than the per-agent gather up to N = 256, 2.9x slower at N = 1024
(``benchmarks/attention_paths.py``, docs/performance.md)."""


def masked_softmax(scores: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Softmax over the last dim restricted to ``mask``; a row with no True gives all 0.

    Masked scores are replaced by the dtype's lowest finite value (never ``-inf``, so a fully
    masked row is a finite uniform softmax), and the weights of masked entries are then set
    to 0 with ``where``: forward and backward stay finite, and empty rows get exact zeros.
    """
    filled = scores.masked_fill(~mask, torch.finfo(scores.dtype).min)
    return torch.where(mask, torch.softmax(filled, dim=-1), 0.0)


def check_offset_clip(relative_position: int | None) -> None:
    """Refuse an offset clip ``c`` that is not None or an integer >= 1 (``ValueError``)."""
    if relative_position is not None and (
        isinstance(relative_position, bool) or not isinstance(relative_position, int)
        or relative_position < 1
    ):
        raise ValueError("relative_position must be None or an integer >= 1, got "
                         f"relative_position={relative_position!r}")


def offset_table(c: int, dim: int) -> nn.Parameter:
    """A learned table of the ``(2c + 1)^2`` clipped offsets, ``(2c+1)^2 x dim``, drawn from
    ``N(0, 1/dim)`` (rows of norm about 1)."""
    return nn.Parameter(torch.randn((2 * c + 1) ** 2, dim) / math.sqrt(dim))


def offset_row(offset: torch.Tensor, c: int) -> torch.Tensor:
    """Row of an :func:`offset_table` for each offset ``p_j - p_i`` int64 ``(..., 2)``: int64
    ``(...)``, the clipped ``o = clip(p_j - p_i, -c, c)`` as
    ``(o_row + c) (2c + 1) + o_col + c``."""
    offset = offset.clamp(-c, c) + c  # in [0, 2c]
    return offset[..., 0] * (2 * c + 1) + offset[..., 1]


def pairwise_offset_row(position: torch.Tensor, c: int) -> torch.Tensor:
    """:func:`offset_row` of every pair: int64 ``(*B, N, N)``, entry ``[i, j]`` for sender
    ``j`` seen from receiver ``i``, from ``position`` int64 ``(*B, N, 2)``."""
    position = position.long()
    return offset_row(position.unsqueeze(-3) - position.unsqueeze(-2), c)


def offset_scores(query: torch.Tensor, rows: torch.Tensor, table: torch.Tensor) -> torch.Tensor:
    """``q_i . E^K[o_ij]`` ``(*B, N, m)`` for ``query`` ``(*B, N, d_k)`` and rows int64
    ``(*B, N, m)``: the scores of all offsets, one ``(N, (2c+1)^2)`` product, then each pair's."""
    return (query @ table.T).gather(-1, rows)


def binned_offset_values(
    weights: torch.Tensor, rows: torch.Tensor, table: torch.Tensor
) -> torch.Tensor:
    """``sum_j w_ij E^V[o_ij]`` ``(*B, N, d)`` for weights ``(*B, N, m)`` and rows int64
    ``(*B, N, m)``: the weights binned by offset (``scatter_add`` into ``(*B, N, (2c+1)^2)``)
    times the table ``E^V`` ``((2c+1)^2, d)``; no ``(N, m, d)`` tensor."""
    binned = weights.new_zeros((*weights.shape[:-1], table.shape[0]))
    return binned.scatter_add_(-1, rows, weights) @ table


class _Messenger(TensorDictModuleBase):
    def __init__(self, in_keys: Sequence[NestedKey], out_keys: Sequence[NestedKey]) -> None:
        super().__init__()
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)


class AttentionMessenger(_Messenger):
    """Scaled dot-product attention over the selected neighbours (Eq. 15-18).

    ``msg_i = W_msg z_i``, ``q_i = W_q z_i`` (Eq. 15); ``k_j = W_k msg_j``,
    ``v_j = W_v msg_j`` (Eq. 16); ``alpha_ij = softmax_{j in N_i}(q_i . k_j / sqrt(d_k))``
    (Eq. 17) over the valid slots only; ``Msg_i = sum_j alpha_ij v_j`` (Eq. 18). All four
    projections are bias-free, as in the equations. An agent with no valid slot gets exactly
    0, with finite gradients.

    With ``relative_position=c`` (beyond the paper, whose messages do not say where their
    sender stands) keys and values also carry the sender's offset from the receiver, as
    Shaw et al. (2018)'s relative position representations: with
    ``o_ij = clip(p_j - p_i, -c, c)`` per axis and two learned tables ``E^K``, ``E^V`` of
    ``(2c + 1)^2`` rows, ``k_ij = W_k msg_j + E^K[o_ij]`` and ``v_ij = W_v msg_j +
    E^V[o_ij]``, so ``alpha_ij`` and ``Msg_i`` can depend on where each neighbour is.
    The offset terms add no ``(k, d)`` tensor per agent: ``q_i . E^K[o]`` for all ``o`` is one
    ``(N, (2c+1)^2)`` product, and ``sum_j alpha_ij E^V[o_ij]`` is the weights binned by
    offset times ``E^V``.

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``neighbours`` int64 ``(*B, N, k)``,
        ``neighbour_mask`` bool ``(*B, N, k)``; with ``relative_position``, also
        ``position`` int64 ``(*B, N, 2)``.
        out: ``message`` ``(*B, N, d_msg)``.

    Args:
        d: size of ``z_obs``.
        d_msg: size of the draft message and of the value (default ``d``).
        d_k: size of queries and keys (default ``d``).
        init: ``"orthogonal"`` (``W_msg``, ``W_v`` orthogonal: the value path keeps the
            norm of ``z``) or ``"default"`` (PyTorch's), see :mod:`ucmar.modules.message_init`.
        relative_position: ``c``, the clip of the sender offsets embedded in keys and values
            (see above), or None (the paper's Eq. 16). The tables start at ``N(0, 1/d_k)``
            (keys) and ``N(0, 1/d_msg)`` (values): rows of norm about 1.
    """

    def __init__(
        self,
        d: int = ModelConfig.hidden,
        d_msg: int | None = None,
        d_k: int | None = None,
        init: str = CommConfig.message_init,
        relative_position: int | None = CommConfig.relative_position,
        *,
        in_keys: Sequence[NestedKey] = (
            keys.Z_OBS,
            keys.NEIGHBOURS,
            keys.NEIGHBOUR_MASK,
            keys.POSITION,
        ),
        out_keys: Sequence[NestedKey] = (keys.MESSAGE,),
    ) -> None:
        check_offset_clip(relative_position)
        super().__init__(list(in_keys)[: 3 if relative_position is None else 4], out_keys)
        d_msg = d_msg or d
        d_k = d_k or d
        self.d_k = d_k
        self.w_msg = nn.Linear(d, d_msg, bias=False)
        self.w_q = nn.Linear(d, d_k, bias=False)
        self.w_k = nn.Linear(d_msg, d_k, bias=False)
        self.w_v = nn.Linear(d_msg, d_msg, bias=False)
        init_message_layers((self.w_msg, self.w_v), init)
        self.relative_position = relative_position
        if relative_position is not None:
            self.offset_key = offset_table(relative_position, d_k)
            self.offset_value = offset_table(relative_position, d_msg)

    def offset_index(self, position: torch.Tensor, neighbours: torch.Tensor) -> torch.Tensor:
        """Row of ``E^K``/``E^V`` for each slot: int64 ``(*B, N, k)``, the offset
        ``o = clip(p_j - p_i, -c, c)`` of slot ``j`` (see :func:`offset_row`)."""
        position = position.long()
        sender = gather_agents(position, neighbours)  # (*B, N, k, 2)
        return offset_row(sender - position.unsqueeze(-2), self.relative_position)

    def attend(
        self,
        z_obs: torch.Tensor,
        neighbours: torch.Tensor,
        mask: torch.Tensor,
        position: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns ``Msg`` ``(*B, N, d_msg)`` and the weights ``alpha`` ``(*B, N, k)``.

        Two evaluations of the same equations, chosen by ``N`` for speed (the same numbers
        up to float rounding, tested): up to :data:`DENSE_MAX_AGENTS` agents the scores of
        all pairs come from one ``(N, N)`` matrix product and the messages from the
        weights scattered into an ``(N, N)`` matrix (small matrix products, much faster on
        CPU than gathering ``k`` keys and values per agent); above it, the per-agent gather
        (linear in ``N``). A traced program (``torch.export`` with a dynamic ``N``) holds
        one path for every ``N``, chosen by the slot count: the gather for a fixed ``k``
        (a top-k selector), the ``(N, N)`` path for ``k = N - 1`` (every agent a candidate:
        both quadratic then, and this one what eager execution runs up to
        :data:`DENSE_MAX_AGENTS`).
        """
        draft = self.w_msg(z_obs)
        query = self.w_q(z_obs)
        key, value = self.w_k(draft), self.w_v(draft)
        scale = 1.0 / math.sqrt(self.d_k)
        offset_score, offsets = 0.0, None  # q_i . E^K[o_ij], 0 without relative positions
        if self.relative_position is not None:
            if position is None:
                raise ValueError("relative_position needs the agents' positions")
            offsets = self.offset_index(position, neighbours)  # (*B, N, k)
            offset_score = offset_scores(query, offsets, self.offset_key)
        if traced():  # no guard on a traced N: a symbolic slot count is k = N - 1
            dense = not isinstance(neighbours.shape[-1], int)
        else:
            dense = z_obs.shape[-2] <= DENSE_MAX_AGENTS
        if dense:
            all_scores = query @ key.transpose(-1, -2)  # (*B, N, N)
            scores = all_scores.gather(-1, neighbours) + offset_score
            alpha = masked_softmax(scores * scale, mask)
            # scatter_add: a padding slot repeating a real neighbour's index adds its 0 weight
            weights = torch.zeros_like(all_scores).scatter_add_(-1, neighbours, alpha)
            message = weights @ value
        else:
            key_nb, value_nb = gather_agents(torch.cat([key, value], dim=-1), neighbours).split(
                [self.d_k, value.shape[-1]], dim=-1
            )  # (*B, N, k, d_k), (*B, N, k, d_msg)
            scores = (key_nb * query.unsqueeze(-2)).sum(-1) + offset_score
            alpha = masked_softmax(scores * scale, mask)
            message = (alpha.unsqueeze(-1) * value_nb).sum(-2)
        if offsets is not None:  # + sum_j alpha_ij E^V[o_ij]
            message = message + binned_offset_values(alpha, offsets, self.offset_value)
        return message, alpha

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        inputs = [tensordict.get(key) for key in self.in_keys]
        tensordict.set(self.out_keys[0], self.attend(*inputs)[0])
        return tensordict


class TarMACMessenger(_Messenger):
    """TarMAC's targeted multi-round attention (Das et al., 2019), the ``tarmac`` baseline.

    Round ``r`` (``r = 1..R``) from hidden states ``h`` (``h^1 = z_obs``): signature
    ``k_j = W_k^r h_j``, value ``v_j = W_v^r h_j``, query ``q_i = W_q^r h_i``; ``alpha_ij``
    is a softmax of ``q_i . k_j / sqrt(d_k)`` over the allowed senders ``j``: every active
    agent, the receiver itself included (or, with ``use_neighbours``, the receiver and its
    selected neighbours); ``c_i^r = sum_j alpha_ij v_j``. Between rounds the hidden state
    is updated, ``h <- h + tanh(W_u^r c^r)``; the output ``Msg_i`` is the last round's
    ``c_i^R``. Each round has its own parameters. Inactive receivers get exactly 0.
    ``init="orthogonal"`` (default) makes the value path (``W_v^r``, ``W_u^r``) orthogonal.

    With ``relative_position=c`` (beyond TarMAC's paper, whose messages carry no position;
    the extension of :class:`AttentionMessenger`, Shaw et al. 2018) every round's
    signatures and values also carry the sender's offset ``o_ij = clip(p_j - p_i, -c, c)``
    per axis, from per-round tables ``E^K_r`` ``((2c+1)^2, d_k)`` and ``E^V_r``
    ``((2c+1)^2, d_msg)``: ``alpha_ij = softmax_j(q_i . (k_j + E^K_r[o_ij]) / sqrt(d_k))``
    and ``c_i^r = sum_j alpha_ij (v_j + E^V_r[o_ij])``. The offset rows are one
    ``(*B, N, N)`` index (:func:`pairwise_offset_row`), the key term one ``(N, (2c+1)^2)``
    product and the value term the weights binned by offset times ``E^V_r``.

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``active`` bool ``(*B, N)`` (optional), with
        ``use_neighbours`` ``neighbours`` ``(*B, N, k)``, ``neighbour_mask`` ``(*B, N, k)``,
        and with ``relative_position`` ``position`` int64 ``(*B, N, 2)`` (the last in_key).
        out: ``message`` ``(*B, N, d_msg)``.

    Args:
        relative_position: ``c``, the clip of the sender offsets (see above), or None
            (TarMAC's paper). The tables start at ``N(0, 1/d_k)`` and ``N(0, 1/d_msg)``.
    """

    def __init__(
        self,
        d: int = ModelConfig.hidden,
        d_msg: int | None = None,
        d_k: int | None = None,
        rounds: int = CommConfig.rounds,
        use_neighbours: bool = False,
        init: str = CommConfig.message_init,
        relative_position: int | None = CommConfig.relative_position,
        *,
        in_keys: Sequence[NestedKey] = (
            keys.Z_OBS,
            keys.ACTIVE,
            keys.NEIGHBOURS,
            keys.NEIGHBOUR_MASK,
            keys.POSITION,
        ),
        out_keys: Sequence[NestedKey] = (keys.MESSAGE,),
    ) -> None:
        if rounds < 1:
            raise ValueError(f"rounds must be >= 1, got rounds={rounds!r}")
        check_offset_clip(relative_position)
        in_keys = list(in_keys)
        chosen = in_keys[:2] + (in_keys[2:4] if use_neighbours else [])
        super().__init__(chosen + (in_keys[4:5] if relative_position is not None else []),
                         out_keys)
        d_msg = d_msg or d
        d_k = d_k or d
        self.d_k = d_k
        self.rounds = rounds
        self.use_neighbours = use_neighbours
        self.w_q = nn.ModuleList(nn.Linear(d, d_k, bias=False) for _ in range(rounds))
        self.w_k = nn.ModuleList(nn.Linear(d, d_k, bias=False) for _ in range(rounds))
        self.w_v = nn.ModuleList(nn.Linear(d, d_msg, bias=False) for _ in range(rounds))
        self.w_u = nn.ModuleList(nn.Linear(d_msg, d, bias=False) for _ in range(rounds - 1))
        init_message_layers((*self.w_v, *self.w_u), init)  # the value path, as for attention
        self.relative_position = relative_position
        if relative_position is not None:
            self.offset_key = nn.ParameterList(
                offset_table(relative_position, d_k) for _ in range(rounds))
            self.offset_value = nn.ParameterList(
                offset_table(relative_position, d_msg) for _ in range(rounds))

    def allowed(
        self,
        active: torch.Tensor,
        neighbours: torch.Tensor | None = None,
        neighbour_mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Bool ``(*B, N, N)``: receiver ``i`` (row) may attend to sender ``j`` (column)."""
        n = active.shape[-1]
        allowed = active.unsqueeze(-1) & active.unsqueeze(-2)
        if neighbours is not None:
            eye = torch.eye(n, dtype=torch.bool, device=active.device)
            counts = torch.zeros(
                (*neighbours.shape[:-1], n), dtype=torch.long, device=active.device
            )
            linked = counts.scatter_add_(-1, neighbours, neighbour_mask.long()) > 0
            allowed = allowed & (linked | eye)
        return allowed

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        h = tensordict.get(self.in_keys[0])
        active = active_mask(tensordict, self.in_keys[1], h.shape[:-1])
        if self.use_neighbours:
            nbrs, nmask = tensordict.get(self.in_keys[2]), tensordict.get(self.in_keys[3])
            allowed = self.allowed(active, nbrs, nmask)
        else:
            allowed = self.allowed(active)
        offsets = None
        if self.relative_position is not None:  # (*B, N, N) rows of E^K_r / E^V_r
            offsets = pairwise_offset_row(tensordict.get(self.in_keys[-1]),
                                          self.relative_position)
        scale = 1.0 / math.sqrt(self.d_k)
        for r in range(self.rounds):
            query, key, value = self.w_q[r](h), self.w_k[r](h), self.w_v[r](h)
            scores = query @ key.transpose(-1, -2)  # (*B, N, N)
            if offsets is not None:  # + q_i . E^K_r[o_ij]
                scores = scores + offset_scores(query, offsets, self.offset_key[r])
            alpha = masked_softmax(scores * scale, allowed)
            message = alpha @ value  # (*B, N, d_msg)
            if offsets is not None:  # + sum_j alpha_ij E^V_r[o_ij]
                message = message + binned_offset_values(alpha, offsets, self.offset_value[r])
            if r < self.rounds - 1:
                h = h + torch.tanh(self.w_u[r](message))
        tensordict.set(self.out_keys[0], message)
        return tensordict


class IC3NetAggregator(_Messenger):
    """IC3Net's gated mean of the other agents' hidden states (Singh et al., 2019).

    ``Msg_i = C( g_i * sum_{j != i, j active} g_j h_j / max(N_alive - 1, 1) )`` where
    ``g`` is the hard IC3Net gate (sender mask for ``j``, receiver mask for ``i``),
    ``N_alive`` the number of active agents of the environment, ``h`` the agent state
    (``z_obs``, which is the recurrent state when the recurrent core is on), and ``C`` a
    bias-free linear map (IC3Net's communication matrix; ``project=False`` drops it).
    Linear in ``N``: the sum over senders is a total minus the receiver's own term.

    With ``relative_position=c`` (beyond IC3Net's paper, whose mean carries no position;
    the extension of :class:`AttentionMessenger`, Shaw et al. 2018) each sender's term
    also carries the embedding of its offset ``o_ij = clip(p_j - p_i, -c, c)`` per axis,
    from a learned table ``E^V`` ``((2c+1)^2, d_msg)``::

        Msg_i = C( g_i * sum_{j != i, active} g_j h_j / max(N_alive - 1, 1) )
                + g_i * sum_{j != i, active} g_j E^V[o_ij] / max(N_alive - 1, 1)

    The offset term is the ``(*B, N, N)`` mean weights binned by offset times ``E^V``
    (memory ``O(N^2)`` per environment, as TarMAC's).

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``gate`` ``(*B, N, 1)``, ``active`` bool ``(*B, N)``
        (optional), and with ``relative_position`` ``position`` int64 ``(*B, N, 2)``.
        out: ``message`` ``(*B, N, d_msg)``.

    Args:
        relative_position: ``c``, the clip of the sender offsets (see above), or None
            (IC3Net's paper). The table starts at ``N(0, 1/d_msg)``.
    """

    def __init__(
        self,
        d: int = ModelConfig.hidden,
        d_msg: int | None = None,
        project: bool = True,
        init: str = CommConfig.message_init,
        relative_position: int | None = CommConfig.relative_position,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS, keys.GATE, keys.ACTIVE, keys.POSITION),
        out_keys: Sequence[NestedKey] = (keys.MESSAGE,),
    ) -> None:
        check_offset_clip(relative_position)
        super().__init__(list(in_keys)[: 3 if relative_position is None else 4], out_keys)
        d_msg = d_msg or d
        if not project and d_msg != d:
            raise ValueError(f"project=False needs d_msg == d, got d_msg={d_msg}, d={d}")
        self.comm = nn.Linear(d, d_msg, bias=False) if project else nn.Identity()
        init_message_layers((self.comm,) if project else (), init)
        self.relative_position = relative_position
        if relative_position is not None:
            self.offset_value = offset_table(relative_position, d_msg)

    def aggregate(
        self,
        h: torch.Tensor,
        gate: torch.Tensor,
        active: torch.Tensor,
        position: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``h`` ``(*B, N, d)``, ``gate`` ``(*B, N, 1)``, ``active`` bool ``(*B, N)`` (and
        with ``relative_position``, ``position`` int64 ``(*B, N, 2)``) -> Msg."""
        on = gate * active.unsqueeze(-1).to(h.dtype)  # (*B, N, 1)
        sent = on * h
        others = sent.sum(-2, keepdim=True) - sent
        n_alive = active.sum(-1, keepdim=True).unsqueeze(-1).to(h.dtype)  # (*B, 1, 1)
        denominator = (n_alive - 1).clamp_min(1)
        message = self.comm(on * others / denominator)
        if self.relative_position is not None:
            if position is None:
                raise ValueError("relative_position needs the agents' positions")
            # w_ij = g_i g_j / max(N_alive - 1, 1) for j != i: the mean's weights (*B, N, N)
            eye = torch.eye(h.shape[-2], dtype=torch.bool, device=h.device)
            weights = torch.where(eye, 0.0, on * on.transpose(-1, -2) / denominator)
            rows = pairwise_offset_row(position, self.relative_position)
            message = message + binned_offset_values(weights, rows, self.offset_value)
        return message

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        h = tensordict.get(self.in_keys[0])
        gate = tensordict.get(self.in_keys[1])
        active = active_mask(tensordict, self.in_keys[2], h.shape[:-1])
        position = tensordict.get(self.in_keys[3]) if self.relative_position is not None else None
        tensordict.set(self.out_keys[0], self.aggregate(h, gate, active, position))
        return tensordict


class ZeroMessenger(_Messenger):
    """No communication (the ``none`` strategy): ``Msg = 0`` exactly.

    Keys:
        in: ``z_obs`` ``(*B, N, d)`` (for its shape).
        out: ``message`` ``(*B, N, d_msg)`` of zeros.
    """

    def __init__(
        self,
        d_msg: int = ModelConfig.message_dim,
        *,
        in_keys: Sequence[NestedKey] = (keys.Z_OBS,),
        out_keys: Sequence[NestedKey] = (keys.MESSAGE,),
    ) -> None:
        super().__init__(in_keys, out_keys)
        self.d_msg = d_msg

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z = tensordict.get(self.in_keys[0])
        tensordict.set(self.out_keys[0], z.new_zeros((*z.shape[:-1], self.d_msg)))
        return tensordict
