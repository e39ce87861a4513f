import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type

from ucmar import keys
from ucmar.config import ConfigError, ModelConfig, comm_preset
from ucmar.losses import TeacherGateLoss
from ucmar.modules import (
    AttentionMessenger,
    ConstantGate,
    IC3NetAggregator,
    IC3NetGate,
    RandomGate,
    RecurrentCore,
    ResidualQuantileCritic,
    StudentGate,
    TarMACMessenger,
    ZeroMessenger,
    build_actor,
)
from ucmar.strategies import STRATEGIES, build_strategy

SMALL = dict(d=16, message_dim=8, conv_channels=4)


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_every_strategy_runs_with_leading_dims(name, agent_td):
    parts = build_strategy(name, **SMALL)
    td = parts.actor(agent_td(batch=(2, 3), n=4))
    assert td.get(keys.LOGITS).shape == (2, 3, 4, 5)
    assert td.get(keys.ACTION).shape == (2, 3, 4)
    assert td.get(keys.SAMPLE_LOG_PROB).shape == (2, 3, 4)
    for key in (keys.GATE, keys.GATE_PROB, keys.GATE_WEIGHT):
        assert td.get(key).shape == (2, 3, 4, 1)
    assert td.get(keys.Z_FUSE).shape == td.get(keys.Z_OBS).shape == (2, 3, 4, 16)
    if name == "ic3net":
        assert td.get(keys.GATE_LOG_PROB).shape == (2, 3, 4)


def test_none_strategy_is_exactly_local(agent_td):
    parts = build_strategy("none", **SMALL)
    td = parts.actor(agent_td(n=5))
    assert torch.equal(td.get(keys.Z_FUSE), td.get(keys.Z_OBS))
    assert td.get(keys.GATE).eq(0).all()


GATE_CLASSES = {"constant": ConstantGate, "random": RandomGate, "student": StudentGate,
                "ic3net": IC3NetGate}
MESSENGER_CLASSES = {"none": ZeroMessenger, "attention": AttentionMessenger,
                     "tarmac": TarMACMessenger, "ic3net": IC3NetAggregator}


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_strategy_actor_is_built_from_its_preset(name):
    """Every piece of the actor follows conf/comm/<name>.yaml (read via comm_preset)."""
    preset = comm_preset(name)
    parts = build_strategy(name)
    assert type(parts.gate) is GATE_CLASSES[preset.gate]
    assert type(parts.messenger) is MESSENGER_CLASSES[preset.messenger]
    if preset.gate == "constant":
        assert parts.gate.value == preset.gate_value
    if preset.gate == "random":
        assert parts.gate.p == preset.gate_p
    if preset.gate == "student":
        assert parts.gate.threshold == preset.tau_g
    if preset.messenger == "tarmac":
        assert parts.messenger.rounds == preset.rounds
    # the selector exists for attention only (TarMAC and IC3Net range over all agents)
    assert (parts.selector is not None) == (preset.messenger == "attention")
    if parts.selector is not None:
        sel = preset.selector
        assert (parts.selector.radius, parts.selector.top_k, parts.selector.distance) == (
            sel.radius, sel.top_k, sel.distance)


def test_build_strategy_overrides_and_refusals():
    assert build_strategy("random", gate_p=0.25).gate.p == 0.25
    with pytest.raises(ConfigError, match="'bogus' has no preset; expected one of"):
        build_strategy("bogus")
    with pytest.raises(ValueError, match=r"messenger='transformer' is not valid; expected one "
                                         r"of \['none', 'attention', 'tarmac', 'ic3net'\]"):
        build_actor(messenger="transformer")
    with pytest.raises(ValueError, match=r"gate='always_on' is not valid; expected one of "
                                         r"\['constant', 'random', 'student', 'ic3net'\]"):
        build_actor(gate="always_on")


def test_build_actor_defaults_are_the_config_defaults(agent_td):
    """build_actor() with no argument is the default ModelConfig's network (16 channels)."""
    parts = build_actor()
    assert parts.encoder.net[0].out_channels == ModelConfig().conv_channels == 16
    td = parts.actor(agent_td(batch=(1,), n=3))
    assert td.get(keys.Z_OBS).shape[-1] == ModelConfig().hidden == 64
    assert td.get(keys.MESSAGE).shape[-1] == ModelConfig().message_dim == 64


class CountingMessenger(TensorDictModuleBase):
    """A messenger of one's own: the mean of the neighbours' z_obs, projected; counts calls."""

    def __init__(self, d, d_msg):
        super().__init__()
        self.in_keys, self.out_keys = [keys.Z_OBS], [keys.MESSAGE]
        self.proj = torch.nn.Linear(d, d_msg)
        self.calls = 0

    def forward(self, td):
        self.calls += 1
        z = td.get(keys.Z_OBS)
        td.set(keys.MESSAGE, self.proj(z.mean(-2, keepdim=True).expand_as(z)))
        return td


def test_a_registered_strategy_with_its_own_messenger_runs_it(agent_td):
    from ucmar.config import CommConfig
    from ucmar.strategies import build_from_config, build_policy, register_strategy

    @register_strategy("counting")
    def build_counting(comm, model, obs_size, in_channels):
        return build_from_config(comm, model, obs_size, in_channels,
                                 messenger=CountingMessenger(model.hidden, model.message_dim))

    try:
        model = ModelConfig(hidden=16, message_dim=8, conv_channels=4)
        comm = CommConfig(name="counting", gate="constant", gate_value=1.0)
        policy = build_policy(comm, model, 11)
        messenger = policy.parts.messenger
        assert isinstance(messenger, CountingMessenger)
        td = policy.actor(agent_td(batch=(2,), n=4))
        assert messenger.calls == 1
        # its message reaches the action: zeroing its projection changes z_fuse
        fused = td.get(keys.Z_FUSE).clone()
        with torch.no_grad():
            messenger.proj.weight.zero_()
            messenger.proj.bias.fill_(3.0)
        again = policy.actor(agent_td(batch=(2,), n=4))
        assert messenger.calls == 2
        assert not torch.allclose(again.get(keys.Z_FUSE), fused)
        # its parameters are trained: they are among the policy's
        assert {id(p) for p in messenger.parameters()} <= {id(p) for p in policy.parameters()}
    finally:
        STRATEGIES.pop("counting")


# positions (0, 2^a): every agent's distances to the others are all different, so top-k has
# no ties and the selection is permutation equivariant
POSITIONS = torch.tensor([[0, 1], [0, 2], [0, 4], [0, 8], [0, 16], [0, 32]])


@pytest.mark.parametrize(
    "name, overrides",
    [
        ("ucmar", dict(radius=10.0, top_k=2)),
        ("always", dict(radius=10.0)),
        ("tarmac", {}),
        ("ic3net", {}),
    ],
)
def test_actor_logits_permutation_equivariant(name, overrides, agent_td):
    torch.manual_seed(0)
    parts = build_strategy(name, **SMALL, **overrides)
    active = torch.tensor([[True, True, False, True, True, True]])
    td = agent_td(batch=(1,), n=6, positions=POSITIONS[None], active=active, seed=5)
    perm = torch.tensor([4, 2, 0, 5, 1, 3])
    permuted = td.clone()
    agents = permuted.get("agents")
    permuted.set("agents", agents[:, perm])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = parts.actor(td)
        out_perm = parts.actor(permuted)
    assert torch.allclose(out_perm.get(keys.LOGITS), out.get(keys.LOGITS)[:, perm], atol=1e-5)
    assert torch.equal(out_perm.get(keys.GATE), out.get(keys.GATE)[:, perm])


@pytest.mark.parametrize("name", sorted(STRATEGIES))
@pytest.mark.parametrize("case", ["no_neighbours", "one_agent", "all_inactive"])
def test_no_nan_in_degenerate_cases(name, case, agent_td):
    torch.manual_seed(0)
    overrides = dict(radius=0.0) if comm_preset(name).messenger == "attention" else {}
    parts = build_strategy(name, **SMALL, **overrides)
    if case == "no_neighbours":
        td = agent_td(n=4, positions=torch.tensor([[[0, 0], [0, 2], [0, 4], [0, 6]]] * 2))
        if comm_preset(name).messenger in ("tarmac", "ic3net"):  # global: one active per env
            td.set(keys.ACTIVE, torch.tensor([[True, False, False, False]] * 2))
    elif case == "one_agent":
        td = agent_td(n=1)
    else:
        td = agent_td(n=3, active=torch.zeros(2, 3, dtype=torch.bool))
    out = parts.actor(td)
    critic = ResidualQuantileCritic(d=16, n_quantiles=4, centralised=True)
    critic(out)
    teacher = TeacherGateLoss(parts.head, parts.fusion)
    losses = teacher(out)
    for key in (keys.LOGITS, keys.MESSAGE, keys.Z_FUSE, keys.QUANTILES):
        assert torch.isfinite(out.get(key)).all(), key
    if comm_preset(name).messenger != "tarmac":  # tarmac includes the receiver itself
        assert torch.equal(out.get(keys.MESSAGE), torch.zeros_like(out.get(keys.MESSAGE)))
    total = out.get(keys.LOGITS).sum() + out.get(keys.QUANTILES).sum() + losses["loss_gate"]
    total = total + out.get(keys.MESSAGE).pow(2).sum()
    total.backward()
    for param in [*parts.actor.parameters(), *critic.parameters()]:
        assert param.grad is None or torch.isfinite(param.grad).all()


@pytest.mark.parametrize("name", ["random", "ic3net"])
def test_stochastic_gates_replay_collected_forward(name, agent_td):
    torch.manual_seed(0)
    parts = build_strategy(name, **SMALL, **({"radius": None} if name == "random" else {}))
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        batch = parts.actor(agent_td(batch=(4,), n=16, seed=2))
    action, log_prob = batch.get(keys.ACTION), batch.get(keys.SAMPLE_LOG_PROB)
    stored = batch.clone()  # a stored transition holds its outcome
    stored.set(("next", *keys.REWARD), torch.zeros(*action.shape, 1))
    dist = parts.actor.get_dist(stored)
    assert torch.allclose(dist.log_prob(action), log_prob, atol=1e-5)
    torch.manual_seed(123)
    fresh = parts.actor.get_dist(batch.clone())  # a policy input: the gates are redrawn
    assert not torch.allclose(fresh.log_prob(action), log_prob, atol=1e-5)


def test_recurrent_state_carries_and_resets_in_a_rollout(toy_env_cls):
    torch.manual_seed(0)
    parts = build_strategy("ucmar", recurrent="gru", **SMALL)
    env = TransformedEnv(toy_env_cls(n_agents=3, max_steps=4), InitTracker())
    env.append_transform(parts.core.make_tensordict_primer(3))
    check_env_specs(env)
    with torch.no_grad():
        rollout = env.rollout(10, parts.actor, break_when_any_done=False)
    hidden = rollout.get(keys.HIDDEN)
    next_hidden = rollout.get(("next", *keys.HIDDEN))
    is_init = rollout.get("is_init").squeeze(-1)
    assert is_init.tolist() == [True, False, False, False] * 2 + [True, False]
    for t in range(9):
        if is_init[t + 1]:
            assert hidden[t + 1].eq(0).all()
        else:
            assert torch.equal(hidden[t + 1], next_hidden[t])
            assert hidden[t + 1].abs().sum() > 0
    # the policy's features are the recurrent output, which is the next hidden state
    assert torch.equal(rollout.get(keys.Z_OBS), next_hidden)


@pytest.mark.parametrize("cell", ["gru", "lstm"])
def test_recurrent_core_is_init_resets_state(cell):
    torch.manual_seed(0)
    core = RecurrentCore(d=4, cell=cell)
    x = torch.randn(2, 3, 4)
    state = {key[-1]: torch.randn(2, 3, 4) for key in core.state_keys}
    td = TensorDict(
        {
            "agents": TensorDict({"z_obs": x, **state}, [2, 3]),
            "is_init": torch.tensor([[True], [False]]),
        },
        [2],
    )
    out = core(td.clone())
    fresh = core(TensorDict({"agents": TensorDict({"z_obs": x}, [2, 3])}, [2]))  # no state: zeros
    carried = core(TensorDict({"agents": TensorDict({"z_obs": x, **state}, [2, 3])}, [2]))
    assert torch.allclose(out.get(keys.Z_OBS)[0], fresh.get(keys.Z_OBS)[0])
    assert torch.allclose(out.get(keys.Z_OBS)[1], carried.get(keys.Z_OBS)[1])
    assert not torch.allclose(out.get(keys.Z_OBS)[1], fresh.get(keys.Z_OBS)[1])
    assert torch.equal(out.get(("next", *keys.HIDDEN)), out.get(keys.Z_OBS))
    assert out.get(("next", "agents")).batch_size == (2, 3)
    with pytest.raises(ValueError, match="rnn"):
        RecurrentCore(cell="rnn")


def test_mlp_encoder_option_builds_an_actor_of_the_same_interface(agent_td):
    from ucmar.modules import ObservationEncoder

    parts = build_actor(messenger="none", gate="constant", gate_value=0.0, d=16,
                        encoder_kind="mlp")
    td = parts.actor(agent_td(n=3))
    assert td.get(keys.Z_OBS).shape[-1] == 16
    n_params = sum(p.numel() for p in parts.encoder.parameters())
    assert n_params == (3 * 11 * 11) * 16 + 16 + 16 * 16 + 16  # two Linear layers
    with pytest.raises(ValueError, match="'rnn'.*cnn"):
        ObservationEncoder(kind="rnn")


@pytest.mark.parametrize("name", ["random", "ic3net", "ucmar_explore"])
def test_a_stock_clip_ppo_loss_replays_the_stochastic_gates(name, toy_env_cls):
    """Replay is in the data: TorchRL's own ClipPPOLoss (which knows nothing of ucmar's gates)
    recomputes the collected forward pass, so every ratio on the rollout's own data is 1.
    ``ucmar_explore``: the student gate with exploration (comm.gate_explore) draws too."""
    from torchrl.objectives import ClipPPOLoss

    torch.manual_seed(0)
    if name == "ucmar_explore":  # tau_g 0.99: closed but where exploration opens it
        parts = build_strategy("ucmar", **SMALL, radius=None, gate_explore=0.5, tau_g=0.99)
    else:
        parts = build_strategy(name, **SMALL, **({"radius": None} if name == "random" else {}))
    env = toy_env_cls(n_agents=4, max_steps=4)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        rollout = env.rollout(6, parts.actor, break_when_any_done=False)
    assert rollout.get(keys.GATE).std() > 0  # the gates were drawn, not constant
    rollout.set(keys.ADVANTAGE, torch.ones(*rollout.get(keys.ACTION).shape, 1))
    loss = ClipPPOLoss(parts.actor, critic_network=None, critic_coeff=None)
    loss.set_keys(advantage=keys.ADVANTAGE)
    torch.manual_seed(1)  # another random stream than the collection's
    out = loss(rollout)
    # 1 up to float32 round-off of the batched matmuls (1 ulp = 1.2e-7)
    assert out["max_ratio"].item() == pytest.approx(1.0, abs=1e-6)
    assert out["mean_ratio"].item() == pytest.approx(1.0, abs=1e-6)
    assert out["clip_fraction"].item() == 0.0
    # without the step's outcome the rows are policy inputs: the gates are redrawn
    redrawn = loss(rollout.exclude("next"))
    assert abs(redrawn["max_ratio"].item() - 1.0) > 1e-5


@pytest.mark.parametrize("name", ["tarmac", "ic3net", "tarmac_rnn", "ic3net_rnn", "always"])
def test_relative_position_config_builds_a_policy_that_reads_positions(name, agent_td):
    """comm=<name> comm.relative_position=3: validated, built by build_policy, and the
    messages of a forward pass depend on where the senders stand (the env's position)."""
    from dataclasses import replace

    from ucmar.config import ExperimentConfig, validate
    from ucmar.strategies import build_policy

    comm = replace(comm_preset(name), relative_position=3)
    validate(replace(ExperimentConfig(), comm=comm))
    torch.manual_seed(0)
    policy = build_policy(comm, ModelConfig(hidden=16, message_dim=8, conv_channels=4), 11)
    messenger = policy.parts.messenger
    assert type(messenger) is MESSENGER_CLASSES[comm.messenger]
    assert messenger.relative_position == 3 and messenger.in_keys[-1] == keys.POSITION
    positions = torch.tensor([[[0, 0], [1, 2], [2, 1], [3, 3]]] * 2)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = policy.actor(agent_td(batch=(2,), n=4, positions=positions, seed=3))
        moved = positions.clone()
        moved[:, 0] = torch.tensor([2, 0])
        td_moved = policy.actor(agent_td(batch=(2,), n=4, positions=moved, seed=3))
    message = td.get(keys.MESSAGE)
    assert message.shape == (2, 4, 8) and torch.isfinite(message).all()
    if comm.gate == "ic3net":  # only an open sender's offset reaches an open receiver
        gate = td.get(keys.GATE)[..., 0].bool()  # (2, 4), the same in both passes
        open_pair = gate[:, :1] & gate[:, 1:]  # agent 0 and receiver 1..3 open
        assert open_pair.any()
        changed = ~torch.isclose(td_moved.get(keys.MESSAGE), message).all(-1)[:, 1:]
        assert torch.equal(changed, open_pair)
    else:
        assert not torch.allclose(td_moved.get(keys.MESSAGE)[:, 1:], message[:, 1:])


def test_relative_position_has_no_effect_with_the_none_messenger(agent_td):
    """A preset that sets the clip (learn_comm) still runs comm=none: no message, so the
    clip is moot and the message stays exactly 0 however the agents stand."""
    torch.manual_seed(0)
    parts = build_strategy("none", relative_position=3)
    positions = torch.tensor([[[0, 0], [1, 2], [2, 1], [3, 3]]] * 2)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = parts.actor(agent_td(batch=(2,), n=4, positions=positions, seed=3))
    assert torch.equal(td.get(keys.MESSAGE), torch.zeros_like(td.get(keys.MESSAGE)))
