"""Runs examples/torchrl_ppo.py (ucmar's modules and UcmarLoss in a plain TorchRL
multi-agent PPO loop on an env of its own) for 2 iterations, and checks what it claims."""


import torch
from helpers import load_example

from ucmar import keys


def test_the_torchrl_example_trains_ucmar_modules_on_a_foreign_env():
    example = load_example("torchrl_ppo.py")
    torch.manual_seed(0)
    actor, critic, teacher = example.build()
    before = {name: p.detach().clone() for name, p in actor.named_parameters()}
    history = example.train(actor, critic, teacher, iterations=2)
    assert len(history) == 2
    for batch, losses in history:
        # the collector's batch: 32 steps of the env's N agents, with what the ucmar modules
        # wrote and what the value estimator added
        assert batch.batch_size == (32,)
        assert batch.get(keys.ACTION).shape == (32, example.N)
        for key in (keys.NEIGHBOUR_MASK, keys.GATE, keys.GATE_PROB, keys.MESSAGE, keys.Z_FUSE,
                    keys.SAMPLE_LOG_PROB, keys.ADVANTAGE, keys.VALUE_TARGET, keys.STATE_VALUE,
                    ("next", *keys.REWARD), ("next", *keys.DONE)):
            assert key in batch.keys(True), key
        assert batch.get(keys.GATE).shape == (32, example.N, 1)
        # every term of Eq. 36 is there and finite, the teacher's included
        for term in ("loss_objective", "loss_critic", "loss_entropy", "loss_gate", "loss_comm"):
            assert torch.isfinite(losses[term]), term
        assert torch.isfinite(losses["gate_target"])
    # the updates moved the parameters: the encoder's, the messenger's and the gate's
    after = dict(actor.named_parameters())
    moved = {name for name, p in before.items() if not torch.equal(p, after[name])}
    assert len(moved) == len(before), sorted(set(before) - moved)
