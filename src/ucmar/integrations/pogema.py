"""``PogemaAgent``: a trained ucmar actor behind pogema-toolbox's algorithm interface.

pogema-toolbox runs an algorithm as an object with ``act(observations) -> actions`` and
``reset_states()`` inside plain ``pogema_v0``; this class is that object, without
depending on pogema-toolbox (which pins wandb <= 0.13 and cannot be installed beside
ucmar). A hand-written loop::

    from pogema import GridConfig, pogema_v0
    from ucmar.integrations.pogema import PogemaAgent

    agent = PogemaAgent.load("runs/RUN/policy.pt2")        # greedy, torch alone
    env = pogema_v0(GridConfig(..., observation_type="MAPF", obs_radius=5))
    obs, info = env.reset()
    agent.reset_states()
    while True:
        obs, reward, terminated, truncated, info = env.step(agent.act(obs))
        if all(terminated) or all(truncated):
            break

Observations must be ``observation_type="MAPF"``: ucmar's neighbour selection needs every
agent's global position, which POGEMA gives only there (``global_xy``,
``global_target_xy``); other types are refused with :class:`ObservationTypeError`.
A policy trained with ``env.observation=guided`` gets its 4 guidance channels
(:mod:`ucmar.envs.guidance`: shortest-path directions on the whole static map) built from
``MAPF``'s ``global_obstacles`` and ``global_target_xy``, once per episode (when the map or
the goals change). A policy trained with ``env.observation=guided_history`` gets, beside
those, the agents channel of the step before, built from the positions of the last
:meth:`PogemaAgent.act` call (the current ones at an episode's first step, after
:meth:`PogemaAgent.reset_states`). A policy trained with ``env.observation=guided_priority``
gets, beside the guided channels, its priority bits (:func:`ucmar.envs.guidance.priority_bits`):
the steps it has been off its goal, counted over the :meth:`PogemaAgent.act` calls of the
episode, and its start-to-goal distance, taken at the episode's first call.

``shield="pibt"`` (``policy.pt`` only: the shield ranks each agent's actions by its logits)
rewrites the team's actions with the collision shield of ``eval.shield=pibt``
(:mod:`ucmar.envs.collision_shield`; beyond the paper, centralised), its priorities carried
over the :meth:`PogemaAgent.act` calls of an episode; ``shield="pibt_local"``, each agent's
action by that shield's step over the agents in its view.

Two exported files load: ``policy.pt2`` (:mod:`ucmar.integrations.export`; greedy actions
only, torch alone) and ``policy.pt`` (the pickled TorchRL actor; greedy or sampled, and
recurrent actors, whose hidden state this object carries between steps and
:meth:`reset_states` clears). Registering the agent in pogema-toolbox: docs/deployment.md.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from ucmar.config import LOCAL_SHIELDS, OBSERVATION_CHANNELS, SHIELDS, SWAP_SHIELDS, EvalConfig
from ucmar.envs.collision_shield import ShieldPriorities, shield_step
from ucmar.envs.guidance import (
    GUIDANCE_SLICE,
    goal_distances,
    guidance,
    next_off_goal_steps,
    priority_bits,
)
from ucmar.integrations.export import EXPORT_FILE, META_FILE

ON_TARGET = ("nothing", "finish")
POGEMA_CHANNELS = OBSERVATION_CHANNELS["pogema"]  # what observations_to_arrays builds
GUIDED_CHANNELS = OBSERVATION_CHANNELS["guided"]  # those plus the guidance channels
HISTORY_CHANNELS = OBSERVATION_CHANNELS["guided_history"]  # plus the agents a step before
PRIORITY_CHANNELS = OBSERVATION_CHANNELS["guided_priority"]  # the guided 7 plus priority bits
_MAPF_KEYS = ("obstacles", "agents", "global_xy", "global_target_xy")


class ObservationTypeError(ValueError):
    """The observations are not POGEMA's ``observation_type="MAPF"`` dicts."""


def observations_to_arrays(observations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """POGEMA ``MAPF`` observations (one dict per agent) -> ucmar's inputs.

    Returns ``observation`` float32 ``(N, 3, S, S)`` (obstacles, agents, goal clipped onto
    the view border exactly as POGEMA's default observation), ``position`` and ``goal``
    int64 ``(N, 2)`` in map coordinates (POGEMA's padded ``global_xy`` minus the radius).
    """
    views, position, goal = _mapf_views(observations)
    return np.ascontiguousarray(views.transpose(0, 3, 1, 2)), position, goal


def _mapf_views(observations, guide: _GuidanceGrids | None = None):
    """:func:`observations_to_arrays` channels last: ``views`` float32 ``(N, S, S, C)``,
    ``C = 3``, or 7 with the guidance channels of ``guide``, and ``position``, ``goal``.

    Channels last is the memory format the encoder's convolutions run in (and the one
    ``policy.pt2`` converts its input to), so ``torch.from_numpy(views).permute(0, 3, 1, 2)``
    reaches them as it is: no copy, the numbers of a ``(N, C, S, S)`` array.
    """
    if not isinstance(observations, list | tuple) or not observations:
        raise ObservationTypeError(
            f"observations must be POGEMA's list of per-agent dicts, got "
            f"{type(observations).__name__}")
    first = observations[0]
    missing = [k for k in _MAPF_KEYS if not isinstance(first, dict) or k not in first]
    if missing:
        got = sorted(first) if isinstance(first, dict) else type(first).__name__
        raise ObservationTypeError(
            f"PogemaAgent needs GridConfig(observation_type='MAPF'): ucmar selects each "
            f"agent's neighbours from the global positions, which only 'MAPF' observations "
            f"carry (missing {missing}; got {got})")
    n, side = len(observations), np.shape(first["obstacles"])[-1]
    r = (side - 1) // 2
    xy = np.array([o["global_xy"] for o in observations], dtype=np.int64)  # POGEMA's padding
    target = np.array([o["global_target_xy"] for o in observations], dtype=np.int64)
    if guide is None:
        views = np.empty((n, side, side, POGEMA_CHANNELS), dtype=np.float32)
        views[..., 0] = np.array([o["obstacles"] for o in observations], dtype=np.float32)
    else:  # obstacles and guidance from the episode's grids
        views = guide.windows(observations, xy, target, r)
    views[..., 1] = np.array([o["agents"] for o in observations], dtype=np.float32)
    position, goal = xy - r, target - r
    views[..., 2] = 0.0
    d = np.clip(position - goal, -r, r)
    views[np.arange(n), r - d[:, 0], r - d[:, 1], 2] = 1.0
    return views, position, goal


def agents_before(position: np.ndarray, before: np.ndarray, active_before: np.ndarray,
                  radius: int) -> np.ndarray:
    """``(N, S, S)`` float32: agent ``i``'s view, centred on ``position[i]`` ``(N, 2)``, of
    the cells ``before`` ``(N, 2)`` where the agents active then (``active_before``
    ``(N,)``) stood a step before: the ``guided_history`` channel of
    :mod:`ucmar.envs.pogema`."""
    side = 2 * radius + 1
    n = len(position)
    offset = before[None, :, :] - position[:, None, :] + radius  # (N, N, 2) view cells
    seen = (offset >= 0).all(-1) & (offset < side).all(-1) & active_before[None, :]
    out = np.zeros((n, side, side), dtype=np.float32)
    i, j = np.nonzero(seen)
    out[i, offset[i, j, 0], offset[i, j, 1]] = 1.0
    return out


class _GuidanceGrids:
    """The guidance channels of one episode (:mod:`ucmar.envs.guidance`), computed once
    from ``MAPF``'s ``global_obstacles`` and ``global_target_xy`` and again only when the
    map or the goals change.

    They are kept as one ``(N, H, W, 7)`` float32 grid per agent in POGEMA's padded
    coordinates, channel 0 the obstacles (``global_obstacles``, of which POGEMA's
    ``obstacles`` view is the window), 3-6 the guidance, 1-2 zero; their ``S x S`` windows
    around the agents are one ``np.take`` of whole 28-byte cells per step,
    ``(N, S, S, 7)``, the bytes as they are; :func:`_mapf_views` writes channels 1-2.
    """

    def __init__(self):
        self.key: tuple | None = None

    def windows(self, observations, xy: np.ndarray, target: np.ndarray,
                radius: int) -> np.ndarray:
        if "global_obstacles" not in observations[0]:
            raise ObservationTypeError(
                "a guided policy needs MAPF observations with 'global_obstacles' (the "
                "static map its guidance channels are computed on)")
        obstacles = np.asarray(observations[0]["global_obstacles"])
        key = (obstacles.tobytes() + target.tobytes(), radius)
        if self.key != key:
            self._build(obstacles, target, radius)
            self.key = key
        start = (xy[:, 0] - radius) * self.width + xy[:, 1] - radius  # window corners
        cells = np.take(self.cells, self.offsets + start[:, None, None])  # (N, S, S) cells
        return cells.view(np.float32).reshape(*cells.shape, GUIDED_CHANNELS)

    def _build(self, obstacles: np.ndarray, target: np.ndarray, radius: int) -> None:
        self.distances = goal_distances(obstacles, target)  # (N, H, W), padded coordinates
        guide = guidance(self.distances)  # (N, H, W, 4)
        n, h, w = guide.shape[:3]
        grids = np.zeros((n, h, w, GUIDED_CHANNELS), dtype=np.float32)
        grids[..., 0] = obstacles
        grids[..., POGEMA_CHANNELS:] = guide
        self.cells = grids.view(np.dtype((np.void, grids.strides[-2]))).reshape(-1)
        side = np.arange(2 * radius + 1)
        self.offsets = (np.arange(n)[:, None, None] * (h * w) + side[:, None] * w
                        + side[None, :])  # (N, S, S): cell index of each window cell
        self.width = w


class PogemaAgent:
    """pogema-toolbox's algorithm interface over an exported ucmar actor.

    Use :meth:`load`. ``on_target`` says which POGEMA rule the env runs: under
    ``"nothing"`` (the POGEMA benchmark) every agent acts at every step, under ``"finish"``
    an agent standing on its goal has left the map and is inactive, as in ucmar's env.
    """

    def __init__(self, runner, *, greedy: bool, on_target: str = "nothing",
                 shield: str = EvalConfig.shield):
        if on_target not in ON_TARGET:
            raise ValueError(f"on_target={on_target!r} is not valid; expected one of "
                             f"{list(ON_TARGET)}")
        if shield not in SHIELDS:
            raise ValueError(f"shield={shield!r} is not valid; expected one of {list(SHIELDS)}")
        if shield != "none" and not runner.gives_logits:
            raise ValueError(f"shield={shield!r} ranks actions by the policy's logits, which "
                             f"{EXPORT_FILE} does not give; load policy.pt")
        if runner.in_channels not in (POGEMA_CHANNELS, GUIDED_CHANNELS, HISTORY_CHANNELS,
                                      PRIORITY_CHANNELS):
            raise ValueError(
                f"this policy reads {runner.in_channels}-channel observations; PogemaAgent "
                f"builds POGEMA's {POGEMA_CHANNELS} (obstacles, agents, goal), those plus "
                f"the guidance channels ({GUIDED_CHANNELS}, env.observation=guided), those "
                f"plus the agents a step before ({HISTORY_CHANNELS}, guided_history) or the "
                f"guided ones plus the priority bits ({PRIORITY_CHANNELS}, guided_priority)")
        if shield in SWAP_SHIELDS and runner.in_channels == POGEMA_CHANNELS:
            raise ValueError(f"shield={shield!r} reads the guidance channels, which this "
                             f"policy's {POGEMA_CHANNELS}-channel observation lacks; use "
                             "pibt or pibt_local")
        self._runner = runner
        self.guided = runner.in_channels in (GUIDED_CHANNELS, HISTORY_CHANNELS, PRIORITY_CHANNELS)
        self.history = runner.in_channels == HISTORY_CHANNELS
        self.priority = runner.in_channels == PRIORITY_CHANNELS
        self._guide = _GuidanceGrids() if self.guided else None
        self._before: tuple[np.ndarray, np.ndarray] | None = None  # (position, active)
        # guided_priority: (steps off the goal, start-to-goal distance) per agent
        self._priority: tuple[np.ndarray, np.ndarray] | None = None
        self.greedy = greedy
        self.on_target = on_target
        self.shield = shield
        self._priorities = ShieldPriorities()  # the shield's, over an episode's act() calls
        self._first = True  # the next act() is an episode's first
        self.last_gate: np.ndarray | None = None  # (N,) hard gate of the last act()

    @classmethod
    def load(cls, path: str | Path, greedy: bool = False, device: str = "cpu", *,
             on_target: str = "nothing", shield: str = EvalConfig.shield) -> PogemaAgent:
        """An agent from ``policy.pt2`` (greedy only) or ``policy.pt`` (greedy or sampled;
        the only one a ``shield`` takes)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no exported policy at {str(path)!r}; expected a "
                                    f"{EXPORT_FILE} or policy.pt written by a ucmar run")
        if path.suffix == ".pt2":
            if not greedy:
                raise ValueError(
                    f"{str(path)!r} holds the greedy actor only (its output is the mode); "
                    "load it with greedy=True, or load policy.pt for sampled actions")
            return cls(_ProgramRunner(path, device), greedy=True, on_target=on_target,
                       shield=shield)
        if path.suffix == ".pt":
            return cls(_ActorRunner(path, device, greedy), greedy=greedy, on_target=on_target,
                       shield=shield)
        raise ValueError(f"{str(path)!r} is neither a .pt2 nor a .pt file; expected "
                         f"{EXPORT_FILE} or policy.pt from a ucmar run")

    def act(self, observations) -> list[int]:
        """One action (0 wait, 1 up, 2 down, 3 left, 4 right) per agent."""
        views, position, goal = _mapf_views(observations, self._guide)
        if self.on_target == "finish":
            active = ~(position == goal).all(-1)
        else:
            active = np.ones(len(views), dtype=bool)
        if self.history:
            before = self._before or (position, active)
            views = np.concatenate(
                [views, agents_before(position, *before, (views.shape[1] - 1) // 2)[..., None]],
                axis=-1)
            self._before = (position, active)
        if self.priority:
            views = np.concatenate([views, self._priority_planes(position, goal, views.shape[1])],
                                   axis=-1)
        obs = torch.from_numpy(views).permute(0, 3, 1, 2)  # (N, C, S, S), channels last
        action, gate, logits = self._runner(obs, torch.from_numpy(position),
                                            torch.from_numpy(active))
        self.last_gate = gate
        if self.shield != "none":
            guidance = None
            if self.shield in SWAP_SHIELDS:  # (N, 4, S, S), the moves up, down, left, right
                guidance = np.moveaxis(views[..., GUIDANCE_SLICE], -1, 1)
            action = self.shielded(action, logits, views[..., 0], position, goal, active,
                                   guidance)
        self._first = False
        return action.tolist()

    def shielded(self, action, logits, obstacles, position, goal, active,
                 guidance=None) -> np.ndarray:
        """``(N,)`` the team's actions after the collision shield (``obstacles``: the
        ``(N, S, S)`` walls of the views; ``guidance``: their ``(N, 4, S, S)`` guidance
        channels, for the swap shields)."""
        return shield_step(self._priorities, action[None], logits[None], obstacles[None],
                           position[None], goal[None], active[None], np.array([self._first]),
                           local=self.shield in LOCAL_SHIELDS,
                           guidance=None if guidance is None else guidance[None])[0]

    def reset_states(self) -> None:
        """Forget the recurrent state (if any): call it before every episode."""
        self._runner.reset()
        self._guide = _GuidanceGrids() if self.guided else None
        self._before = None
        self._priority = None
        self._first = True

    def _priority_planes(self, position: np.ndarray, goal: np.ndarray, side: int) -> np.ndarray:
        """``(N, S, S, K)``: the priority bits of ``guided_priority`` as constant planes (a
        read-only broadcast view, copied by :meth:`act`'s concatenation), the steps off the
        goal advanced from the last call (0 at an episode's first)."""
        if self._priority is None:  # the episode's first call: the agents on their starts
            radius = (side - 1) // 2
            agents = np.arange(len(position))
            start = self._guide.distances[agents, position[:, 0] + radius,
                                          position[:, 1] + radius]
            self._priority = (np.zeros(len(position), dtype=np.int64), start)
        else:
            off_goal, start = self._priority
            self._priority = (next_off_goal_steps(off_goal, (position == goal).all(-1)), start)
        bits = priority_bits(*self._priority)  # (N, K)
        return np.broadcast_to(bits[:, None, None, :], (len(bits), side, side, bits.shape[-1]))

    def _guidance(self, observations) -> np.ndarray:
        """``(N, 4, S, S)``: the guidance channels :meth:`act` adds to POGEMA's three."""
        views, _, _ = _mapf_views(observations, self._guide or _GuidanceGrids())
        return np.moveaxis(views[..., POGEMA_CHANNELS:], -1, 1)


class _ProgramRunner:
    """``policy.pt2``: pads the team to the program's minimum agent count; runs the program
    under ``torch.inference_mode`` (its parameters require grad: without it every call
    would record an autograd graph)."""

    def __init__(self, path: Path, device: str):
        extra = {META_FILE: ""}
        program = torch.export.load(str(path), extra_files=extra)
        meta = json.loads(extra[META_FILE]) if extra[META_FILE] else {}
        self.min_agents = int(meta.get("min_agents", 1))
        # files exported before guided observations existed are all POGEMA's channels
        self.in_channels = int(meta.get("in_channels", POGEMA_CHANNELS))
        self.device = torch.device(device)
        self.module = program.module().to(self.device)

    gives_logits = False  # the program returns the action and the gate only

    @torch.inference_mode()
    def __call__(self, obs, position, active):
        n = obs.shape[0]
        pad = max(0, self.min_agents - n)
        if pad:
            obs = torch.cat([obs, obs.new_zeros((pad, *obs.shape[1:]))])
            position = torch.cat([position, position.new_zeros((pad, 2))])
            active = torch.cat([active, active.new_zeros(pad)])
        d = self.device
        action, gate = self.module(obs[None].to(d), position[None].to(d), active[None].to(d))
        return action[0, :n].cpu().numpy(), gate[0, :n].cpu().numpy(), None

    def reset(self):
        pass


class _ActorRunner:
    """``policy.pt``: the TorchRL actor, with its recurrent state carried across steps.

    Greedy actions of a ``Categorical`` actor (every ucmar policy) skip the actor's
    distribution module: the network inside the actor runs as it does there, and the
    action is the mode of ``Categorical(logits)``, which is what that module returns under
    ``DETERMINISTIC``, without the log-probability and the spec checks it also computes.
    Sampled actions run the whole actor.
    """

    def __init__(self, path: Path, device: str, greedy: bool):
        from ucmar import keys
        from ucmar.execution import action_exploration

        self.keys = keys
        self.device = torch.device(device)
        self.actor = torch.load(path, map_location=self.device, weights_only=False)
        self.in_channels = _encoder_channels(self.actor)
        self.mode = action_exploration(greedy)
        self.network = _categorical_network(self.actor) if greedy else None
        self.state: dict = {}

    gives_logits = True

    @torch.inference_mode()
    def __call__(self, obs, position, active):
        from tensordict import TensorDict
        from torchrl.envs.utils import set_exploration_type

        k, n = self.keys, obs.shape[0]
        group = {"observation": obs, "position": position, "active": active, **self.state}
        td = TensorDict({k.GROUP: TensorDict(group, batch_size=[n])}, batch_size=[],
                        device=self.device)
        with set_exploration_type(self.mode):
            if self.network is None:
                td = self.actor(td)
                action = td.get(k.ACTION)
            else:
                td = self.network(td)
                action = torch.distributions.Categorical(logits=td.get(k.LOGITS)).mode
        self.state = {key[-1]: td.get(("next", *key)) for key in (k.HIDDEN, k.CELL)
                      if ("next", *key) in td.keys(True)}
        gate = td.get(k.GATE, None)
        gate = np.zeros(n, np.float32) if gate is None else gate.reshape(n).cpu().numpy()
        return action.cpu().numpy(), gate, td.get(k.LOGITS).float().cpu().numpy()

    def reset(self):
        self.state = {}


def _categorical_network(actor):
    """The network inside ``actor`` that writes the logits of its ``Categorical`` actions
    (a :class:`~torchrl.modules.ProbabilisticActor` is that network followed by the
    distribution module), or None for an actor of another form (it then runs whole)."""
    from ucmar import keys

    modules = getattr(actor, "module", None)
    if not isinstance(modules, torch.nn.ModuleList) or len(modules) != 2:
        return None
    network, distribution = modules
    if (getattr(distribution, "distribution_class", None) is not torch.distributions.Categorical
            or getattr(distribution, "distribution_kwargs", None)
            or list(getattr(distribution, "in_keys", ())) != [keys.LOGITS]
            or list(getattr(distribution, "out_keys", ()))[:1] != [keys.ACTION]
            or keys.LOGITS not in getattr(network, "out_keys", ())):
        return None
    return network


def _encoder_channels(actor) -> int:
    """``C`` of the observation encoder inside a pickled actor."""
    from ucmar.modules.encoder import ObservationEncoder

    for module in actor.modules():
        if isinstance(module, ObservationEncoder):
            return module.in_channels
    raise ValueError("the pickled actor holds no ucmar ObservationEncoder; expected the "
                     "policy.pt a ucmar run writes")
