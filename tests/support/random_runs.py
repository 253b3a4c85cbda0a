"""Random request streams, fleets and a random valid policy, for the simulator's invariant checks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rsopt.core.model import Decision, Event, Fleet, Plan, Requests, RunSetup, StateView, Stop, StopKind
from rsopt.core.network import RoadNetwork
from tests.support.networks import random_point


def random_requests(net: RoadNetwork, rng: np.random.Generator, n: int, horizon: float) -> Requests:
    t = np.round(np.sort(rng.uniform(0, horizon, n)))  # whole seconds, so that some times coincide
    return Requests(t, tuple(random_point(net, rng) for _ in range(n)),
                    tuple(random_point(net, rng) for _ in range(n)), source="random")


def random_fleet(net: RoadNetwork, rng: np.random.Generator, n: int, *, leave: bool = False) -> Fleet:
    cap = rng.integers(1, 5, n)
    speed = rng.uniform(5.0, 15.0, n)
    leave_t = np.where(rng.random(n) < 0.3, rng.uniform(100, 2000, n), np.inf) if leave else None
    return Fleet(cap, speed, tuple(random_point(net, rng) for _ in range(n)), leave_time=leave_t)


class RandomPolicy:
    """Issues arbitrary valid controls: random plans of drops and picks, idling, wake-ups."""

    name = "random"

    def __init__(self, seed: int, node_arrival_epochs: bool = False) -> None:
        self.rng = np.random.default_rng(seed)
        self.node_arrival_epochs = node_arrival_epochs

    def start(self, setup: RunSetup) -> None:
        pass

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        rng = self.rng
        if rng.random() < 0.1:
            return None
        plans = {j: v.plan for j, v in state.vehicles.items()}
        controls: dict[int, Plan] = {}
        for j, v in state.vehicles.items():
            if rng.random() > 0.4:
                continue
            held = {s.passenger for k, p in plans.items() if k != j for s in p if s.kind is StopKind.PICK}
            free = [i for i in state.waiting if i not in held]
            stops = [Stop.drop(i) for i in v.onboard if rng.random() < 0.8]
            if not v.leaving and free and rng.random() < 0.8:
                k = int(rng.integers(0, v.capacity - v.load + 1))
                picks = rng.choice(free, size=min(k, len(free)), replace=False)
                stops += [Stop.pick(int(i)) for i in picks]
            order = rng.permutation(len(stops))
            plan = tuple(stops[k] for k in order)
            plans[j] = plan
            controls[j] = plan
        wake = float(state.time + rng.uniform(1, 200)) if rng.random() < 0.3 else None
        return Decision(controls, wake_at=wake, kind="random")
