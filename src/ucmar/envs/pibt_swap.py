"""PIBT's swap operation (Okumura 2023, "Improving LaCAM for scalable eventually optimal
multi-agent pathfinding", IJCAI), once, for every PIBT of the package.

Two agents that must pass each other in a corridor one cell wide livelock under plain PIBT:
the one behind pushes the other ahead, deeper into the corridor. The swap operation detects
the case and turns the push into a pull: the agent steps back, the other follows it into
the cell it leaves, until the two reach a cell where one can step aside.

:class:`CorridorSwap` holds the tests; what they read of the grid and of the PIBT step
that asks comes from five methods its subclass gives, so the planners
(:mod:`ucmar.envs.lacam`: flat cell ids, shortest-path distances) and the collision shield
(:mod:`ucmar.envs.shield_swap`: ``(row, col)`` cells, the agents' views) share them.

Standard library only.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

__all__ = ["CorridorSwap"]


class CorridorSwap:
    """The swap operation's tests over a grid and a PIBT step, read through:

    * :meth:`neighbours` ``(cell)``: the free cells one move away;
    * :meth:`nearer` ``(agent, a, b)``: whether the move from ``a`` into the adjacent ``b``
      takes ``agent`` nearer its goal;
    * :meth:`goal` ``(agent)``: its goal cell;
    * :meth:`occupant` ``(cell)``: the agent standing there now, or -1;
    * :meth:`decided` ``(agent)``: whether its move of this step is fixed.

    ``swap_walk_limit``: the most cells a corridor walk takes (a bound on loops)."""

    swap_walk_limit: int = 10**6

    def neighbours(self, cell: Hashable) -> Sequence:
        raise NotImplementedError

    def nearer(self, agent: int, a: Hashable, b: Hashable) -> bool:
        raise NotImplementedError

    def goal(self, agent: int) -> Hashable:
        raise NotImplementedError

    def occupant(self, cell: Hashable) -> int:
        raise NotImplementedError

    def decided(self, agent: int) -> bool:
        raise NotImplementedError

    def swap_partner(self, i: int, v: Hashable, best: Hashable) -> int:
        """The agent that ``i`` (on ``v``, whose first choice is ``best``) should pull
        behind it rather than push ahead, or -1. Either the agent on ``best`` must come
        past ``i`` and would only be pushed deeper into the corridor, or a neighbour of
        ``i`` must pass ``i`` once ``i`` has entered ``best``; and behind ``i`` there is
        room to back up to a cell where the two can pass."""
        if best == v:
            return -1
        j = self.occupant(best)
        if (j != -1 and not self.decided(j) and self._swap_required(i, j, v, best)
                and self._swap_possible(best, v)):
            return j
        for u in self.neighbours(v):
            k = self.occupant(u)
            if (k != -1 and u != best and not self.decided(k)
                    and self._swap_required(k, i, v, best) and self._swap_possible(best, v)):
                return k
        return -1

    def _exits(self, back: Hashable, cell: Hashable) -> list:
        """The cells one may go on to from ``cell`` without going ``back``: not a dead end
        held by an agent that stands on its goal there."""
        out = []
        for u in self.neighbours(cell):
            a = self.occupant(u)
            if u != back and not (a != -1 and self.goal(a) == u and len(self.neighbours(u)) == 1):
                out.append(u)
        return out

    def _swap_required(self, pusher: int, puller: int, at_pusher: Hashable,
                       at_puller: Hashable) -> bool:
        """Whether ``pusher`` (on ``at_pusher``) pushing ``puller`` (on ``at_puller``) ahead
        of it, single file along the pusher's way, ends with the puller needing to come
        back past the pusher; False as soon as the puller could step aside."""
        for _ in range(self.swap_walk_limit):
            if not self.nearer(pusher, at_pusher, at_puller):
                break
            exits = self._exits(at_pusher, at_puller)
            if len(exits) >= 2:
                return False
            if not exits:
                break
            at_pusher, at_puller = at_puller, exits[0]
        return self.nearer(puller, at_puller, at_pusher) and (
            self.goal(pusher) == at_pusher or self.nearer(pusher, at_pusher, at_puller))

    def _swap_possible(self, at_pusher: Hashable, at_puller: Hashable) -> bool:
        """Whether backing up from ``at_puller`` away from ``at_pusher``, single file,
        reaches a cell with two ways on before a dead end or the start."""
        origin = at_pusher
        for _ in range(self.swap_walk_limit):
            if at_puller == origin:
                return False
            exits = self._exits(at_pusher, at_puller)
            if len(exits) >= 2:
                return True
            if not exits:
                return False
            at_pusher, at_puller = at_puller, exits[0]
        return False
