"""The full training objective (paper Eq. 36) as one TorchRL ``LossModule``.

``L = L_actor + beta_v L_critic + beta_g L_gate + beta_c L_comm - beta_e H(pi)``

- ``L_actor``: MAPPO's clipped surrogate (shared parameters, per-agent advantages), with
  the PPO ratio over the joint stochastic decision of the agent: its action and, for
  IC3Net, its gate action (``log pi(a) + log pi_g(g)``).
- ``L_critic``: the quantile Huber loss (Eq. 37) of ``Q_wc`` against the lambda-returns.
- ``L_gate``, ``L_comm``: the teacher's gate loss (Eq. 31) and the mean soft gate (Eq. 38),
  for strategies with a student gate.
- ``H(pi)``: the policy entropy.

Every term is averaged over the agents that were active at that step (finished agents are
padding). One actor forward serves all terms: the actor fills ``z_obs``, ``message``,
``gate_prob``, ``z_fuse`` and ``logits`` into the minibatch, and the critic and teacher
read them. Stochastic gates are replayed from the rollout (``replay_stochastic``);
deterministic ones (the student gate) are recomputed.

Why not a ``ClipPPOLoss`` subclass: ClipPPOLoss runs actor and critic as two separate
networks on the input, while here the critic reads the actor's representation (Eq. 33) and
the teacher reads its message, so the three share one forward pass; and the IC3Net gate's
log-probability must join the action's in the ratio. The clipped surrogate itself is the
textbook one.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from ucmar import keys
from ucmar.losses.quantile import quantile_huber_loss
from ucmar.modules import replay_stochastic


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` over the True entries of ``mask`` (same shape); 0 if none."""
    mask = mask.to(x.dtype)
    return (x * mask).sum() / mask.sum().clamp_min(1.0)


class UcmarLoss(LossModule):
    """Eq. 36 on a minibatch of transitions.

    Keys read: the actor's inputs, ``("agents", "action")``, the rollout's
    ``("agents", "sample_log_prob")`` (and ``gate_log_prob`` for IC3Net),
    ``("agents", "advantage")`` and ``("agents", "value_target")`` ``(M, N, 1)`` from
    :func:`ucmar.training.advantages.compute_advantages`, ``("agents", "active")``.

    Returns a TensorDict with ``loss_objective``, ``loss_critic``, ``loss_entropy``,
    ``loss_gate``, ``loss_comm`` (each already weighted; their sum is the loss) and
    detached diagnostics (``entropy``, ``clip_fraction``, ``kl_approx``,
    ``entropy_reduction``, ``gate_prob``, ``value_uncertainty``).

    Args:
        policy: a :class:`ucmar.strategies.Policy`.
        clip_epsilon: PPO clip range.
        beta_v, beta_g, beta_c, beta_e: the weights of Eq. 36.
        kappa: quantile Huber threshold.
        normalize_advantage: standardise advantages over the active agents of the minibatch.
    """

    def __init__(self, policy, *, clip_epsilon=0.2, beta_v=0.5, beta_g=1.0, beta_c=0.0,
                 beta_e=0.01, kappa=1.0, normalize_advantage=True):
        super().__init__()
        self.policy = policy
        self.clip_epsilon = clip_epsilon
        self.beta_v, self.beta_g, self.beta_c, self.beta_e = beta_v, beta_g, beta_c, beta_e
        self.kappa = kappa
        self.normalize_advantage = normalize_advantage

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        td = tensordict.clone(False)  # the forward writes into it; keep the caller's intact
        mask = td.get(keys.ACTIVE)
        old_log_prob = td.get(keys.SAMPLE_LOG_PROB)
        if keys.GATE_LOG_PROB in td.keys(True):
            old_log_prob = old_log_prob + td.get(keys.GATE_LOG_PROB)
        advantage = td.get(keys.ADVANTAGE).squeeze(-1)
        if self.normalize_advantage:
            mean = masked_mean(advantage, mask)
            std = masked_mean((advantage - mean) ** 2, mask).sqrt()
            advantage = (advantage - mean) / (std + 1e-8)

        with replay_stochastic():
            dist = self.policy.actor.get_dist(td)  # fills z_obs ... logits into td
        log_prob = dist.log_prob(td.get(keys.ACTION))
        if keys.GATE_LOG_PROB in td.keys(True):
            log_prob = log_prob + td.get(keys.GATE_LOG_PROB)
        log_ratio = log_prob - old_log_prob
        ratio = log_ratio.exp()
        clipped = ratio.clamp(1.0 - self.clip_epsilon, 1.0 + self.clip_epsilon)
        surrogate = torch.minimum(ratio * advantage, clipped * advantage)
        entropy = dist.entropy()

        self.policy.critic(td)
        loss_critic = quantile_huber_loss(td.get(keys.QUANTILES), td.get(keys.VALUE_TARGET),
                                          kappa=self.kappa, mask=mask)
        out = {
            "loss_objective": -masked_mean(surrogate, mask),
            "loss_critic": self.beta_v * loss_critic,
            "loss_entropy": -self.beta_e * masked_mean(entropy, mask),
        }
        diagnostics = {
            "entropy": masked_mean(entropy, mask),
            "clip_fraction": masked_mean(((ratio - 1.0).abs() > self.clip_epsilon).float(), mask),
            "kl_approx": masked_mean((ratio - 1.0) - log_ratio, mask),
            "value_uncertainty": masked_mean(td.get(keys.VALUE_UNCERTAINTY).squeeze(-1), mask),
            "gate_prob": masked_mean(td.get(keys.GATE_PROB).squeeze(-1), mask),
        }
        if self.policy.teacher is not None:
            teacher = self.policy.teacher(td)
            out["loss_gate"] = self.beta_g * teacher.get("loss_gate")
            out["loss_comm"] = self.beta_c * teacher.get("loss_comm")
            diagnostics["entropy_reduction"] = teacher.get("entropy_reduction")
            diagnostics["gate_target"] = teacher.get("gate_target")
        result = TensorDict(out, batch_size=[])
        result.update({k: v.detach() for k, v in diagnostics.items()})
        return result

    @staticmethod
    def total(losses: TensorDictBase) -> torch.Tensor:
        """The sum of the ``loss_*`` entries: the scalar to minimise."""
        return sum(v for k, v in losses.items() if k.startswith("loss_"))
