"""Optional recurrent core over ``z_obs`` (off by default; the recurrent IC3Net and TarMAC
presets use it), step-wise or through time (truncated BPTT)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs import TensorDictPrimer

from ucmar import keys
from ucmar.config import RECURRENT_CELLS as CELLS
from ucmar.config import ModelConfig


def _as_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)


def set_next(tensordict: TensorDictBase, key: NestedKey, value: torch.Tensor) -> None:
    """Write ``("next", *key)``; a missing ``("next", group)`` gets the batch size of ``group``
    (e.g. ``(*B, N)`` for ``"agents"``), so it merges cleanly with the environment's ``next``."""
    key = _as_tuple(key)
    parent = ("next", *key[:-1])
    if len(key) > 1 and tensordict.get(parent, None) is None:
        group = tensordict.get(key[:-1], None)
        tensordict.set(parent, group.empty() if group is not None else tensordict.empty())
    tensordict.set(("next", *key), value)


class RecurrentCore(TensorDictModuleBase):
    """A GRU or LSTM cell applied per agent: one environment step per call, or, inside
    :meth:`over_time`, a whole sequence of steps (truncated backpropagation through time).

    ``h_t = Cell(x_t, h_{t-1})`` with ``h_{t-1}`` read from ``hidden`` (zeros when the key
    is absent) and reset to 0 where ``is_init`` is True (TorchRL's ``InitTracker``,
    ``(*B, 1)`` at the root or ``(*B, N, 1)`` per agent). ``h_t`` is written both as the
    output (by default over ``z_obs``, so every later module sees the recurrent feature
    and the gate stays a function of the agent's own history) and to ``("next", hidden)``,
    which TorchRL's ``step_mdp`` turns into the next step's ``hidden``, as TorchRL's
    ``GRUModule`` / ``LSTMModule`` do in their step-wise mode.

    Two modes:

    - step (default; collection, evaluation, the value estimator): every entry of the
      batch is one step, fed its own ``hidden`` (the state the collector stored for it).
    - sequence (inside ``with core.over_time():``): the last batch dim of the root
      tensordict is time, ``(*B, L)`` steps of the same env instance in order. Only the
      first step reads the stored ``hidden``; step ``t > 0`` reads the ``h_{t-1}`` just
      computed, so gradients flow back through the ``L`` steps, and a step whose
      ``is_init`` is True starts again from zeros (no gradient crosses an episode
      boundary). With the parameters that collected the steps, the states it computes
      equal the stored ones (``tests/test_bptt_core.py``).

    Environments need :meth:`make_tensordict_primer` so that ``hidden`` is part of the
    specs and reset to zeros.

    Keys:
        in: ``z_obs`` ``(*B, N, d)``, ``hidden`` ``(*B, N, H)`` (and ``cell`` for the LSTM),
        ``is_init`` bool (optional).
        out: ``z_obs`` ``(*B, N, H)`` (``out_key``), ``("next", "agents", "hidden")`` (and
        ``("next", "agents", "cell")``): in sequence mode, every step's new state.

    Args:
        d: input size.
        hidden: state size ``H`` (default ``d``; keep it ``d`` when writing over ``z_obs``).
        cell: ``"gru"`` or ``"lstm"``.
    """

    def __init__(
        self,
        d: int = ModelConfig.hidden,
        hidden: int | None = None,
        cell: str = "gru",
        *,
        in_key: NestedKey = keys.Z_OBS,
        out_key: NestedKey = keys.Z_OBS,
        hidden_key: NestedKey = keys.HIDDEN,
        cell_key: NestedKey = keys.CELL,
        is_init_key: NestedKey = keys.IS_INIT,
    ) -> None:
        super().__init__()
        if cell not in CELLS:
            raise ValueError(f"cell={cell!r} is not one of {CELLS}")
        hidden = hidden or d
        self.hidden_size = hidden
        self.cell_type = cell
        self.cell = nn.GRUCell(d, hidden) if cell == "gru" else nn.LSTMCell(d, hidden)
        self.state_keys = [hidden_key] if cell == "gru" else [hidden_key, cell_key]
        self.in_keys = [in_key, *self.state_keys, is_init_key]
        self.out_keys = [out_key, *(("next", *_as_tuple(key)) for key in self.state_keys)]
        self.is_init_key = is_init_key
        self.sequence_mode = False

    @contextmanager
    def over_time(self) -> Iterator[RecurrentCore]:
        """Within the block, :meth:`forward` runs the cell through time over the last batch
        dim of the root tensordict (sequence mode); step mode is restored on exit."""
        previous, self.sequence_mode = self.sequence_mode, True
        try:
            yield self
        finally:
            self.sequence_mode = previous

    def _reset_mask(self, tensordict: TensorDictBase, lead: torch.Size) -> torch.Tensor | None:
        """Bool ``(*B, N, 1)`` or None."""
        is_init = tensordict.get(self.is_init_key, None)
        if is_init is None:
            return None
        is_init = is_init.to(torch.bool)
        if is_init.dim() == len(lead):  # (*B, 1) at the root: one flag per environment
            is_init = is_init.unsqueeze(-2)
        return is_init.expand(*lead, 1)

    def _stored_states(self, tensordict: TensorDictBase, x: torch.Tensor) -> list[torch.Tensor]:
        """``hidden`` (and ``cell``) ``(*B, N, H)``; zeros for a missing key."""
        states = [tensordict.get(key, None) for key in self.state_keys]
        return [x.new_zeros((*x.shape[:-1], self.hidden_size)) if state is None else state
                for state in states]

    def _step(self, x: torch.Tensor, states: list[torch.Tensor],
              reset: torch.Tensor | None) -> list[torch.Tensor]:
        """One cell step on ``x`` ``(*A, d)`` from ``states`` ``(*A, H)``, zeroed first where
        ``reset`` ``(*A, 1)`` is True; returns the new states ``(*A, H)``."""
        lead = x.shape[:-1]
        if reset is not None:
            states = [torch.where(reset, torch.zeros_like(s), s) for s in states]
        flat = [s.reshape(-1, self.hidden_size) for s in states]
        flat_x = x.reshape(-1, x.shape[-1])
        new = self.cell(flat_x, flat[0]) if self.cell_type == "gru" else self.cell(flat_x,
                                                                                 tuple(flat))
        new = (new,) if self.cell_type == "gru" else new
        return [s.reshape(*lead, self.hidden_size) for s in new]

    def _over_sequence(self, x: torch.Tensor, states: list[torch.Tensor],
                       reset: torch.Tensor | None, time_dim: int) -> list[torch.Tensor]:
        """The cell through the ``L`` steps of ``time_dim`` of ``x`` ``(*B, L, N, d)``, from
        the states stored at the first step; returns every step's states ``(*B, L, N, H)``."""
        state = [s.select(time_dim, 0) for s in states]
        steps = []
        for t in range(x.shape[time_dim]):
            state = self._step(x.select(time_dim, t), state,
                               None if reset is None else reset.select(time_dim, t))
            steps.append(state)
        return [torch.stack(per_state, time_dim) for per_state in zip(*steps)]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        x = tensordict.get(self.in_keys[0])
        reset = self._reset_mask(tensordict, x.shape[:-1])
        states = self._stored_states(tensordict, x)
        if self.sequence_mode:
            if tensordict.batch_dims < 1:
                raise ValueError("sequence mode needs a time dim: the root tensordict has "
                                 f"batch size {tuple(tensordict.batch_size)}")
            new = self._over_sequence(x, states, reset, time_dim=tensordict.batch_dims - 1)
        else:
            new = self._step(x, states, reset)
        tensordict.set(self.out_keys[0], new[0])
        for key, value in zip(self.state_keys, new):
            set_next(tensordict, key, value)
        return tensordict

    def make_tensordict_primer(self, n_agents: int) -> TensorDictPrimer:
        """A transform that puts zeroed ``hidden`` (and ``cell``) ``(N, H)`` per agent into
        the environment's specs and reset output."""
        groups: dict[tuple, dict] = {}
        for key in self.state_keys:
            key = _as_tuple(key)
            groups.setdefault(key[:-1], {})[key[-1]] = Unbounded(shape=(n_agents, self.hidden_size))
        spec = Composite()
        for group, leaves in groups.items():
            if group:
                spec[group] = Composite(leaves, shape=(n_agents,))
            else:
                spec.update(Composite(leaves))
        return TensorDictPrimer(spec, reset_key="_reset", expand_specs=True)
