"""The student gate learned under imitation (beyond the paper): where the expert's action
says a message helps.

Cloning gives the teacher what reinforcement learning lacks, the expert's action ``a*``, so
whether a message helps can be measured directly instead of through the sharpness of the
policy (the paper's ``dH``, Eq. 27, which the messages that matter most often *lower*):

- :func:`demonstration_gain` ``= log pi_full(a*) - log pi_obs(a*)``, with
  ``pi_full = pi(Fuse(z_obs, Msg))`` and ``pi_obs = pi(z_obs)`` (Eq. 24-25): how much more
  likely the message makes the expert's move.
- :func:`conflict_risk` ``= sum_a pi_obs(a) c(a)``: the probability that the agent's move
  drawn without the message collides with a neighbour's next move in the expert's joint
  plan (``c(a) = 1`` where action ``a`` reaches the cell another agent's expert move reaches,
  or swaps cells with it). The message carries the neighbours' intentions; this says where
  acting without them runs into one.
- ``near`` is no teacher's measurement but the one-step proximity rule as a target, 1 where
  another active agent stands one step away (Manhattan distance 1): the rule that
  ``gate_control near=1 near_metric=manhattan`` tests at execution, given to the student
  gate to learn, so that whether ``G_phi(z_obs)`` can carry it is measured apart from
  whether a score finds it.
- :func:`gate_score` is that gain, ``KL(pi_full || pi_obs)`` (I2C's causal effect), the
  paper's ``dH``, the conflict risk or ``near``, per agent-step.
- :func:`imitation_gate_targets` labels the informative agent-steps (active, with a
  neighbour) whose score is above ``margin``, or among the ``top`` share of the minibatch's
  scores: the target ``y`` of the student gate ``g_hat = G_phi(z_obs)`` (Eq. 19, 21), which
  is trained on it with the class-balanced BCE of Eq. 31 (:func:`~ucmar.losses.teacher.gate_loss`).

The policy is cloned with *message dropout* (:func:`dropout_logits`): each agent-step's
cross-entropy is taken on ``pi_obs`` with probability ``p`` and on ``pi_full`` otherwise, so
that both fit the demonstrations and the policy acts well whichever way its gate goes.
Shapes: logits ``(*B, N, A)``, actions ``(*B, N)``, scores and masks ``(*B, N)``.
"""

from __future__ import annotations

import torch

from ucmar.config import IMITATION_GATE_SCORES as SCORES
from ucmar.envs.moves import MOVES
from ucmar.losses.teacher import entropy_reduction, message_kl
from ucmar.modules.neighbours import someone_within


def demonstration_gain(logits_obs: torch.Tensor, logits_full: torch.Tensor,
                       expert: torch.Tensor) -> torch.Tensor:
    """``log pi_full(a*) - log pi_obs(a*)`` in nats, detached: ``(*B, N)``."""
    index = expert.long().unsqueeze(-1)
    full = torch.log_softmax(logits_full.detach(), -1).gather(-1, index).squeeze(-1)
    obs = torch.log_softmax(logits_obs.detach(), -1).gather(-1, index).squeeze(-1)
    return full - obs


def move_conflicts(position: torch.Tensor, expert: torch.Tensor,
                   active: torch.Tensor) -> torch.Tensor:
    """``c`` bool ``(*B, N, A)``: agent ``i``'s action ``a`` collides with another active
    agent ``j`` moving by its expert action ``a*_j``: a vertex conflict (both reach the same
    cell) or a swap (``i`` reaches ``j``'s cell while ``j`` reaches ``i``'s). ``position``
    ``(*B, N, 2)`` (row, column), ``expert`` and ``active`` ``(*B, N)``; obstacles are not
    looked at (a move into a wall is no collision with an agent)."""
    moves = torch.tensor(MOVES, device=position.device)  # (A, 2)
    position = position.long()
    reached = position.unsqueeze(-2) + moves  # (*B, N, A, 2): i's cell after action a
    expert_next = position + moves[expert.long()]  # (*B, N, 2): j's cell after a*_j
    others = active.unsqueeze(-2) & ~torch.eye(active.shape[-1], dtype=torch.bool,
                                                 device=active.device)  # (*B, N_i, N_j)
    vertex = (reached.unsqueeze(-2) == expert_next[..., None, None, :, :]).all(-1)
    into_j = (reached.unsqueeze(-2) == position[..., None, None, :, :]).all(-1)
    j_into_i = (expert_next.unsqueeze(-3) == position.unsqueeze(-2)).all(-1)  # (*B, N_i, N_j)
    swap = into_j & j_into_i.unsqueeze(-2)
    return ((vertex | swap) & others.unsqueeze(-2)).any(-1)


def conflict_risk(logits_obs: torch.Tensor, position: torch.Tensor, expert: torch.Tensor,
                  active: torch.Tensor) -> torch.Tensor:
    """``sum_a pi_obs(a) c(a)`` (:func:`move_conflicts`), detached, 0 for an inactive agent:
    ``(*B, N)``."""
    conflicts = move_conflicts(position, expert, active).to(logits_obs.dtype)
    risk = (torch.softmax(logits_obs.detach(), -1) * conflicts).sum(-1)
    return risk * active.to(risk.dtype)


def gate_score(score: str, logits_obs: torch.Tensor, logits_full: torch.Tensor,
               expert: torch.Tensor, *, position: torch.Tensor | None = None,
               active: torch.Tensor | None = None) -> torch.Tensor:
    """The per-agent-step score that the gate target thresholds (:data:`SCORES`);
    ``conflict`` and ``near`` need the agents' ``position`` and ``active`` mask."""
    if score in ("conflict", "near") and (position is None or active is None):
        raise ValueError(f"gate_score={score!r} needs position= and active=")
    if score == "conflict":
        return conflict_risk(logits_obs, position, expert, active)
    if score == "near":
        near = someone_within(position, active, 1, "manhattan") & active
        return near.to(logits_obs.dtype)
    if score == "gain":
        return demonstration_gain(logits_obs, logits_full, expert)
    if score == "kl":
        return message_kl(logits_obs.detach(), logits_full.detach())
    if score == "dh":
        return entropy_reduction(logits_obs.detach(), logits_full.detach())
    raise ValueError(f"score={score!r} is not valid; expected one of {SCORES}")


def imitation_gate_targets(score: torch.Tensor, informative: torch.Tensor, *,
                           top: float = 0.5, margin: float | None = None) -> torch.Tensor:
    """``y = 1`` for the informative agent-steps whose ``score`` exceeds ``margin`` or, when
    ``margin`` is None, for the ``round(top * M)`` highest scores of the ``M`` informative
    ones (ties broken by position); 0 elsewhere (an agent with no neighbour has nothing to
    gain). Float ``(*B, N)``."""
    if margin is not None:
        return ((score > margin) & informative).to(score.dtype)
    if not 0.0 <= top <= 1.0:
        raise ValueError(f"top must lie in [0, 1], got top={top!r}")
    flat = torch.zeros(score.numel(), dtype=score.dtype)
    where = informative.reshape(-1).nonzero().squeeze(-1)
    kept = int(round(top * where.numel()))
    if kept:
        order = torch.sort(score.reshape(-1)[where], descending=True, stable=True).indices
        flat[where[order[:kept]]] = 1.0
    return flat.reshape(score.shape)


def dropout_logits(logits_obs: torch.Tensor, logits_full: torch.Tensor, p: float,
                   generator: torch.Generator | None = None) -> torch.Tensor:
    """Per agent-step, ``logits_obs`` with probability ``p`` and ``logits_full`` otherwise."""
    if p <= 0.0:
        return logits_full
    drop = torch.rand(logits_obs.shape[:-1], generator=generator) < p
    return torch.where(drop.unsqueeze(-1), logits_obs, logits_full)
