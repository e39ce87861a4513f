"""Animated episodes: what the trace records (positions, gates, who hears whom), the GIF,
the run's figures/episode.gif and policy.pt2, and python -m ucmar.envs.render --checkpoint."""

import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ucmar.envs import PogemaEnv
from ucmar.envs.maps import MapInstance
from ucmar.envs.render import MAX_FRAMES, animate_episode, record_episode

from .conftest import tiny_parts

GIF_MAGIC = b"GIF89a"
# 7 x 7 open room; agents 0 and 1 two cells apart, agent 2 far from both (Chebyshev > 5)
OPEN = np.zeros((7, 7), dtype=bool)
STARTS = np.array([[0, 0], [0, 2], [6, 6]])
GOALS = np.array([[1, 0], [1, 2], [5, 6]])


def env_for(inst, max_steps=6):
    env = PogemaEnv("random", inst.num_agents, size=7, max_steps=max_steps, obs_radius=3,
                    batch_size=1, split="eval", density=0.0)
    env.core.fix_instances([inst])
    return env


def trace_of(strategy, **overrides):
    parts = tiny_parts(strategy, **overrides)
    inst = MapInstance(OPEN, STARTS, GOALS, name="room")
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return record_episode(env_for(inst), parts.actor, max_frames=5)


def test_always_on_links_the_two_close_agents_only():
    trace = trace_of("always")  # gate 1, neighbours within Chebyshev radius 5
    assert trace.num_frames <= 5 and np.array_equal(trace.positions[0], STARTS)
    assert trace.gate[0].all() and not trace.gate[-1].any()  # no gate after the last step
    assert sorted(map(tuple, trace.links[0].tolist())) == [(0, 1), (1, 0)]
    # consecutive frames differ by at most one move per agent
    steps = np.abs(np.diff(trace.positions, axis=0)).sum(-1)
    assert steps.max() <= 1


def test_no_communication_has_closed_gates_and_no_links():
    trace = trace_of("none")
    assert not trace.gate.any() and all(len(pairs) == 0 for pairs in trace.links)


def test_gif_has_one_frame_per_trace_frame(tmp_path):
    trace = trace_of("always")
    path = tmp_path / "ep.gif"
    frames = animate_episode(trace, path, title="room")
    assert path.read_bytes()[:6] == GIF_MAGIC
    assert frames == trace.num_frames == Image.open(path).n_frames


def test_bad_frame_bound_is_refused():
    inst = MapInstance(OPEN, STARTS, GOALS, name="room")
    with pytest.raises(ValueError, match="max_frames=1"):
        record_episode(env_for(inst), tiny_parts("none").actor, max_frames=1)


def test_every_run_writes_policy_pt2_and_an_animated_episode(tiny_run):
    gif = tiny_run / "figures" / "episode.gif"
    assert gif.read_bytes()[:6] == GIF_MAGIC
    n = Image.open(gif).n_frames
    assert 2 <= n <= min(MAX_FRAMES, 16 + 1)  # bounded by the frames and the episode
    program = torch.export.load(str(tiny_run / "policy.pt2")).module()
    action, gate = program(torch.zeros(1, 5, 3, 7, 7), torch.zeros(1, 5, 2, dtype=torch.long),
                           torch.ones(1, 5, dtype=torch.bool))
    assert action.shape == (1, 5) and gate.shape == (1, 5)


def test_render_cli_animates_a_checkpoint_on_any_instance(tiny_run, tmp_path):
    out = tmp_path / "maze.gif"
    proc = subprocess.run(
        [sys.executable, "-m", "ucmar.envs.render", "mazes", "--agents", "4", "--size", "11",
         "--checkpoint", str(tiny_run / "checkpoint.pt"), "--frames", "6", "--out", str(out)],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.read_bytes()[:6] == GIF_MAGIC and Image.open(out).n_frames == 6
