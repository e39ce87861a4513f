"""policy.pt2: same greedy actions as policy.pt, loads without ucmar/torchrl/tensordict."""

import subprocess
import sys

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar import keys
from ucmar.integrations.export import ExportError, export_policy, min_agents
from ucmar.modules import hard_gates

from .conftest import tiny_parts


def random_inputs(b, n, side=7, seed=1, p_active=0.8):
    g = torch.Generator().manual_seed(seed)
    obs = (torch.rand(b, n, 3, side, side, generator=g) < 0.3).float()
    pos = torch.randint(0, 9, (b, n, 2), generator=g)  # close together: many neighbours
    active = torch.rand(b, n, generator=g) < p_active
    active[:, 0] = True
    return obs, pos, active


def actor_greedy(path, obs, pos, active):
    """What ucmar's evaluation runs: the pickled ProbabilisticActor under DETERMINISTIC."""
    actor = torch.load(path, weights_only=False)
    td = TensorDict({keys.OBSERVATION: obs, keys.POSITION: pos, keys.ACTIVE: active},
                    batch_size=obs.shape[:2])
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = actor(td)
    return td.get(keys.ACTION), td.get(keys.GATE).squeeze(-1)


@pytest.mark.parametrize("strategy", ["ucmar", "ic3net"])
@pytest.mark.parametrize("b,n", [(1, 5), (3, 9), (2, 17)])
def test_greedy_actions_and_gates_match_policy_pt(exported, strategy, b, n):
    _, pt, pt2 = exported[strategy]
    program = torch.export.load(str(pt2)).module()
    obs, pos, active = random_inputs(b, n)
    want_action, want_gate = actor_greedy(pt, obs, pos, active)
    action, gate = program(obs, pos, active)
    assert action.dtype == torch.int64 and action.shape == (b, n)
    assert torch.equal(action[active], want_action[active])
    assert torch.equal(action[~active], torch.zeros_like(action[~active]))  # wait
    assert torch.equal(gate, want_gate)
    assert set(gate.unique().tolist()) <= {0.0, 1.0} and not gate[~active].any()
    if b * n > 20:  # the wide random weights open some gates and close others
        assert set(gate[active].unique().tolist()) == {0.0, 1.0}
        assert len(action[active].unique()) > 1


@pytest.mark.parametrize("strategy", ["tarmac", "ic3net", "ucmar"])
def test_baselines_with_relative_positions_export(strategy):
    """comm.relative_position on TarMAC / IC3Net, and on ucmar's top-4 selector (the
    `learn_comm` preset's): the offset terms trace at a dynamic N."""
    parts = tiny_parts(strategy, relative_position=3)
    program = export_policy(parts).module()
    for b, n in [(1, 5), (3, 9)]:
        obs, pos, active = random_inputs(b, n)
        td = TensorDict({keys.OBSERVATION: obs, keys.POSITION: pos, keys.ACTIVE: active},
                        batch_size=[b, n])
        with hard_gates(parts.gate), set_exploration_type(ExplorationType.DETERMINISTIC), \
                torch.no_grad():
            want = parts.actor(td)
        action, gate = program(obs, pos, active)
        assert torch.equal(action[active], want.get(keys.ACTION)[active])
        assert torch.equal(gate, want.get(keys.GATE).squeeze(-1))


def test_padding_with_inactive_agents_changes_no_action(exported):
    parts, _, pt2 = exported["ucmar"]
    program = torch.export.load(str(pt2)).module()
    obs, pos, active = random_inputs(2, 6, p_active=1.0)
    action, gate = program(obs, pos, active)
    pad = 4
    padded = (torch.cat([obs, torch.rand(2, pad, 3, 7, 7)], 1),
              torch.cat([pos, torch.randint(0, 9, (2, pad, 2))], 1),
              torch.cat([active, torch.zeros(2, pad, dtype=torch.bool)], 1))
    a2, g2 = program(*padded)
    assert torch.equal(a2[:, :6], action) and torch.equal(g2[:, :6], gate)
    assert min_agents(parts) == 5  # ucmar's top_k = 4: k = min(4, N - 1) is fixed for N >= 5


def test_every_agent_a_candidate_exports_the_dense_attention_of_policy_pt(tmp_path):
    """top_k=None (+experiment=pogema_benchmark_random's selector): k = N - 1 slots, a
    symbolic slot count under torch.export, so the program holds the (N, N) attention
    path, the one eager execution (policy.pt) takes up to 256 agents; its greedy actions
    and gates are policy.pt's exactly."""
    parts = tiny_parts("ucmar", seed=2, top_k=None, radius=3.0, relative_position=3)
    with hard_gates(parts.gate):
        torch.save(parts.actor, tmp_path / "policy.pt")
    program = export_policy(parts).module()
    ops = [node.target for node in program.graph.nodes if node.op == "call_function"]
    # the weights scattered into (N, N) and the offset weights binned: two scatter_adds
    # (the per-slot gather path has the second only)
    assert ops.count(torch.ops.aten.scatter_add_.default) == 2
    assert min_agents(parts) == 3
    opened = []
    for b, n in [(1, 3), (1, 5), (3, 9), (2, 17), (1, 40)]:
        obs, pos, active = random_inputs(b, n)
        want_action, want_gate = actor_greedy(tmp_path / "policy.pt", obs, pos, active)
        action, gate = program(obs, pos, active)
        assert torch.equal(action[active], want_action[active])
        assert torch.equal(gate, want_gate)
        opened.append(gate[active].mean().item())
    assert 0 < min(opened) and max(opened) < 1


def test_recurrent_actor_is_refused_with_the_reason():
    parts = tiny_parts("ic3net", recurrent="gru")
    with pytest.raises(ExportError, match="recurrent.*'gru'.*hidden state"):
        export_policy(parts)


BLOCKED = '''
import sys
class Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("ucmar", "torchrl", "tensordict"):
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Blocker())
for name in ("ucmar", "torchrl", "tensordict"):
    try:
        __import__(name)
    except ImportError:
        pass
    else:
        raise SystemExit(name + " is importable")
import torch
program = torch.export.load(sys.argv[1]).module()
inputs = torch.load(sys.argv[2], weights_only=True)
action, gate = program(inputs["observation"], inputs["position"], inputs["active"])
torch.save({"action": action, "gate": gate}, sys.argv[3])
leaked = [m for m in sys.modules if m.split(".")[0] in ("ucmar", "torchrl", "tensordict")]
assert not leaked, leaked
'''


def test_loads_and_runs_where_ucmar_torchrl_tensordict_cannot_be_imported(exported, tmp_path):
    _, pt, pt2 = exported["ucmar"]
    obs, pos, active = random_inputs(2, 7)
    torch.save({"observation": obs, "position": pos, "active": active}, tmp_path / "in.pt")
    proc = subprocess.run([sys.executable, "-I", "-c", BLOCKED, str(pt2), str(tmp_path / "in.pt"),
                           str(tmp_path / "out.pt")], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = torch.load(tmp_path / "out.pt", weights_only=True)
    want_action, want_gate = actor_greedy(pt, obs, pos, active)
    assert torch.equal(got["action"][active], want_action[active])
    assert torch.equal(got["gate"], want_gate)
