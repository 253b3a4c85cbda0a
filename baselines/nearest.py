"""``nearest``: a reference policy that exercises the simulator end to end.

Each waiting passenger, first come first served, is taken by the nearest idle vehicle (shortest-path
distance, ties by vehicle id), which carries that one passenger to its destination before it is idle
again. It shares no rides and plans nothing: a sanity baseline, not a contender.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rsopt.core.model import Decision, Event, EventKind, Plan, RunSetup, StateView, Stop


class NearestPolicy:
    """Nearest idle vehicle, first come first served, one passenger at a time."""

    name = "nearest"
    node_arrival_epochs = False

    def start(self, setup: RunSetup) -> None:
        pass

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        controls: dict[int, Plan] = {}
        for e in events:  # a passenger just picked up is driven to its now known destination
            if e.kind is EventKind.PICKUP:
                controls[e.vehicle] = (Stop.drop(e.passenger),)
        assigned = {s.passenger for v in state.vehicles.values() for s in v.plan}
        idle = [j for j, v in state.vehicles.items() if not v.plan and v.load == 0 and j not in controls
                and not v.leaving]
        queue = [i for i in state.waiting if i not in assigned]
        queue.sort(key=lambda i: (state.waiting[i].request_time, i))
        if not idle or not queue:
            return Decision(controls, kind="nearest") if controls else None
        # One matrix of distances, then a greedy first-come-first-served sweep.
        d = state.network.distance_matrix([state.vehicles[j].position for j in idle],
                                      [state.waiting[i].origin for i in queue])
        free = np.ones(len(idle), dtype=bool)
        for col, i in enumerate(queue):
            if not free.any():
                break
            cand = np.where(free, d[:, col], np.inf)
            k = int(np.argmin(cand))  # argmin returns the first minimum: the lowest id among ties
            if not np.isfinite(cand[k]):
                continue
            free[k] = False
            controls[idle[k]] = (Stop.pick(i),)
        return Decision(controls, kind="nearest", stats={"idle": len(idle), "queue": len(queue)})
