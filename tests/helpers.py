"""Shared builders for tests: small graphs, request streams and a random valid policy."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from rsopt.core.model import (
    Decision,
    Event,
    Fleet,
    PassengerView,
    Plan,
    Requests,
    RunSetup,
    StateView,
    Stop,
    StopKind,
    VehicleView,
)
from rsopt.core.network import Point, RoadNetwork, build_network, node_point


def line_graph(n: int, length: float = 1.0, two_way: bool = True, speed: float = 13.9) -> RoadNetwork:
    """Junctions 0..n-1 on a line, ``length`` meters apart (two-way unless told)."""
    edges = []
    for a in range(n - 1):
        edges.append((f"{a}to{a + 1}", a, a + 1, length, speed))
        if two_way:
            edges.append((f"{a + 1}to{a}", a + 1, a, length, speed))
    xy = np.array([(a * length, 0.0) for a in range(n)])
    return build_network(f"line{n}", [str(a) for a in range(n)], xy, edges)


def random_point(net: RoadNetwork, rng: np.random.Generator) -> Point:
    if rng.random() < 0.3:
        return node_point(int(rng.integers(net.n_nodes)))
    e = int(rng.integers(net.n_edges))
    return net.edge_point(e, float(rng.uniform(0.05, 0.95)) * float(net.edge_length[e]))


def quarter_point(net: RoadNetwork, rng: np.random.Generator) -> Point:
    """A junction, or a point a quarter, half or three quarters along an edge: exact ties are common."""
    if rng.random() < 0.4:
        return node_point(int(rng.integers(net.n_nodes)))
    e = int(rng.integers(net.n_edges))
    return net.edge_point(e, float(rng.choice([0.25, 0.5, 0.75])) * float(net.edge_length[e]))


def rhc_state(rng: np.random.Generator, net: RoadNetwork, n_veh: int, n_wait: int, *, t: float = 30.0,
              plans: bool = False) -> StateView:
    """A random state for the RHC builder: loads, passengers on board and waiting, at integer times.

    With ``plans``, a vehicle may have a current target (a drop on board or a waiting pick) and a
    leave request; without, every vehicle is IDLE and in service.
    """
    vehicles: dict[int, VehicleView] = {}
    onboard: dict[int, PassengerView] = {}
    pid = 0
    for j in range(n_veh):
        cap = int(rng.integers(1, 5))
        load = int(rng.integers(0, cap + 1))
        ids = tuple(range(pid, pid + load))
        for i in ids:
            rho = t - float(rng.integers(0, 20))
            onboard[i] = PassengerView(i, rho - float(rng.integers(0, 10)), quarter_point(net, rng),
                                       quarter_point(net, rng), j, rho)
        pid += load
        speed = float(rng.choice([0.5, 1.0, 2.0]))
        vehicles[j] = VehicleView(j, quarter_point(net, rng), load, cap, speed, ids, ())
    waiting = {i: PassengerView(i, t - float(rng.integers(0, 20)), quarter_point(net, rng), None)
               for i in range(pid, pid + n_wait)}
    if plans:
        for j, v in vehicles.items():
            u = rng.random()
            plan: Plan = ()
            if u < 0.35 and v.onboard:
                plan = (Stop.drop(int(rng.choice(v.onboard))),)
            elif u < 0.7 and waiting:
                plan = (Stop.pick(int(rng.choice(list(waiting)))),)
            vehicles[j] = v._replace(plan=plan, leaving=bool(rng.random() < 0.1))
    return StateView(t, net, vehicles, waiting, dict(sorted(onboard.items())))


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


def _interruptible() -> None:
    # A suite started as a background job inherits SIGINT ignored, and so would every child: give the
    # child the default disposition, so that a test's Ctrl-C reaches it as it would from a terminal.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def rsopt_process(*args: str, **kw: Any) -> subprocess.Popen[Any]:
    """``python -m rsopt.cli ARGS`` as a child process that Ctrl-C (SIGINT) interrupts, whatever ours does."""
    return subprocess.Popen([sys.executable, "-m", "rsopt.cli", *args], preexec_fn=_interruptible, **kw)
