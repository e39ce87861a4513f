"""UcmarLoss on hand-built minibatches whose ratios, advantages and critic values are set
directly, so that every expected number is worked out by hand below."""

import math
from types import SimpleNamespace

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch.distributions import Categorical
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.utils import ValueEstimators

from ucmar import keys
from ucmar.losses import UcmarLoss

LOGITS_IN = keys.agents("logits_in")  # what the stand-in actor turns into logits
GATE_LP_IN = keys.agents("gate_lp_in")  # what it writes as the recomputed gate log-prob
Q_IN = keys.agents("q_in")  # what the stand-in critic writes as quantiles


def stand_in_policy(with_gate=False):
    """An actor whose logits (and gate log-prob) are read from the input, and a critic whose
    quantiles are: ratios and critic errors are then whatever the test sets."""
    modules = [TensorDictModule(lambda x: x, in_keys=[LOGITS_IN], out_keys=[keys.LOGITS])]
    if with_gate:
        modules.insert(0, TensorDictModule(lambda x: x, in_keys=[GATE_LP_IN],
                                           out_keys=[keys.GATE_LOG_PROB]))
    actor = ProbabilisticActor(TensorDictSequential(*modules), in_keys=[keys.LOGITS],
                               out_keys=[keys.ACTION], distribution_class=Categorical,
                               return_log_prob=True, log_prob_key=keys.SAMPLE_LOG_PROB)
    critic = TensorDictModule(
        lambda q: (q, q.mean(-1, keepdim=True), q.amax(-1, keepdim=True) - q.amin(-1, keepdim=True)),
        in_keys=[Q_IN], out_keys=[keys.QUANTILES, keys.STATE_VALUE, keys.VALUE_UNCERTAINTY])
    return SimpleNamespace(actor=actor, critic=critic, value=critic)


def minibatch(ratio, advantage, active=None, quantiles=None, target=None):
    """One step of ``N`` agents with two equally likely actions (log pi(a) = log 0.5 now),
    whose stored log-prob makes pi_new / pi_old = ``ratio``."""
    n = len(ratio)
    ratio = torch.tensor([ratio])
    active = torch.ones(1, n, dtype=torch.bool) if active is None else torch.tensor([active])
    quantiles = torch.zeros(1, n, 2) if quantiles is None else torch.tensor([quantiles])
    target = torch.zeros(1, n, 1) if target is None else torch.tensor([target]).unsqueeze(-1)
    return TensorDict({"agents": TensorDict({
        "logits_in": torch.zeros(1, n, 2),
        "action": torch.zeros(1, n, dtype=torch.long),
        "sample_log_prob": math.log(0.5) - ratio.log(),
        "advantage": torch.tensor([advantage]).unsqueeze(-1),
        "value_target": target,
        "q_in": quantiles,
        "active": active,
        "gate_prob": torch.zeros(1, n, 1),
    }, [1, n])}, [1])


def make_loss(**kwargs):
    # kappa = 1: the hand-worked Huber terms below lie in its quadratic part
    kwargs = {"clip_epsilon": 0.2, "beta_v": 0.5, "beta_e": 0.0, "normalize_advantage": False,
              "kappa": 1.0, **kwargs}
    policy = stand_in_policy(kwargs.pop("with_gate", False))
    return UcmarLoss(policy.actor, policy.critic, value_network=policy.value, **kwargs)


# ratios and advantages covering both clip sides:
#   r=0.5, A=+1: min(0.5, 0.8) = 0.5   (below 1-eps, unclipped term is the smaller)
#   r=1.0, A=-1: min(-1, -1)   = -1
#   r=1.5, A=+1: min(1.5, 1.2) = 1.2   (clipped at 1+eps)
#   r=0.5, A=-1: min(-0.5, -0.8) = -0.8 (clipped at 1-eps)
#   r=1.5, A=-1: min(-1.5, -1.2) = -1.5 (above 1+eps, unclipped term is the smaller)
RATIOS = [0.5, 1.0, 1.5, 0.5, 1.5]
ADVANTAGES = [1.0, -1.0, 1.0, -1.0, -1.0]
SURROGATE = (0.5 - 1.0 + 1.2 - 0.8 - 1.5) / 5  # = -0.32


def test_clipped_surrogate_on_both_clip_sides():
    out = make_loss()(minibatch(RATIOS, ADVANTAGES))
    assert out["loss_objective"].item() == pytest.approx(-SURROGATE)  # 0.32
    assert out["clip_fraction"].item() == pytest.approx(4 / 5)  # all but r = 1
    # kl_approx = mean (r - 1) - log r
    kl = sum((r - 1) - math.log(r) for r in RATIOS) / 5
    assert out["kl_approx"].item() == pytest.approx(kl)


def test_quantile_critic_and_entropy_terms():
    # K = 2: tau = (1/4, 3/4); quantiles (0, 2), target 1: u = (1, -1), Huber 1/2 each,
    # weights |tau - 1[u<0]| = (1/4, 1/4): rho = (1/8, 1/8), mean 1/8; times beta_v = 0.5
    out = make_loss(beta_e=0.1)(minibatch([1.0], [1.0], quantiles=[[0.0, 2.0]], target=[1.0]))
    assert out["loss_critic"].item() == pytest.approx(0.5 / 8)
    assert out["value_uncertainty"].item() == pytest.approx(2.0)
    # two equally likely actions: H = ln 2
    assert out["entropy"].item() == pytest.approx(math.log(2))
    assert out["loss_entropy"].item() == pytest.approx(-0.1 * math.log(2))


@pytest.mark.parametrize("normalize", [False, True])
def test_inactive_agents_contribute_nothing(normalize):
    loss = make_loss(beta_e=0.1, normalize_advantage=normalize)
    active = [True] * 5 + [False]
    base = minibatch(RATIOS + [1.0], ADVANTAGES + [0.0], active=active,
                     quantiles=[[0.0, 2.0]] * 6, target=[1.0] * 6)
    other = minibatch(RATIOS + [3.0], ADVANTAGES + [50.0], active=active,
                      quantiles=[[0.0, 2.0]] * 5 + [[-9.0, 40.0]], target=[1.0] * 5 + [-7.0])
    other.set(LOGITS_IN,
              torch.cat([torch.zeros(1, 5, 2), torch.tensor([[[4.0, -4.0]]])], 1))
    other.set(keys.GATE_PROB, torch.tensor([[[0.0]] * 5 + [[1.0]]]))
    first, second = loss(base), loss(other)
    for key in first.keys():
        assert first[key].item() == pytest.approx(second[key].item()), key
    if not normalize:  # the active agents alone: the numbers of the five-agent test
        assert first["loss_objective"].item() == pytest.approx(-SURROGATE)
        assert first["clip_fraction"].item() == pytest.approx(4 / 5)
        assert first["loss_critic"].item() == pytest.approx(0.5 / 8)


def test_ic3net_gate_log_prob_joins_the_ratio():
    # action ratio 1 (log 0.5 before and after); gate: P(stored gate) 0.5 at collection,
    # 0.75 now, so the joint ratio is 0.75 / 0.5 = 1.5; eps = 0.9 keeps it unclipped
    td = minibatch([1.0], [1.0])
    td.set(keys.GATE_LOG_PROB, torch.tensor([[math.log(0.5)]]))
    td.set(GATE_LP_IN, torch.tensor([[math.log(0.75)]]))
    out = make_loss(with_gate=True, clip_epsilon=0.9)(td)
    assert out["loss_objective"].item() == pytest.approx(-1.5)
    assert out["kl_approx"].item() == pytest.approx(0.5 - math.log(1.5))
    # with eps = 0.2 the joint ratio 1.5 is clipped to 1.2
    assert make_loss(with_gate=True)(td)["loss_objective"].item() == pytest.approx(-1.2)


def test_set_keys_renames_what_the_loss_reads():
    loss = make_loss()
    td = minibatch(RATIOS, ADVANTAGES)
    renamed = keys.agents("my_advantage")
    td.set(renamed, td.get(keys.ADVANTAGE))
    td = td.exclude(keys.ADVANTAGE)
    loss.set_keys(advantage=renamed)
    assert loss.tensor_keys.advantage == renamed
    assert loss(td)["loss_objective"].item() == pytest.approx(-SURROGATE)
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(no_such_key="x")


def test_value_estimator_is_gae_with_the_losss_keys():
    """gamma 0.5, lambda 1, V = mean of quantiles = 1, one agent, two steps, no ends:
    delta_1 = r_1 + 0.5 V(s_2) - V(s_1) with V(s_2) the row's last next value."""
    loss = make_loss()
    loss.make_value_estimator(gamma=0.5, lmbda=1.0)
    batch = value_batch()
    loss.value_estimator(batch)
    # delta = (1 + 0.5 - 1, 0 + 0.5 - 1) = (0.5, -0.5); A_1 = -0.5, A_0 = 0.5 + 0.5 * -0.5
    assert batch.get(keys.ADVANTAGE).flatten().tolist() == pytest.approx([0.25, -0.5])
    # TD(lambda) is the same lambda-return: the same advantages
    loss.make_value_estimator(ValueEstimators.TDLambda, gamma=0.5, lmbda=1.0)
    loss.value_estimator(batch)
    assert batch.get(keys.ADVANTAGE).flatten().tolist() == pytest.approx([0.25, -0.5])


def value_batch():
    """One agent, two steps: V = 1 at both, rewards (1, 0), no ends."""
    q = torch.ones(1, 2, 1, 2)
    return TensorDict({
        "agents": TensorDict({"q_in": q}, [1, 2, 1]),
        "next": {"done": torch.zeros(1, 2, 1, dtype=torch.bool), "agents": TensorDict({
            "q_in": q, "reward": torch.tensor([[[[1.0]], [[0.0]]]]),
            "done": torch.zeros(1, 2, 1, 1, dtype=torch.bool),
            "terminated": torch.zeros(1, 2, 1, 1, dtype=torch.bool)}, [1, 2, 1])},
    }, [1, 2])


def test_td0_and_td1_are_gae_at_lambda_0_and_1():
    """gamma 0.5, V = 1: TD(0) A_t = r_t + 0.5 V - V = (0.5, -0.5); TD(1) bootstraps once at
    the row's end: A_1 = -0.5, A_0 = 1 + 0.5 (0 + 0.5 * 1) - 1 = 0.25; names work too."""
    loss = make_loss()
    for value_type, expected in ((ValueEstimators.TD0, [0.5, -0.5]), ("td1", [0.25, -0.5])):
        batch = value_batch()
        loss.make_value_estimator(value_type, gamma=0.5)
        loss.value_estimator(batch)
        assert batch.get(keys.ADVANTAGE).flatten().tolist() == pytest.approx(expected)
    with pytest.raises(ValueError, match="lmbda=0.5 does not go with TD0"):
        loss.make_value_estimator(ValueEstimators.TD0, lmbda=0.5)


@pytest.mark.parametrize("value_type", [ValueEstimators.VTrace, "vtrace", "no-such"])
def test_other_value_estimators_are_refused_in_one_line(value_type):
    with pytest.raises(ValueError, match="is not supported by UcmarLoss; expected one of") as err:
        make_loss().make_value_estimator(value_type)
    assert "\n" not in str(err.value) and repr(value_type) in str(err.value)
    assert all(name in str(err.value) for name in ("GAE", "MAGAE", "TD0", "TD1", "TDLambda"))


def test_ucmar_loss_is_a_clip_ppo_loss():
    assert issubclass(UcmarLoss, ClipPPOLoss)


def test_gate_loss_weight_halves_every_half_life():
    loss = make_loss(beta_g=2.0, beta_g_half_life=1000)
    assert [loss.set_frames(f) for f in (0, 1000, 3000)] == pytest.approx([2.0, 1.0, 0.25])
    assert loss.beta_g == pytest.approx(0.25)  # the weight in force for the next update
    constant = make_loss(beta_g=2.0)
    assert constant.set_frames(10**6) == 2.0
    with pytest.raises(ValueError, match="beta_g_half_life=0.*> 0"):
        make_loss(beta_g_half_life=0)
