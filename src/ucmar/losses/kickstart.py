"""Kickstarting: a term that ties PPO to a frozen reference policy, the cloned one
(``algo.beta_clone``; beyond the paper; Schmitt et al., "Kickstarting Deep Reinforcement
Learning", 2018; SCRIMP and PRIMAL tie their RL to imitation in the same spirit).

``L_ref = beta_ref * E_active[ KL(pi_ref(. | o) || pi_theta(. | o)) ]``

over the active agent-steps of a PPO minibatch, where ``pi_theta`` is the actor's policy of
that minibatch (the logits :class:`~ucmar.losses.UcmarLoss` had its actor write) and
``pi_ref`` the reference actor's on the same observations, without gradient. The KL is
taken over the action logits of Eq. 23 (the gate's own decision is not in it).
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import LossModule

from ucmar import keys
from ucmar.masking import active_mask, masked_mean


class KickstartLoss(LossModule):
    """``beta * KL(pi_ref || pi_theta)`` on an actor-filled minibatch ``(M, N)``.

    Args:
        reference_actor: the policy to stay near (ucmar's: the cloned ``Policy.actor``); a
            frozen copy is kept, so later changes to the argument do not move it.
        beta: the term's weight (> 0).

    ``forward(tensordict)`` reads ``logits`` ``(M, N, A)`` (written by the trained actor,
    with its graph) and ``active`` ``(M, N)`` (every agent when absent), runs the
    reference actor on a shallow copy of the same entries (its outputs never reach
    ``tensordict``) and returns ``loss_kickstart`` (weighted) and ``kl_reference`` (the
    unweighted mean KL, detached). Feed-forward actors only: a recurrent core would need
    the reference's own state through time.
    """

    def __init__(self, reference_actor: ProbabilisticTensorDictSequential, beta: float):
        super().__init__()
        if not beta > 0:
            raise ValueError(f"beta={beta!r} is not valid; expected a number > 0")
        self.reference = copy.deepcopy(reference_actor).requires_grad_(False)
        self.beta = float(beta)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        logits = tensordict.get(keys.LOGITS)
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):  # as collected
            seen = tensordict.select(*self.reference.in_keys, strict=False).copy()
            ref_logits = self.reference.get_dist_params(seen).get(keys.LOGITS)
        ref_log_p = torch.log_softmax(ref_logits.float(), dim=-1)
        kl = (ref_log_p.exp() * (ref_log_p - torch.log_softmax(logits.float(), dim=-1))).sum(-1)
        mask = active_mask(tensordict, keys.ACTIVE, kl.shape)
        mean_kl = masked_mean(kl, mask)
        return TensorDict({"loss_kickstart": self.beta * mean_kl,
                           "kl_reference": mean_kl.detach()}, batch_size=[])
