"""ucmar's neighbour selector, student gate, attention messenger and fusion in a stock
ProbabilisticActor, trained by UcmarLoss (with the gate's teacher) in a plain TorchRL PPO loop
on an env that is not ucmar's. ``tests/test_torchrl_example.py`` runs it for 2 iterations."""
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch.distributions import Categorical
from torchrl.collectors import Collector
from torchrl.data import Binary, Composite, Unbounded
from torchrl.data import Categorical as Discrete
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor

from ucmar import keys, modules
from ucmar.losses import TeacherGateLoss, UcmarLoss

N, SIZE, HORIZON, D = 4, 6, 8, 16
MOVES = torch.tensor([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]])


def flag(*shape):
    return Binary(1, shape or (1,), dtype=torch.bool)


class GoalGrid(EnvBase):
    """One env, an ``"agents"`` group of N with a 2-D ``position``; 5 moves; per-agent reward
    ``-|goal - position|_1 / SIZE``; episodes of HORIZON steps (truncated)."""

    def __init__(self, seed=0):
        super().__init__(batch_size=())
        group = {"shape": (N,)}
        self.observation_spec = Composite(agents=Composite(observation=Unbounded((N, 4)),
                                          position=Unbounded((N, 2), dtype=torch.long), **group))
        self.action_spec = Composite(agents=Composite(action=Discrete(5, (N,)), **group))
        self.reward_spec = Composite(agents=Composite(reward=Unbounded((N, 1)), **group))
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(),
                                   agents=Composite(done=flag(N, 1), terminated=flag(N, 1), **group))
        self.set_seed(seed)

    def _set_seed(self, seed):
        self.rng = torch.Generator().manual_seed(seed)

    def _out(self, **reward):
        end, no = torch.tensor([self.t >= HORIZON]), torch.zeros(1, dtype=torch.bool)
        agents = TensorDict(observation=torch.cat([self.pos, self.goal - self.pos], -1) / SIZE,
                            position=self.pos, done=end.expand(N, 1), terminated=no.expand(N, 1),
                            **reward, batch_size=[N])
        return TensorDict(agents=agents, done=end, truncated=end, terminated=no)

    def _reset(self, tensordict=None):
        self.pos, self.goal, self.t = *torch.randint(0, SIZE, (2, N, 2), generator=self.rng), 0
        return self._out()

    def _step(self, tensordict):
        self.pos = (self.pos + MOVES[tensordict.get(keys.ACTION)]).clamp(0, SIZE - 1)
        self.t += 1
        return self._out(reward=-(self.goal - self.pos).abs().sum(-1, keepdim=True) / SIZE)


def build():
    """The actor (encoder, selector, gate, messenger, fusion, head), the critic, the teacher."""
    encoder = TensorDictModule(MLP(in_features=4, out_features=D, num_cells=[D]),
                               in_keys=[keys.OBSERVATION], out_keys=[keys.Z_OBS])
    fusion, head = modules.MessageFusion(D), modules.PolicyHead(D, n_actions=5, hidden=D)
    trunk = TensorDictSequential(encoder, modules.NeighbourSelector(radius=3, top_k=2),
                                 modules.StudentGate(D, hidden=D), modules.AttentionMessenger(D),
                                 fusion, head)
    actor = ProbabilisticActor(trunk, in_keys=[keys.LOGITS], out_keys=[keys.ACTION],
                               distribution_class=Categorical, return_log_prob=True,
                               log_prob_key=keys.SAMPLE_LOG_PROB)
    critic = modules.ResidualQuantileCritic(D, n_quantiles=4, hidden=2 * D)
    return actor, critic, TeacherGateLoss(head, fusion)


def train(actor, critic, teacher, iterations=2, frames=32, epochs=2, seed=0):
    """PPO: collect, GAE, ``epochs`` updates on the batch; returns its (batch, losses) pairs."""
    loss_fn = UcmarLoss(actor, critic, teacher=teacher)
    loss_fn.make_value_estimator(gamma=0.9, lmbda=0.9)
    optimiser = torch.optim.Adam(loss_fn.parameters(), lr=3e-3)
    collector = Collector(GoalGrid(seed), actor, frames_per_batch=frames,
                          total_frames=iterations * frames, auto_register_policy_transforms=False)
    history = []
    for batch in collector:
        with torch.no_grad():
            loss_fn.value_estimator(batch)  # advantage, value_target (OnePassGAE)
        for _ in range(epochs):
            losses = loss_fn(batch)
            optimiser.zero_grad()
            UcmarLoss.total(losses).backward()
            optimiser.step()
        history.append((batch, losses.detach()))
    collector.shutdown()
    return history


if __name__ == "__main__":
    for i, (_, losses) in enumerate(train(*build(), iterations=5)):
        print(i, {k: round(float(v), 4) for k, v in losses.items() if k.startswith("loss_")})
