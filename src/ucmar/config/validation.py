"""Checks of a config before any work: :func:`validate` refuses a bad value with a
:class:`ConfigError` that names the value and what is allowed; the config arithmetic the
loop and the checks share (:func:`sequence_length`, :func:`planned_iterations`).

This module imports neither torch, nor ``ucmar.envs``, nor the strategy registry: map
families are checked against :data:`~ucmar.config.options.MAP_FAMILY_NAMES`, strategy
names where strategies are built (:func:`ucmar.strategies.build_policy`).
"""

from __future__ import annotations

import math
from dataclasses import asdict

from ucmar.config.options import CHOICES, MAP_FAMILY_NAMES, SHIELDS, SWAP_SHIELDS
from ucmar.config.resolve import recurrent_cell
from ucmar.config.schema import AlgoConfig, ExperimentConfig
from ucmar.errors import BadInputError


class ConfigError(BadInputError):
    """A configuration value is out of range or not one of the valid choices."""


def check_shield(shield: str, collision_system: str, observation: str | None = None) -> None:
    """Refuse a shield (``pibt``, ``pibt_local``, ...) under a collision system other than
    ``soft``: the shield moves agents into cells their occupants leave, which ``priority``
    and ``block_both`` refuse; a shield that is not one of ``SHIELDS``; and a swap shield
    (``SWAP_SHIELDS``) over an ``observation`` without the guidance channels (``pogema``)."""
    if shield not in SHIELDS:
        raise ConfigError(f"eval.shield={shield!r} is not valid; expected one of "
                          f"{list(SHIELDS)}")
    if shield in SWAP_SHIELDS and observation == "pogema":
        raise ConfigError(f"eval.shield={shield!r} reads the guidance channels, which "
                          "env.observation='pogema' lacks; expected pibt or pibt_local, or "
                          "a policy of observation guided (or one built on it)")
    if shield != "none" and collision_system != "soft":
        raise ConfigError(f"eval.shield={shield!r} is not valid with collision_system="
                          f"{collision_system!r}; expected 'none' (the shield's moves follow "
                          "agents into the cells they leave: soft only)")


def validate(cfg: ExperimentConfig, *, training: bool = True) -> ExperimentConfig:
    """Check ranges and choices; raise :class:`ConfigError` naming the first bad value.

    ``training=False`` (evaluation of a trained checkpoint) skips the checks that concern
    collection only (:func:`check_horizon`): evaluation runs whole episodes of any length.
    """
    def bad(path, value, allowed):
        raise ConfigError(f"{path}={value!r} is not valid; expected {allowed}")

    if cfg.env.family not in MAP_FAMILY_NAMES:
        bad("env.family", cfg.env.family, f"one of {sorted(MAP_FAMILY_NAMES)}")
    for path, allowed in CHOICES.items():
        value = _get(cfg, path)
        if value not in allowed:
            bad(path, value, f"one of {list(allowed)}")
    positive = ["env.num_agents", "env.max_steps", "env.obs_radius", "model.hidden",
                "model.conv_channels", "model.message_dim", "model.quantiles", "comm.rounds",
                "algo.num_envs", "algo.rollout_steps", "algo.epochs",
                "algo.minibatches", "algo.bptt_length", "eval.episodes", "eval.num_envs",
                "checkpoint_every", "algo.imitation.epochs", "algo.imitation.minibatch",
                "algo.imitation.attempts"]
    for path in positive:
        value = _get(cfg, path)
        if not _integer(value, 1):
            bad(path, value, "an integer >= 1")
    sel = cfg.comm.selector
    if sel.radius is not None and not sel.radius >= 0:
        bad("comm.selector.radius", sel.radius, "a number >= 0, or null for all agents")
    if sel.top_k is not None and not _integer(sel.top_k, 1):
        bad("comm.selector.top_k", sel.top_k, "an integer >= 1, or null for all in radius")
    offset_clip = cfg.comm.relative_position
    if offset_clip is not None:
        if not _integer(offset_clip, 1):
            bad("comm.relative_position", offset_clip, "null or an integer >= 1")
    if cfg.comm.tau_exec is not None and not 0.0 <= cfg.comm.tau_exec <= 1.0:
        bad("comm.tau_exec", cfg.comm.tau_exec, "null or a number in [0, 1]")
    for path in ("comm.tau_g", "comm.gate_p", "comm.gate_value", "comm.gate_explore",
                 "algo.gamma", "algo.gae_lambda",
                 "env.reward.gamma"):
        value = _get(cfg, path)
        if value is None and path == "env.reward.gamma":  # null: algo.gamma
            continue
        if not 0.0 <= value <= 1.0:
            bad(path, value, "a number in [0, 1]")
    if cfg.comm.teacher.percentile is not None and not 0.0 < cfg.comm.teacher.percentile < 100.0:
        bad("comm.teacher.percentile", cfg.comm.teacher.percentile, "null or a number in (0, 100)")
    episodes = cfg.algo.imitation.episodes
    if not _integer(episodes, 0):
        bad("algo.imitation.episodes", episodes, "an integer >= 0 (0: no imitation)")
    frames = cfg.algo.total_frames
    if not _integer(frames, 0 if episodes else 1):
        bad("algo.total_frames", frames, "an integer >= 1 (0 only with algo.imitation.episodes "
            "> 0: behaviour cloning alone, no PPO)")
    expert = cfg.algo.imitation.expert
    if episodes and expert != "prioritised" and cfg.env.collision_system != "soft":
        bad("algo.imitation.expert", expert, "'prioritised' with env.collision_system="
            f"{cfg.env.collision_system!r} (lacam and pibt plan following moves: soft only)")
    check_shield(cfg.eval.shield, cfg.env.collision_system, cfg.env.observation)
    icfg = cfg.algo.imitation
    for path in ("algo.imitation.message_dropout", "algo.imitation.gate_top"):
        if not 0.0 <= _get(cfg, path) <= 1.0:
            bad(path, _get(cfg, path), "a number in [0, 1]")
    if icfg.gate_margin is not None and not _number(icfg.gate_margin):
        bad("algo.imitation.gate_margin", icfg.gate_margin, "null or a number")
    if episodes and icfg.gate_score is not None and cfg.comm.gate != "student":
        bad("algo.imitation.gate_score", icfg.gate_score,
            f"null with comm.gate={cfg.comm.gate!r} (only the student gate is learned from a "
            "score)")
    if episodes and (icfg.gate_score is not None or icfg.message_dropout) \
            and cfg.comm.messenger == "none":
        bad("algo.imitation.message_dropout" if icfg.message_dropout else
            "algo.imitation.gate_score", icfg.message_dropout or icfg.gate_score,
            "0 / null with comm.messenger='none' (there is no message)")
    for path in ("algo.imitation.beta_c", "algo.imitation.focal_gamma"):  # 0: off
        value = _get(cfg, path)
        if not _number(value) or not value >= 0:
            bad(path, value, "a number >= 0 (0: off)")
    if episodes and icfg.beta_c > 0 and (cfg.comm.gate != "student" or icfg.message_dropout
                                         or icfg.gate_score is not None):
        bad("algo.imitation.beta_c", icfg.beta_c,
            "0 unless comm.gate='student', algo.imitation.message_dropout=0 and "
            "algo.imitation.gate_score=null (the cost acts on the gate that the cloning loss "
            f"trains; here comm.gate={cfg.comm.gate!r}, message_dropout="
            f"{icfg.message_dropout!r}, gate_score={icfg.gate_score!r})")
    if icfg.agents is not None and (
            not isinstance(icfg.agents, list | tuple) or not icfg.agents
            or not all(_count(n) for n in icfg.agents)
            or len(set(icfg.agents)) != len(icfg.agents)):
        bad("algo.imitation.agents", icfg.agents,
            "null or a list of distinct integers >= 1, e.g. [32,64]")
    if icfg.extra_sets and not episodes:
        bad("algo.imitation.extra_sets", icfg.extra_sets,
            "[] with algo.imitation.episodes=0 (no cloning runs)")
    check_extra_sets(icfg.extra_sets, [(cfg.env.family, n)
                                       for n in icfg.agents or [cfg.env.num_agents]])
    if icfg.round_agents is not None and (
            not isinstance(icfg.round_agents, list | tuple) or not icfg.round_agents
            or not all(_count(n) for n in icfg.round_agents)
            or len(set(icfg.round_agents)) != len(icfg.round_agents)):
        bad("algo.imitation.round_agents", icfg.round_agents,
            "null or a list of distinct integers >= 1, e.g. [64]")
    if icfg.goal_wait_cap is not None and not 0.0 <= icfg.goal_wait_cap < 1.0:
        bad("algo.imitation.goal_wait_cap", icfg.goal_wait_cap, "null or a number in [0, 1)")
    rounds = icfg.rounds
    if not _integer(rounds, 0):
        bad("algo.imitation.rounds", rounds, "an integer >= 0 (0: no data aggregation)")
    if rounds:
        for path in ("algo.imitation.round_episodes", "algo.imitation.round_epochs",
                     "algo.imitation.round_stride"):
            value = _get(cfg, path)
            if not _integer(value, 1):
                bad(path, value, "an integer >= 1")
        if not episodes:
            bad("algo.imitation.rounds", rounds, "0 without demonstrations "
                "(algo.imitation.episodes=0: nothing is cloned to aggregate on)")
    start = icfg.beta_c_start  # after the rounds' checks: the epochs it counts include theirs
    if not _integer(start, 0):
        bad("algo.imitation.beta_c_start", start, "an integer >= 0 (0: from the first epoch)")
    cloning_epochs = icfg.epochs + (rounds * icfg.round_epochs if rounds else 0)
    if start and not (icfg.beta_c > 0 and start < cloning_epochs):
        bad("algo.imitation.beta_c_start", start,
            f"0, or an epoch below the cloning's {cloning_epochs} with algo.imitation.beta_c "
            f"> 0 (here beta_c={icfg.beta_c!r}): else the cost never applies")
    if episodes and recurrent_cell(cfg.comm, cfg.model) is not None:
        bad("algo.imitation.episodes", episodes,
            "0 with a recurrent core (behaviour cloning trains feed-forward policies only)")
    for path in ("algo.lr", "algo.clip_epsilon", "algo.max_grad_norm", "algo.kappa",
                 "comm.teacher.eta", "eval.temperature", "algo.imitation.lr"):
        if not _get(cfg, path) > 0:
            bad(path, _get(cfg, path), "a number > 0")
    if cfg.algo.beta_clone and not (episodes and cfg.algo.total_frames):
        bad("algo.beta_clone", cfg.algo.beta_clone, "0 without PPO after cloning (it needs "
            "algo.imitation.episodes > 0 and algo.total_frames > 0)")
    for path in ("algo.beta_v", "algo.beta_g", "algo.beta_c", "algo.beta_e", "algo.comm_penalty",
                 "algo.beta_clone", "comm.teacher.eps", "env.reward.neighbour_weight"):
        if not _get(cfg, path) >= 0:
            bad(path, _get(cfg, path), "a number >= 0")
    if cfg.algo.num_envs * cfg.algo.rollout_steps < cfg.algo.minibatches:
        bad("algo.minibatches", cfg.algo.minibatches,
            f"at most num_envs * rollout_steps = {cfg.algo.num_envs * cfg.algo.rollout_steps}")
    if recurrent_cell(cfg.comm, cfg.model) is not None:
        check_sequences(cfg.algo)
    if cfg.device != "cpu" and not cfg.device.startswith("cuda"):
        bad("device", cfg.device, "'cpu' or 'cuda[:N]'")
    check_seeds_threads_and_finite(cfg)
    if training:
        check_horizon(cfg)
    return cfg


def sequence_length(algo: AlgoConfig) -> int:
    """``L``, the steps per PPO sequence of a recurrent core: ``bptt_length``, at most the
    whole rollout."""
    return min(algo.bptt_length, algo.rollout_steps)


def check_sequences(algo: AlgoConfig) -> None:
    """For a recurrent core: the rollout cuts into whole chunks of ``L``
    (:func:`sequence_length`) steps, and there are at least ``minibatches`` chunks."""
    length = sequence_length(algo)
    if algo.rollout_steps % length:
        raise ConfigError(
            f"algo.bptt_length={algo.bptt_length} is not valid with algo.rollout_steps="
            f"{algo.rollout_steps}; expected a divisor of rollout_steps (each env's rollout "
            "is cut into whole chunks of bptt_length steps), or >= rollout_steps")
    chunks = algo.num_envs * algo.rollout_steps // length
    if chunks < algo.minibatches:
        raise ConfigError(
            f"algo.minibatches={algo.minibatches} is not valid with a recurrent core; "
            f"expected at most num_envs * rollout_steps / bptt_length = {chunks} (the number "
            f"of {length}-step chunks per rollout)")


def check_seeds_threads_and_finite(cfg: ExperimentConfig) -> None:
    """Seeds are integers >= 0, ``num_threads`` null or >= 1, and no number anywhere in
    the config (``env.map_options`` included) is NaN or infinite."""
    for path in ("seed", "eval.seed"):
        if not _integer(_get(cfg, path), 0):
            raise ConfigError(f"{path}={_get(cfg, path)!r} is not valid; expected an integer >= 0")
    if cfg.num_threads is not None and not _integer(cfg.num_threads, 1):
        raise ConfigError(f"num_threads={cfg.num_threads!r} is not valid; expected null "
                          "(the free cores) or an integer >= 1")
    for path, value in _leaves(asdict(cfg)):
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{path}={value!r} is not valid; expected a finite number")


def _leaves(tree: dict, prefix: str = ""):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def check_horizon(cfg: ExperimentConfig) -> None:
    """Refuse ``env.max_steps > algo.rollout_steps``.

    Training collects with ``reset_at_each_iter=True`` (every iteration starts from fresh
    episodes, which makes a resumed run identical to an uninterrupted one): an episode
    longer than one rollout would be cut at ``rollout_steps`` every time, silently, and
    the agents would never meet the steps beyond it.
    """
    if cfg.env.max_steps > cfg.algo.rollout_steps:
        raise ConfigError(
            f"env.max_steps={cfg.env.max_steps} is longer than algo.rollout_steps="
            f"{cfg.algo.rollout_steps}: every iteration starts from fresh episodes, so each "
            f"episode would be cut at {cfg.algo.rollout_steps} steps; set "
            f"algo.rollout_steps={cfg.env.max_steps} (or more), or env.max_steps<="
            f"{cfg.algo.rollout_steps}")


EXTRA_SET_KEYS = ("family", "agents", "episodes")


def check_extra_sets(extra_sets, taken: list[tuple[str, int]]) -> None:
    """Refuse ``algo.imitation.extra_sets`` unless it is a list of ``{family, agents,
    episodes}``: a map family (not ``file``, whose map options are the env's own), an agent
    count >= 1 and a number of episodes >= 1, each (family, count) once, none of ``taken``
    (the sets of ``algo.imitation.agents`` on ``env.family``)."""
    path = "algo.imitation.extra_sets"
    example = "e.g. [{family:benchmark_mazes,agents:32,episodes:500}]"
    if not isinstance(extra_sets, list | tuple):
        raise ConfigError(f"{path}={extra_sets!r} is not valid; expected a list, {example}")
    families = sorted(set(MAP_FAMILY_NAMES) - {"file"})
    for i, extra in enumerate(extra_sets):
        where = f"{path}[{i}]"
        if not isinstance(extra, dict) or sorted(extra) != sorted(EXTRA_SET_KEYS):
            raise ConfigError(f"{where}={extra!r} is not valid; expected the keys "
                              f"{list(EXTRA_SET_KEYS)}, {example}")
        if extra["family"] not in families:
            raise ConfigError(f"{where}.family={extra['family']!r} is not valid; expected "
                              f"one of {families}")
        for name in ("agents", "episodes"):
            n = extra[name]
            if not _count(n):
                raise ConfigError(f"{where}.{name}={n!r} is not valid; expected an integer "
                                  ">= 1")
        here = (extra["family"], extra["agents"])
        if here in taken:
            raise ConfigError(f"{where}={extra!r} is not valid; expected a (family, agents) "
                              f"that no other demonstration set has (taken: {taken})")
        taken = [*taken, here]


def _integer(value, low: int) -> bool:
    """Whether ``value`` is an integer (not a bool) of at least ``low``."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


def _number(value) -> bool:
    """Whether ``value`` is a real number: an int or a float, not a bool, not NaN."""
    return isinstance(value, int | float) and not isinstance(value, bool) and value == value


def _count(n) -> bool:
    """Whether ``n`` is an integer >= 1: an agent count or a number of episodes."""
    return _integer(n, 1)


def _get(cfg, path: str):
    value = cfg
    for part in path.split("."):
        value = getattr(value, part)
    return value


def planned_iterations(algo) -> int:
    """The number of iterations of a run: ``ceil(total_frames / (num_envs * rollout_steps))``."""
    return math.ceil(algo.total_frames / (algo.num_envs * algo.rollout_steps))
