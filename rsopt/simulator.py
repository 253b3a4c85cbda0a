"""The discrete-event ride-sharing simulator (paper §II, spec §1, §2.1 and A32-A36).

The kernel is a heap of ``(time, priority, sequence, entry)``: equal-time events are processed as one
batch in the fixed order δ, π, γ, β, α, ζ, κ (the priority) and, within a kind, in the order they were
scheduled (the sequence), so a run is a function of its inputs and seed alone. After each batch the
policy is handed a read-only :class:`~rsopt.model.StateView` and the batch, and its controls are
validated and applied.

Vehicles move along shortest paths at their nominal speed times an optional seeded per-edge factor;
each route's milestones (node arrivals, drop-off points passed, the target) are pushed on the heap
when the route is set and made stale by bumping the vehicle's route version when it changes.

The simulator records an event log and a decision log; it computes no metrics (see
:mod:`rsopt.metrics`).
"""

from __future__ import annotations

import bisect
import heapq
import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
import pandas as pd

from rsopt.errors import InputError, PolicyError, RunStopped
from rsopt.model import (
    Decision,
    Event,
    EventKind,
    Fleet,
    Objective,
    PassengerView,
    Plan,
    Policy,
    Requests,
    RunSetup,
    StateView,
    Stop,
    StopKind,
    VehicleView,
    round_time,
)
from rsopt.network import Point, RoadNetwork

EVENT_NAMES = {
    EventKind.DROPOFF: "dropoff",
    EventKind.PICKUP: "pickup",
    EventKind.LEAVE: "leave",
    EventKind.JOIN: "join",
    EventKind.REQUEST: "request",
    EventKind.NODE: "node",
    EventKind.WAKE: "wake",
}
EVENT_COLUMNS = ["time", "event", "vehicle", "passenger", "node", "edge", "offset", "load", "odometer_m"]


#: Called after every batch with the simulated time and the number of measured deliveries so far;
#: it may raise :class:`~rsopt.errors.RunStopped` to end the run early (a wall-time limit) and
#: serves progress bars. It only observes: it never changes the run.
Monitor = Callable[[float, int], None]


class InvariantError(AssertionError):
    """A simulation invariant (spec §7) does not hold: a bug, never bad input."""


@dataclass(frozen=True)
class StopRule:
    """When a run ends and which passengers are measured (A39, A42).

    Parameters
    ----------
    end_time
        Simulated seconds after which no event is processed.
    deliveries
        Stop at the ``deliveries``-th drop-off at or after ``warmup``; those passengers are measured.
    warmup
        Seconds of simulated time before measurement starts.
    time_limit
        A safety bound on simulated time when only ``deliveries`` is given.
    """

    end_time: float | None = None
    deliveries: int | None = None
    warmup: float = 0.0
    time_limit: float = 24 * 3600.0

    def __post_init__(self) -> None:
        if self.end_time is None and self.deliveries is None:
            raise InputError("stop rule: give an end time or a number of deliveries")
        if self.end_time is not None and not (math.isfinite(self.end_time) and self.end_time > 0):
            raise InputError(f"stop rule: end time {self.end_time!r} is not a positive number of seconds")
        if self.deliveries is not None and self.deliveries < 1:
            raise InputError(f"stop rule: deliveries {self.deliveries!r} is not >= 1")
        if not (math.isfinite(self.warmup) and self.warmup >= 0):
            raise InputError(f"stop rule: warm-up {self.warmup!r} is not >= 0 seconds")
        if self.end_time is not None and self.warmup >= self.end_time:
            raise InputError(f"stop rule: warm-up {self.warmup} s is not before the end time {self.end_time} s")

    def describe(self) -> str:
        if self.deliveries is not None:
            return (f"the first {self.deliveries} passengers delivered at or after the {self.warmup:g} s "
                    "warm-up, in delivery order")
        return f"passengers delivered between the {self.warmup:g} s warm-up and the {self.end_time:g} s end"


@dataclass
class RunResult:
    """What a run recorded: the event log, the decision log, and how it ended."""

    events: pd.DataFrame
    decisions: pd.DataFrame
    requests: Requests
    fleet: Fleet
    network: RoadNetwork
    objective: Objective
    stop: StopRule
    policy: str
    seed: int
    end_reason: str
    end_time: float
    measured: tuple[int, ...]
    notes: tuple[str, ...] = ()
    wall_s: float = 0.0
    #: The method's full settings and the engine, filled in by the runner (recorded in summary.json).
    method_parameters: dict[str, Any] = field(default_factory=dict)
    engine: str = "builtin"

    @property
    def passengers(self) -> pd.DataFrame:
        from rsopt.metrics import passenger_table

        return passenger_table(self)


# ------------------------------------------------------------------------------------ internal state
@dataclass
class _Route:
    segs: list[tuple[int, float, float]]
    t_end: list[float]  # absolute time at the end of each segment
    d_end: list[float]  # cumulative meters at the end of each segment
    speed: list[float]  # m/s on each segment
    t0: float
    target: Point


@dataclass
class _Vehicle:
    id: int
    capacity: int
    speed: float
    active: bool = False
    leaving: bool = False
    onboard: list[int] = field(default_factory=list)
    plan: list[Stop] = field(default_factory=list)
    pos: Point = Point(-1, -1, 0.0)  # position at time ``t0`` (the position itself when idle)
    t0: float = 0.0
    odo0: float = 0.0
    route: _Route | None = None
    route_stop: Stop | None = None  # the stop the current route leads to
    version: int = 0


@dataclass
class _Passenger:
    id: int
    state: int = -2  # -2 not yet requested, -1 waiting, j >= 0 in vehicle j, -3 delivered


class Simulator:
    """One run: build it with the problem data and a policy, then call :meth:`run` once."""

    def __init__(
        self,
        network: RoadNetwork,
        fleet: Fleet,
        requests: Requests,
        policy: Policy,
        objective: Objective,
        *,
        stop: StopRule,
        seed: int = 0,
        check: bool = False,
        speed_factor_sigma: float = 0.0,
        dest_known_at_request: bool = False,
        monitor: Monitor | None = None,
    ) -> None:
        if not speed_factor_sigma >= 0:
            raise InputError(f"speed factor sigma {speed_factor_sigma!r} is not >= 0")
        self.net = network
        self.fleet = fleet
        self.requests = requests
        self.policy = policy
        self.objective = objective
        self.stop = stop
        self.seed = int(seed)
        self.check = check
        self.dest_known = dest_known_at_request
        self.monitor = monitor
        if speed_factor_sigma > 0:
            rng = np.random.default_rng([self.seed, 3])
            f = np.clip(rng.normal(1.0, speed_factor_sigma, network.n_edges), 0.8, 1.2)
        else:
            f = np.ones(network.n_edges)
        self.edge_factor = f
        self._validate_inputs()

    def _validate_inputs(self) -> None:
        n_edges = self.net.n_edges
        for kind, pts in (("start position", self.fleet.start), ("origin", self.requests.origin),
                          ("destination", self.requests.destination)):
            for k, p in enumerate(pts):
                ok = (p.edge < 0 and 0 <= p.node < self.net.n_nodes) or (
                    0 <= p.edge < n_edges and 0 < p.offset < self.net.edge_length[p.edge]
                )
                if not ok:
                    raise InputError(f"{kind} {k} ({p}) is not a point of network {self.net.name!r}")
        # Unreachable trips would wait forever: refuse them up front.
        for i, (o, r) in enumerate(zip(self.requests.origin, self.requests.destination, strict=True)):
            if not math.isfinite(self.net.distance(o, r)):
                raise InputError(f"request {i}: destination unreachable from origin in {self.net.name!r}")

    # -------------------------------------------------------------------------------- kernel
    def _push(self, t: float, kind: EventKind, payload: tuple[Any, ...]) -> None:
        heapq.heappush(self._heap, (round_time(t), int(kind), self._seq, payload))
        self._seq += 1

    def run(self) -> RunResult:
        wall0 = _time.perf_counter()
        self._heap: list[tuple[float, int, int, tuple[Any, ...]]] = []
        self._seq = 0
        self._log: list[tuple[Any, ...]] = []
        self._decisions: list[dict[str, Any]] = []
        self._wake_token = 0
        self._now = 0.0
        self.veh = [
            _Vehicle(j, int(self.fleet.capacity[j]), float(self.fleet.speed[j])) for j in range(len(self.fleet))
        ]
        self.pas = [_Passenger(i) for i in range(len(self.requests))]
        self.rho = np.full(len(self.requests), np.nan)
        self.sigma = np.full(len(self.requests), np.nan)
        self._measured: list[int] = []
        self._waiting: dict[int, PassengerView] = {}
        self._onboard: dict[int, PassengerView] = {}
        notes: list[str] = []
        if len(self.fleet) == 0:
            notes.append("the fleet has no vehicles: no passenger can be served")
        if len(self.requests) == 0:
            notes.append("there are no requests")
        joins, leaves = self.fleet.join_time, self.fleet.leave_time
        assert joins is not None and leaves is not None  # Fleet fills both in __post_init__
        for j in range(len(self.fleet)):
            self._push(joins[j], EventKind.JOIN, ("join", j))
            if math.isfinite(leaves[j]):
                self._push(leaves[j], EventKind.LEAVE, ("leave", j))
        for i in range(len(self.requests)):
            self._push(self.requests.time[i], EventKind.REQUEST, ("request", i))
        self.policy.start(RunSetup(self.net, self.fleet, self.objective, self.dest_known, self.seed))

        try:
            end_reason = self._loop()
        except KeyboardInterrupt:  # keep what was simulated: the caller writes a partial run
            end_reason = "interrupted"
            notes.append(f"interrupted by the user at t={self._now:g} s: a partial run")
        except RunStopped as stop:
            end_reason = f"stopped: {stop.reason}"
            notes.append(f"stopped at t={self._now:g} s ({stop.reason}): a partial run")
        if self.stop.deliveries is not None and len(self._measured) < self.stop.deliveries:
            notes.append(f"stopped short: {len(self._measured)} of {self.stop.deliveries} measured deliveries "
                         f"({end_reason})")
        if end_reason == "no more events" and self.stop.end_time is not None:
            self._now = self.stop.end_time
        end_t = self._now
        for v in self.veh:
            pos, odo = self._position(v, end_t)
            self._log.append((end_t, "end", v.id, -1, pos.node, pos.edge, pos.offset, len(v.onboard), odo))
        if self.stop.deliveries is None:
            self._measured = [
                int(i) for i in np.flatnonzero(np.isfinite(self.sigma)) if self.sigma[i] >= self.stop.warmup
            ]
            self._measured.sort(key=lambda i: (self.sigma[i], i))
        events = pd.DataFrame(self._log, columns=EVENT_COLUMNS)
        decisions = pd.DataFrame(self._decisions)
        if decisions.empty:
            decisions = pd.DataFrame(columns=["epoch", "time", "kind", "n_events", "wall_s"])
        return RunResult(
            events=events, decisions=decisions, requests=self.requests, fleet=self.fleet, network=self.net,
            objective=self.objective, stop=self.stop, policy=self.policy.name, seed=self.seed,
            end_reason=end_reason, end_time=end_t, measured=tuple(int(i) for i in self._measured),
            notes=tuple(notes), wall_s=_time.perf_counter() - wall0,
        )

    def _loop(self) -> str:
        """Process batches until the stop rule ends the run; returns why it ended."""
        limit = self.stop.end_time if self.stop.end_time is not None else self.stop.time_limit
        while self._heap:
            t = self._heap[0][0]
            if t > limit:
                self._now = limit
                return "end time reached" if self.stop.end_time is not None else "time limit reached"
            if self.check and t < self._now:
                raise InvariantError(f"time went backwards: {t} < {self._now}")
            self._now = t
            batch = self._process_batch(t)
            if self.stop.deliveries is not None and len(self._measured) >= self.stop.deliveries:
                return f"{self.stop.deliveries} measured deliveries"
            if batch:
                self._decide(t, batch)
            if self.monitor is not None:
                self.monitor(t, len(self._measured))
        if len(self.requests) and self.stop.deliveries is not None:
            return f"no more events after {len(self._measured)} of {self.stop.deliveries} measured deliveries"
        return "no more events"

    def _process_batch(self, t: float) -> list[Event]:
        batch: list[Event] = []
        while self._heap and self._heap[0][0] == t:
            _, _, _, payload = heapq.heappop(self._heap)
            ev = self._apply(t, payload)
            if ev is not None:
                batch.append(ev)
                if self.stop.deliveries is not None and len(self._measured) >= self.stop.deliveries:
                    break
        return batch

    # -------------------------------------------------------------------------------- events
    def _apply(self, t: float, payload: tuple[Any, ...]) -> Event | None:
        tag = payload[0]
        if tag == "move":
            _, j, version, kind, arg, point = payload
            v = self.veh[j]
            if version != v.version or not v.active:
                return None
            if kind == EventKind.NODE:
                return self._log_event(t, EventKind.NODE, v, -1, point)
            if kind == EventKind.DROPOFF:
                if arg not in v.onboard:  # dropped already by an earlier milestone at this point
                    return None
                return self._dropoff(t, v, arg, point)
            return self._pickup(t, v, arg, point)
        if tag == "request":
            i = payload[1]
            self.pas[i].state = -1
            dest = self.requests.destination[i] if self.dest_known else None
            self._waiting[i] = PassengerView(i, float(self.requests.time[i]), self.requests.origin[i], dest)
            return self._log_event(t, EventKind.REQUEST, None, i, self.requests.origin[i])
        if tag == "join":
            v = self.veh[payload[1]]
            v.active, v.pos, v.t0, v.odo0 = True, self.fleet.start[v.id], t, 0.0
            return self._log_event(t, EventKind.JOIN, v, -1, v.pos)
        if tag == "leave":
            v = self.veh[payload[1]]
            if not v.active:
                return None
            if v.onboard:  # γ only when empty: leave at the last drop-off, taking no one new
                v.leaving = True
                v.plan = [s for s in v.plan if s.kind is StopKind.DROP]
                if (v.plan[0] if v.plan else None) != v.route_stop:
                    self._set_route(v, t)
                return None
            return self._leave(t, v)
        if tag == "wake":
            if payload[1] != self._wake_token:
                return None
            return self._log_event(t, EventKind.WAKE, None, -1, None)
        raise AssertionError(f"unknown heap entry {payload!r}")

    def _log_event(self, t: float, kind: EventKind, v: _Vehicle | None, i: int, p: Point | None) -> Event:
        if v is not None:
            pos, odo = self._position(v, t)
            p = p if p is not None else pos
            load = len(v.onboard)
        else:
            odo, load = math.nan, -1
        if p is None:
            p = Point(-1, -1, math.nan)
        self._log.append((t, EVENT_NAMES[kind], v.id if v else -1, i, p.node, p.edge, p.offset, load, odo))
        return Event(t, kind, v.id if v else -1, i, p.node)

    def _pickup(self, t: float, v: _Vehicle, i: int, point: Point) -> Event:
        if self.check:
            if not v.plan or v.plan[0] != Stop.pick(i):
                raise InvariantError(f"pickup of {i} by vehicle {v.id} whose target is not pick {i}")
            if self.pas[i].state != -1:
                raise InvariantError(f"pickup of passenger {i} who is not waiting")
            if len(v.onboard) >= v.capacity:
                raise InvariantError(f"pickup by full vehicle {v.id}")
            if point != self.requests.origin[i]:
                raise InvariantError(f"pickup of {i} away from its origin")
        v.plan.pop(0)
        bisect.insort(v.onboard, i)
        self.pas[i].state = v.id
        del self._waiting[i]
        self._onboard[i] = PassengerView(i, float(self.requests.time[i]), self.requests.origin[i],
                                         self.requests.destination[i], v.id, t)
        self.rho[i] = t
        self._settle(v, t, point)
        return self._log_event(t, EventKind.PICKUP, v, i, point)

    def _dropoff(self, t: float, v: _Vehicle, i: int, point: Point) -> Event:
        if self.check and point != self.requests.destination[i]:
            raise InvariantError(f"drop-off of {i} away from its destination")
        if self.check and not (self.requests.time[i] <= self.rho[i] <= t):
            raise InvariantError(f"passenger {i}: request {self.requests.time[i]}, pickup {self.rho[i]}, drop {t}")
        v.onboard.remove(i)
        del self._onboard[i]
        drop = Stop.drop(i)
        at_target = bool(v.plan) and v.plan[0] == drop
        if drop in v.plan:
            v.plan.remove(drop)
        self.pas[i].state = -3
        self.sigma[i] = t
        if t >= self.stop.warmup and self.stop.deliveries is not None:
            self._measured.append(i)
        if at_target:
            self._settle(v, t, point)
        ev = self._log_event(t, EventKind.DROPOFF, v, i, point)
        if v.leaving and not v.onboard:
            self._push(t, EventKind.LEAVE, ("leave", v.id))
        return ev

    def _leave(self, t: float, v: _Vehicle) -> Event:
        if self.check and v.onboard:
            raise InvariantError(f"vehicle {v.id} left with passengers on board")
        ev = self._log_event(t, EventKind.LEAVE, v, -1, None)
        pos, odo = self._position(v, t)
        v.active, v.plan, v.route, v.route_stop = False, [], None, None
        v.pos, v.t0, v.odo0, v.version = pos, t, odo, v.version + 1
        return ev

    def _settle(self, v: _Vehicle, t: float, point: Point) -> None:
        """The vehicle reached the end of its route: it stands at ``point`` until it is given a route.

        The version bump makes the old route's remaining milestones stale, including drop-offs of other
        passengers bound for this very point at this very time: those are pushed again, now.
        """
        _, odo = self._position(v, t)
        v.pos, v.t0, v.odo0, v.route, v.route_stop = point, t, odo, None, None
        v.version += 1
        self._drop_here(v, t, point)

    def _drop_here(self, v: _Vehicle, t: float, point: Point) -> None:
        """Drop-offs, at once, of every passenger on board whose destination is where the vehicle stands."""
        for k in v.onboard:
            if self.requests.destination[k] == point:
                self._push(t, EventKind.DROPOFF, ("move", v.id, v.version, EventKind.DROPOFF, k, point))

    # -------------------------------------------------------------------------------- motion
    def _position(self, v: _Vehicle, t: float) -> tuple[Point, float]:
        """Position and odometer of ``v`` at time ``t`` (``t`` at or after its last route change)."""
        r = v.route
        if r is None or not r.segs:
            return v.pos, v.odo0
        k = bisect.bisect_right(r.t_end, t)  # the segment being driven at t (ends after t)
        if k >= len(r.segs):
            return r.target, v.odo0 + r.d_end[-1]
        edge, a, b = r.segs[k]
        start_t = r.t0 if k == 0 else r.t_end[k - 1]
        start_d = 0.0 if k == 0 else r.d_end[k - 1]
        s = min(b, max(a, a + (t - start_t) * r.speed[k]))
        return self.net.edge_point(edge, s), v.odo0 + start_d + (s - a)

    def _set_route(self, v: _Vehicle, t: float) -> None:
        """Drive ``v`` from where it is at ``t`` towards the first stop of its plan."""
        pos, odo = self._position(v, t)
        v.pos, v.t0, v.odo0 = pos, t, odo
        v.version += 1
        stop = v.plan[0] if v.plan else None
        v.route_stop = stop
        if stop is None:
            v.route = None
            return
        i = stop.passenger
        target = self.requests.origin[i] if stop.kind is StopKind.PICK else self.requests.destination[i]
        segs = self.net.route(pos, target)
        t_end, d_end, speed = [], [], []
        tt, dd = t, 0.0
        for e, a, b in segs:
            sp = v.speed * float(self.edge_factor[e])
            tt = round_time(tt + (b - a) / sp)  # milestone times are heap times: keep them identical
            dd += b - a
            t_end.append(tt)
            d_end.append(dd)
            speed.append(sp)
        v.route = _Route(segs, t_end, d_end, speed, t, target)
        want_nodes = self.policy.node_arrival_epochs
        # Onboard destinations on this route are passed, and dropped, on the way (A32).
        dest_on_edge: dict[int, list[int]] = {}
        dest_at_node: dict[int, list[int]] = {}
        for k in v.onboard:
            r = self.requests.destination[k]
            (dest_at_node.setdefault(r.node, []) if r.edge < 0 else dest_on_edge.setdefault(r.edge, [])).append(k)
        self._drop_here(v, t, pos)  # standing on a destination (a junction or mid-edge): drop at once
        for idx, (e, a, b) in enumerate(segs):
            start_t = t if idx == 0 else t_end[idx - 1]
            for k in dest_on_edge.get(e, ()):
                off = self.requests.destination[k].offset
                if a < off <= b:
                    at = start_t + (off - a) / speed[idx]
                    self._push(at, EventKind.DROPOFF,
                               ("move", v.id, v.version, EventKind.DROPOFF, k, self.requests.destination[k]))
            if b >= float(self.net.edge_length[e]) - 1e-9:  # the segment ends at a junction
                node = int(self.net.edge_to[e])
                p = Point(node, -1, 0.0)
                for k in dest_at_node.get(node, ()):
                    self._push(t_end[idx], EventKind.DROPOFF,
                               ("move", v.id, v.version, EventKind.DROPOFF, k, p))
                if want_nodes:
                    self._push(t_end[idx], EventKind.NODE, ("move", v.id, v.version, EventKind.NODE, -1, p))
        if stop.kind is StopKind.PICK:
            self._push(t_end[-1] if segs else t, EventKind.PICKUP,
                       ("move", v.id, v.version, EventKind.PICKUP, i, target))

    # -------------------------------------------------------------------------------- decisions
    def _view(self, t: float) -> StateView:
        vehicles: dict[int, VehicleView] = {}
        for v in self.veh:
            if v.active:
                pos, _ = self._position(v, t)
                vehicles[v.id] = VehicleView(v.id, pos, len(v.onboard), v.capacity, v.speed,
                                             tuple(v.onboard), tuple(v.plan), v.leaving)
        # Requests arrive in id order, so the waiting dict is in ascending id order already.
        waiting = MappingProxyType(dict(self._waiting))
        onboard = MappingProxyType({i: self._onboard[i] for i in sorted(self._onboard)})
        return StateView(t, self.net, MappingProxyType(vehicles), waiting, onboard)

    def _decide(self, t: float, batch: list[Event]) -> None:
        view = self._view(t)
        w0 = _time.perf_counter()
        decision = self.policy.decide(view, batch)
        wall = _time.perf_counter() - w0
        if decision is not None:
            self._apply_decision(t, decision)
            row: dict[str, Any] = {"epoch": len(self._decisions), "time": t, "kind": decision.kind,
                                   "n_events": len(batch), "wall_s": wall}
            row.update(decision.stats)
            self._decisions.append(row)
        for v in self.veh:  # vehicles whose first stop changed, or that reached theirs, get a new route
            if v.active and (v.plan[0] if v.plan else None) != v.route_stop:
                self._set_route(v, t)
        if self.check:
            self._check_state(t)

    def _apply_decision(self, t: float, d: Decision) -> None:
        name = self.policy.name
        new_plans: dict[int, Plan] = {}
        for j, plan in d.controls.items():
            if not isinstance(j, (int, np.integer)) or not (0 <= j < len(self.veh)) or not self.veh[j].active:
                raise PolicyError(f"policy {name!r}: control for vehicle {j!r}, which is not in service")
            new_plans[int(j)] = tuple(plan)
        for j, plan in new_plans.items():
            self._validate_plan(name, self.veh[j], plan)
        holder: dict[int, int] = {}
        for v in self.veh:
            plan = new_plans.get(v.id, tuple(v.plan)) if v.active else ()
            for s in plan:
                if s.kind is StopKind.PICK:
                    if s.passenger in holder:
                        raise PolicyError(f"policy {name!r}: vehicles {holder[s.passenger]} and {v.id} "
                                          f"both plan pick {s.passenger}")
                    holder[s.passenger] = v.id
        for j, plan in new_plans.items():
            self.veh[j].plan = list(plan)
        if d.wake_at is not None:
            self._wake_token += 1
            if math.isfinite(d.wake_at):
                if not d.wake_at > t:
                    raise PolicyError(f"policy {name!r}: wake-up at {d.wake_at} is not after now ({t})")
                self._push(d.wake_at, EventKind.WAKE, ("wake", self._wake_token))

    def _validate_plan(self, name: str, v: _Vehicle, plan: Plan) -> None:
        load = len(v.onboard)
        seen: set[Stop] = set()
        picked: set[int] = set()
        for s in plan:
            if not isinstance(s, Stop) or not isinstance(s.kind, StopKind):
                raise PolicyError(f"policy {name!r}: vehicle {v.id}: {s!r} is not a Stop")
            i = s.passenger
            if s in seen:
                raise PolicyError(f"policy {name!r}: vehicle {v.id}: {s.kind.name.lower()} {i} twice in its plan")
            seen.add(s)
            if not (0 <= i < len(self.pas)):
                raise PolicyError(f"policy {name!r}: vehicle {v.id}: passenger {i} does not exist")
            if s.kind is StopKind.PICK:
                if self.pas[i].state != -1:
                    raise PolicyError(f"policy {name!r}: vehicle {v.id}: pick {i}, who is not waiting")
                if v.leaving:
                    raise PolicyError(f"policy {name!r}: vehicle {v.id} is leaving and cannot pick {i}")
                load += 1
                picked.add(i)
                if load > v.capacity:
                    raise PolicyError(f"policy {name!r}: vehicle {v.id}: pick {i} exceeds capacity {v.capacity}")
            else:
                if i in v.onboard:
                    load -= 1
                elif i in picked and self.dest_known:
                    load -= 1
                else:
                    raise PolicyError(f"policy {name!r}: vehicle {v.id}: drop {i}, who is not on board")

    def _check_state(self, t: float) -> None:
        on = 0
        targets: dict[int, int] = {}
        for v in self.veh:
            if not (0 <= len(v.onboard) <= v.capacity):
                raise InvariantError(f"t={t}: vehicle {v.id} load {len(v.onboard)} outside 0..{v.capacity}")
            for i in v.onboard:
                if self.pas[i].state != v.id:
                    raise InvariantError(f"t={t}: passenger {i} in vehicle {v.id} has state {self.pas[i].state}")
            on += len(v.onboard)
            for s in v.plan:
                if s.kind is StopKind.PICK:
                    if s.passenger in targets:
                        raise InvariantError(f"t={t}: two vehicles target passenger {s.passenger}")
                    if self.pas[s.passenger].state != -1:
                        raise InvariantError(f"t={t}: vehicle {v.id} targets non-waiting {s.passenger}")
                    targets[s.passenger] = v.id
            if v.active and v.plan and v.route_stop != v.plan[0]:
                raise InvariantError(f"t={t}: vehicle {v.id} is not driving to the first stop of its plan")
        if on != len(self._onboard):
            raise InvariantError(f"t={t}: onboard count differs from the passengers in vehicles")


def simulate(
    network: RoadNetwork,
    fleet: Fleet,
    requests: Requests,
    policy: Policy,
    objective: Objective,
    *,
    stop: StopRule,
    seed: int = 0,
    check: bool = False,
    speed_factor_sigma: float = 0.0,
    dest_known_at_request: bool = False,
    monitor: Monitor | None = None,
) -> RunResult:
    """Run ``policy`` on one instance and return the logs (see :class:`Simulator`)."""
    return Simulator(
        network, fleet, requests, policy, objective, stop=stop, seed=seed, check=check,
        speed_factor_sigma=speed_factor_sigma, dest_known_at_request=dest_known_at_request, monitor=monitor,
    ).run()


__all__ = ["InvariantError", "Monitor", "RunResult", "Simulator", "StopRule", "simulate"]
