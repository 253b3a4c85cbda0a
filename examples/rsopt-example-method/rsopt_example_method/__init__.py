"""``closest-first``: an example rsopt dispatch method in a package of its own (``docs/extending.md``).

Each waiting passenger, first come first served, goes to the closest vehicle (shortest-path distance
to the passenger, ties by vehicle id) among those that have a free seat, are not leaving, and are
either idle or can pick the passenger up *first* for a detour of at most ``max_detour_m`` meters on
the way to their current first stop. The destination is known only at pickup; the drop-off then goes
at the end of the vehicle's plan. Passengers no vehicle can take wait for the next epoch.

The policy keeps no state of its own between epochs: every decision is rebuilt from the plans in the
state view, which the engine updates as stops are served (drop-offs passed on the way included).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rsopt.core.errors import InputError
from rsopt.core.model import Decision, Event, Plan, RunSetup, StateView, Stop, StopKind, VehicleView
from rsopt.core.network import Point
from rsopt.core.params import as_dict, configure


@dataclass(frozen=True)
class ClosestFirstParams:
    """Settings of ``closest-first``.

    Attributes
    ----------
    max_detour_m
        The longest detour (meters) a pickup inserted before a busy vehicle's first stop may add to
        the way there.
    pool
        Whether busy vehicles take new passengers at all; ``False`` sends idle vehicles only.
    """

    max_detour_m: float = 300.0
    pool: bool = True

    def __post_init__(self) -> None:
        if not (self.max_detour_m >= 0):  # also refuses NaN
            raise InputError(f"closest-first: max_detour_m {self.max_detour_m} is not a number of meters >= 0")


class ClosestFirstPolicy:
    """Closest vehicle with a free seat first, a pickup put in front of the plan when the detour is short."""

    name = "closest-first"
    node_arrival_epochs = False  # decisions at requests, pickups, drop-offs and joins only

    def __init__(self, params: ClosestFirstParams | None = None) -> None:
        self.params = params if params is not None else ClosestFirstParams()

    @property
    def parameters(self) -> dict[str, Any]:
        """The settings, recorded with every run."""
        return as_dict(self.params)

    def start(self, setup: RunSetup) -> None:
        pass  # nothing to precompute: distances come from the state's network

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        plans = {j: v.plan for j, v in state.vehicles.items()}
        controls: dict[int, Plan] = {}
        for j, v in state.vehicles.items():  # riders whose drop-off is not planned yet: just picked up
            planned = {s.passenger for s in v.plan if s.kind is StopKind.DROP}
            missing = tuple(Stop.drop(i) for i in v.onboard if i not in planned)
            if missing:
                controls[j] = plans[j] = plans[j] + missing
        taken = {s.passenger for plan in plans.values() for s in plan if s.kind is StopKind.PICK}
        queue = sorted((i for i in state.waiting if i not in taken), key=lambda i: (state.waiting[i].request_time, i))
        for i in queue:
            origin = state.waiting[i].origin
            best: tuple[float, int] | None = None
            for j, v in state.vehicles.items():
                if self._can_take(state, v, plans[j], origin):
                    d = state.network.distance(v.position, origin)
                    best = min(best, (d, j)) if best is not None else (d, j)
            if best is not None and math.isfinite(best[0]):
                j = best[1]
                controls[j] = plans[j] = (Stop.pick(i), *plans[j])
        if not controls:
            return None
        return Decision(controls, kind="closest-first", stats={"queue": len(queue)})

    def _can_take(self, state: StateView, v: VehicleView, plan: Plan, origin: Point) -> bool:
        picks = sum(1 for s in plan if s.kind is StopKind.PICK)
        if v.leaving or v.load + picks >= v.capacity:
            return False
        if not plan:
            return True
        if not self.params.pool:
            return False
        net = state.network
        first = _place(state, plan[0])
        detour = net.distance(v.position, origin) + net.distance(origin, first) - net.distance(v.position, first)
        return detour <= self.params.max_detour_m


def _place(state: StateView, stop: Stop) -> Point:
    """Where a stop is: the passenger's origin for a pickup, the destination for a drop-off."""
    if stop.kind is StopKind.PICK:
        return state.waiting[stop.passenger].origin
    destination = state.onboard[stop.passenger].destination
    assert destination is not None  # known once on board
    return destination


def make(**overrides: Any) -> ClosestFirstPolicy:
    """``closest-first`` with :class:`ClosestFirstParams` defaults changed by ``overrides`` (typed or text)."""
    return ClosestFirstPolicy(configure(ClosestFirstParams, overrides, method="closest-first"))


__all__ = ["ClosestFirstParams", "ClosestFirstPolicy", "make"]
