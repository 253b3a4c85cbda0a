"""The discrete-event ride-sharing simulator (paper §II, docs/simulator.md, A32-A36).

The kernel is a heap of ``(time, priority, sequence, entry)``: equal-time events are processed as one
batch in the fixed order δ, π, γ, β, α, ζ, κ (the priority) and, within a kind, in the order they were
scheduled (the sequence), so a run is a function of its inputs and seed alone. After each batch the
policy is handed a read-only :class:`~rsopt.core.model.StateView` and the batch, and its controls are
validated and applied.

Vehicles move along shortest paths at their nominal speed times an optional seeded per-edge factor;
each route's milestones (node arrivals, drop-off points passed, the target) are pushed on the heap
when the route is set and made stale by bumping the vehicle's route version when it changes.

The simulator records an event log and a decision log; it computes no metrics (see
:mod:`rsopt.core.metrics`).
"""

from __future__ import annotations

import bisect
import heapq
import math
import time as _time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
import pandas as pd

from rsopt.core.errors import InputError
from rsopt.core.instances import InstanceLike
from rsopt.core.model import (
    NO_LIMITS,
    Event,
    EventKind,
    Fleet,
    Objective,
    Policy,
    Requests,
    RunSetup,
    ServiceLimits,
    StateView,
    Stop,
    StopKind,
    VehicleView,
    round_time,
)
from rsopt.core.network import Point, RoadNetwork
from rsopt.core.records import (
    EVENT_COLUMNS,
    EVENT_NAMES,
    EndKind,
    EndReason,
    InvariantError,
    Monitor,
    RunResult,
    StopRule,
)
from rsopt.core.traveltimes import EdgeTimes, TravelModel, TravelTimeSpec, read_times
from rsopt.engines.base import RunOptions
from rsopt.engines.contract import (
    decision_row,
    decision_table,
    run_loop,
    short_note,
    validate_decision,
)
from rsopt.engines.ledger import AT_DEADLINE, BY_METHOD, WAITING, Ledger
from rsopt.engines.predict import Predictions


# ------------------------------------------------------------------------------------ internal state
@dataclass
class _Route:
    segs: list[tuple[int, float, float]]
    t_end: list[float]  # absolute time at the end of each segment
    d_end: list[float]  # cumulative meters at the end of each segment
    speed: list[float]  # m/s on each segment
    t0: float
    target: Point
    reported: int = 0  # segments before this one were handed to the travel model as traversals


@dataclass
class _Vehicle:
    id: int
    capacity: int
    speed: float
    active: bool = False
    leaving: bool = False
    onboard: list[int] = field(default_factory=list)  # the ledger's list of this vehicle's riders
    plan: list[Stop] = field(default_factory=list)
    pos: Point = Point(-1, -1, 0.0)  # position at time ``t0`` (the position itself when idle)
    t0: float = 0.0
    odo0: float = 0.0
    route: _Route | None = None
    route_stop: Stop | None = None  # the stop the current route leads to
    version: int = 0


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
        travel: TravelModel | None = None,
        move: EdgeTimes | None = None,
        limits: ServiceLimits = NO_LIMITS,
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
        self.limits = limits
        if speed_factor_sigma > 0:
            rng = np.random.default_rng([self.seed, 3])
            f = np.clip(rng.normal(1.0, speed_factor_sigma, network.n_edges), 0.8, 1.2)
        else:
            f = np.ones(network.n_edges)
        self.edge_factor = f
        #: What the methods plan on (free flow unless given), and what moves the vehicles: their speed,
        #: or the seconds per edge of ``move`` (a times file, scaled by ``speed / v_ref``).
        self.travel = travel if travel is not None else TravelModel(TravelTimeSpec(), network, fleet.speed)
        self.move = move
        self.predictions = Predictions(self.travel)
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
        #: The last view of each standing vehicle (:meth:`_view`), and the vehicles touched since.
        self._view_cache: dict[int, VehicleView] = {}
        self._touched: set[int] = set()
        self.led = Ledger(self.requests, len(self.fleet), self.stop, limits=self.limits,
                          dest_known=self.dest_known, ordered=True)
        self.veh = [
            _Vehicle(j, int(self.fleet.capacity[j]), float(self.fleet.speed[j]), onboard=self.led.onboard[j])
            for j in range(len(self.fleet))
        ]
        self.rho, self.sigma = self.led.rho, self.led.sigma
        self._tally = self.led.tally
        self._measured = self._tally.delivered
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
        self.policy.start(RunSetup(self.travel.network_at(0.0), self.fleet, self.objective.planning(),
                                   self.dest_known, self.seed, self.limits))

        end_reason, stopped = run_loop(self._loop, lambda: self._now)
        notes += stopped
        notes += short_note(self.stop, len(self._measured), end_reason)
        notes += self._tally.notes()
        if end_reason.kind is EndKind.NO_MORE_EVENTS and self.stop.end_time is not None:
            self._now = self.stop.end_time
        end_t = self._now
        for v in self.veh:
            pos, odo = self._position(v, end_t)
            self._log.append((end_t, "end", v.id, -1, pos.node, pos.edge, pos.offset, len(v.onboard), odo))
        measured = self._tally.measured(self.sigma)
        for v in self.veh:
            self._report(v, end_t)
        if self.move is not None or not self.travel.identity:
            notes += self.travel.notes() + self.predictions.notes()
        events = pd.DataFrame(self._log, columns=EVENT_COLUMNS)
        return RunResult(
            events=events, decisions=decision_table(self._decisions), requests=self.requests, fleet=self.fleet,
            network=self.net, objective=self.objective, stop=self.stop, policy=self.policy.name, seed=self.seed,
            end_reason=end_reason, end_time=end_t, measured=measured,
            notes=tuple(notes), wall_s=_time.perf_counter() - wall0,
            travel={**self.travel.figures(), **self.predictions.figures()},
            traversals=self.travel.traversal_table(),
            limits=self.limits, service=self.led.service_table(),
            service_counts=self.led.figures() if self.limits.active else {},
        )

    def _loop(self) -> EndReason:
        """Process batches until the stop rule ends the run; returns why it ended."""
        limit = self.stop.limit
        while self._heap:
            t = self._heap[0][0]
            if t > limit:
                self._now = limit
                return EndReason.at_limit(self.stop)
            if self.check and t < self._now:
                raise InvariantError(f"time went backwards: {t} < {self._now}")
            self._now = t
            batch = self._process_batch(t)
            if self._tally.reached():
                return self._tally.reason()
            if batch:
                self._decide(t, batch)
            if self.monitor is not None:
                self.monitor(t, len(self._measured))
        return self._tally.no_more_events(len(self.requests))

    def _process_batch(self, t: float) -> list[Event]:
        batch: list[Event] = []
        while self._heap and self._heap[0][0] == t:
            _, _, _, payload = heapq.heappop(self._heap)
            ev = self._apply(t, payload)
            if ev is not None:
                batch.append(ev)
                if self._tally.reached():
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
            self._touched.add(j)
            if kind == EventKind.NODE:
                return self._log_event(t, EventKind.NODE, v, -1, point)
            if kind == EventKind.DROPOFF:
                if arg not in v.onboard:  # dropped already by an earlier milestone at this point
                    return None
                return self._dropoff(t, v, arg, point)
            return self._pickup(t, v, arg, point)
        if tag == "request":
            i = payload[1]
            o, r = self.requests.origin[i], self.requests.destination[i]
            direct = math.nan
            if math.isfinite(self.limits.max_delay_s):  # the direct time on what the methods plan on
                self._report_all(t)
                direct = self.travel.distance(t, o, r) / self.travel.v_ref
            p = self.led.request(i, direct)
            if math.isfinite(p.pickup_deadline):
                self._push(p.pickup_deadline, EventKind.EXPIRE, ("expire", i))
            return self._log_event(t, EventKind.REQUEST, None, i, o)
        if tag == "expire":
            i = payload[1]
            if self.led.state[i] != WAITING:
                return None
            self._reject(t, i, AT_DEADLINE)
            return self._log_event(t, EventKind.EXPIRE, None, i, self.requests.origin[i])
        if tag == "join":
            v = self.veh[payload[1]]
            self._touched.add(v.id)
            v.active, v.pos, v.t0, v.odo0 = True, self.fleet.start[v.id], t, 0.0
            return self._log_event(t, EventKind.JOIN, v, -1, v.pos)
        if tag == "leave":
            v = self.veh[payload[1]]
            if not v.active:
                return None
            self._touched.add(v.id)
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
            if self.led.state[i] != WAITING:
                raise InvariantError(f"pickup of passenger {i} who is not waiting")
            if len(v.onboard) >= v.capacity:
                raise InvariantError(f"pickup by full vehicle {v.id}")
            if point != self.requests.origin[i]:
                raise InvariantError(f"pickup of {i} away from its origin")
        v.plan.pop(0)
        self.led.pickup(i, v.id, t)
        self.predictions.happened(StopKind.PICK, i, t)
        self._settle(v, t, point)
        return self._log_event(t, EventKind.PICKUP, v, i, point)

    def _dropoff(self, t: float, v: _Vehicle, i: int, point: Point) -> Event:
        if self.check and point != self.requests.destination[i]:
            raise InvariantError(f"drop-off of {i} away from its destination")
        if self.check and not (self.requests.time[i] <= self.rho[i] <= t):
            raise InvariantError(f"passenger {i}: request {self.requests.time[i]}, pickup {self.rho[i]}, drop {t}")
        self.led.dropoff(i, v.id, t)
        drop = Stop.drop(i)
        at_target = bool(v.plan) and v.plan[0] == drop
        if drop in v.plan:
            v.plan.remove(drop)
        self.predictions.happened(StopKind.DROP, i, t)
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
        self._report(v, t)
        v.active, v.plan, v.route, v.route_stop = False, [], None, None
        v.pos, v.t0, v.odo0, v.version = pos, t, odo, v.version + 1
        return ev

    def _settle(self, v: _Vehicle, t: float, point: Point) -> None:
        """The vehicle reached the end of its route: it stands at ``point`` until it is given a route.

        The version bump makes the old route's remaining milestones stale, including drop-offs of other
        passengers bound for this very point at this very time: those are pushed again, now.
        """
        _, odo = self._position(v, t)
        self._report(v, t)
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
        self._report(v, t)
        v.pos, v.t0, v.odo0 = pos, t, odo
        v.version += 1
        self._touched.add(v.id)
        stop = v.plan[0] if v.plan else None
        v.route_stop = stop
        if stop is None:
            v.route = None
            return
        i = stop.passenger
        target = self.requests.origin[i] if stop.kind is StopKind.PICK else self.requests.destination[i]
        self._report_all(t)
        segs = self.travel.route(t, pos, target)
        t_end, d_end, speed = [], [], []
        tt, dd = t, 0.0
        for e, a, b in segs:
            if self.move is None:
                sp = v.speed * float(self.edge_factor[e])
            else:
                sp = (float(self.net.edge_length[e]) / float(self.move.at(tt)[e]) * (v.speed / self.travel.v_ref)
                      * float(self.edge_factor[e]))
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

    def _report(self, v: _Vehicle, t: float) -> None:
        """Hand the travel model the whole edges ``v`` finished driving by ``t`` on its current route."""
        r = v.route
        if r is None:
            return
        k = r.reported
        while k < len(r.segs) and r.t_end[k] <= t:
            e, a, b = r.segs[k]
            if a <= 1e-9 and b >= float(self.net.edge_length[e]) - 1e-9:
                self.travel.traversed(v.id, e, r.t0 if k == 0 else r.t_end[k - 1], r.t_end[k])
            k += 1
        r.reported = k

    # -------------------------------------------------------------------------------- decisions
    def _report_all(self, t: float) -> None:
        """An online model learns from what every vehicle drove up to ``t`` before it plans or routes."""
        if self.travel.online is not None:
            for v in self.veh:
                if v.active:
                    self._report(v, t)

    def _view(self, t: float) -> StateView:
        """The state the policy sees at ``t``.

        A vehicle standing still (no route) that nothing touched since the last view (``_touched``: every
        change of its position, plan, riders or leave flag adds it) keeps the very same
        :class:`VehicleView` object: at city scale most of the fleet stands idle between two decisions,
        so only the moving and the touched vehicles are read again, and a policy may key tables of its
        own on that identity (``rhc`` does).
        """
        self._report_all(t)
        cache = self._view_cache
        for j in self._touched:
            cache.pop(j, None)
        self._touched.clear()
        vehicles: dict[int, VehicleView] = {}
        for v in self.veh:
            if v.active:
                if v.route is None:
                    view = cache.get(v.id)
                    if view is None:
                        view = cache[v.id] = VehicleView(v.id, v.pos, len(v.onboard), v.capacity, v.speed,
                                                         tuple(v.onboard), tuple(v.plan), v.leaving)
                    vehicles[v.id] = view
                    continue
                pos, _ = self._position(v, t)
                vehicles[v.id] = VehicleView(v.id, pos, len(v.onboard), v.capacity, v.speed,
                                             tuple(v.onboard), tuple(v.plan), v.leaving)
        waiting, onboard = self.led.views()
        return self.travel.view(StateView(t, self.net, MappingProxyType(vehicles), waiting, onboard))

    def _decide(self, t: float, batch: list[Event]) -> None:
        view = self._view(t)
        w0 = _time.perf_counter()
        decision = self.policy.decide(view, batch)
        wall = _time.perf_counter() - w0
        if decision is not None:
            checked = validate_decision(view, decision, policy=self.policy.name, n_passengers=len(self.requests),
                                        dest_known=self.dest_known, describe=self.led.describe)
            for i in checked.reject:
                self._reject(t, i, BY_METHOD)
                self._log_event(t, EventKind.REJECT, None, i, self.requests.origin[i])
            for j, plan in checked.plans.items():
                self.veh[j].plan = list(plan)
                self._touched.add(j)
                self._predict(self.veh[j], t)
            if checked.wake_at is not None:
                self._wake_token += 1
                if math.isfinite(checked.wake_at):
                    self._push(checked.wake_at, EventKind.WAKE, ("wake", self._wake_token))
            self._decisions.append(decision_row(len(self._decisions), t, decision, len(batch), wall))
        for v in self.veh:  # vehicles whose first stop changed, or that reached theirs, get a new route
            if v.active and (v.plan[0] if v.plan else None) != v.route_stop:
                self._set_route(v, t)
        if self.check:
            self._check_state(t)

    def _reject(self, t: float, i: int, reason: str) -> None:
        """``i`` leaves for good: the ledger records it, and a plan that picks it is free of its stops (the
        vehicle gets a new route after the decision, if its first stop changed)."""
        self.led.reject(i, t, reason)
        stops = (Stop.pick(i), Stop.drop(i))  # a drop too, where destinations are known at the request
        for v in self.veh:
            if any(x in v.plan for x in stops):
                v.plan = [x for x in v.plan if x not in stops]
                self._touched.add(v.id)
                self._predict(v, t)

    def _predict(self, v: _Vehicle, t: float) -> None:
        req = self.requests
        stops = [(s.passenger, s.kind, req.origin[s.passenger] if s.kind is StopKind.PICK
                  else req.destination[s.passenger]) for s in v.plan]
        self.predictions.plan(t, self._position(v, t)[0], v.speed, stops)

    def _check_state(self, t: float) -> None:
        self.led.check(t, self.fleet.capacity)
        targets: dict[int, int] = {}
        for v in self.veh:
            for s in v.plan:
                if s.kind is StopKind.PICK:
                    if s.passenger in targets:
                        raise InvariantError(f"t={t}: two vehicles target passenger {s.passenger}")
                    if self.led.state[s.passenger] != WAITING:
                        raise InvariantError(f"t={t}: vehicle {v.id} targets non-waiting {s.passenger}")
                    targets[s.passenger] = v.id
            if v.active and v.plan and v.route_stop != v.plan[0]:
                raise InvariantError(f"t={t}: vehicle {v.id} is not driving to the first stop of its plan")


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


class BuiltinEngine:
    """The built-in discrete-event engine (:class:`Simulator`)."""

    name = "builtin"

    #: The engine's one setting: ``move_times=PATH``, a travel-times file (``rsopt.core.traveltimes``) that
    #: moves the vehicles instead of their nominal speed (SUMO-measured times in the fast engine).
    OPTIONS = ("move_times",)

    def check(self, opts: RunOptions) -> dict[str, str]:
        """Refuse what this engine cannot take; its settings by name."""
        given = dict(opts.engine_options)
        unknown = [f"{k}={v}" for k, v in opts.engine_options if k not in self.OPTIONS]
        if unknown:
            raise InputError(f"engine_option {', '.join(unknown)}: the builtin engine's only setting is "
                             "move_times=PATH (the others are the sumo engine's: docs/sumo.md)", param="engine_option")
        return given

    def check_inputs(self, instance: InstanceLike, opts: RunOptions) -> None:
        """Read the run's travel-time files against the instance's network (what :meth:`__call__` reads)."""
        self._times(instance.network, instance.make_fleet(0, vehicles=opts.vehicles, capacity=opts.capacity), opts)

    def _times(self, net: RoadNetwork, fleet: Fleet, opts: RunOptions) -> tuple[TravelModel, EdgeTimes | None]:
        given = self.check(opts)
        travel = TravelModel.for_run(opts.travel_times, net, fleet.speed)
        move = read_times(given["move_times"], net, travel.free) if "move_times" in given else None
        return travel, move

    def __call__(
        self, instance: InstanceLike, fleet: Fleet, requests: Requests, policy: Policy, objective: Objective, *,
        stop: StopRule, seed: int, opts: RunOptions, monitor: Monitor | None,
    ) -> RunResult:
        net = instance.network
        travel, move = self._times(net, fleet, opts)
        return Simulator(
            net, fleet, requests, policy, objective, stop=stop, seed=seed, check=opts.check,
            speed_factor_sigma=opts.speed_factor_sigma, monitor=monitor, travel=travel, move=move,
            limits=opts.limits,
        ).run()


builtin_engine = BuiltinEngine()


__all__ = ["BuiltinEngine", "Simulator", "builtin_engine", "simulate"]
