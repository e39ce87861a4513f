import pytest
import torch
from tensordict import TensorDict

from ucmar import keys
from ucmar.modules import NeighbourSelector, gather_agents

# agent 0 at the origin; the others' distances to agent 0, worked out by hand:
#            chebyshev  manhattan  euclidean^2
# 1 (2, 1)       2          3          5
# 2 (1, 2)       2          3          5
# 3 (0, 3)       3          3          9
# 4 (3, 3)       3          6         18
POSITIONS = torch.tensor([[0, 0], [2, 1], [1, 2], [0, 3], [3, 3]])


def neighbours_of_0(selector, active=None):
    nbrs, mask = selector.select(POSITIONS, active)
    return nbrs[0][mask[0]].tolist()


def test_chebyshev_radius_topk_ties_by_index():
    assert neighbours_of_0(NeighbourSelector(radius=3, top_k=3)) == [1, 2, 3]  # 3 and 4 tie at 3
    assert neighbours_of_0(NeighbourSelector(radius=3, top_k=1)) == [1]  # 1 and 2 tie at 2
    assert neighbours_of_0(NeighbourSelector(radius=3)) == [1, 2, 3, 4]


def test_radius_boundary_is_inclusive_for_each_distance():
    assert neighbours_of_0(NeighbourSelector(radius=2, distance="chebyshev")) == [1, 2]
    assert neighbours_of_0(NeighbourSelector(radius=3, distance="manhattan")) == [1, 2, 3]
    assert neighbours_of_0(NeighbourSelector(radius=2.99, distance="manhattan")) == []
    assert neighbours_of_0(NeighbourSelector(radius=3, distance="euclidean")) == [1, 2, 3]  # 9 <= 9
    assert neighbours_of_0(NeighbourSelector(radius=2.9, distance="euclidean")) == [1, 2]


def test_euclidean_orders_by_distance():
    # agent 4 is farther than 3 in euclidean (18 > 9) but ties with it in chebyshev
    assert neighbours_of_0(NeighbourSelector(radius=None, top_k=3, distance="euclidean")) == [
        1,
        2,
        3,
    ]
    positions = torch.tensor([[0, 0], [3, 3], [0, 4]])  # euclidean^2: 18 vs 16
    nbrs, mask = NeighbourSelector(top_k=1, distance="euclidean").select(positions)
    assert nbrs[0, 0].item() == 2
    nbrs, mask = NeighbourSelector(top_k=1, distance="chebyshev").select(positions)
    assert nbrs[0, 0].item() == 1  # chebyshev 3 < 4


def test_slots_sorted_by_distance_then_index():
    nbrs, mask = NeighbourSelector(distance="manhattan").select(POSITIONS)
    # agent 4 (3, 3): manhattan to 0..3 = 6, 3, 3, 3
    assert nbrs[4].tolist() == [1, 2, 3, 0]
    assert mask.all()


def test_inactive_agents_never_selected_and_inactive_receivers_empty():
    active = torch.tensor([True, False, True, True, True])
    selector = NeighbourSelector(radius=3, top_k=2)
    nbrs, mask = selector.select(POSITIONS, active)
    assert neighbours_of_0(selector, active) == [2, 3]
    assert not mask[1].any()
    assert not ((nbrs == 1) & mask).any()


def test_empty_slots_hold_a_valid_index_and_shapes():
    nbrs, mask = NeighbourSelector(radius=0, top_k=3).select(POSITIONS)
    assert nbrs.shape == mask.shape == (5, 3)
    assert not mask.any()
    assert (nbrs == 0).all()
    nbrs, _ = NeighbourSelector().select(POSITIONS)
    assert nbrs.shape == (5, 4)  # k = N - 1 without top-k
    nbrs, _ = NeighbourSelector(top_k=10).select(POSITIONS)
    assert nbrs.shape == (5, 4)  # capped at N - 1


def test_single_agent_gets_one_empty_slot():
    nbrs, mask = NeighbourSelector(top_k=4).select(torch.tensor([[3, 3]]))
    assert nbrs.shape == (1, 1) and not mask.any() and nbrs.item() == 0


def test_leading_batch_dims_match_per_sample():
    gen = torch.Generator().manual_seed(1)
    positions = torch.randint(0, 6, (2, 3, 7, 2), generator=gen)
    active = torch.rand(2, 3, 7, generator=gen) > 0.3
    selector = NeighbourSelector(radius=3, top_k=3, distance="manhattan")
    nbrs, mask = selector.select(positions, active)
    assert nbrs.shape == (2, 3, 7, 3)
    for a in range(2):
        for b in range(3):
            n1, m1 = selector.select(positions[a, b], active[a, b])
            assert torch.equal(n1, nbrs[a, b]) and torch.equal(m1, mask[a, b])


def test_forward_reads_and_writes_keys():
    td = TensorDict(
        {
            "agents": TensorDict(
                {"position": POSITIONS[None], "active": torch.ones(1, 5, dtype=torch.bool)}, [1, 5]
            )
        },
        [1],
    )
    NeighbourSelector(radius=3, top_k=2)(td)
    assert td.get(keys.NEIGHBOURS).dtype == torch.int64
    assert td.get(keys.NEIGHBOUR_MASK).dtype == torch.bool
    assert td.get(keys.NEIGHBOURS)[0, 0].tolist() == [1, 2]


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(radius=-1), ["radius", "-1"]),
        (dict(top_k=0), ["top_k", "0"]),
        (dict(top_k=1.5), ["top_k", "1.5"]),
        (dict(distance="cosine"), ["cosine", "chebyshev", "manhattan", "euclidean"]),
    ],
)
def test_bad_arguments_raise_clear_errors(kwargs, words):
    with pytest.raises(ValueError) as err:
        NeighbourSelector(**kwargs)
    for word in words:
        assert word in str(err.value)


def test_gather_agents_picks_rows():
    x = torch.arange(2 * 3 * 2, dtype=torch.float32).reshape(2, 3, 2)
    index = torch.tensor([[[1, 2]] * 3, [[0, 0]] * 3])
    out = gather_agents(x, index)
    assert out.shape == (2, 3, 2, 2)
    assert out[0, 0].tolist() == [[2.0, 3.0], [4.0, 5.0]]
    assert out[1, 2].tolist() == [[6.0, 7.0], [6.0, 7.0]]
