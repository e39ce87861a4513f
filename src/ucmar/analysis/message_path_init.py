"""The message path and the gate at initialisation, for each gate mode and message init.

For each setting (``settings``, ``gate_mode/message_init``: ``comm.gate_mode`` and
``comm.message_init``; ``soft`` and ``default`` are the behaviour before issue 12) and seed, a fresh ucmar
policy (the default config) collects one rollout (``envs`` x ``steps``, Random 12x12,
8 agents, ``ExplorationType.RANDOM`` as the collector does) and prints:

- ``rel``: median ``|Fuse(z, Msg) - z| / |z|`` and ``kl``: mean ``KL(pi_full || pi_obs)``
  (nats) over the agents with a neighbour (:func:`ucmar.metrics.message_statistics`);
- ``dH q50`` / ``dH>0``: the teacher's entropy reduction, median and fraction above 0;
- ``|r-1|``: the largest ``|pi_new / pi_old - 1|`` of the PPO ratio over the active
  agent-steps when :class:`~ucmar.losses.UcmarLoss` recomputes the rollout's own data with
  unchanged parameters (1 exactly means the loss evaluates the policy that acted);
- ``|g_gate|``, ``|g_pol|``, ``ratio``: the gradient norms, over all policy parameters, of
  the weighted gate loss ``beta_g L_gate`` and of the clipped surrogate ``L_actor`` on the
  whole rollout (advantages from the loss's GAE), and their ratio; ``|g_total|`` and
  ``|g_total - g_gate|``: the norm of the whole objective's gradient with and without the
  gate term (the loop clips the total at ``algo.max_grad_norm = 0.5``).

    python -m ucmar.analysis.message_path_init
    python -m ucmar.analysis.message_path_init seeds=0,1,2 settings=straight_through/orthogonal \
        [envs=8] [steps=32]
"""

from __future__ import annotations

from dataclasses import replace

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.analysis.cli import csv_list, int_list, parse_args, plain_parser
from ucmar.config import CHOICES, ExperimentConfig
from ucmar.envs.factory import make_env_from_config
from ucmar.losses import UcmarLoss
from ucmar.metrics import message_statistics
from ucmar.strategies import build_policy, build_teacher

NAME = "message_path_init"
SETTINGS = ("soft/default", "straight_through/default", "soft/orthogonal",
            "straight_through/orthogonal")


def grad_norm(loss: torch.Tensor, params: list[torch.nn.Parameter]) -> float:
    grads = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
    return float(torch.sqrt(sum((g ** 2).sum() for g in grads if g is not None)))


def measure(gate_mode: str, message_init: str, seed: int, envs: int, steps: int) -> str:
    torch.manual_seed(seed)
    cfg = ExperimentConfig()
    comm = replace(cfg.comm, gate_mode=gate_mode, message_init=message_init)
    env = make_env_from_config(cfg.env, num_envs=envs, seed=seed, split="train")
    policy = build_policy(comm, cfg.model, env.core.observation_side,
                          env.core.observation_channels)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        batch = env.rollout(steps, policy.actor, break_when_any_done=False)
    teacher = build_teacher(comm, policy.parts)
    stats = message_statistics(batch, policy.parts.head.logits, policy.parts.fusion.fuse,
                               eps=comm.teacher.eps, teacher=teacher)
    algo = cfg.algo
    # kappa=1.0: the value of the measurements in docs/components.md (algo.kappa is 0.05)
    loss_fn = UcmarLoss(policy.actor, policy.critic, teacher=teacher, value_network=policy.value,
                        clip_epsilon=algo.clip_epsilon, beta_v=algo.beta_v,
                        beta_g=algo.beta_g, beta_c=algo.beta_c, beta_e=algo.beta_e, kappa=1.0)
    loss_fn.make_value_estimator(gamma=algo.gamma, lmbda=algo.gae_lambda)
    with torch.no_grad():
        loss_fn.value_estimator(batch)
    flat = batch.exclude("next").reshape(-1)
    flat.set(("next", *keys.REWARD), batch.get(("next", *keys.REWARD)).flatten(0, 1))
    losses = loss_fn(flat)
    # the loss's own evaluation of the stored actions (ClipPPOLoss runs under DETERMINISTIC)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        dist = policy.actor.get_dist(flat.clone())
    log_ratio = dist.log_prob(flat.get(keys.ACTION)) - flat.get(keys.SAMPLE_LOG_PROB)
    max_dev = float(((log_ratio.exp() - 1).abs() * flat.get(keys.ACTIVE)).max())
    params = [p for p in policy.parameters() if p.requires_grad]
    g_gate = grad_norm(losses["loss_gate"], params)
    g_pol = grad_norm(losses["loss_objective"], params)
    total = UcmarLoss.total(losses)
    g_all, g_rest = grad_norm(total, params), grad_norm(total - losses["loss_gate"], params)
    return (f"{gate_mode:>16s}/{message_init:<10s} seed {seed}:"
            f" rel {stats['message_rel_change']:.3f}"
            f"  kl {stats['message_kl']:.2e}  dH q50 {stats['dh_q50']:.2e}"
            f"  dH>0 {stats['dh_above_eps']:.2f}  |r-1| {max_dev:.2e}"
            f"  |g_gate| {g_gate:.3f}  |g_pol| {g_pol:.3f}  ratio {g_gate / g_pol:.1f}"
            f"  |g_total| {g_all:.3f}  |g_total - g_gate| {g_rest:.3f}")


def check_setting(setting: str) -> tuple[str, str]:
    """``(gate_mode, message_init)`` of ``gate_mode/message_init``; ``ValueError`` naming
    the valid values otherwise."""
    gate_mode, sep, message_init = setting.partition("/")
    modes, inits = CHOICES["comm.gate_mode"], CHOICES["comm.message_init"]
    if not sep or gate_mode not in modes or message_init not in inits:
        raise ValueError(f"settings={setting!r} is not valid; expected GATE_MODE/MESSAGE_INIT "
                         f"with GATE_MODE one of {', '.join(modes)} and MESSAGE_INIT one of "
                         f"{', '.join(inits)}")
    return gate_mode, message_init


def main(argv=None) -> None:
    parser = plain_parser(NAME, __doc__)
    parser.add_argument("--seeds", type=int_list, default=[0, 1, 2])
    parser.add_argument("--settings", type=csv_list, default=list(SETTINGS),
                        help="gate_mode/message_init pairs, comma-separated")
    parser.add_argument("--envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=32)
    args = parse_args(parser, argv)
    try:
        settings = [check_setting(s) for s in args.settings]
    except ValueError as exc:
        parser.error(str(exc))
    for key in ("envs", "steps"):
        if getattr(args, key) < 1:
            parser.error(f"{key}={getattr(args, key)!r} is not valid; expected an integer >= 1")
    torch.set_num_threads(1)
    for gate_mode, message_init in settings:
        for seed in args.seeds:
            print(measure(gate_mode, message_init, seed, args.envs, args.steps), flush=True)


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
