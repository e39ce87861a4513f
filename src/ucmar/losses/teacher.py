"""The train-only teacher of the student gate (paper Eq. 24-31) and the regulariser Eq. 38.

Pure functions (:func:`top2_entropy`, :func:`gate_targets`, :func:`gate_loss`,
:func:`communication_cost`) and a tensordict module, :class:`TeacherGateLoss`, that reads
what the actor wrote and returns the two loss terms.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from ucmar import keys
from ucmar.config import TEACHER_TARGETS as TARGETS


def top2_entropy(logits: torch.Tensor) -> torch.Tensor:
    """Top-2 entropy ``H2(pi)`` in nats over the last dim (Eq. 28), shape ``logits.shape[:-1]``.

    The two largest probabilities renormalised to sum to 1 are the softmax of the two
    largest logits, so ``H2`` is the binary entropy of that softmax. Logits of ``-inf``
    (zero probabilities) are fine: ``0 log 0`` is taken as 0, in the forward and the
    backward pass. A tie of the top two gives ``ln 2``, a one-hot distribution 0.
    """
    top2 = logits.topk(2, dim=-1).values
    log_p = torch.log_softmax(top2, dim=-1)
    p = log_p.exp()
    safe_log_p = torch.where(p > 0, log_p, torch.zeros_like(log_p))
    return -(p * safe_log_p).sum(-1)


def entropy_reduction(logits_obs: torch.Tensor, logits_full: torch.Tensor) -> torch.Tensor:
    """``dH = H2(pi_obs) - H2(pi_fuse)`` (Eq. 27); positive when the message sharpens."""
    return top2_entropy(logits_obs) - top2_entropy(logits_full)


def _masked_quantile(values: torch.Tensor, mask: torch.Tensor, q: float) -> torch.Tensor:
    selected = values[mask]
    if selected.numel() == 0:
        return values.new_zeros(())
    return torch.quantile(selected, q)


def gate_targets(
    dh: torch.Tensor,
    has_neighbour: torch.Tensor | None = None,
    *,
    target: str = "binary",
    eps: float = 0.0,
    eta: float = 0.1,
    percentile: float | None = None,
    mask: torch.Tensor | None = None,
    logits_obs: torch.Tensor | None = None,
    logits_full: torch.Tensor | None = None,
) -> torch.Tensor:
    """Teacher targets ``y`` (Eq. 29/30 and the options), detached, same shape as ``dh``.

    - ``"binary"``: ``y = 1[dH > eps]`` (Eq. 29); with ``percentile`` (in ``[0, 100]``) the
      margin is instead the ``percentile``-th percentile of ``dH`` over the valid agents
      (``mask`` and ``has_neighbour``) of the batch (I2C-style).
    - ``"soft"``: ``y = sigmoid(dH / eta)`` (Eq. 30).
    - ``"action_flip"``: ``y = 1[argmax pi_obs != argmax pi_fuse]`` (DCC-style); needs
      ``logits_obs`` and ``logits_full`` with one more (action) dim than ``dh``.

    Agents without a neighbour get ``y = 0`` (nothing to gain from an empty message).
    """
    if target not in TARGETS:
        raise ValueError(f"target={target!r} is not one of {TARGETS}")
    dh = dh.detach()
    valid = (
        torch.ones_like(dh, dtype=torch.bool) if mask is None else mask.to(torch.bool).expand_as(dh)
    )
    if has_neighbour is not None:
        has_neighbour = has_neighbour.to(torch.bool).expand_as(dh)
        valid = valid & has_neighbour
    if target == "binary":
        threshold = eps if percentile is None else _masked_quantile(dh, valid, percentile / 100.0)
        y = (dh > threshold).to(dh.dtype)
    elif target == "soft":
        if eta <= 0:
            raise ValueError(f"eta must be > 0, got eta={eta!r}")
        y = torch.sigmoid(dh / eta)
    else:
        if logits_obs is None or logits_full is None:
            raise ValueError("target='action_flip' needs logits_obs and logits_full")
        flip = logits_obs.detach().argmax(-1) != logits_full.detach().argmax(-1)
        y = flip.reshape(dh.shape).to(dh.dtype)
    if has_neighbour is not None:
        y = y * has_neighbour.to(y.dtype)
    return y


def _masked_mean(values: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    if mask is None:
        return values.mean()
    weight = mask.to(values.dtype).expand_as(values)
    return (values * weight).sum() / weight.sum().clamp_min(1)


def gate_loss(
    gate_prob: torch.Tensor,
    target: torch.Tensor,
    *,
    kind: str = "bce",
    mask: torch.Tensor | None = None,
    class_balanced: bool = False,
) -> torch.Tensor:
    """``L_gate`` (Eq. 31): BCE (binary targets) or MSE (soft targets) of ``g_hat`` against
    ``y``, averaged over the agents where ``mask`` is True (all when None).

    With ``class_balanced`` each of the two classes of a binary target gets total weight 1/2
    among the masked agents (``w = M / (2 M_c)``, I2C-style), so rare positives still count.
    """
    target = target.detach().to(gate_prob.dtype)
    if kind == "bce":
        prob = gate_prob.clamp(1e-6, 1 - 1e-6)
        loss = -(target * prob.log() + (1 - target) * (1 - prob).log())
    elif kind == "mse":
        loss = (gate_prob - target).pow(2)
    else:
        raise ValueError(f"kind={kind!r} is not one of ('bce', 'mse')")
    if class_balanced:
        valid = torch.ones_like(target) if mask is None else mask.to(target.dtype).expand_as(target)
        positive = (target > 0.5).to(target.dtype)
        total = valid.sum()
        n_pos = (positive * valid).sum()
        n_neg = total - n_pos
        w_pos = total / (2 * n_pos.clamp_min(1))
        w_neg = total / (2 * n_neg.clamp_min(1))
        loss = loss * (positive * w_pos + (1 - positive) * w_neg)
    return _masked_mean(loss, mask)


def communication_cost(gate_prob: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """``L_comm`` (Eq. 38): the mean soft gate ``g_hat`` over the agents where ``mask`` is True."""
    return _masked_mean(gate_prob, mask)


class TeacherGateLoss(TensorDictModuleBase):
    """The teacher path and the gate losses, on a tensordict the actor has filled.

    Computes ``logits_obs = head(z_obs)`` (Eq. 24), ``z_full = Fuse(z_obs, Msg)`` ungated
    (Eq. 25), ``logits_full = head(z_full)`` (Eq. 26), ``dH`` (Eq. 27) and the targets
    ``y`` (Eq. 29/30 or the options of :func:`gate_targets`), all without gradient (they are
    targets), writes them into the input tensordict, and returns ``loss_gate`` (Eq. 31, BCE
    for binary targets, MSE for soft ones) and ``loss_comm`` (Eq. 38), each averaged over
    the active agents (and an optional extra ``mask``), plus detached statistics
    ``entropy_reduction`` (mean dH over active agents with a neighbour) and ``gate_target``
    (mean target).

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``message`` ``(*B, N, d_msg)`` (ungated Msg),
        ``neighbour_mask`` ``(*B, N, k)`` (optional: all agents count as having a neighbour
        when absent), ``gate_prob`` ``(*B, N, 1)``, ``active`` ``(*B, N)`` (optional).
        out (written into the input): ``logits_obs``, ``logits_full`` ``(*B, N, A)``,
        ``entropy_reduction``, ``gate_target`` ``(*B, N, 1)``.
        returns: TensorDict with scalars ``loss_gate``, ``loss_comm``,
        ``entropy_reduction``, ``gate_target``.

    Args:
        head: the policy head (a module with ``logits(z)``, e.g. :class:`PolicyHead`, or any
            callable ``z -> logits``).
        fusion: the fusion (a module with ``fuse(z, m)``, e.g. :class:`MessageFusion`, or any
            callable ``(z, m) -> z_fuse``).
        target, eps, eta, percentile: see :func:`gate_targets`.
        class_balanced: see :func:`gate_loss`.
    """

    def __init__(
        self,
        head: Callable[[torch.Tensor], torch.Tensor],
        fusion: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        target: str = "binary",
        eps: float = 0.0,
        eta: float = 0.1,
        percentile: float | None = None,
        class_balanced: bool = False,
        *,
        in_keys: Sequence[NestedKey] = (
            keys.Z_OBS,
            keys.MESSAGE,
            keys.NEIGHBOUR_MASK,
            keys.GATE_PROB,
            keys.ACTIVE,
        ),
        out_keys: Sequence[NestedKey] = (
            keys.LOGITS_OBS,
            keys.LOGITS_FULL,
            keys.ENTROPY_REDUCTION,
            keys.GATE_TARGET,
        ),
    ) -> None:
        super().__init__()
        if target not in TARGETS:
            raise ValueError(f"target={target!r} is not one of {TARGETS}")
        if percentile is not None and not 0 <= percentile <= 100:
            raise ValueError(f"percentile must lie in [0, 100], got percentile={percentile!r}")
        if percentile is not None and target != "binary":
            raise ValueError(f"percentile applies to target='binary' only, got target={target!r}")
        if class_balanced and target == "soft":
            raise ValueError("class_balanced needs binary targets, got target='soft'")
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        # kept as plain callables, not submodules: their parameters belong to the actor
        self._head = head.logits if hasattr(head, "logits") else head
        self._fuse = fusion.fuse if hasattr(fusion, "fuse") else fusion
        self.target = target
        self.eps = eps
        self.eta = eta
        self.percentile = percentile
        self.class_balanced = class_balanced

    def _active(self, tensordict: TensorDictBase, lead: torch.Size) -> torch.Tensor:
        active = tensordict.get(self.in_keys[4], None)
        if active is None:
            return torch.ones((*lead, 1), dtype=torch.bool, device=tensordict.device)
        active = active.to(torch.bool)
        return active if active.dim() == len(lead) + 1 else active.unsqueeze(-1)

    @torch.no_grad()
    def compute_targets(
        self, tensordict: TensorDictBase, mask: torch.Tensor | None = None
    ) -> TensorDictBase:
        """Write ``logits_obs``, ``logits_full``, ``entropy_reduction``, ``gate_target``."""
        z_obs = tensordict.get(self.in_keys[0]).detach()
        message = tensordict.get(self.in_keys[1]).detach()
        lead = z_obs.shape[:-1]
        neighbour_mask = tensordict.get(self.in_keys[2], None)
        has_neighbour = None if neighbour_mask is None else neighbour_mask.any(-1, keepdim=True)
        valid = self._active(tensordict, lead)
        if mask is not None:
            valid = valid & mask.reshape(valid.shape).to(torch.bool)
        logits_obs = self._head(z_obs)
        logits_full = self._head(self._fuse(z_obs, message))
        dh = entropy_reduction(logits_obs, logits_full).unsqueeze(-1)
        y = gate_targets(
            dh,
            has_neighbour,
            target=self.target,
            eps=self.eps,
            eta=self.eta,
            percentile=self.percentile,
            mask=valid,
            logits_obs=logits_obs,
            logits_full=logits_full,
        )
        for key, value in zip(self.out_keys, (logits_obs, logits_full, dh, y)):
            tensordict.set(key, value)
        return tensordict

    def forward(self, tensordict: TensorDictBase, mask: torch.Tensor | None = None) -> TensorDict:
        """Loss terms for the actor-filled ``tensordict``; ``mask`` ``(*B, N)`` or ``(*B, N, 1)``."""
        self.compute_targets(tensordict, mask)
        gate_prob = tensordict.get(self.in_keys[3])
        valid = self._active(tensordict, gate_prob.shape[:-1])
        if mask is not None:
            valid = valid & mask.reshape(valid.shape).to(torch.bool)
        y = tensordict.get(self.out_keys[3])
        kind = "mse" if self.target == "soft" else "bce"
        loss = gate_loss(gate_prob, y, kind=kind, mask=valid, class_balanced=self.class_balanced)
        neighbour_mask = tensordict.get(self.in_keys[2], None)
        informative = (
            valid if neighbour_mask is None else valid & neighbour_mask.any(-1, keepdim=True)
        )
        dh = tensordict.get(self.out_keys[2])
        return TensorDict(
            {
                "loss_gate": loss,
                "loss_comm": communication_cost(gate_prob, valid),
                "entropy_reduction": _masked_mean(dh, informative).detach(),
                "gate_target": _masked_mean(y, valid).detach(),
            },
            batch_size=[],
        )
