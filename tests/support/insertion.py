"""States for the insertion baselines (gh, fh-milp, rtv): vehicles, passengers and random small states."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rsopt.core.model import Objective, PassengerView, Plan, Requests, StateView, Stop, StopKind, VehicleView
from rsopt.core.network import Point, RoadNetwork, node_point
from tests.support.networks import random_point

# The oracle profile of tests.support.rhc_oracles: unit line graphs, v = 1, μ_w = μ_y = 0.05 at ω = 0.5.
ORACLE = Objective(omega=0.5, w_max=10.0, y_max=10.0, horizon_T=100.0)
P, D = Stop.pick, Stop.drop


def veh(j: int, at: Point | int, *, onboard: Sequence[int] = (), plan: Plan = (), capacity: int = 4,
        speed: float = 1.0, leaving: bool = False) -> VehicleView:
    pos = node_point(at) if isinstance(at, int) else at
    return VehicleView(j, pos, len(onboard), capacity, speed, tuple(sorted(onboard)), tuple(plan), leaving)


def waiting(i: int, at: int, phi: float = 0.0, dest: int | None = None) -> PassengerView:
    return PassengerView(i, phi, node_point(at), None if dest is None else node_point(dest))


def riding(i: int, dest: int, vehicle: int, rho: float = 0.0, phi: float = 0.0) -> PassengerView:
    return PassengerView(i, phi, node_point(0), node_point(dest), vehicle, rho)


def state(net: RoadNetwork, vehicles: Sequence[VehicleView], wait: Sequence[PassengerView] = (),
          board: Sequence[PassengerView] = (), t: float = 0.0) -> StateView:
    return StateView(
        t, net, {v.id: v for v in sorted(vehicles, key=lambda v: v.id)},
        {p.id: p for p in sorted(wait, key=lambda p: p.id)}, {p.id: p for p in sorted(board, key=lambda p: p.id)},
    )


def random_state(rng: np.random.Generator, net: RoadNetwork) -> StateView:
    """Vehicles with random loads and plans (drops of all on board, some picks), a few waiting requests."""
    n_veh, n_wait = int(rng.integers(1, 4)), int(rng.integers(1, 6))
    wait = [PassengerView(i, float(rng.uniform(0, 10)), random_point(net, rng), None) for i in range(n_wait)]
    free = list(range(n_wait))
    rng.shuffle(free)
    vehicles, board = [], []
    pid = 100
    for j in range(n_veh):
        cap = int(rng.integers(1, 5))
        load = int(rng.integers(0, cap + 1))
        on = list(range(pid, pid + load))
        pid += load
        board += [PassengerView(i, 0.0, node_point(0), random_point(net, rng), j, float(rng.uniform(0, 10)))
                  for i in on]
        stops = [D(i) for i in on]
        while free and load + sum(s.kind is StopKind.PICK for s in stops) < cap and rng.random() < 0.5:
            stops.append(P(free.pop()))
        order = rng.permutation(len(stops))
        plan = tuple(stops[k] for k in order)
        # Keep only capacity-feasible plans, as the simulator would.
        loads = load + np.cumsum([1 if s.kind is StopKind.PICK else -1 for s in plan])
        if len(plan) and loads.max() > cap:
            plan = tuple(sorted(plan, key=lambda s: s.kind))  # drops first
        vehicles.append(VehicleView(j, random_point(net, rng), load, cap, float(rng.uniform(5, 15)),
                                    tuple(on), plan))
    return state(net, vehicles, wait, board, t=10.0)


def random_requests(net: RoadNetwork, rng: np.random.Generator, n: int, span: float) -> Requests:
    t = np.sort(np.round(rng.uniform(0, span, n)))  # rounding makes some requests simultaneous
    origin = tuple(random_point(net, rng) for _ in range(n))
    dest = []
    for o in origin:
        r = random_point(net, rng)
        while r == o:
            r = random_point(net, rng)
        dest.append(r)
    return Requests(t, origin, tuple(dest), source="random")
