"""The train-only teacher of the student gate (paper Eq. 24-31) and the regulariser Eq. 38.

Pure functions (:func:`top2_entropy`, :func:`gate_targets`, :func:`gate_loss`,
:func:`communication_cost`) and a tensordict module, :class:`TeacherGateLoss`, that reads
what the actor wrote and returns the two loss terms. The teacher is a part of the loss
(``UcmarLoss(..., teacher=...)``), not of the policy: it holds no parameters and nothing of
it is saved. The diagnostics built on it (:func:`ucmar.metrics.message_statistics`,
:func:`ucmar.metrics.gate_precision_recall`) are metrics.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from ucmar import keys
from ucmar.config import TEACHER_TARGETS as TARGETS
from ucmar.config import TeacherConfig
from ucmar.masking import active_mask, masked_mean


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


def message_kl(logits_obs: torch.Tensor, logits_full: torch.Tensor) -> torch.Tensor:
    """``KL(pi_full || pi_obs)`` in nats over the last dim: how far the message moves the
    whole action distribution (I2C's causal effect of a message, Ding et al. 2020)."""
    log_p_full = torch.log_softmax(logits_full, -1)
    return (log_p_full.exp() * (log_p_full - torch.log_softmax(logits_obs, -1))).sum(-1)


def entropy_reduction(logits_obs: torch.Tensor, logits_full: torch.Tensor) -> torch.Tensor:
    """``dH = H2(pi_obs) - H2(pi_fuse)`` (Eq. 27); positive when the message sharpens."""
    return top2_entropy(logits_obs) - top2_entropy(logits_full)


def policy_gain(
    logits_obs: torch.Tensor,
    logits_full: torch.Tensor,
    action: torch.Tensor,
    behaviour_log_prob: torch.Tensor,
    advantage: torch.Tensor,
) -> torch.Tensor:
    """What fusing the message gains the agent, estimated from one step (beyond the paper).

    ``gain = (pi_full(a) - pi_obs(a)) / pi_old(a) * A``: the importance-weighted one-sample
    estimate of ``sum_a (pi_full(a) - pi_obs(a)) A(s, a)``, the first-order policy
    improvement of acting on the message rather than without it, with ``a`` the action the
    behaviour policy ``pi_old`` took and ``A`` its advantage estimate (GAE). The two policies'
    probabilities sum to 1 each, so a baseline added to ``A`` changes nothing in expectation.

    Shapes: ``logits_* (*B, N, A)``, ``action`` and ``behaviour_log_prob`` ``(*B, N)``,
    ``advantage (*B, N, 1)``; returns ``(*B, N, 1)``, detached.
    """
    index = action.long().unsqueeze(-1)
    p_obs = torch.softmax(logits_obs.detach(), -1).gather(-1, index)
    p_full = torch.softmax(logits_full.detach(), -1).gather(-1, index)
    weight = (p_full - p_obs) / behaviour_log_prob.detach().unsqueeze(-1).exp()
    return weight * advantage.detach().reshape(weight.shape)


def _masked_quantile(values: torch.Tensor, mask: torch.Tensor, q: float) -> torch.Tensor:
    selected = values[mask]
    if selected.numel() == 0:
        return values.new_zeros(())
    return torch.quantile(selected, q)


# the targets thresholded at eps or at a percentile of their score
THRESHOLDED = ("binary", "magnitude", "kl", "advantage")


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
    gain: torch.Tensor | None = None,
) -> torch.Tensor:
    """Teacher targets ``y`` (Eq. 29/30 and the options), detached, same shape as ``dh``.

    - ``"binary"``: ``y = 1[dH > eps]`` (Eq. 29); with ``percentile`` (in ``[0, 100]``) the
      margin is instead the ``percentile``-th percentile of ``dH`` over the valid agents
      (``mask`` and ``has_neighbour``) of the batch (I2C-style).
    - ``"soft"``: ``y = sigmoid(dH / eta)`` (Eq. 30).
    - ``"action_flip"``: ``y = 1[argmax pi_obs != argmax pi_fuse]`` (DCC-style); needs
      ``logits_obs`` and ``logits_full`` with one more (action) dim than ``dh``.
    - ``"magnitude"`` (beyond the paper): ``y = 1[|dH| > eps]``, or with ``percentile`` above
      that percentile of ``|dH|``: the message moves the top-2 entropy either way, so a
      message that makes the policy less sure (``dH < 0``, e.g. a neighbour about to take
      the cell ahead) counts as one that matters.
    - ``"kl"`` (beyond the paper, I2C-style): ``y = 1[KL(pi_full || pi_obs) > eps]``, or
      above that percentile of the KL (:func:`message_kl`; needs ``logits_obs`` and
      ``logits_full``): the message matters where it moves the action distribution at all,
      sharper, blurrier or onto another action.
    - ``"advantage"`` (beyond the paper): ``y = 1[gain > eps]``, or above that percentile of
      the ``gain`` (same shape as ``dh``, :func:`policy_gain`): the message is useful where
      acting on it is estimated to raise the return, whatever it does to the entropy.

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
    if target in THRESHOLDED:
        if target == "advantage" and gain is None:
            raise ValueError("target='advantage' needs gain (see policy_gain)")
        if target == "kl" and (logits_obs is None or logits_full is None):
            raise ValueError("target='kl' needs logits_obs and logits_full")
        if target == "binary":
            score = dh
        elif target == "magnitude":
            score = dh.abs()
        elif target == "kl":
            score = message_kl(logits_obs.detach(), logits_full.detach()).reshape(dh.shape)
        else:
            score = gain.detach()
        threshold = eps if percentile is None else _masked_quantile(score, valid,
                                                                    percentile / 100.0)
        y = (score > threshold).to(dh.dtype)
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
    return masked_mean(loss, mask)


def communication_cost(gate_prob: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """``L_comm`` (Eq. 38): the mean soft gate ``g_hat`` over the agents where ``mask`` is True."""
    return masked_mean(gate_prob, mask)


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
        when absent), ``gate_prob`` ``(*B, N, 1)``, ``active`` ``(*B, N)`` (optional);
        for ``target="advantage"`` only, ``action`` and ``sample_log_prob`` ``(*B, N)`` (the
        behaviour policy's) and ``advantage`` ``(*B, N, 1)``.
        out (written into the input): ``logits_obs``, ``logits_full`` ``(*B, N, A)``,
        ``entropy_reduction``, ``gate_target`` ``(*B, N, 1)``.
        returns: TensorDict with scalars ``loss_gate``, ``loss_comm``,
        ``entropy_reduction``, ``gate_target``.

    Args:
        head: the policy head (a module with ``logits(z)``, e.g. :class:`PolicyHead`, or any
            callable ``z -> logits``).
        fusion: the fusion (a module with ``fuse(z, m)``, e.g. :class:`MessageFusion`, or any
            callable ``(z, m) -> z_fuse``).
        target, eps, eta, percentile: see :func:`gate_targets`; ``percentile`` is used by
            the thresholded targets only (``"binary"``, ``"magnitude"``, ``"kl"``,
            ``"advantage"``; as ``eta`` by ``"soft"`` only), so that the experiment default
            (``comm.teacher.percentile``) does not stand in the way of another target.
        class_balanced: see :func:`gate_loss`; binary targets (every target but ``"soft"``).

    The defaults are :class:`~ucmar.config.TeacherConfig`'s, the experiments' (binary at the
    75th percentile of the batch's ``dH``, class-balanced; docs/components.md); the paper's
    Eq. 29 is ``percentile=None, class_balanced=False`` (``1[dH > eps]``, ``eps = 0``).
    """

    def __init__(
        self,
        head: Callable[[torch.Tensor], torch.Tensor],
        fusion: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        target: str = TeacherConfig.target,
        eps: float = TeacherConfig.eps,
        eta: float = TeacherConfig.eta,
        percentile: float | None = TeacherConfig.percentile,
        class_balanced: bool = TeacherConfig.class_balanced,
        *,
        in_keys: Sequence[NestedKey] = (
            keys.Z_OBS,
            keys.MESSAGE,
            keys.NEIGHBOUR_MASK,
            keys.GATE_PROB,
            keys.ACTIVE,
            keys.ACTION,
            keys.SAMPLE_LOG_PROB,
            keys.ADVANTAGE,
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
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)
        # kept as plain callables, not submodules: their parameters belong to the actor
        self._head = head.logits if hasattr(head, "logits") else head
        self._fuse = fusion.fuse if hasattr(fusion, "fuse") else fusion
        self.target = target
        self.eps = eps
        self.eta = eta
        self.percentile = percentile if target in THRESHOLDED else None
        self.class_balanced = class_balanced and target != "soft"

    def _active(self, tensordict: TensorDictBase, lead: torch.Size) -> torch.Tensor:
        """Bool ``(*B, N, 1)``; ``lead`` is ``(*B, N)``."""
        return active_mask(tensordict, self.in_keys[4], lead).unsqueeze(-1)

    @property
    def needs_advantage(self) -> bool:
        """Whether the target reads the rollout's action, behaviour log-prob and advantage."""
        return self.target == "advantage"

    def gain(self, tensordict: TensorDictBase, logits_obs: torch.Tensor,
             logits_full: torch.Tensor) -> torch.Tensor | None:
        """:func:`policy_gain` from the tensordict's action, behaviour log-prob and
        advantage, for ``target="advantage"``; None for the other targets."""
        if not self.needs_advantage:
            return None
        action, log_prob, advantage = (tensordict.get(key) for key in self.in_keys[5:8])
        return policy_gain(logits_obs, logits_full, action, log_prob, advantage)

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
        gain = self.gain(tensordict, logits_obs, logits_full)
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
            gain=gain,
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
                "entropy_reduction": masked_mean(dh, informative).detach(),
                "gate_target": masked_mean(y, valid).detach(),
            },
            batch_size=[],
        )
