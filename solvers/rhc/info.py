"""What a build of the subproblem found (``H_k``, the sets, the routes), for the controller, logs and tests."""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from rsopt.core.model import Stop
from rsopt.core.network import Point
from rsopt.solvers.rhc.active import ActiveSets
from rsopt.solvers.rhc.context import Context, Target
from rsopt.solvers.rhc.routes import RouteStep

_Routes = dict[tuple[int, Stop], tuple[RouteStep, ...]]


class BuildInfo:
    """What the builder found, by vehicle id, for logs and tests.

    The sets by vehicle id are assembled on first access: the controller itself reads only ``H``
    and ``context``, and listing every set as :class:`Stop` objects costs as much as a quarter of
    a build at 1,000 vehicles. ``fut``, ``routes`` and ``tau`` may be given as functions that make
    them (the fast path's), called on first access.
    """

    def __init__(
        self,
        time: float,
        H: float,
        context: Context,
        act: ActiveSets,
        fut: Mapping[int, tuple[Target, ...]] | Callable[[], Mapping[int, tuple[Target, ...]]],
        ranks: np.ndarray,
        routes: _Routes | Callable[[], _Routes],
        tau: dict[tuple[int, Stop], float] | Callable[[], dict[tuple[int, Stop], float]],
    ) -> None:
        self.time = time
        self.H = H
        self.context = context
        self._act = act
        self._sources = {"fut": fut, "routes": routes, "tau": tau}
        self._ranks = ranks
        self._vid = [int(j) for j in context.veh_id]

    def _made(self, name: str) -> Any:
        src = self._sources[name]
        return src() if callable(src) else src

    @functools.cached_property
    def routes(self) -> dict[tuple[int, Stop], tuple[RouteStep, ...]]:
        """The simulated future route of every pair, by (vehicle id, target)."""
        return self._made("routes")

    @functools.cached_property
    def tau(self) -> dict[tuple[int, Stop], float]:
        """``τ̂_{j,g}`` of every pair, by (vehicle id, target)."""
        return self._made("tau")

    def _by_id(self, sets: Mapping[int, Sequence[Target]]) -> dict[int, tuple[Stop, ...]]:
        ctx = self.context
        return {self._vid[k]: tuple(ctx.stop(g) for g in s) for k, s in sets.items()}

    @functools.cached_property
    def horizon_points(self) -> dict[int, tuple[Point, ...]]:
        return {self._vid[k]: pts for k, pts in self._act.points.items()}

    @functools.cached_property
    def raw_active(self) -> dict[int, tuple[Stop, ...]]:
        return self._by_id(self._act.raw)

    @functools.cached_property
    def active(self) -> dict[int, tuple[Stop, ...]]:
        return self._by_id(self._act.active)

    @functools.cached_property
    def future(self) -> dict[int, tuple[Stop, ...]]:
        return self._by_id(self._made("fut"))

    @functools.cached_property
    def ranks(self) -> dict[int, tuple[int, ...]]:
        """Waiting passenger id -> vehicle ids by rank."""
        vid, ctx = self._vid, self.context
        return {int(ctx.wait_id[w]): tuple(vid[int(k)] for k in self._ranks[w] if k >= 0) for w in range(ctx.n_waiting)}

    def feasible(self, j: int) -> tuple[Stop, ...]:
        """``Φ_j`` of vehicle id ``j`` (computed on demand: it lists every waiting passenger)."""
        ctx = self.context
        k = int(np.searchsorted(ctx.veh_id, j))
        if k >= ctx.n_vehicles or int(ctx.veh_id[k]) != j:
            raise KeyError(j)
        return tuple(ctx.stop(g) for g in ctx.feasible(k))
