"""Static pictures of MAPF instances and states with matplotlib (Agg, no display needed).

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
"""

from __future__ import annotations

import os

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

__all__ = ["agent_colors", "render_instance", "render_map_instance"]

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


def main(argv=None) -> None:
    """``python -m ucmar.envs.render FAMILY [--agents N] [--seed S] [--out PNG] [k=v ...]``:
    draw one instance of a map family (options as ``key=value``, e.g. ``density=0.2``)."""
    import yaml

    from ucmar.cli import ArgumentParser
    from ucmar.envs.maps import generate

    parser = ArgumentParser(description=main.__doc__.splitlines()[0])
    parser.add_argument("family")
    parser.add_argument("--agents", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", type=int, default=None)
    parser.add_argument("--out", default=None, help="default: <family>.png")
    parser.add_argument("options", nargs="*", help="generator options as key=value")
    args = parser.parse_intermixed_args(argv)
    options = {}
    for option in args.options:
        key, sep, text = option.partition("=")
        if not sep or not key:
            raise ValueError(f"option {option!r} is not valid; expected key=value "
                             "(e.g. density=0.2)")
        try:
            options[key] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"option {option!r}: the value does not parse ({exc})") from exc
    inst = generate(args.family, args.agents, seed=args.seed, size=args.size, **options)
    out = args.out or f"{args.family}.png"
    render_map_instance(inst, out, title=f"{inst.name} ({inst.height}x{inst.width})")
    print(out)


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
