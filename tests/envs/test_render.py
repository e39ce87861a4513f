"""Tests of ucmar.envs.render: figures are built off-screen and PNGs are written."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from ucmar.envs.maps import generate
from ucmar.envs.render import agent_colors, render_instance, render_map_instance

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_render_writes_png(tmp_path):
    inst = generate("mazes", 5, 0)
    path = tmp_path / "maze.png"
    fig = render_instance(inst.obstacles, inst.starts, inst.goals, path=path, title="maze")
    assert isinstance(fig, Figure)
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 2000
    ax = fig.axes[0]
    assert ax.get_title() == "maze"
    assert len(ax.patches) == 2 * 5  # a circle and a goal square per agent
    assert len(ax.lines) == 5  # one agent-goal line each


def test_render_active_mask_and_map_instance(tmp_path):
    inst = generate("warehouse", 6, 1, preset="small")
    active = np.array([True, False, True, False, True, True])
    fig = render_instance(inst.obstacles, inst.starts, inst.goals, active=active)
    assert len(fig.axes[0].lines) == 4  # no line for inactive agents
    path = tmp_path / "wh.png"
    fig2 = render_map_instance(inst, path=path)
    assert fig2.axes[0].get_title() == inst.name
    assert path.stat().st_size > 1000
    fig3 = render_instance(inst, lines=False)  # a MapInstance as first argument
    assert len(fig3.axes[0].lines) == 0 and len(fig3.axes[0].patches) == 12


def test_render_map_only_and_bad_shapes():
    obs = np.zeros((4, 6), dtype=bool)
    fig = render_instance(obs)
    assert len(fig.axes[0].patches) == 0
    with pytest.raises(ValueError, match="goals"):
        render_instance(obs, [[0, 0], [1, 1]], [[2, 2]])
    with pytest.raises(ValueError, match="active"):
        render_instance(obs, [[0, 0]], [[2, 2]], active=[True, False])


def test_agent_colors_distinct():
    for n in (1, 8, 20, 64):
        c = agent_colors(n)
        assert c.shape == (n, 4)
        assert len({tuple(np.round(row, 4)) for row in c}) == n
