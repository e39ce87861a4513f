"""Behaviour cloning of an expert's actions as a TorchRL loss (``algo.imitation``; beyond the
paper): the loss that :func:`ucmar.training.imitation.clone` minimises before PPO.

``L = CE(pi(. | o), a*) + beta_v L_critic [+ beta_g L_gate] [+ beta_c L_comm]``, each term a
mean over the active agent-steps of a minibatch of demonstrations (env steps ``(M, N)``):

- ``loss_bc``: the cross-entropy of the policy against the expert's action ``a*`` (over the
  agent-steps :data:`~ucmar.keys.CLONED` marks, where a minibatch holds it: label hygiene,
  :mod:`ucmar.training.labels`), each agent-step's term weighed by ``(1 - pi(a*))^gamma``
  with ``focal_gamma = gamma > 0`` (the focal loss, Lin et al. 2017); with
  message dropout (``message_dropout = p``) taken on ``pi_obs = pi(z_obs)`` (Eq. 24) for a
  share ``p`` of the agent-steps and on ``pi_full = pi(Fuse(z_obs, Msg))`` (Eq. 25) for the
  others (:func:`~ucmar.losses.imitation_gate.dropout_logits`).
- ``loss_critic``: ``beta_v`` times the quantile Huber loss of Eq. 37 of the critic's
  quantiles against the demonstrations' discounted returns, the term PPO's
  :meth:`UcmarLoss.loss_critic <ucmar.losses.UcmarLoss.loss_critic>` takes against the
  lambda-returns (one implementation, :func:`~ucmar.losses.quantile.quantile_critic_loss`),
  so that PPO does not start from a critic that knows nothing of the cloned policy.
- ``loss_gate`` (with ``gate_score``): ``beta_g`` times the student gate's class-balanced
  BCE (Eq. 31, :func:`~ucmar.losses.teacher.gate_loss`) against the imitation targets of
  :func:`~ucmar.losses.imitation_gate.imitation_gate_targets`.
- ``loss_comm`` (with ``beta_c > 0``): ``beta_c`` times Eq. 38's ``mean(g_hat)``
  (:func:`~ucmar.losses.teacher.communication_cost`, PPO's term), on the cross-entropy of
  the policy as it acts: the message enters gated, ``Fuse(z_obs, w Msg)`` with the student
  gate's straight-through weight ``w = g + g_hat - sg(g_hat)`` (Eq. 22), so the
  cross-entropy's gradient reaches ``g_hat`` and the gate learns, with the expert's action,
  where the message lowers the cross-entropy by more than the cost (beyond the paper: a
  gate trained end to end under imitation, at the threshold it executes with).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType
from torchrl.objectives import LossModule

from ucmar import keys
from ucmar.config import AlgoConfig, ImitationConfig
from ucmar.losses.imitation_gate import (
    SCORES,
    dropout_logits,
    gate_score,
    imitation_gate_targets,
)
from ucmar.losses.objective import UcmarLoss
from ucmar.losses.quantile import quantile_critic_loss
from ucmar.losses.teacher import communication_cost, gate_loss
from ucmar.masking import active_mask, masked_mean


class CloningLoss(LossModule):
    """Behaviour cloning (cross-entropy on the expert's actions), the quantile critic on the
    demonstrations' returns and, optionally, the student gate's imitation targets.

    Returns a TensorDict of scalars: the terms to sum (:meth:`total`), each already weighted,
    ``loss_gate`` (with ``gate_score``), ``loss_bc``, ``loss_critic`` (with a critic), and
    detached diagnostics, each over the active agent-steps: ``accuracy`` (the share whose
    most likely action is the expert's), ``critic_error`` (the unweighted Eq. 37 term) and,
    when the loss reads the message apart (``message_dropout > 0`` or ``gate_score``),
    ``cross_entropy_full`` / ``cross_entropy_obs`` (the cross-entropy of ``pi_full`` and
    ``pi_obs``), and with ``gate_score`` ``gate_error`` (the unweighted BCE),
    ``gate_target_rate`` and ``gate_rate`` (the share of hard gates open at the training
    threshold); with ``focal_gamma > 0`` ``cross_entropy`` (the plain one, unweighed);
    with ``beta_c > 0`` ``loss_comm`` and ``gate_rate`` (of the hard gates the
    actor used).

    The actor runs as it collects, not as it executes: :attr:`deterministic_sampling_mode`
    is ``RANDOM`` (TorchRL's collectors' type), so a gate with ``hard=None`` is in its
    training mode and a stochastic gate draws (see :mod:`ucmar.modules.gates`), as PPO's
    collection will run the cloned policy. Only the actor's modules before its distribution
    run (:meth:`~tensordict.nn.ProbabilisticTensorDictSequential.get_dist_params`): nothing
    is sampled.

    Keys (``set_keys``): ``expert_action`` ``(M, N)``, ``active`` ``(M, N)`` (all agents
    when absent), ``logits`` (what the actor writes), ``z_obs``, ``message``,
    ``neighbour_mask`` (the message path's), ``quantiles`` (the critic's) and
    ``value_target`` ``(M, N, 1)`` (the returns).

    Args:
        actor_network: the actor, a :class:`~torchrl.modules.ProbabilisticActor` writing
            ``logits`` (ucmar's: ``Policy.actor``).
        critic_network: the critic on the actor's output (``Policy.critic``), or None: no
            critic term (``algo.imitation.critic=false``).
        kappa: quantile Huber threshold (Eq. 37).
        beta_v: the critic term's weight; ``beta_g``: the gate term's.
        message_dropout: the share of agent-steps cloned on ``pi_obs``.
        focal_gamma: ``gamma`` of the focal loss (0: the plain cross-entropy).
        beta_c: the weight of Eq. 38's ``mean(g_hat)`` (``loss_comm``); > 0 only on the
            gated cross-entropy (``message_dropout=0``, ``gate_score=None``), where the
            cross-entropy trains the gate. A loss built with ``beta_c > 0`` keeps its
            ``loss_comm`` term and may have :attr:`beta_c` changed between minibatches (0
            included: the warm-up of ``algo.imitation.beta_c_start``).
        gate_score: None (the gate is not trained), or one of
            :data:`~ucmar.losses.imitation_gate.SCORES`; ``gate_top`` and ``gate_margin``:
            see :func:`~ucmar.losses.imitation_gate.imitation_gate_targets`.
        head, fusion, gate: the actor's policy head (``logits(z)``), fusion (``fuse(z, m)``)
            and student gate (``prob(z)``, ``threshold``), needed when the loss reads the
            message apart (the gate with ``gate_score`` only). Kept out of the module tree:
            their parameters are the actor's.

    The defaults are :class:`~ucmar.config.AlgoConfig`'s and
    :class:`~ucmar.config.ImitationConfig`'s.
    """

    @dataclass
    class _AcceptedKeys:
        """Every tensordict key the loss reads; change any with ``set_keys(name=key)``."""

        expert_action: NestedKey = keys.EXPERT_ACTION
        active: NestedKey = keys.ACTIVE
        cloned: NestedKey = keys.CLONED  # absent: every active agent-step is cloned
        logits: NestedKey = keys.LOGITS
        z_obs: NestedKey = keys.Z_OBS
        message: NestedKey = keys.MESSAGE
        neighbour_mask: NestedKey = keys.NEIGHBOUR_MASK
        position: NestedKey = keys.POSITION  # read by the gate scores "conflict" and "near"
        quantiles: NestedKey = keys.QUANTILES
        value_target: NestedKey = keys.VALUE_TARGET
        gate_prob: NestedKey = keys.GATE_PROB
        gate: NestedKey = keys.GATE

    default_keys = _AcceptedKeys
    deterministic_sampling_mode = ExplorationType.RANDOM
    total = staticmethod(UcmarLoss.total)

    def __init__(self, actor_network: ProbabilisticTensorDictSequential,
                 critic_network: TensorDictModuleBase | None, *,
                 kappa: float = AlgoConfig.kappa, beta_v: float = AlgoConfig.beta_v,
                 beta_g: float = AlgoConfig.beta_g,
                 message_dropout: float = ImitationConfig.message_dropout,
                 gate_score: str | None = ImitationConfig.gate_score,
                 gate_top: float = ImitationConfig.gate_top,
                 gate_margin: float | None = ImitationConfig.gate_margin,
                 beta_c: float = ImitationConfig.beta_c,
                 focal_gamma: float = ImitationConfig.focal_gamma,
                 head=None, fusion=None, gate=None) -> None:
        super().__init__()
        if gate_score is not None and gate_score not in SCORES:
            raise ValueError(f"gate_score={gate_score!r} is not valid; expected None or one "
                             f"of {SCORES}")
        if not 0.0 <= message_dropout <= 1.0:
            raise ValueError(f"message_dropout must lie in [0, 1], got "
                             f"message_dropout={message_dropout!r}")
        self.reads_message = gate_score is not None or message_dropout > 0
        if not beta_c >= 0.0 or (beta_c > 0 and self.reads_message):
            raise ValueError(f"beta_c must be 0, or > 0 with message_dropout=0 and "
                             f"gate_score=None (the cross-entropy then trains the gate), got "
                             f"beta_c={beta_c!r}")
        if self.reads_message and (head is None or fusion is None):
            raise ValueError("message_dropout > 0 or a gate_score needs head= and fusion=, "
                             "the actor's policy head and fusion")
        if gate_score is not None and gate is None:
            raise ValueError(f"gate_score={gate_score!r} needs gate=, the actor's student gate")
        self.actor_network = actor_network
        self.critic_network = critic_network
        self.kappa, self.beta_v, self.beta_g = kappa, beta_v, beta_g
        self.message_dropout, self.gate_score = message_dropout, gate_score
        if not focal_gamma >= 0.0:
            raise ValueError(f"focal_gamma must be >= 0, got focal_gamma={focal_gamma!r}")
        self.gate_top, self.gate_margin, self.beta_c = gate_top, gate_margin, beta_c
        self.costs_gate = beta_c > 0  # loss_comm is a term; its weight may change later
        self.focal_gamma = focal_gamma
        self._message_path = (head, fusion, gate)  # a tuple: not registered as submodules
        self.in_keys = list(vars(self._AcceptedKeys()).values())
        self.out_keys = ["loss_bc", "accuracy"]

    @property
    def functional(self) -> bool:
        return False

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """The terms on a minibatch of demonstrations ``(M,)`` of ``N`` agents (observations
        as floats); the actor and the critic write their outputs into ``tensordict``."""
        k = self.tensor_keys
        self.actor_network.get_dist_params(tensordict)  # z_obs, message, ..., logits
        expert = tensordict.get(k.expert_action)
        active = active_mask(tensordict, k.active, expert.shape)
        losses, diagnostics = {}, {}
        if self.reads_message:
            logits = self._message_terms(tensordict, expert, active, losses, diagnostics)
        else:
            logits = tensordict.get(k.logits).float()
            if self.costs_gate:
                losses["loss_comm"] = self.beta_c * communication_cost(
                    tensordict.get(k.gate_prob).squeeze(-1), active)
                diagnostics["gate_rate"] = masked_mean(
                    tensordict.get(k.gate).squeeze(-1).float(), active).detach()
        labelled = tensordict.get(k.cloned, active)  # label hygiene (ucmar.training.labels)
        if self.focal_gamma > 0:
            cross_entropy = F.cross_entropy(logits[labelled], expert[labelled],
                                            reduction="none")
            weight = (1.0 - torch.exp(-cross_entropy)) ** self.focal_gamma  # (1 - pi(a*))^g
            losses["loss_bc"] = (weight * cross_entropy).mean()
            diagnostics["cross_entropy"] = cross_entropy.mean().detach()
        else:  # the fused mean, so the plain loss's numbers stay those of before the option
            losses["loss_bc"] = F.cross_entropy(logits[labelled], expert[labelled])
        if self.critic_network is not None:
            critic_error = masked_mean(
                quantile_critic_loss(self.critic_network, tensordict, kappa=self.kappa,
                                     quantiles_key=k.quantiles, target_key=k.value_target),
                active)
            losses["loss_critic"] = self.beta_v * critic_error
            diagnostics["critic_error"] = critic_error.detach()
        diagnostics["accuracy"] = (logits.argmax(-1) == expert)[labelled].float().mean()
        return TensorDict({**losses, **diagnostics}, batch_size=[])

    def _message_terms(self, tensordict: TensorDictBase, expert: torch.Tensor,
                       active: torch.Tensor, losses: dict, diagnostics: dict) -> torch.Tensor:
        """The terms that read the message apart; returns the logits of the cross-entropy.

        ``pi_obs = pi(z_obs)`` and ``pi_full = pi(Fuse(z_obs, Msg))`` (Eq. 24-25) from the
        actor's one pass; message dropout picks between them per agent-step; with a
        ``gate_score`` the student gate ``g_hat = G_phi(z_obs)`` is fitted to the targets of
        that score (adds ``loss_gate``)."""
        k = self.tensor_keys
        head, fusion, gate = self._message_path
        logits_of = head.logits if hasattr(head, "logits") else head
        fuse = fusion.fuse if hasattr(fusion, "fuse") else fusion
        z_obs, message = tensordict.get(k.z_obs), tensordict.get(k.message)
        logits_obs = logits_of(z_obs).float()
        logits_full = logits_of(fuse(z_obs, message)).float()
        logits = dropout_logits(logits_obs, logits_full, self.message_dropout)
        diagnostics["cross_entropy_full"] = F.cross_entropy(logits_full[active],
                                                            expert[active]).detach()
        diagnostics["cross_entropy_obs"] = F.cross_entropy(logits_obs[active],
                                                           expert[active]).detach()
        if self.gate_score is not None:
            neighbours = tensordict.get(k.neighbour_mask, None)
            informative = active if neighbours is None else active & neighbours.any(-1)
            score = gate_score(self.gate_score, logits_obs, logits_full, expert,
                               position=tensordict.get(k.position, None), active=active)
            target = imitation_gate_targets(score, informative, top=self.gate_top,
                                            margin=self.gate_margin)
            prob = gate.prob(z_obs).squeeze(-1)
            gate_error = gate_loss(prob, target, mask=active, class_balanced=True)
            losses["loss_gate"] = self.beta_g * gate_error
            diagnostics.update(
                gate_error=gate_error.detach(),
                gate_target_rate=masked_mean(target, active).detach(),
                gate_rate=masked_mean((prob > gate.threshold).float(), active))
        return logits
