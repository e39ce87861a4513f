"""The full training objective (paper Eq. 36) as a TorchRL :class:`ClipPPOLoss`.

``L = L_actor + beta_v L_critic + beta_g L_gate + beta_c L_comm - beta_e H(pi)``

- ``L_actor``: MAPPO's clipped surrogate (shared parameters, per-agent advantages), computed
  by :class:`~torchrl.objectives.ClipPPOLoss` itself, with the PPO ratio over the joint
  stochastic decision of the agent: its action and, for IC3Net, its gate action
  (``log pi(a) + log pi_g(g)``).
- ``L_critic``: the quantile Huber loss (Eq. 37) of ``Q_wc`` against the lambda-returns
  (:meth:`UcmarLoss.loss_critic`, :func:`~ucmar.losses.quantile.quantile_critic_loss`).
- ``L_gate``, ``L_comm``: the teacher's gate loss (Eq. 31) and the mean soft gate (Eq. 38),
  for strategies with a student gate: the loss's ``teacher`` (a
  :class:`~ucmar.losses.teacher.TeacherGateLoss`, a part of the loss, not of the policy;
  :meth:`UcmarLoss.loss_gate`).
- ``H(pi)``: the policy entropy.

Recurrent cores (``model.recurrent``) train with truncated backpropagation through time:
a minibatch of sequences ``(M, L)`` of consecutive steps of one env instance (what
:mod:`ucmar.training.minibatches` samples, ``L = algo.bptt_length``) runs the core through
the ``L`` steps from the state stored at the first, resetting it at episode starts; a flat
minibatch ``(M,)`` feeds every step its stored state (one-step backpropagation, what
``algo.bptt_length=1`` amounts to).

Every term is averaged over the agents that were active at that step (finished agents are
padding): the loss's ``loss_mask_key`` is the active mask, so TorchRL's own reduction drops
them. One actor forward serves all terms (the shared-trunk pattern of ClipPPOLoss's
docstring, with the critic reading the actor's output): the actor fills ``z_obs``,
``message``, ``gate_prob``, ``z_fuse`` and ``logits`` into the minibatch, and the critic
(Eq. 33) and the teacher read them. Stochastic gates replay the draw stored in the
minibatch (``gate``, see :mod:`ucmar.modules.gates`); deterministic ones (the
student gate) are recomputed.

Gate consistency. Every TorchRL loss runs its actor under ``ExplorationType.DETERMINISTIC``
(its ``deterministic_sampling_mode``), the collector under ``RANDOM``. The student gate's
default ``gate_mode="straight_through"`` gives the same weight, ``g + g_hat - sg(g_hat)``
(value ``g``), in both, so the ratio is computed for the policy that acted (exactly 1 on
the rollout's own data, ``tests/losses/test_gate_consistency.py``). With
``gate_mode="soft"`` (the behaviour before issue 12) the rollout used ``g_hat`` and the
loss uses ``g``: the ratio then compares two different policies.
"""

from __future__ import annotations

from contextlib import ExitStack
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import (
    ProbabilisticTensorDictSequential,
    TensorDictModuleBase,
    TensorDictSequential,
)
from tensordict.utils import NestedKey
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.utils import ValueEstimators, default_value_kwargs

from ucmar import keys
from ucmar.config import AlgoConfig, TeacherConfig
from ucmar.losses.kickstart import KickstartLoss
from ucmar.losses.quantile import quantile_critic_loss
from ucmar.losses.teacher import TeacherGateLoss
from ucmar.losses.value import OnePassGAE
from ucmar.masking import active_mask, masked_mean
from ucmar.modules.recurrent import RecurrentCore

# TorchRL's value estimators that UcmarLoss builds, each as OnePassGAE (per-agent GAE on
# the collected V_wc) with the lambda it amounts to: GAE / MAGAE / TD(lambda) at the given
# lambda (TD(lambda)'s target is GAE's lambda-return, its advantage that return minus V),
# TD(0) at lambda = 0 (the one-step TD error), TD(1) at lambda = 1 (the bootstrapped Monte
# Carlo return). V-trace (off-policy importance weights) is refused.
VALUE_ESTIMATORS = {ValueEstimators.GAE: None, ValueEstimators.MAGAE: None,
                    ValueEstimators.TDLambda: None, ValueEstimators.TD0: 0.0,
                    ValueEstimators.TD1: 1.0}
_UNMASKED_DIAGNOSTICS = ("ESS", "max_ratio", "mean_ratio")


def _value_type(value_type) -> ValueEstimators:
    """``value_type`` (a :class:`ValueEstimators` or its name, any case) if UcmarLoss builds
    it; else a one-line ``ValueError`` naming it and the valid choices."""
    names = {v.name.lower(): v for v in ValueEstimators}
    found = value_type if isinstance(value_type, ValueEstimators) else (
        names.get(value_type.lower()) if isinstance(value_type, str) else None)
    if found not in VALUE_ESTIMATORS:
        raise ValueError(f"value_type={value_type!r} is not supported by UcmarLoss; expected "
                         f"one of {[v.name for v in VALUE_ESTIMATORS]}")
    return found


def _features(actor_network: TensorDictModuleBase) -> TensorDictSequential:
    """The actor's modules before its distribution (what writes the policy's features and
    logits): the front of a value network ``features -> critic``."""
    if not isinstance(actor_network, ProbabilisticTensorDictSequential):
        raise TypeError(f"UcmarLoss cannot build a value network from a "
                        f"{type(actor_network).__name__}; pass value_network= (the modules "
                        "that compute the critic's inputs from an observation, then the critic)")
    return TensorDictSequential(*actor_network.module[:-1])


@dataclass
class _ActorPass:
    """The minibatch after the actor's one forward pass, with its log-ratio and policy."""

    tensordict: TensorDictBase
    log_weight: torch.Tensor  # (M, N, 1): log pi_theta - log pi_old of (action, gate)
    dist: torch.distributions.Distribution


class UcmarLoss(ClipPPOLoss):
    """Eq. 36 on a minibatch of transitions ``(M,)`` (or of sequences ``(M, L)``) with
    agents on the last batch dim.

    What it overrides of :class:`~torchrl.objectives.ClipPPOLoss`, and why:

    - :meth:`_log_weight`: the joint log-probability. The rollout's ``sample_log_prob``
      plus the stored ``gate_log_prob`` are the behaviour log-prob, the recomputed ones the
      current log-prob; the parent then clips the ratio of the two. It also keeps the
      minibatch the actor filled, which the teacher term reads (the parent clones its input,
      so that one forward pass is otherwise out of reach).
    - :meth:`loss_critic`: the quantile Huber loss (Eq. 37) in place of the parent's
      ``smooth_l1`` of one value, per agent-step so that the parent's masked reduction
      applies.
    - :meth:`_maybe_normalize_advantage`: the standardisation runs over the *active*
      agent-steps of the minibatch (the parent's would include the padding).
    - :meth:`make_value_estimator`: GAE and MAGAE build :class:`OnePassGAE` (one critic pass
      per rollout) over ``value_network`` (``trunk -> critic``).
    - :meth:`forward`: the parent's forward (with a recurrent core run through time on a
      ``(M, L)`` minibatch), plus the teacher's terms; its diagnostics
      restated over the active agents (``ESS``, ``max_ratio``, ``mean_ratio``, which include
      the padding, are left out).

    Keys (``set_keys``): the parent's ``advantage``, ``value_target``, ``value``,
    ``sample_log_prob``, ``action``, ``reward``, ``done``, ``terminated`` (defaults from
    :mod:`ucmar.keys`), plus ``gate_log_prob``, ``active``, ``quantiles``,
    ``value_uncertainty``, ``gate_prob``. ``advantage`` and ``value_target`` are
    ``(M, N, 1)``, written by :attr:`value_estimator` on the rollout.

    Returns a TensorDict with ``loss_objective``, ``loss_critic``, ``loss_entropy``,
    ``loss_gate``, ``loss_comm`` and, with ``kickstart``, ``loss_kickstart`` (each already
    weighted; :meth:`total` sums them) and
    detached diagnostics (``entropy``, ``clip_fraction``, ``kl_approx``,
    ``value_uncertainty``, ``gate_prob``, and for the teacher ``entropy_reduction``,
    ``gate_target``), each a mean over the active agent-steps.

    The signature is :class:`~torchrl.objectives.ClipPPOLoss`'s: the two networks, then
    keyword options. The defaults are :class:`~ucmar.config.AlgoConfig`'s (and
    ``beta_g_half_life`` :class:`~ucmar.config.TeacherConfig`'s ``weight_half_life``), the
    experiments' values.

    Args:
        actor_network: the actor, a :class:`~torchrl.modules.ProbabilisticActor` writing
            ``logits``, ``action`` and ``sample_log_prob`` (ucmar's: ``Policy.actor``). A
            :class:`~ucmar.modules.RecurrentCore` inside it runs through time on ``(M, L)``
            minibatches.
        critic_network: the critic on the actor's output (``z_obs`` / ``z_fuse`` ->
            ``quantiles``, ``state_value``, ``value_uncertainty``; ucmar's:
            ``Policy.critic``, a :class:`~ucmar.modules.ResidualQuantileCritic`).
        teacher: the student gate's teacher, a :class:`~ucmar.losses.TeacherGateLoss`
            (Eq. 24-31; :func:`ucmar.strategies.build_teacher` builds it beside the
            policy), or None (no gate terms).
        value_network: what the value estimator runs on observations (``Policy.value``,
            ``trunk -> critic``); None: the actor's modules before its distribution, then
            the critic.
        kickstart: a :class:`~ucmar.losses.kickstart.KickstartLoss`, the KL to a frozen
            reference policy (``algo.beta_clone``: the cloned one), or None (no such term).
        clip_epsilon: PPO clip range.
        beta_v, beta_g, beta_c, beta_e: the weights of Eq. 36.
        kappa: quantile Huber threshold (Eq. 37).
        normalize_advantage: standardise advantages over the active agents of the minibatch.
        beta_g_half_life: frames over which the gate-loss weight halves,
            ``beta_g(f) = beta_g * 0.5 ** (f / half_life)`` (set ``f`` with
            :meth:`set_frames`); None (default) keeps ``beta_g`` constant.

    A minibatch without ``active`` counts every agent as active. ``examples/torchrl_ppo.py``
    runs the loss in a plain TorchRL multi-agent PPO loop on an environment of its own
    (``tests/test_torchrl_example.py``).

    Examples:
        >>> loss = UcmarLoss(policy.actor, policy.critic, teacher=teacher)
        >>> loss.make_value_estimator(gamma=0.99, lmbda=0.95)
        >>> loss.value_estimator(rollout)  # (B, T) rollout: advantage, value_target
        >>> losses = loss(rollout.exclude("next").reshape(-1))
        >>> UcmarLoss.total(losses).backward()
    """

    @dataclass
    class _AcceptedKeys(ClipPPOLoss._AcceptedKeys):
        """Every tensordict key the loss reads; change any with ``set_keys(name=key)``."""

        advantage: NestedKey = keys.ADVANTAGE
        value_target: NestedKey = keys.VALUE_TARGET
        value: NestedKey = keys.STATE_VALUE
        sample_log_prob: NestedKey = keys.SAMPLE_LOG_PROB
        action: NestedKey = keys.ACTION
        reward: NestedKey = keys.REWARD
        done: NestedKey = keys.DONE
        terminated: NestedKey = keys.TERMINATED
        gate_log_prob: NestedKey = keys.GATE_LOG_PROB
        active: NestedKey = keys.ACTIVE
        quantiles: NestedKey = keys.QUANTILES
        value_uncertainty: NestedKey = keys.VALUE_UNCERTAINTY
        gate_prob: NestedKey = keys.GATE_PROB

    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.MAGAE

    def __init__(self, actor_network: ProbabilisticTensorDictSequential,
                 critic_network: TensorDictModuleBase, *,
                 teacher: TeacherGateLoss | None = None,
                 value_network: TensorDictModuleBase | None = None,
                 kickstart: KickstartLoss | None = None,
                 clip_epsilon: float = AlgoConfig.clip_epsilon,
                 beta_v: float = AlgoConfig.beta_v, beta_g: float = AlgoConfig.beta_g,
                 beta_c: float = AlgoConfig.beta_c, beta_e: float = AlgoConfig.beta_e,
                 kappa: float = AlgoConfig.kappa,
                 normalize_advantage: bool = AlgoConfig.normalize_advantage,
                 beta_g_half_life: float | None = TeacherConfig.weight_half_life):
        super().__init__(
            actor_network, critic_network, clip_epsilon=clip_epsilon, entropy_coeff=beta_e,
            critic_coeff=beta_v, normalize_advantage=normalize_advantage, functional=False,
            log_explained_variance=False,
        )
        self.value_network = (TensorDictSequential(_features(actor_network), critic_network)
                              if value_network is None else value_network)
        self.teacher = teacher
        # the recurrent cores, run through time on (M, L) minibatches (none: feed-forward)
        self.cores = [m for m in actor_network.modules() if isinstance(m, RecurrentCore)]
        if kickstart is not None and self.cores:
            raise ValueError("kickstart needs a feed-forward actor (the reference would need "
                             "its own recurrent state through time)")
        self.kickstart = kickstart
        if beta_g_half_life is not None and not beta_g_half_life > 0:
            raise ValueError(f"beta_g_half_life={beta_g_half_life!r} is not valid; expected "
                             "a number of frames > 0, or None for a constant beta_g")
        self.beta_v, self.beta_g, self.beta_c = beta_v, beta_g, beta_c
        self.beta_g_initial, self.beta_g_half_life = beta_g, beta_g_half_life
        self.kappa = kappa
        self._actor_pass: _ActorPass | None = None

    def _loss_mask_keys(self) -> tuple[NestedKey, ...]:
        """The active mask: TorchRL's reduction averages every term over active agents."""
        return (self.tensor_keys.active,)

    # --- the PPO ratio over (action, gate) ---------------------------------------------
    def _log_weight(self, tensordict: TensorDictBase, adv_shape: torch.Size):
        # the behaviour log-prob of the joint decision, a constant (detached: a rollout
        # collected outside no_grad stores it with a graph)
        behaviour = tensordict.get(self.tensor_keys.sample_log_prob)
        stored_gate_lp = tensordict.get(self.tensor_keys.gate_log_prob, None)
        if stored_gate_lp is not None:
            behaviour = behaviour + stored_gate_lp
        tensordict.set(self.tensor_keys.sample_log_prob, behaviour.detach())
        out = super()._log_weight(tensordict, adv_shape)
        # the actor wrote z_obs ... logits into ``tensordict``: the teacher reads that pass
        self._actor_pass = _ActorPass(tensordict, log_weight=out[0], dist=out[1])
        return out

    def _get_cur_log_prob(self, tensordict: TensorDictBase, params=None):
        log_prob, dist, is_composite = super()._get_cur_log_prob(tensordict, params)
        gate_lp = tensordict.get(self.tensor_keys.gate_log_prob, None)  # recomputed by the gate
        if gate_lp is not None:
            log_prob = log_prob + gate_lp
        return log_prob, dist, is_composite

    def _maybe_normalize_advantage(self, advantage: torch.Tensor, tensordict: TensorDictBase,
                                   *, update_norm: bool) -> torch.Tensor:
        if not self.normalize_advantage:
            return advantage
        mask = active_mask(tensordict, self.tensor_keys.active,
                           advantage.shape[:-1]).unsqueeze(-1)
        mean = masked_mean(advantage, mask)
        std = masked_mean((advantage - mean) ** 2, mask).sqrt()
        return (advantage - mean) / (std + 1e-8)

    # --- the critic: quantile Huber (Eq. 37) on the actor's representation ---------------
    def loss_critic(self, tensordict: TensorDictBase):
        """``beta_v`` times the per-agent-step quantile Huber loss ``(M, N, 1)`` (mean over
        the K quantiles); the parent averages it over the active agents. The critic reads
        ``z_obs`` / ``z_fuse`` that the actor wrote into ``tensordict``. With value
        normalisation the loss compares standardised quantiles and targets (``kappa`` is
        then in units of the return's standard deviation): the term
        :func:`~ucmar.losses.quantile.quantile_critic_loss` computes, as cloning does."""
        loss = quantile_critic_loss(self.critic_network, tensordict, kappa=self.kappa,
                                    quantiles_key=self.tensor_keys.quantiles,
                                    target_key=self.tensor_keys.value_target)
        return self.critic_coeff * loss.unsqueeze(-1), None, None

    # --- the teacher: its own term ---------------------------------------------------------
    def set_frames(self, frames: int) -> float:
        """Decay the gate-loss weight to ``frames`` collected so far (a no-op without a
        half-life); returns the weight now in force."""
        if self.beta_g_half_life is not None:
            self.beta_g = self.beta_g_initial * 0.5 ** (frames / self.beta_g_half_life)
        return self.beta_g

    def loss_gate(self, tensordict: TensorDictBase) -> TensorDict:
        """``beta_g L_gate`` and ``beta_c L_comm`` (Eq. 31, 38) and the teacher's statistics,
        on the actor-filled ``tensordict``; empty without a teacher."""
        if self.teacher is None:
            return TensorDict({}, batch_size=[])
        teacher = self.teacher(tensordict)
        return TensorDict({
            "loss_gate": self.beta_g * teacher.get("loss_gate"),
            "loss_comm": self.beta_c * teacher.get("loss_comm"),
            "entropy_reduction": teacher.get("entropy_reduction").detach(),
            "gate_target": teacher.get("gate_target").detach(),
        }, batch_size=[])

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """The loss terms on a minibatch of transitions ``(M,)`` or, for a recurrent core,
        of sequences ``(M, L)`` (truncated BPTT: the core runs through the ``L`` steps from
        the state stored at the first, see :meth:`RecurrentCore.over_time`)."""
        if self.cores and tensordict.batch_dims > 1:
            with ExitStack() as stack:
                for core in self.cores:
                    stack.enter_context(core.over_time())
                return self._forward(tensordict)
        return self._forward(tensordict)

    def _forward(self, tensordict: TensorDictBase) -> TensorDict:
        out = super().forward(tensordict)
        actor_pass, self._actor_pass = self._actor_pass, None
        filled = actor_pass.tensordict
        if not self._has_critic:  # beta_v = 0: no critic term, the diagnostics still need it
            self.critic_network(filled)
            out.set("loss_critic", torch.zeros((), device=out.device))
        # ESS and the ratio extremes run over the padding too (and ESS per agent): not kept
        out = out.exclude(*_UNMASKED_DIAGNOSTICS)
        out.update(self._active_diagnostics(actor_pass))
        out.update(self.loss_gate(filled))
        if self.kickstart is not None:
            out.update(self.kickstart(filled))
        return out

    @torch.no_grad()
    def _active_diagnostics(self, actor_pass: _ActorPass) -> dict[str, torch.Tensor]:
        """The parent's ``entropy``, ``clip_fraction``, ``kl_approx`` run over every
        agent-step, padding included: restated over the active ones (``kl_approx`` as the
        ``(r - 1) - log r`` estimator)."""
        filled = actor_pass.tensordict
        log_ratio = actor_pass.log_weight.squeeze(-1)
        mask = active_mask(filled, self.tensor_keys.active, log_ratio.shape)
        ratio = log_ratio.exp()
        clipped = log_ratio.clamp(*self._clip_bounds) != log_ratio
        return {
            "entropy": masked_mean(actor_pass.dist.entropy(), mask),
            "clip_fraction": masked_mean(clipped.to(ratio.dtype), mask),
            "kl_approx": masked_mean((ratio - 1.0) - log_ratio, mask),
            "value_uncertainty": masked_mean(
                filled.get(self.tensor_keys.value_uncertainty).squeeze(-1), mask),
            "gate_prob": masked_mean(filled.get(self.tensor_keys.gate_prob).squeeze(-1), mask),
        }

    # --- the value estimator --------------------------------------------------------------
    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams):
        """GAE on the per-agent ``V_wc``: :class:`OnePassGAE` over :attr:`value_network`.

        ``value_type`` (a :class:`~torchrl.objectives.utils.ValueEstimators` or its name) is
        one of :data:`VALUE_ESTIMATORS`: ``GAE`` or ``MAGAE`` (the same estimator here, the
        rewards being per agent), ``TDLambda`` (the same lambda-return), ``TD0`` (GAE at
        ``lmbda=0``) or ``TD1`` (at ``lmbda=1``); any other raises a one-line
        ``ValueError``. ``hyperparams`` (``gamma``, ``lmbda``, ...) default to TorchRL's
        :func:`~torchrl.objectives.utils.default_value_kwargs`.
        """
        value_type = _value_type(self.default_value_estimator if value_type is None
                                 else value_type)
        hp = {**default_value_kwargs(value_type), "differentiable": False, **hyperparams}
        fixed = VALUE_ESTIMATORS[value_type]
        if fixed is not None:  # TD(0) and TD(1) are GAE at lambda 0 and 1
            if hp.get("lmbda", fixed) != fixed:
                raise ValueError(f"lmbda={hp['lmbda']!r} does not go with {value_type.name}, "
                                 f"whose lambda is {fixed}")
            hp["lmbda"] = fixed
        self._value_estimator = OnePassGAE(value_network=self.value_network, **hp)
        self.value_type = value_type
        self._forward_value_estimator_keys()
        return self

    @staticmethod
    def total(losses: TensorDictBase) -> torch.Tensor:
        """The sum of the ``loss_*`` entries: the scalar to minimise."""
        return sum(v for k, v in losses.items() if k.startswith("loss_"))
