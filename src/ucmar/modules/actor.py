"""Builder composing the actor: encoder -> [core] -> [neighbours] -> gate -> messenger ->
fusion -> head, wrapped in a TorchRL :class:`~torchrl.modules.ProbabilisticActor`."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch.distributions import Categorical
from torchrl.modules import ProbabilisticActor

from ucmar import keys
from ucmar.config import (
    GATES,
    MESSENGERS,
    OBSERVATION_CHANNELS,
    CommConfig,
    EnvConfig,
    ModelConfig,
    SelectorConfig,
)
from ucmar.modules.encoder import ObservationEncoder
from ucmar.modules.fusion import MessageFusion
from ucmar.modules.gates import ConstantGate, IC3NetGate, RandomGate, StudentGate
from ucmar.modules.heads import PolicyHead
from ucmar.modules.messenger import (
    AttentionMessenger,
    IC3NetAggregator,
    TarMACMessenger,
    ZeroMessenger,
)
from ucmar.modules.neighbours import NeighbourSelector
from ucmar.modules.recurrent import RecurrentCore


@dataclass
class ActorParts:
    """What :func:`build_actor` returns.

    Attributes:
        actor: the :class:`ProbabilisticActor` (Categorical over ``logits``; writes
            ``("agents", "action")`` and ``("agents", "sample_log_prob")``).
        trunk: :class:`TensorDictSequential` from the observation to ``z_fuse`` (what a
            critic reading ``z_obs`` / ``z_fuse`` must run first, e.g. for GAE on ``next``).
        encoder, core, selector, gate, messenger, fusion, head: the pieces (``core`` and
            ``selector`` may be None). ``head`` and ``fusion`` feed :class:`TeacherGateLoss`.
    """

    actor: ProbabilisticActor
    trunk: TensorDictSequential
    encoder: ObservationEncoder
    core: RecurrentCore | None
    selector: NeighbourSelector | None
    gate: TensorDictModuleBase
    messenger: TensorDictModuleBase
    fusion: MessageFusion
    head: PolicyHead


def _make_gate(gate: str, d: int, gate_value: float, gate_p: float, tau_g: float,
               gate_detach: bool = True,
               gate_mode: str = CommConfig.gate_mode,
               gate_explore: float = CommConfig.gate_explore,
               tau_exec: float | None = CommConfig.tau_exec) -> TensorDictModuleBase:
    """The gate named ``gate`` (one of :data:`ucmar.config.GATES`)."""
    if gate == "constant":
        return ConstantGate(gate_value)
    if gate == "random":
        return RandomGate(gate_p)
    if gate == "student":
        return StudentGate(d, hidden=d, threshold=tau_g, detach_input=gate_detach,
                           mode=gate_mode, explore=gate_explore, execution_threshold=tau_exec)
    if gate == "ic3net":
        return IC3NetGate(d)
    raise ValueError(f"gate={gate!r} is not valid; expected one of {list(GATES)}")


def _make_messenger(messenger: str, d: int, d_msg: int, rounds: int,
                    tarmac_neighbours: bool,
                    init: str = CommConfig.message_init,
                    relative_position: int | None = CommConfig.relative_position,
                    ) -> TensorDictModuleBase:
    """The messenger named ``messenger`` (one of :data:`ucmar.config.MESSENGERS`); every
    one but ``none`` (which sends nothing) uses the offset clip ``relative_position``."""
    if messenger == "none":  # no message, so no sender offsets: relative_position is moot
        return ZeroMessenger(d_msg)
    if messenger == "attention":
        return AttentionMessenger(d, d_msg=d_msg, init=init,
                                  relative_position=relative_position)
    if messenger == "tarmac":
        return TarMACMessenger(d, d_msg=d_msg, rounds=rounds, use_neighbours=tarmac_neighbours,
                               init=init, relative_position=relative_position)
    if messenger == "ic3net":
        return IC3NetAggregator(d, d_msg=d_msg, init=init, relative_position=relative_position)
    raise ValueError(f"messenger={messenger!r} is not valid; expected one of {list(MESSENGERS)}")


def build_actor(
    messenger: str = CommConfig.messenger,
    gate: str = CommConfig.gate,
    *,
    gate_value: float = CommConfig.gate_value,
    gate_p: float = CommConfig.gate_p,
    tau_g: float = CommConfig.tau_g,
    tau_exec: float | None = CommConfig.tau_exec,
    gate_detach: bool = CommConfig.gate_detach,
    gate_mode: str = CommConfig.gate_mode,
    gate_explore: float = CommConfig.gate_explore,
    message_init: str = CommConfig.message_init,
    relative_position: int | None = CommConfig.relative_position,
    rounds: int = CommConfig.rounds,
    radius: float | None = None,
    top_k: int | None = None,
    distance: str = SelectorConfig.distance,
    tarmac_neighbours: bool = False,
    d: int = ModelConfig.hidden,
    conv_channels: int = ModelConfig.conv_channels,
    encoder_kind: str = ModelConfig.encoder,
    message_dim: int = ModelConfig.message_dim,
    recurrent: str | None = ModelConfig.recurrent,
    in_channels: int = OBSERVATION_CHANNELS[EnvConfig.observation],
    obs_size: int = 2 * EnvConfig.obs_radius + 1,
    n_actions: int = 5,
    action_spec=None,
    messenger_module: TensorDictModuleBase | None = None,
    gate_module: TensorDictModuleBase | None = None,
) -> ActorParts:
    """Compose an actor for one communication strategy (the presets of the paper's seven
    are the YAML files of ``conf/comm``, see :func:`ucmar.strategies.build_strategy`).

    The neighbour selector is built for ``messenger="attention"`` (and for TarMAC with
    ``tarmac_neighbours=True``); TarMAC and IC3Net otherwise range over all active agents
    as in their originals. The gate runs before the messenger because IC3Net's aggregator
    masks senders with it (the student gate depends on ``z_obs`` only, so the order does
    not matter for it).

    Args:
        messenger: ``"none"``, ``"attention"``, ``"tarmac"`` or ``"ic3net"``.
        gate: ``"constant"`` (``gate_value``), ``"random"`` (``gate_p``), ``"student"``
            (threshold ``tau_g``; ``tau_exec``, when set, at execution: inside
            :func:`~ucmar.modules.gates.hard_gates`) or ``"ic3net"``.
        gate_detach: the student gate reads ``z_obs`` without gradient (see
            :class:`StudentGate`).
        gate_mode: the student gate's weight, ``"straight_through"`` (the hard ``g`` with a
            straight-through gradient, in training and execution) or ``"soft"`` (``g_hat``
            in training, ``g`` in execution); see :class:`StudentGate`.
        gate_explore: the student gate's exploration probability in collection (replayed in
            the loss, 0 at execution); see :class:`StudentGate`.
        message_init: ``"orthogonal"`` or ``"default"``, the init of the messenger's value
            path and of the fusion (:mod:`ucmar.modules.message_init`).
        relative_position: the messenger's offset clip ``c`` (sender offsets in the
            messages, beyond the papers: see :class:`AttentionMessenger`,
            :class:`TarMACMessenger`, :class:`IC3NetAggregator`), or None (the papers);
            no effect with ``messenger="none"``, which sends nothing. The messengers read
            ``position``, which the env always provides.
        rounds: TarMAC rounds.
        radius, top_k, distance: :class:`NeighbourSelector` options.
        tarmac_neighbours: restrict TarMAC to the selected neighbours (plus itself).
        d: size of ``z_obs`` (and of ``z_fuse``, and of the recurrent state).
        conv_channels: encoder conv channels.
        encoder_kind: ``"cnn"`` (the paper's CNN + MLP) or ``"mlp"`` (see
            :class:`ObservationEncoder`).
        message_dim: size of ``Msg``.
        recurrent: None, ``"gru"`` or ``"lstm"`` (:class:`RecurrentCore` over ``z_obs``).
        in_channels, obs_size, n_actions: observation channels ``C`` (3 for
            ``env.observation=pogema``, 7 for ``guided``), side ``S``, actions.
        action_spec: optional action spec handed to the :class:`ProbabilisticActor`.
        messenger_module: a messenger of one's own (a TensorDict module reading
            ``z_obs`` and the selector's keys, writing ``message`` ``(*B, N, message_dim)``)
            used instead of the one named ``messenger``; the neighbour selector is then
            built. How a strategy plugs in its own module: :mod:`ucmar.strategies`.
        gate_module: a gate of one's own (writing ``gate``, ``gate_prob``,
            ``gate_weight``) used instead of the one named ``gate``.

    The defaults are those of :class:`~ucmar.config.CommConfig` and
    :class:`~ucmar.config.ModelConfig`, except ``radius=None`` and ``top_k=None`` (all
    agents; the ucmar preset's selector is in ``conf/comm/ucmar.yaml``).
    """
    encoder = ObservationEncoder(in_channels, obs_size, d, conv_channels, kind=encoder_kind)
    core = RecurrentCore(d, cell=recurrent) if recurrent is not None else None
    if gate_module is None:
        gate_module = _make_gate(gate, d, gate_value, gate_p, tau_g, gate_detach, gate_mode,
                                 gate_explore, tau_exec)
    needs_selector = messenger == "attention" or (messenger == "tarmac" and tarmac_neighbours)
    if messenger_module is None:
        messenger_module = _make_messenger(messenger, d, message_dim, rounds, tarmac_neighbours,
                                           message_init, relative_position)
    else:
        needs_selector = True
    selector = NeighbourSelector(radius, top_k, distance) if needs_selector else None
    fusion = MessageFusion(d, d_msg=message_dim, init=message_init)
    head = PolicyHead(d, n_actions, hidden=d)
    pieces = [encoder, core, selector, gate_module, messenger_module, fusion]
    trunk = TensorDictSequential(*(p for p in pieces if p is not None))
    actor = ProbabilisticActor(
        TensorDictSequential(trunk, head),
        in_keys=[keys.LOGITS],
        out_keys=[keys.ACTION],
        spec=action_spec,
        distribution_class=Categorical,
        return_log_prob=True,
        log_prob_key=keys.SAMPLE_LOG_PROB,
    )
    return ActorParts(
        actor, trunk, encoder, core, selector, gate_module, messenger_module, fusion, head
    )
