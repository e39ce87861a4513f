"""Pictures of MAPF instances with matplotlib (Agg, no display needed): static figures and
animated episodes.

``render_instance(obstacles, positions, goals, active=None, path=None, title=None, *,
lines=True, labels=None, cell_inches=0.35, dpi=100) -> matplotlib.figure.Figure``

* obstacles dark grey, free cells white, a light cell grid;
* agent ``i``: a filled circle in colour ``i`` (``tab20`` up to 20 agents, evenly spaced
  ``hsv`` hues beyond) at ``positions[i]``, its goal a translucent square with an edge of
  the same colour at ``goals[i]``; with ``lines=True`` a dashed line joins them;
* ``active`` (bool ``(N,)``): inactive agents (e.g. finished ones) are drawn faded, without
  a line; ``labels`` writes the agent index in the circle (default: when ``N <= 32``);
* coordinates are ``(row, col)``, row 0 at the top (POGEMA's orientation);
* with ``path`` the figure is also saved (format from the suffix, e.g. PNG).

The figure is a bare :class:`matplotlib.figure.Figure` on an Agg canvas, not a pyplot
figure, so nothing global is touched and it is freed like any object.
:func:`render_map_instance` draws a :class:`ucmar.envs.maps.MapInstance` at its starts;
``render_instance`` also accepts a ``MapInstance`` as its first argument.

Animated episodes (GIF)
-----------------------
Each frame ``t`` shows the agents at their positions before action ``t`` (the last frame:
after the last action), each agent's path so far as a thin line of its colour, its goal as
the static square above, and the gate of step ``t``: a black ring
around every agent whose hard gate is open (it fuses a message, Eq. 21-22) and a dotted
grey line from it to every neighbour it hears (the selected neighbours; all other active
agents for strategies without a selector, as :func:`ucmar.metrics.message_degree` counts).
Inactive (finished) agents are drawn faded.

``episode_trace(env, rollout)`` reads an :class:`EpisodeTrace` from a ``(T,)`` rollout of a
:class:`~ucmar.envs.PogemaEnv` (a single instance, ``batch_size=1``);
``record_episode(env, policy, max_frames)`` rolls out any TorchRL policy for it (the caller
sets the exploration type and the gates' mode); ``animate_episode(trace, path)`` writes the
GIF with Pillow (a dependency of matplotlib, so it is always there), drawing the map once
and only the moving artists per frame. Frames are bounded by ``max_frames`` (default
:data:`MAX_FRAMES`) so the file stays small and quick. A trained policy in execution mode
is animated by :func:`ucmar.integrations.run_outputs.animate_policy`: this module draws
what it is given and never runs a policy's modules itself.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from PIL import Image

from ucmar import keys

__all__ = ["EpisodeTrace", "agent_colors", "animate_episode", "episode_trace",
           "record_episode", "render_instance", "render_map_instance"]

_OBSTACLE_COLOR = "#2b2b2b"
_FREE_COLOR = "#ffffff"
_GRID_COLOR = "#d0d0d0"


def agent_colors(n: int) -> np.ndarray:
    """``(n, 4)`` RGBA colours, one per agent, distinct for small ``n``."""
    if n <= 0:
        return np.zeros((0, 4))
    if n <= 20:
        return np.asarray(colormaps["tab20"](np.arange(n)))
    return np.asarray(colormaps["hsv"](np.arange(n) / n))


def _coords(name: str, value, n: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=np.int64)
    if arr.size == 0:
        arr = arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {arr.shape}")
    if n is not None and len(arr) != n:
        raise ValueError(f"{name} has {len(arr)} rows but positions has {n}")
    return arr


def render_instance(obstacles, positions=None, goals=None, active=None,
                    path: str | os.PathLike | None = None, title: str | None = None, *,
                    lines: bool = True, labels: bool | None = None, cell_inches: float = 0.35,
                    dpi: int = 100) -> Figure:
    """Draw a map with agents and goals; see the module docstring.

    Args:
        obstacles: ``(H, W)`` array, nonzero = obstacle; or a ``MapInstance`` (then
            ``positions``/``goals`` default to its starts/goals, ``title`` to its name).
        positions: ``(N, 2)`` ``(row, col)`` agent cells.
        goals: ``(N, 2)`` ``(row, col)`` goal cells.
        active: optional ``(N,)`` bool; ``False`` agents are drawn faded.
        path: if given, save the figure there.
        title: axes title.
        lines: draw a dashed line from each active agent to its goal.
        labels: write agent indices (``None``: only when ``N <= 32``).
        cell_inches: size of one cell in the figure (inches); the figure is at least 3 in.
        dpi: resolution when saving.
    """
    if hasattr(obstacles, "starts") and hasattr(obstacles, "obstacles"):
        inst = obstacles
        obstacles = inst.obstacles
        positions = inst.starts if positions is None else positions
        goals = inst.goals if goals is None else goals
        title = inst.name if title is None else title
    obs = np.asarray(obstacles)
    if obs.ndim != 2:
        raise ValueError(f"obstacles must be a 2-D array, got shape {obs.shape}")
    obs = obs.astype(bool)
    h, w = obs.shape
    pos = _coords("positions", np.zeros((0, 2)) if positions is None else positions)
    n = len(pos)
    gls = _coords("goals", np.zeros((0, 2)) if goals is None else goals, n)
    if active is None:
        act = np.ones(n, dtype=bool)
    else:
        act = np.asarray(active, dtype=bool).reshape(-1)
        if len(act) != n:
            raise ValueError(f"active has {len(act)} entries but positions has {n}")
    if labels is None:
        labels = n <= 32

    fig = Figure(figsize=(max(3.0, w * cell_inches), max(3.0, h * cell_inches) + 0.3 * bool(title)))
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.96 - 0.06 * bool(title)))
    ax.imshow(obs, cmap=ListedColormap([_FREE_COLOR, _OBSTACLE_COLOR]), vmin=0, vmax=1,
              origin="upper", interpolation="nearest", extent=(-0.5, w - 0.5, h - 0.5, -0.5))
    ax.set_xticks(np.arange(-0.5, w, 1.0), minor=True)
    ax.set_yticks(np.arange(-0.5, h, 1.0), minor=True)
    ax.grid(which="minor", color=_GRID_COLOR, linewidth=0.4)
    ax.tick_params(which="both", bottom=False, left=False, labelbottom=False, labelleft=False)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")

    colors = agent_colors(n)
    fontsize = max(4.0, min(9.0, 72 * cell_inches * 0.45))
    for i in range(n):
        col = colors[i]
        alpha = 1.0 if act[i] else 0.25
        (pr, pc), (gr, gc) = pos[i], gls[i]
        ax.add_patch(Rectangle((gc - 0.4, gr - 0.4), 0.8, 0.8, facecolor=(*col[:3], 0.3 * alpha),
                               edgecolor=(*col[:3], alpha), linewidth=1.2, zorder=2))
        if lines and act[i]:
            ax.plot([pc, gc], [pr, gr], linestyle="--", linewidth=0.8, color=col, alpha=0.6,
                    zorder=3)
        ax.add_patch(Circle((pc, pr), 0.36, facecolor=(*col[:3], alpha),
                            edgecolor=(0, 0, 0, 0.6 * alpha), linewidth=0.6, zorder=4))
        if labels and act[i]:
            ax.text(pc, pr, str(i), ha="center", va="center", fontsize=fontsize, color="black",
                    zorder=5)
    if title:
        ax.set_title(title, fontsize=9)
    if path is not None:
        fig.savefig(os.fspath(path), dpi=dpi)
    return fig


def render_map_instance(instance, path: str | os.PathLike | None = None,
                        title: str | None = None, **kwargs) -> Figure:
    """Draw a ``MapInstance`` with its agents at their starts (``title`` = its name)."""
    return render_instance(instance.obstacles, instance.starts, instance.goals, path=path,
                           title=instance.name if title is None else title, **kwargs)


# --------------------------------------------------------------------------- animation

MAX_FRAMES = 48  # the default bound on an animation's frames


@dataclass
class EpisodeTrace:
    """One episode, frame by frame (``F`` frames, ``N`` agents).

    Attributes:
        obstacles: bool ``(H, W)``.
        goals: int64 ``(N, 2)``.
        positions: int64 ``(F, N, 2)``.
        active: bool ``(F, N)``.
        gate: bool ``(F, N)``: the hard gate at that frame's step (False on the last frame).
        links: ``F`` int arrays ``(E, 2)`` of ``(receiver, sender)`` pairs heard that step.
        name: the instance's name.
    """

    obstacles: np.ndarray
    goals: np.ndarray
    positions: np.ndarray
    active: np.ndarray
    gate: np.ndarray
    links: list
    name: str = ""

    @property
    def num_frames(self) -> int:
        return len(self.positions)


def _links(step, n: int) -> list[np.ndarray]:
    """``(receiver, sender)`` pairs per time step of a ``(T,)`` rollout, for open gates."""
    gate = step.get(keys.GATE).reshape(-1, n).numpy() > 0.5  # (T, N)
    active = step.get(keys.ACTIVE).reshape(-1, n).numpy()
    if keys.NEIGHBOUR_MASK in step.keys(True):
        nbrs = step.get(keys.NEIGHBOURS).reshape(len(gate), n, -1).numpy()
        mask = step.get(keys.NEIGHBOUR_MASK).reshape(len(gate), n, -1).numpy()
    else:  # every other active agent
        nbrs = np.broadcast_to(np.arange(n), (len(gate), n, n))
        mask = active[:, None, :] & ~np.eye(n, dtype=bool)[None]
    out = []
    for t in range(len(gate)):
        rows, slots = np.nonzero(mask[t] & gate[t][:, None])
        out.append(np.stack([rows, nbrs[t][rows, slots]], 1).astype(np.int64))
    return out


@torch.no_grad()
def record_episode(env, policy, max_frames: int = MAX_FRAMES) -> EpisodeTrace:
    """Run ``policy`` (a TorchRL policy) for at most ``max_frames - 1`` steps (stopping
    when the episode ends) on ``env`` (a :class:`~ucmar.envs.PogemaEnv` with
    ``batch_size=1``, possibly wrapped in the policy's transforms) and read its
    :func:`episode_trace`; the caller sets the exploration type and the gates' mode."""
    if max_frames < 2:
        raise ValueError(f"max_frames={max_frames!r} is not valid; expected an integer >= 2")
    return episode_trace(env, env.rollout(max_frames - 1, policy, break_when_any_done=True)[0])


def episode_trace(env, rollout) -> EpisodeTrace:
    """The :class:`EpisodeTrace` of ``rollout``, a ``(T,)`` rollout from a reset (row 0 of
    ``env.rollout``'s ``(1, T)``) of ``env`` (a :class:`~ucmar.envs.PogemaEnv` with
    ``batch_size=1``, possibly wrapped in transforms): positions and activity at every step
    and after the last one, and the gate and the links heard where the rollout holds a
    gate."""
    base = getattr(env, "base_env", env)
    n = base.num_agents
    inst = base.instance(0)
    positions = torch.cat([rollout.get(keys.POSITION),
                           rollout.get(("next", keys.POSITION))[-1:]]).numpy()
    active = torch.cat([rollout.get(keys.ACTIVE), rollout.get(("next", keys.ACTIVE))[-1:]])
    t = len(rollout)
    if keys.GATE in rollout.keys(True):
        gate = rollout.get(keys.GATE).reshape(t, n).numpy() > 0.5
        links = _links(rollout, n)
    else:
        gate, links = np.zeros((t, n), bool), [np.zeros((0, 2), np.int64)] * t
    gate = np.concatenate([gate, np.zeros((1, n), bool)])
    links = [*links, np.zeros((0, 2), np.int64)]
    return EpisodeTrace(np.asarray(inst.obstacles, bool), np.asarray(inst.goals), positions,
                        active.numpy(), gate, links, inst.name)


def animate_episode(trace: EpisodeTrace, path: str | os.PathLike, *, fps: int = 4,
                    title: str | None = None, cell_inches: float = 0.3, dpi: int = 80) -> int:
    """Write ``trace`` as an animated GIF to ``path``; returns the number of frames."""
    n = trace.positions.shape[1]
    fig = render_instance(trace.obstacles, trace.positions[0], trace.goals, trace.active[0],
                          lines=False, labels=False, cell_inches=cell_inches,
                          title=title or trace.name)
    ax = fig.axes[0]
    for patch in list(ax.patches)[1::2]:  # drop the static agent circles (goals stay)
        patch.remove()
    colors = agent_colors(n)
    paths = [ax.plot([], [], color=colors[i], linewidth=1.0, alpha=0.7, zorder=3)[0]
             for i in range(n)]
    bodies = [ax.add_patch(Circle((0, 0), 0.34, facecolor=colors[i], edgecolor="none",
                                  zorder=5)) for i in range(n)]
    rings = [ax.add_patch(Circle((0, 0), 0.46, facecolor="none", edgecolor="black",
                                 linewidth=1.4, zorder=6, visible=False)) for i in range(n)]
    heard = LineCollection([], colors="#555555", linewidths=0.8, linestyles=":", zorder=4)
    ax.add_collection(heard)
    caption = ax.text(0.01, 0.99, "", transform=ax.transAxes, ha="left", va="top", fontsize=7,
                      color="black", zorder=7,
                      bbox=dict(facecolor="white", alpha=0.7, edgecolor="none", pad=1.0))

    artists = [*paths, *bodies, *rings, heard, caption]
    for artist in artists:
        artist.set_animated(True)  # drawn per frame over a background rendered once
    fig.set_dpi(dpi)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for f in range(trace.num_frames):
        pos = trace.positions[f]
        for i in range(n):
            paths[i].set_data(trace.positions[: f + 1, i, 1], trace.positions[: f + 1, i, 0])
            bodies[i].center = rings[i].center = (pos[i, 1], pos[i, 0])
            bodies[i].set_alpha(1.0 if trace.active[f, i] else 0.25)
            rings[i].set_visible(bool(trace.gate[f, i]))
        heard.set_segments([[(pos[r, 1], pos[r, 0]), (pos[s, 1], pos[s, 0])]
                            for r, s in trace.links[f]])
        caption.set_text(f"step {f}/{trace.num_frames - 1}  gates open "
                         f"{int(trace.gate[f].sum())}/{int(trace.active[f].sum())}")
        canvas.restore_region(background)
        for artist in artists:
            ax.draw_artist(artist)
        rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3])
        # one palette for all frames, from the first (every colour is in it): fast, no flicker
        images.append(rgb.quantize(64, method=Image.Quantize.FASTOCTREE) if not images
                      else rgb.quantize(palette=images[0], dither=Image.Dither.NONE))
    images[0].save(os.fspath(path), format="GIF", save_all=True, append_images=images[1:],
                   duration=int(1000 / fps), loop=0)
    return trace.num_frames


if __name__ == "__main__":
    # ``python -m ucmar.envs.render`` is the command of :mod:`ucmar.render_command` (which
    # loads checkpoints, a higher layer); run as a program, not imported, so this module
    # holds no import of a layer above it (docs/architecture.md, Layering)
    import runpy

    runpy.run_module("ucmar.render_command", run_name="__main__", alter_sys=True)
