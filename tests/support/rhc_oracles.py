"""The hand-checked RHC oracles' profile and builders: unit graphs, states, a brute-force solver."""

from __future__ import annotations

import itertools

import numpy as np

from rsopt.core.model import Objective, PassengerView, StateView, Stop, VehicleView
from rsopt.core.network import Point, RoadNetwork, build_network, node_point
from rsopt.core.tolerance import tolerance
from rsopt.solvers.rhc import RHCParams
from rsopt.solvers.subproblem import Solution, Subproblem

# The oracle profile: unit line graphs, v = 1, t_k = 0, small bounds so that values are hand-checkable.
OBJ = Objective(omega=0.5, w_max=10.0, y_max=10.0, horizon_T=100.0)
PAR = RHCParams(mu=0.5, D_m=10.0, b=2, gamma=0.2, discount="none", theta=0.3, lexmin=True)


def line(n: int, *, two_way: bool = True) -> RoadNetwork:
    """Unit line graph 0..n-1."""
    edges = []
    for a in range(n - 1):
        edges.append((f"{a}>{a + 1}", a, a + 1, 1.0, 1.0))
        if two_way:
            edges.append((f"{a + 1}>{a}", a + 1, a, 1.0, 1.0))
    return build_network(f"line{n}", [str(a) for a in range(n)], np.array([(a, 0.0) for a in range(n)]), edges)


def ring(n: int) -> RoadNetwork:
    """One-way unit ring 0 -> 1 -> ... -> n-1 -> 0."""
    edges = [(f"{a}>{(a + 1) % n}", a, (a + 1) % n, 1.0, 1.0) for a in range(n)]
    return build_network(f"ring{n}", [str(a) for a in range(n)], np.array([(a, 0.0) for a in range(n)]), edges)


def veh(j: int, at: Point | int, onboard: tuple[int, ...] = (), plan: tuple[Stop, ...] = (), cap: int = 4,
        leaving: bool = False) -> VehicleView:
    pos = node_point(at) if isinstance(at, int) else at
    return VehicleView(j, pos, len(onboard), cap, 1.0, tuple(onboard), tuple(plan), leaving)


def waiting(i: int, at: Point | int, phi: float = 0.0) -> PassengerView:
    return PassengerView(i, phi, node_point(at) if isinstance(at, int) else at, None)


def riding(i: int, dest: int, j: int, rho: float = 0.0) -> PassengerView:
    return PassengerView(i, 0.0, node_point(0), node_point(dest), j, rho)


def state(net: RoadNetwork, vehicles, wait=(), ride=(), t: float = 0.0) -> StateView:
    return StateView(t, net, {v.id: v for v in vehicles}, {p.id: p for p in sorted(wait, key=lambda p: p.id)},
                     {p.id: p for p in sorted(ride, key=lambda p: p.id)})


class BruteForce:
    """Every joint choice scored by ``Subproblem.value``; the lexicographic minimum of the optima."""

    name = "brute"

    def solve(self, problem: Subproblem, *, lexmin: bool = False) -> Solution:
        opts = [[int(p) for p in np.flatnonzero(problem.pair_vehicle == k)]
                + ([-1] if problem.options[k] > problem.pair_count[k] else [])
                for k in range(problem.n_vehicles)]
        scored = []
        for c in itertools.product(*opts):
            try:
                scored.append((problem.value(np.array(c, dtype=np.int64)), c))
            except ValueError:  # a shared pickup
                continue
        best = max(v for v, _ in scored)
        # Options are listed in key order with IDLE last, so product order is the lexicographic order.
        choice = next(c for v, c in scored if v >= best - tolerance(best))
        return Solution(np.array(choice, dtype=np.int64), best)


def solve(sp: Subproblem) -> tuple[float, list[Stop | None]]:
    sol = BruteForce().solve(sp, lexmin=True)
    stops: list[Stop | None] = []
    for c in sol.choice:
        if c < 0:
            stops.append(None)
        else:
            i = int(sp.pair_passenger[c])
            stops.append(Stop.drop(i) if sp.pair_kind[c] == 0 else Stop.pick(i))
    return sol.value, stops


def pair(sp: Subproblem, vehicle: int, stop: Stop) -> int:
    k = int(np.searchsorted(sp.vehicles, vehicle))
    hit = np.flatnonzero((sp.pair_vehicle == k) & (sp.pair_kind == int(stop.kind)) &
                         (sp.pair_passenger == stop.passenger))
    assert len(hit) == 1, f"no pair ({vehicle}, {stop})"
    return int(hit[0])


P, D = Stop.pick, Stop.drop
