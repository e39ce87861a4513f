import math

import pytest
import torch
from tensordict import TensorDict

from ucmar import keys
from ucmar.modules import AttentionMessenger, IC3NetAggregator, TarMACMessenger, ZeroMessenger
from ucmar.modules import messenger as messenger_module


@pytest.fixture(params=["dense", "gather"], autouse=True)
def attention_path(request, monkeypatch):
    """Every test runs on both evaluations of Eq. 15-18 (dense (N, N) and per-agent gather)."""
    if request.param == "gather":
        monkeypatch.setattr(messenger_module, "DENSE_MAX_AGENTS", 0)
    return request.param


def identity_attention(d=2):
    messenger = AttentionMessenger(d=d)
    with torch.no_grad():
        for layer in (messenger.w_msg, messenger.w_q, messenger.w_k, messenger.w_v):
            layer.weight.copy_(torch.eye(d))
    return messenger


def test_attention_weights_three_agent_toy():
    # identity projections: msg = q = k = v = z, scores q_i . z_j / sqrt(2)
    messenger = identity_attention()
    z = torch.tensor([[1.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    neighbours = torch.tensor([[1, 2], [0, 2], [0, 1]])
    mask = torch.tensor([[True, True], [True, False], [False, False]])
    msg, alpha = messenger.attend(z, neighbours, mask)
    # agent 0: scores 2/sqrt2 = sqrt2 and 0
    e = math.exp(math.sqrt(2))
    a01, a02 = e / (e + 1), 1 / (e + 1)
    assert torch.allclose(alpha[0], torch.tensor([a01, a02]), atol=1e-6)
    assert torch.allclose(msg[0], torch.tensor([2 * a01, 2 * a02]), atol=1e-6)
    # agent 1: a single neighbour (agent 0) gets weight 1, the masked slot 0
    assert alpha[1].tolist() == [1.0, 0.0]
    assert torch.allclose(msg[1], z[0])
    # agent 2: no neighbour, exact zeros
    assert alpha[2].tolist() == [0.0, 0.0]
    assert torch.equal(msg[2], torch.zeros(2))


def test_masked_slot_is_ignored_even_with_a_huge_score():
    messenger = identity_attention()
    z = torch.tensor([[1.0, 0.0], [1.0, 1.0], [1000.0, 0.0]])
    msg, alpha = messenger.attend(z, torch.tensor([[1, 2]] * 3), torch.tensor([[True, False]] * 3))
    assert torch.allclose(msg[0], z[1])
    assert alpha[:, 1].eq(0).all()


def test_empty_neighbourhood_no_nan_forward_backward():
    messenger = AttentionMessenger(d=8)
    z = torch.randn(3, 4, 8, requires_grad=True)
    neighbours = torch.zeros(3, 4, 3, dtype=torch.long)
    mask = torch.zeros(3, 4, 3, dtype=torch.bool)
    mask[0, 0, 0] = True  # one agent with one neighbour, all else empty
    msg, _ = messenger.attend(z, neighbours, mask)
    assert torch.equal(msg[1:], torch.zeros_like(msg[1:]))
    (msg.sum() + msg.pow(2).sum()).backward()
    assert torch.isfinite(z.grad).all()
    for p in messenger.parameters():
        assert p.grad is None or torch.isfinite(p.grad).all()


def test_attention_forward_keys_and_batch_dims():
    messenger = AttentionMessenger(d=4, d_msg=6, d_k=3)
    td = TensorDict(
        {
            "agents": TensorDict(
                {
                    "z_obs": torch.randn(2, 3, 5, 4),
                    "neighbours": torch.randint(0, 5, (2, 3, 5, 2)),
                    "neighbour_mask": torch.ones(2, 3, 5, 2, dtype=torch.bool),
                },
                [2, 3, 5],
            )
        },
        [2, 3],
    )
    messenger(td)
    assert td.get(keys.MESSAGE).shape == (2, 3, 5, 6)


def tarmac_identity(d=2, rounds=1):
    messenger = TarMACMessenger(d=d, rounds=rounds)
    with torch.no_grad():
        for layers in (messenger.w_q, messenger.w_k, messenger.w_v):
            for layer in layers:
                layer.weight.copy_(torch.eye(d))
        for layer in messenger.w_u:
            layer.weight.zero_()
    return messenger


def run(messenger, z, active):
    td = TensorDict(
        {"agents": TensorDict({"z_obs": z, "active": active}, [*z.shape[:-1]])}, z.shape[:-2]
    )
    return messenger(td).get(keys.MESSAGE)


def test_tarmac_includes_self_excludes_inactive():
    messenger = tarmac_identity()
    z = torch.tensor([[1.0, 0.0], [0.0, 1.0], [5.0, 5.0]])
    active = torch.tensor([True, True, False])
    msg = run(messenger, z, active)
    # agent 0 attends to itself (score 1/sqrt2) and agent 1 (score 0); agent 2 is inactive
    e = math.exp(1 / math.sqrt(2))
    expected0 = torch.tensor([e / (e + 1), 1 / (e + 1)])
    assert torch.allclose(msg[0], expected0, atol=1e-6)
    assert torch.equal(msg[2], torch.zeros(2))
    # a lone active agent attends to itself only
    msg = run(messenger, z, torch.tensor([True, False, False]))
    assert torch.allclose(msg[0], z[0])


def test_tarmac_rounds_update_hidden_and_neighbour_restriction():
    torch.manual_seed(0)
    z = torch.randn(4, 6)
    active = torch.ones(4, dtype=torch.bool)
    one = TarMACMessenger(d=6, rounds=1)
    two = TarMACMessenger(d=6, rounds=2)
    two.w_q[0].load_state_dict(one.w_q[0].state_dict())
    two.w_k[0].load_state_dict(one.w_k[0].state_dict())
    two.w_v[0].load_state_dict(one.w_v[0].state_dict())
    assert len(two.w_u) == 1
    assert not torch.allclose(run(one, z, active), run(two, z, active))
    # restricted to neighbours: an agent without neighbours sees only itself
    restricted = TarMACMessenger(d=6, rounds=1, use_neighbours=True)
    allowed = restricted.allowed(
        active,
        torch.tensor([[1, 0], [0, 0], [0, 0], [0, 0]]),
        torch.tensor([[True, False]] + [[False, False]] * 3),
    )
    assert allowed.tolist() == [
        [True, True, False, False],
        [False, True, False, False],
        [False, False, True, False],
        [False, False, False, True],
    ]


def test_ic3net_mean_hand_case():
    aggregator = IC3NetAggregator(d=1, project=False)
    h = torch.tensor([[1.0], [2.0], [4.0], [8.0]])
    gate = torch.tensor([[1.0], [1.0], [0.0], [1.0]])
    active = torch.tensor([True, True, True, False])
    # N_alive = 3, so the sum over other open, active senders is divided by 2
    msg = aggregator.aggregate(h, gate, active)
    assert msg.squeeze(-1).tolist() == [1.0, 0.5, 0.0, 0.0]


def test_ic3net_single_alive_agent_and_keys():
    aggregator = IC3NetAggregator(d=3)
    td = TensorDict(
        {
            "agents": TensorDict(
                {
                    "z_obs": torch.randn(2, 4, 3),
                    "gate": torch.ones(2, 4, 1),
                    "active": torch.tensor([[True, False, False, False], [False] * 4]),
                },
                [2, 4],
            )
        },
        [2],
    )
    msg = aggregator(td).get(keys.MESSAGE)
    assert torch.equal(msg, torch.zeros(2, 4, 3))


def test_zero_messenger():
    td = TensorDict({"agents": TensorDict({"z_obs": torch.randn(2, 3, 4)}, [2, 3])}, [2])
    assert torch.equal(ZeroMessenger(7)(td).get(keys.MESSAGE), torch.zeros(2, 3, 7))


def test_both_attention_paths_match_a_loop_reference(monkeypatch):
    """Eq. 15-18 written agent by agent; padding slots repeat a real neighbour's index."""
    torch.manual_seed(0)
    d, n, k = 5, 6, 3
    m = AttentionMessenger(d=d, init="default")
    z = torch.randn(2, n, d)
    neighbours = torch.randint(0, n, (2, n, k))
    neighbours[0, 0] = torch.tensor([3, 3, 1])  # slot 1 pads with agent 3 again
    mask = torch.rand(2, n, k) > 0.3
    mask[0, 0] = torch.tensor([True, False, True])
    want = torch.zeros(2, n, d)
    with torch.no_grad():
        draft = z @ m.w_msg.weight.T
        q, key, v = z @ m.w_q.weight.T, draft @ m.w_k.weight.T, draft @ m.w_v.weight.T
        for b in range(2):
            for i in range(n):
                slots = [s for s in range(k) if mask[b, i, s]]
                if not slots:
                    continue
                js = [int(neighbours[b, i, s]) for s in slots]
                w = torch.softmax(torch.stack([q[b, i] @ key[b, j] for j in js]) / math.sqrt(d), 0)
                want[b, i] = sum(wj * v[b, j] for wj, j in zip(w, js))
    results = {}
    for limit in (128, 0):  # dense, then gather
        monkeypatch.setattr(messenger_module, "DENSE_MAX_AGENTS", limit)
        zz = z.clone().requires_grad_()
        m.zero_grad()
        msg, alpha = m.attend(zz, neighbours, mask)
        assert torch.allclose(msg, want, atol=1e-5)
        assert alpha[~mask].eq(0).all()
        msg.pow(2).sum().backward()
        results[limit] = (zz.grad.clone(), m.w_q.weight.grad.clone())
    for a, b in zip(results[128], results[0]):
        assert torch.allclose(a, b, atol=1e-5)


def offset_attention(c=1):
    """d = d_k = d_msg = 1, msg = q = v = z, keys from the offsets only (W_k = 0)."""
    messenger = AttentionMessenger(d=1, relative_position=c)
    with torch.no_grad():
        for layer in (messenger.w_msg, messenger.w_q, messenger.w_v):
            layer.weight.fill_(1.0)
        messenger.w_k.weight.zero_()
        messenger.offset_key.zero_()
        messenger.offset_value.zero_()
    return messenger


def test_relative_position_hand_case():
    # receiver 0 at (2, 2); agent 1 at (2, 3): offset (0, +1), row (0+1)*3 + (1+1) = 5;
    # agent 2 at (0, 2): offset (-2, 0), clipped to (-1, 0), row (-1+1)*3 + (0+1) = 1
    messenger = offset_attention(c=1)
    with torch.no_grad():
        messenger.offset_key[5] = math.log(3.0)  # score q_0 * ln 3 = ln 3 (z_0 = 1), d_k = 1
        messenger.offset_value[5] = 10.0
        messenger.offset_value[1] = 100.0
    z = torch.tensor([[1.0], [2.0], [3.0]])
    position = torch.tensor([[2, 2], [2, 3], [0, 2]])
    neighbours = torch.tensor([[1, 2], [0, 2], [0, 1]])
    mask = torch.tensor([[True, True], [False, False], [False, False]])
    msg, alpha = messenger.attend(z, neighbours, mask, position)
    # exp(ln 3) : exp(0) = 3 : 1
    assert torch.allclose(alpha[0], torch.tensor([0.75, 0.25]))
    # 0.75 * (z_1 + E^V[5]) + 0.25 * (z_2 + E^V[1]) = 0.75 * 12 + 0.25 * 103
    assert torch.allclose(msg[0], torch.tensor([34.75]))
    assert torch.equal(msg[1:], torch.zeros(2, 1))  # no valid slot: exactly 0


def test_relative_position_translation_invariant_and_reads_position_key():
    torch.manual_seed(0)
    messenger = AttentionMessenger(d=6, relative_position=3)
    assert messenger.in_keys[-1] == keys.POSITION
    z = torch.randn(2, 5, 6)
    position = torch.randint(0, 9, (2, 5, 2))
    neighbours = torch.randint(0, 5, (2, 5, 3))
    mask = torch.rand(2, 5, 3) > 0.3
    msg, _ = messenger.attend(z, neighbours, mask, position)
    shifted, _ = messenger.attend(z, neighbours, mask, position + torch.tensor([4, -7]))
    assert torch.allclose(msg, shifted)
    # the offsets matter: moving one sender changes what its receivers get
    moved = position.clone()
    moved[..., 0, :] += 2
    changed, _ = messenger.attend(z, neighbours, mask, moved)
    receives_from_0 = ((neighbours == 0) & mask).any(-1)
    assert receives_from_0.any()
    assert not torch.allclose(changed[receives_from_0], msg[receives_from_0])


def test_relative_position_refuses_a_bad_clip():
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="relative_position"):
            AttentionMessenger(d=4, relative_position=bad)


def run_with_position(messenger, z, active, position, gate=None):
    agents = {"z_obs": z, "active": active, "position": position}
    if gate is not None:
        agents["gate"] = gate
    td = TensorDict({"agents": TensorDict(agents, [*z.shape[:-1]])}, z.shape[:-2])
    return messenger(td).get(keys.MESSAGE)


def test_tarmac_relative_position_hand_case():
    # d = 1, one round, q = k = v = h = z; c = 1, rows (o_row + 1) * 3 + o_col + 1.
    # receiver 0 at (2, 2): itself (0, 0) -> row 4; agent 1 at (2, 3): (0, +1) -> row 5;
    # agent 2 at (0, 2): (-2, 0) clipped to (-1, 0) -> row 1; agent 3 (inactive) at (2, 1)
    messenger = TarMACMessenger(d=1, rounds=1, relative_position=1)
    assert messenger.in_keys == [keys.Z_OBS, keys.ACTIVE, keys.POSITION]
    with torch.no_grad():
        for layers in (messenger.w_q, messenger.w_k, messenger.w_v):
            layers[0].weight.fill_(1.0)
        table_k, table_v = messenger.offset_key[0], messenger.offset_value[0]
        table_k.zero_()
        table_v.zero_()
        # scores q_0 (z_j + E^K[o_0j]) = 1 + (-1), 2 + (ln 3 - 2), 3 + (-3) = 0, ln 3, 0
        table_k[4], table_k[5], table_k[1] = -1.0, math.log(3.0) - 2.0, -3.0
        table_v[5], table_v[1], table_v[3] = 10.0, 100.0, 1000.0  # row 3: agent 3, inactive
    z = torch.tensor([[1.0], [2.0], [3.0], [7.0]])
    position = torch.tensor([[2, 2], [2, 3], [0, 2], [2, 1]])
    active = torch.tensor([True, True, True, False])
    msg = run_with_position(messenger, z, active, position)
    # weights 1 : 3 : 1 = 0.2, 0.6, 0.2 on values z_j + E^V[o_0j] = 1 + 0, 2 + 10, 3 + 100
    assert torch.allclose(msg[0], torch.tensor([0.2 * 1 + 0.6 * 12 + 0.2 * 103]))  # 28
    assert torch.equal(msg[3], torch.zeros(1))  # inactive receiver: exactly 0


def test_tarmac_relative_position_translation_and_sender_offsets():
    torch.manual_seed(0)
    messenger = TarMACMessenger(d=6, rounds=2, relative_position=3)
    z = torch.randn(2, 4, 6)
    active = torch.ones(2, 4, dtype=torch.bool)
    position = torch.tensor([[0, 0], [1, 1], [2, 0], [0, 2]]).expand(2, 4, 2)
    msg = run_with_position(messenger, z, active, position)
    shifted = run_with_position(messenger, z, active, position + torch.tensor([5, -9]))
    assert torch.equal(msg, shifted)  # the same integer offsets: the same numbers
    # moving sender 0 changes every other receiver's message
    moved = position.clone()
    moved[:, 0] = torch.tensor([1, 0])
    changed = run_with_position(messenger, z, active, moved)
    for i in (1, 2, 3):
        assert not torch.allclose(changed[:, i], msg[:, i])


def test_tarmac_without_relative_position_is_the_paper_form():
    torch.manual_seed(0)
    paper = TarMACMessenger(d=6, rounds=2)
    torch.manual_seed(0)
    relative = TarMACMessenger(d=6, rounds=2, relative_position=2)
    assert not hasattr(paper, "offset_key") and keys.POSITION not in paper.in_keys
    assert len(relative.offset_key) == len(relative.offset_value) == 2  # one table per round
    assert relative.offset_key[0].shape == (25, 6)
    # the tables come after the projections: the same seed draws the same projections
    for name, weight in paper.state_dict().items():
        assert torch.equal(weight, relative.state_dict()[name])
    with torch.no_grad():
        for table in (*relative.offset_key, *relative.offset_value):
            table.zero_()
    z = torch.randn(3, 5, 6)
    active = torch.rand(3, 5) > 0.2
    position = torch.randint(0, 9, (3, 5, 2))
    want = run(paper, z, active)  # no position key: the paper's module does not read it
    assert torch.equal(run_with_position(relative, z, active, position), want)
    # with the neighbour restriction, position is the last in_key
    restricted = TarMACMessenger(d=6, use_neighbours=True, relative_position=2)
    assert restricted.in_keys == [keys.Z_OBS, keys.ACTIVE, keys.NEIGHBOURS,
                                  keys.NEIGHBOUR_MASK, keys.POSITION]


def test_ic3net_relative_position_hand_case():
    # d = 1, C = 2; c = 1, rows (o_row + 1) * 3 + o_col + 1. Agents at (2, 2), (2, 3), (0, 2):
    # from 0: to 1 (0, +1) -> 5, to 2 (-2, 0) -> (-1, 0) -> 1; from 1: to 0 (0, -1) -> 3,
    # to 2 (-2, -1) -> (-1, -1) -> 0; from 2: to 0 (2, 0) -> (1, 0) -> 7, to 1 (1, 1) -> 8
    aggregator = IC3NetAggregator(d=1, relative_position=1)
    assert aggregator.in_keys == [keys.Z_OBS, keys.GATE, keys.ACTIVE, keys.POSITION]
    with torch.no_grad():
        aggregator.comm.weight.fill_(2.0)
        table = aggregator.offset_value
        table.zero_()
        table[5], table[1], table[3], table[0], table[7], table[8] = 10, 100, 1000, 1e4, 1, 3
    h = torch.tensor([[1.0], [2.0], [4.0]])
    position = torch.tensor([[2, 2], [2, 3], [0, 2]])
    active = torch.ones(3, dtype=torch.bool)
    # N_alive = 3 (the closed sender counts): the sums are divided by 2
    closed = torch.tensor([[1.0], [1.0], [0.0]])
    msg = aggregator.aggregate(h, closed, active, position)
    # Msg_0 = 2 * (2 / 2) + 10 / 2; Msg_1 = 2 * (1 / 2) + 1000 / 2; agent 2 is closed:
    # it neither sends (not h_2 = 4, not E^V[1] = 100 to agent 0) nor receives
    assert msg.squeeze(-1).tolist() == [7.0, 501.0, 0.0]
    msg = aggregator.aggregate(h, torch.ones(3, 1), active, position)
    # Msg_0 = 2 * (2 + 4) / 2 + (10 + 100) / 2; Msg_1 = 2 * (1 + 4) / 2 + (1000 + 1e4) / 2;
    # Msg_2 = 2 * (1 + 2) / 2 + (1 + 3) / 2
    assert msg.squeeze(-1).tolist() == [61.0, 5505.0, 5.0]
    # forward reads the position key
    td = TensorDict({"agents": TensorDict(
        {"z_obs": h, "gate": closed, "active": active, "position": position}, [3])}, [])
    assert aggregator(td).get(keys.MESSAGE).squeeze(-1).tolist() == [7.0, 501.0, 0.0]


def test_ic3net_without_relative_position_is_the_paper_form():
    torch.manual_seed(0)
    paper = IC3NetAggregator(d=5)
    torch.manual_seed(0)
    relative = IC3NetAggregator(d=5, relative_position=2)
    assert not hasattr(paper, "offset_value") and paper.in_keys == [keys.Z_OBS, keys.GATE,
                                                                    keys.ACTIVE]
    assert torch.equal(paper.comm.weight, relative.comm.weight)
    with torch.no_grad():
        relative.offset_value.zero_()
    h = torch.randn(2, 6, 5)
    gate = (torch.rand(2, 6, 1) > 0.4).float()
    active = torch.rand(2, 6) > 0.2
    position = torch.randint(0, 9, (2, 6, 2))
    want = paper.aggregate(h, gate, active)
    assert torch.equal(relative.aggregate(h, gate, active, position), want)
    with pytest.raises(ValueError, match="positions"):
        relative.aggregate(h, gate, active)


def test_baselines_refuse_a_bad_clip():
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="relative_position"):
            TarMACMessenger(d=4, relative_position=bad)
        with pytest.raises(ValueError, match="relative_position"):
            IC3NetAggregator(d=4, relative_position=bad)
