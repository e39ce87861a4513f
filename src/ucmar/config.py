"""Typed configuration: the dataclasses are the one source of every default.

``ExperimentConfig()`` is the experiment that ``python -m ucmar.run`` runs without
overrides. The YAML files of ``conf/`` hold only what a preset changes from these
defaults (Hydra merges each group file onto the dataclass schema; :func:`comm_preset` and
:func:`env_preset` do the same merge without Hydra). Hydra checks types against the
schemas; :func:`validate` then checks ranges and choices, so that a bad value stops a run
before any work starts with a message that names the value and what is allowed. The valid
choices of every option are written once, in :data:`CHOICES` (the modules import their
tuples from here). ``docs/configuration.md`` is the reference of every field.

This module imports neither torch nor the strategy registry: strategy names are checked
where strategies are built (:func:`ucmar.strategies.build_policy`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig, OmegaConf

from ucmar.errors import BadInputError

CONF_DIR = Path(__file__).resolve().parent / "conf"

# --- the valid choices of every option with a fixed set of values (written once)
ON_TARGET = ("finish", "nothing")
COLLISION_SYSTEMS = ("priority", "block_both", "soft")
MESSENGERS = ("none", "attention", "tarmac", "ic3net")
GATES = ("constant", "random", "student", "ic3net")
GATE_MODES = ("straight_through", "soft", "sampled")
MESSAGE_INITS = ("orthogonal", "default")
DISTANCES = ("chebyshev", "manhattan", "euclidean")
TEACHER_TARGETS = ("binary", "soft", "action_flip", "magnitude", "kl", "advantage")
# what the student gate learns from under imitation (ucmar.losses.imitation_gate)
IMITATION_GATE_SCORES = ("gain", "kl", "dh")
RECURRENT_CELLS = ("gru", "lstm")
ENCODERS = ("cnn", "mlp")
PRECISIONS = ("fp32", "bf16")  # what the encoder runs in
PRECISION_OPTIONS = ("auto", *PRECISIONS)  # algo.precision: auto chooses for the machine
SCHEDULES = ("constant", "linear")  # ucmar.training.schedules
# the planners behaviour cloning imitates (ucmar.envs.experts)
EXPERTS = ("prioritised", "lacam", "pibt")
# observation name -> channels C of its (C, S, S) view: the paper's 3 (obstacles, agents,
# goal), or those plus 4 guidance channels (one per move; ucmar.envs.pogema)
OBSERVATION_CHANNELS = {"pogema": 3, "guided": 7}
OBSERVATIONS = tuple(OBSERVATION_CHANNELS)
LOGGER_BACKENDS = ("csv", "wandb", "tensorboard", "none")
LOGGER_MODES = ("offline", "online", "disabled")


@dataclass
class RewardConfig:
    """The per-agent reward ``r_i = goal * (on_goal_i(t) - on_goal_i(t-1))
    + shaping * (dist_i(t-1) - dist_i(t)) - step_cost`` for an agent active at ``t-1``.

    ``goal`` is POGEMA's goal reward (1 on arrival; under ``on_target="nothing"`` an agent
    that steps off its goal loses it again). ``shaping`` adds potential-based shaping on
    the shortest-path distance to the goal (it leaves the optimal policy unchanged).
    ``team=True`` gives every agent the mean of the individual rewards.
    ``neighbour_weight`` (beyond the paper) adds to each agent's reward that weight times
    the mean reward of the other agents within its view (Chebyshev distance at most
    ``obs_radius`` after the move): a share in the progress of the agents it can block.

    These class defaults are POGEMA's own reward (what :class:`~ucmar.envs.PogemaEnv`
    gives without a ``reward``); the experiments' default is :class:`EnvConfig`'s.
    """

    goal: float = 1.0
    step_cost: float = 0.0
    shaping: float = 0.0
    team: bool = False
    neighbour_weight: float = 0.0  # r_i + w * mean_{j in view of i, j != i} r_j; 0 = off
    # discount of the shaping potential, gamma Phi(s') - Phi(s): 1.0 = the undiscounted
    # potential, the plain progress d(t-1) - d(t) (default: it learned better, see
    # docs/experiment-log.md); null = algo.gamma (filled in by to_dataclass)
    gamma: float | None = 1.0


@dataclass
class EnvConfig:
    """The env of :class:`~ucmar.envs.PogemaEnv`; ``map_options`` go to the family's map
    generator (each family's own defaults, e.g. ``density``, live there)."""

    family: str = "random"
    num_agents: int = 8
    size: int | None = 12  # null: the family's default size
    max_steps: int = 64
    on_target: str = "finish"
    collision_system: str = "priority"
    obs_radius: int = 5
    reward: RewardConfig = field(default_factory=lambda: RewardConfig(shaping=0.1))
    observation: str = "pogema"  # pogema (the paper's 3 channels) | guided (+4 guidance)
    map_options: dict[str, Any] = field(default_factory=dict)


@dataclass
class SelectorConfig:
    radius: float | None = 5.0  # R_comm; null = all active agents
    top_k: int | None = 4  # k; null = all within the radius
    distance: str = "chebyshev"


@dataclass
class TeacherConfig:
    # binary (BCE) | soft (MSE) | action_flip (BCE) | magnitude | kl | advantage (BCE)
    target: str = "binary"
    eps: float = 0.0  # margin of the binary target (Eq. 29), used when percentile is null
    eta: float = 0.1  # temperature of the soft target (Eq. 30)
    percentile: float | None = 75.0  # binary: threshold dH at this batch percentile (not eps)
    class_balanced: bool = True  # binary targets: each class weighs 1/2 in the gate loss
    weight_half_life: int | None = None  # frames over which beta_g halves; null: constant


@dataclass
class CommConfig:
    name: str = "ucmar"
    messenger: str = "attention"  # none | attention | tarmac | ic3net
    gate: str = "student"  # constant | random | student | ic3net
    gate_value: float = 1.0  # for gate=constant
    gate_p: float = 0.5  # for gate=random
    tau_g: float = 0.5  # hard-gate threshold at execution (Eq. 21)
    # student gate only: the threshold at held-out evaluation and in the exported policies
    # (beyond the paper: an operating point on the gate's cost-utility curve, chosen on
    # validation maps); null: tau_g, the threshold that training used
    tau_exec: float | None = None
    gate_detach: bool = True  # the student gate reads z_obs without gradient (G_phi only)
    # straight_through (hard g, ST gradient) | soft (g_hat) | sampled (g ~ Bernoulli(g_hat), ST)
    gate_mode: str = "straight_through"
    # student gate only: collection also opens a closed gate with this probability (beyond
    # the paper; replayed in the loss, never at execution); 0: the paper's gate
    gate_explore: float = 0.0
    message_init: str = "orthogonal"  # orthogonal (live message path) | default (PyTorch's)
    # attention, tarmac, ic3net: clip c of the sender offsets embedded in the messages (beyond
    # the papers: Shaw et al. 2018's relative positions); null: the papers' position-free
    # messages. No effect with messenger=none, which sends nothing (as the selector's options)
    relative_position: int | None = None
    rounds: int = 2  # TarMAC rounds
    # the strategy's own recurrent cell (the recurrent IC3Net / TarMAC of their papers):
    # null | gru | lstm; fills model.recurrent when that is null (recurrent_cell)
    core: str | None = None
    selector: SelectorConfig = field(default_factory=SelectorConfig)
    teacher: TeacherConfig = field(default_factory=TeacherConfig)


@dataclass
class ModelConfig:
    hidden: int = 64  # d, the size of z_obs
    conv_channels: int = 16
    encoder: str = "cnn"  # cnn (the paper's CNN + MLP) | mlp
    message_dim: int = 64
    recurrent: str | None = None  # null | gru | lstm
    quantiles: int = 16  # K
    centralised_critic: bool = False
    # the critic predicts standardised returns (running mean / std of its targets, MAPPO's
    # value normalisation; beyond the paper); algo.kappa is then in return-std units
    value_norm: bool = False


@dataclass
class ImitationConfig:
    """Behaviour cloning of prioritised planning before PPO (beyond the paper; SCRIMP and
    PRIMAL imitate a centralised planner too): ``ucmar.training.imitation``."""

    episodes: int = 0  # demonstration episodes (instances the planner solves); 0: none
    epochs: int = 4  # passes over the demonstrations
    minibatch: int = 32  # env steps (each with all N agents) per update
    lr: float = 1e-3
    attempts: int = 10  # priority orders / searches / rollouts the planner tries per instance
    # the planner imitated: prioritised | lacam | pibt (lacam and pibt: collision_system soft)
    expert: str = "prioritised"
    critic: bool = True  # also fit the critic to the demonstrations' discounted returns
    # the folder of the on-disk demonstration cache, shared by runs (keyed by everything
    # that determines the demonstrations); null: plan them in every run, keep nothing
    cache: str | None = "~/.cache/ucmar/demonstrations"
    # the share of agent-steps cloned without their message (pi_obs instead of pi_full),
    # so that the policy acts well with its gate open or shut (beyond the paper)
    message_dropout: float = 0.0
    # the student gate learned under imitation (ucmar.losses.imitation_gate; beyond the
    # paper): null: not trained while cloning; gain: log pi_full(a*) - log pi_obs(a*) of the
    # expert's action; kl: KL(pi_full || pi_obs); dh: the paper's top-2 entropy reduction
    gate_score: str | None = None
    gate_top: float = 0.5  # the share of informative agent-steps labelled "open"
    gate_margin: float | None = None  # instead of gate_top: label score > margin "open"


@dataclass
class AlgoConfig:
    total_frames: int = 100_000  # env steps summed over the env batch; 0: imitation alone
    num_envs: int = 16
    rollout_steps: int = 64
    epochs: int = 4
    minibatches: int = 4
    # recurrent cores only: the PPO minibatches are chunks of this many consecutive steps
    # of one env, and the core is backpropagated through them (truncated BPTT); 1 = the
    # one-step backpropagation of before; longer than rollout_steps = the whole rollout
    bptt_length: int = 16
    lr: float = 3e-4
    lr_schedule: str = "constant"  # constant | linear (to 0 at the end of the run)
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    max_grad_norm: float = 0.5
    normalize_advantage: bool = True
    beta_v: float = 0.5  # critic loss weight
    beta_g: float = 1.0  # gate (teacher) loss weight
    beta_c: float = 0.0  # communication regulariser weight (Eq. 38)
    beta_e: float = 0.01  # entropy bonus weight
    entropy_schedule: str = "constant"  # constant | linear: beta_e decays to 0 over the run
    comm_penalty: float = 0.0  # lambda of Eq. 12, per open gate per agent-step
    # quantile Huber threshold, in return units; small, so that the heads learn quantiles
    # (kappa = 1 with returns of order 1 keeps the loss quadratic: expectiles, biased mean)
    kappa: float = 0.05
    # auto | fp32 | bf16: bf16 autocast of the observation encoder; auto takes bf16 only
    # where the hardware runs it natively (ucmar.compute.resolve_precision)
    precision: str = "auto"
    compile: bool = False  # torch.compile the observation encoder (eager on failure)
    imitation: ImitationConfig = field(default_factory=ImitationConfig)


@dataclass
class LoggerConfig:
    backend: str = "csv"  # csv | wandb | tensorboard | none (CSV is always written)
    mode: str = "offline"  # wandb mode: offline | online | disabled
    project: str = "ucmar"
    progress: bool = True


@dataclass
class EvalConfig:
    episodes: int = 32
    num_envs: int = 8
    seed: int = 0
    references: bool = True  # also evaluate a uniform random policy and A*
    greedy: bool = False  # take the most likely action instead of sampling
    temperature: float = 1.0  # sampled actions from softmax(logits / T); greedy ignores it


@dataclass
class ExperimentConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    comm: CommConfig = field(default_factory=CommConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    seed: int = 0
    device: str = "cpu"
    run_dir: str = "."
    resume: bool = False
    checkpoint_every: int = 10  # iterations between checkpoints
    num_threads: int | None = None


CHOICES = {
    "env.on_target": ON_TARGET,
    "env.collision_system": COLLISION_SYSTEMS,
    "env.observation": OBSERVATIONS,
    "comm.messenger": MESSENGERS,
    "comm.gate": GATES,
    "comm.gate_mode": GATE_MODES,
    "comm.message_init": MESSAGE_INITS,
    "comm.selector.distance": DISTANCES,
    "comm.teacher.target": TEACHER_TARGETS,
    "comm.core": (None, *RECURRENT_CELLS),
    "model.recurrent": (None, *RECURRENT_CELLS),
    "model.encoder": ENCODERS,
    "algo.precision": PRECISION_OPTIONS,
    "algo.imitation.gate_score": (None, *IMITATION_GATE_SCORES),
    "algo.lr_schedule": SCHEDULES,
    "algo.entropy_schedule": SCHEDULES,
    "algo.compile": (False, True),
    "logger.backend": LOGGER_BACKENDS,
    "logger.mode": LOGGER_MODES,
    "algo.imitation.expert": EXPERTS,
}


class ConfigError(BadInputError):
    """A configuration value is out of range or not one of the valid choices."""


def to_dataclass(cfg: DictConfig | dict | ExperimentConfig) -> ExperimentConfig:
    """An :class:`ExperimentConfig` from a Hydra/OmegaConf config or a plain dict, with
    ``env.reward.gamma`` and ``model.recurrent`` filled in where they are null and another
    value decides them (:func:`resolve_shaping_gamma`, :func:`resolve_recurrent_cell`)."""
    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    if not isinstance(cfg, ExperimentConfig):
        cfg = _build(ExperimentConfig(), cfg)
    return resolve_recurrent_cell(resolve_shaping_gamma(cfg))


def recurrent_cell(comm: CommConfig, model: ModelConfig) -> str | None:
    """The recurrent core a policy gets: ``model.recurrent``, or where that is null the
    strategy's own ``comm.core`` (``ic3net_rnn``: lstm, ``tarmac_rnn``: gru); None for a
    feed-forward policy."""
    return model.recurrent if model.recurrent is not None else comm.core


def resolve_recurrent_cell(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` with ``model.recurrent`` set to :func:`recurrent_cell` (a copy; ``cfg``
    itself if nothing changes), so that the config a run writes names its core."""
    cell = recurrent_cell(cfg.comm, cfg.model)
    if cell == cfg.model.recurrent:
        return cfg
    return replace(cfg, model=replace(cfg.model, recurrent=cell))


def resolve_shaping_gamma(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` with ``env.reward.gamma=null`` replaced by ``algo.gamma`` (a copy; ``cfg``
    itself if there is nothing to fill): potential-based shaping must use the learner's
    discount to leave the optimal policy unchanged (Ng et al., 1999)."""
    if cfg.env.reward.gamma is not None:
        return cfg
    reward = replace(cfg.env.reward, gamma=cfg.algo.gamma)
    return replace(cfg, env=replace(cfg.env, reward=reward))


def _build(default, data: dict):
    """``default`` (a dataclass instance) with the values of ``data``, nested dicts merged
    onto the nested defaults: the merge Hydra does onto the schema."""
    known = {f.name for f in fields(default)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown config key(s) {unknown} in {type(default).__name__}; "
                          f"valid keys: {sorted(known)}")
    changes = {}
    for name, value in data.items():
        current = getattr(default, name)
        nested = is_dataclass(current) and isinstance(value, dict)
        changes[name] = _build(current, value) if nested else value
    return replace(default, **changes)


def as_dict(cfg: ExperimentConfig) -> dict:
    return asdict(cfg)


def _preset(group: str, name: str) -> dict:
    path = CONF_DIR / group / f"{name}.yaml"
    if not path.is_file():
        presets = sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))
        raise ConfigError(f"{group}={name!r} has no preset; expected one of {presets}")
    return yaml.safe_load(path.read_text()) or {}


def comm_preset(name: str) -> CommConfig:
    """The :class:`CommConfig` of strategy ``name``: ``conf/comm/{name}.yaml`` merged onto
    the defaults, as Hydra composes ``comm={name}`` (the files are the one place where each
    strategy's settings are written down)."""
    return _build(ExperimentConfig(), {"comm": _preset("comm", name)}).comm


def env_preset(name: str) -> EnvConfig:
    """The :class:`EnvConfig` of ``conf/env/{name}.yaml`` merged onto the defaults, as
    Hydra composes ``env={name}`` (``reward.gamma`` stays as written: null means the
    experiment's ``algo.gamma``, filled in by :func:`to_dataclass`)."""
    return _build(ExperimentConfig(), {"env": _preset("env", name)}).env


def env_name(env: EnvConfig | dict) -> str:
    """The family, with the map's name for the file family (``file-room-8x8``)."""
    env = asdict(env) if isinstance(env, EnvConfig) else env
    family = env.get("family", "?")
    map_name = (env.get("map_options") or {}).get("map_name")
    return f"file-{map_name}" if family == "file" and map_name else family


def env_label(env: EnvConfig | dict) -> str:
    """``<family>_n<N>`` (``file-<map_name>_n<N>`` for maps from a file): the name of an
    evaluation folder."""
    env = asdict(env) if isinstance(env, EnvConfig) else env
    return f"{env_name(env)}_n{env['num_agents']}"


def validate(cfg: ExperimentConfig, *, training: bool = True) -> ExperimentConfig:
    """Check ranges and choices; raise :class:`ConfigError` naming the first bad value.

    ``training=False`` (evaluation of a trained checkpoint) skips the checks that concern
    collection only (:func:`check_horizon`): evaluation runs whole episodes of any length.
    """
    from ucmar.envs.maps import MAP_FAMILIES  # light: numpy and the map generators

    def bad(path, value, allowed):
        raise ConfigError(f"{path}={value!r} is not valid; expected {allowed}")

    if cfg.env.family not in MAP_FAMILIES:
        bad("env.family", cfg.env.family, f"one of {sorted(MAP_FAMILIES)}")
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
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            bad(path, value, "an integer >= 1")
    sel = cfg.comm.selector
    if sel.radius is not None and not sel.radius >= 0:
        bad("comm.selector.radius", sel.radius, "a number >= 0, or null for all agents")
    if sel.top_k is not None and (not isinstance(sel.top_k, int) or sel.top_k < 1):
        bad("comm.selector.top_k", sel.top_k, "an integer >= 1, or null for all in radius")
    offset_clip = cfg.comm.relative_position
    if offset_clip is not None:
        if not isinstance(offset_clip, int) or isinstance(offset_clip, bool) or offset_clip < 1:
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
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 0:
        bad("algo.imitation.episodes", episodes, "an integer >= 0 (0: no imitation)")
    frames = cfg.algo.total_frames
    if not isinstance(frames, int) or isinstance(frames, bool) or frames < (0 if episodes else 1):
        bad("algo.total_frames", frames, "an integer >= 1 (0 only with algo.imitation.episodes "
            "> 0: behaviour cloning alone, no PPO)")
    expert = cfg.algo.imitation.expert
    if episodes and expert != "prioritised" and cfg.env.collision_system != "soft":
        bad("algo.imitation.expert", expert, "'prioritised' with env.collision_system="
            f"{cfg.env.collision_system!r} (lacam and pibt plan following moves: soft only)")
    icfg = cfg.algo.imitation
    for path in ("algo.imitation.message_dropout", "algo.imitation.gate_top"):
        if not 0.0 <= _get(cfg, path) <= 1.0:
            bad(path, _get(cfg, path), "a number in [0, 1]")
    if episodes and icfg.gate_score is not None and cfg.comm.gate != "student":
        bad("algo.imitation.gate_score", icfg.gate_score,
            f"null with comm.gate={cfg.comm.gate!r} (only the student gate is learned from a "
            "score)")
    if episodes and (icfg.gate_score is not None or icfg.message_dropout) \
            and cfg.comm.messenger == "none":
        bad("algo.imitation.message_dropout" if icfg.message_dropout else
            "algo.imitation.gate_score", icfg.message_dropout or icfg.gate_score,
            "0 / null with comm.messenger='none' (there is no message)")
    if episodes and recurrent_cell(cfg.comm, cfg.model) is not None:
        bad("algo.imitation.episodes", episodes,
            "0 with a recurrent core (behaviour cloning trains feed-forward policies only)")
    for path in ("algo.lr", "algo.clip_epsilon", "algo.max_grad_norm", "algo.kappa",
                 "comm.teacher.eta", "eval.temperature", "algo.imitation.lr"):
        if not _get(cfg, path) > 0:
            bad(path, _get(cfg, path), "a number > 0")
    for path in ("algo.beta_v", "algo.beta_g", "algo.beta_c", "algo.beta_e", "algo.comm_penalty",
                 "comm.teacher.eps", "env.reward.neighbour_weight"):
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
    def is_int(v):
        return isinstance(v, int) and not isinstance(v, bool)

    for path in ("seed", "eval.seed"):
        if not is_int(_get(cfg, path)) or _get(cfg, path) < 0:
            raise ConfigError(f"{path}={_get(cfg, path)!r} is not valid; expected an integer >= 0")
    if cfg.num_threads is not None and (not is_int(cfg.num_threads) or cfg.num_threads < 1):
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


def _get(cfg, path: str):
    value = cfg
    for part in path.split("."):
        value = getattr(value, part)
    return value


def planned_iterations(algo) -> int:
    """The number of iterations of a run: ``ceil(total_frames / (num_envs * rollout_steps))``."""
    return math.ceil(algo.total_frames / (algo.num_envs * algo.rollout_steps))
