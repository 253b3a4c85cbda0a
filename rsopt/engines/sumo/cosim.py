"""The co-simulation: a policy of the model dispatches SUMO's taxis (``--device.taxi.dispatch-algorithm traci``).

:class:`CoSimulation` turns what SUMO reports at each step into the model's events, calls the policy
at the same kinds of epochs as the built-in engine, and carries its plans out with
``vehicle.dispatchTaxi``:

======================  ==========================================================================
model event             what SUMO reports
======================  ==========================================================================
α request               a new taxi reservation (``person.getTaxiReservations(1)``)
π pickup / δ drop-off   a person enters / leaves a taxi (``vehicle.getPersonIDList``)
γ leave                 the first step at or after the taxi's leave time with no one on board, or
                        its last drop-off after that time (the taxi is then removed from SUMO)
β join                  the taxi is in the simulation after its depart step
ζ node arrival          a taxi leaves a normal edge (for policies with node-arrival epochs)
κ wake-up               the first step at or after the time the policy asked for
======================  ==========================================================================

SUMO's re-dispatch rules (pinned in ``tests/engines/sumo/test_sumo_engine.py``): a list that mentions every
current customer of a taxi (waiting ones twice, riders once) replaces its stops; a list that names
none of them is *appended* to the old stops, one that names some but not all is refused, and a
second taxi dispatched to a customer of another serves it too. A pickup taken away from a taxi is
therefore released first by giving the person its ride again (``person.appendStage`` +
``removeStage``), which cancels the old reservation, clears the taxi's stops for it and opens a new
reservation.

Riders on board are always in a taxi's list (SUMO must know where to drop them): the drops of a
vehicle's plan come first in plan order; riders whose destination lies on the planned route to the
plan's first stop are dropped on the way (A32, as in the built-in engine); the others are dropped
after the plan, nearest first. An empty plan with riders on board therefore keeps driving them home.

A vehicle past its leave time with riders on board is ``leaving`` (in the policy's view, as in the
built-in engine): it keeps only the drops of its plan, the contract refuses it new pickups, and it
leaves at its last drop-off.

Commands SUMO refuses (``TraCIException``) are counted, and the counts end the run's notes.
"""

from __future__ import annotations

import math
import time as _time
from pathlib import Path
from types import MappingProxyType, ModuleType
from typing import Any

import pandas as pd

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
)
from rsopt.core.network import Point, node_point
from rsopt.core.records import EVENT_COLUMNS, EVENT_NAMES, EndReason, Monitor, RunResult, StopRule
from rsopt.core.traveltimes import TravelModel
from rsopt.engines.contract import (
    Checked,
    decision_row,
    decision_table,
    short_note,
    validate_decision,
)
from rsopt.engines.ledger import AT_DEADLINE, BY_METHOD, UNSEEN, WAITING, Ledger
from rsopt.engines.predict import Predictions
from rsopt.engines.sumo.network import SumoNetwork
from rsopt.engines.sumo.parking import Parked, edges_ahead, park_ahead
from rsopt.engines.sumo.settings import SumoSettings
from rsopt.engines.sumo.steps import run_steps

#: Consecutive steps a dispatch whose stops SUMO could not all place is tried again.
MAX_RETRIES = 60
#: Below this speed (m/s) a taxi stands still: SUMO's own threshold for a vehicle's waiting time.
STOPPED_MPS = 0.1
#: The least offset (m) of a taxi on a junction's internal lane under learned turn waits: at 0 it would
#: be the junction node before the turn, with the wait it has behind it still ahead.
ON_JUNCTION_M = 1e-3


class CoSimulation:
    """One co-simulation run; all mutable state of the run lives here."""

    def __init__(
        self, sim: ModuleType, sn: SumoNetwork, fleet: Fleet, requests: Requests, policy: Policy,
        objective: Objective, stop: StopRule, seed: int, settings: SumoSettings, monitor: Monitor | None,
        check: bool, travel: TravelModel, limits: ServiceLimits = NO_LIMITS,
    ) -> None:
        self.sim, self.sn, self.net = sim, sn, sn.network
        self.fleet, self.requests, self.policy, self.objective = fleet, requests, policy, objective
        self.stop, self.seed, self.settings, self.monitor, self.check = stop, seed, settings, monitor, check
        n = len(fleet)
        self.limits = limits
        #: The passengers (:mod:`rsopt.engines.ledger`); ``onboard[j]`` is its list of taxi ``j``'s riders.
        self.led = Ledger(requests, n, stop, limits=limits, dest_known=False, ordered=False)
        self.log: list[tuple[Any, ...]] = []
        self.decisions: list[dict[str, Any]] = []
        self.active = [False] * n
        self.plan: list[list[Stop]] = [[] for _ in range(n)]
        self.onboard: list[list[int]] = self.led.onboard
        self.customers: list[set[int]] = [set() for _ in range(n)]  # SUMO's: assigned and on board
        self.sent: list[list[tuple[int, StopKind]]] = [[] for _ in range(n)]  # the remaining dispatched list
        self.last_edge = [-1] * n
        self.last_road = [""] * n
        self.pos: list[Point] = list(fleet.start)
        self.odo = [0.0] * n
        self.state = self.led.state
        self.res_id: dict[int, str] = {}
        self.tally = self.led.tally
        self.measured = self.tally.delivered
        self.wake_at: float | None = None
        self.now = 0.0
        self.travel = travel
        self.predictions = Predictions(travel, settings.pickup_dwell_s)
        # Traversals (docs/traveltimes.md): the normal edge each taxi is on, when it entered it, and whether it stopped
        # there (a pickup, a drop-off, an idle stop: then the edge's time is not a travel time).
        self.tt_edge = [-1] * n
        self.tt_enter = [math.nan] * n
        self.tt_clean = [False] * n
        # ... and, for the turn it takes (``online`` with ``turn_waits``): the seconds it stood still on the edge
        # (waiting for the junction ahead) and when it drove onto the junction's internal lanes.
        self.tt_stood = [0.0] * n
        self.tt_junction = [math.nan] * n
        self.weights_key: object = None
        self.route_checks = self.route_differs = 0
        self.teleports = 0
        self.dispatch_failures = 0
        self.park_failures = 0
        self.n_dispatch = self.n_release = self.n_park = 0
        self.unplaced = 0
        self.retry: dict[int, int] = {}  # taxi -> consecutive dispatches that left a stop unplaced
        self.vanished: list[tuple[float, int]] = []
        self.failure_notes: list[str] = []
        self.reroute_failures = 0  # changeTarget refused: the taxi kept its route
        self.edge_index = {eid: e for e, eid in enumerate(self.net.edge_ids)}
        self._batch: list[Event] = []  # this step's events, observed before the stop rule, acted on after
        #: A refused command (libsumo's or traci's: the session's module decides which).
        self.refused: type[Exception] = sim.TraCIException
        # Leaving service (the built-in engine's γ): a vehicle past its leave time with riders is
        # ``leaving`` until its last drop-off; one that left is out of the run for good.
        assert fleet.join_time is not None and fleet.leave_time is not None  # Fleet fills both in
        self.leave_at = [float(fleet.leave_time[j]) if fleet.leave_time[j] > fleet.join_time[j] else math.inf
                         for j in range(n)]  # leave == join: the built-in engine processes γ before β
        self.leaving = [False] * n
        self.left = [False] * n

    # -------------------------------------------------------------------------------- observation
    def _position(self, j: int) -> Point:
        v = self.sim.vehicle
        tid = f"t{j}"
        road = v.getRoadID(tid)
        if not road:
            return self.pos[j]
        e = self.edge_index.get(road)
        if e is not None:
            length = float(self.net.edge_length[e])
            at = float(v.getLanePosition(tid)) / self.sn.scale.get(e, 1.0)
            return self.net.edge_point(e, min(max(at, 0.0), length))
        if self.sn.turns:
            lane = v.getLaneID(tid)
            c, before = self.sn.via.get(lane), 0.0
            if c is None and self.travel.learns_turns:
                # A later lane of a turn split at an internal junction. Only with learned turn waits,
                # whose wait such a taxi has behind it (before them the end of the road behind stood in).
                c, before = self.sn.via_after.get(lane, (None, 0.0))
            if c is not None:
                ci = self.edge_index[c]
                length = float(self.net.edge_length[ci])
                at = min(max(before + float(v.getLanePosition(tid)), 0.0), length)
                if self.travel.learns_turns:
                    at = max(at, ON_JUNCTION_M)  # on the edge, not at the junction before the wait
                return self.net.edge_point(ci, at)
        if self.last_edge[j] >= 0:
            return node_point(self.sn.head_node(self.last_edge[j]))
        return self.pos[j]

    def _row(self, t: float, kind: str, j: int, i: int, p: Point | None) -> None:
        if p is None:
            p = self.pos[j] if j >= 0 else Point(-1, -1, math.nan)
        load = len(self.onboard[j]) if j >= 0 else -1
        odo = self.odo[j] if j >= 0 else math.nan
        self.log.append((t, kind, j, i, p.node, p.edge, p.offset, load, odo))

    def _observe(self, t: float, vehicles_present: set[str]) -> list[Event]:
        sim, batch = self.sim, []
        for j in range(len(self.fleet)):
            tid = f"t{j}"
            if self.left[j]:
                continue
            if tid not in vehicles_present:
                if self.active[j]:  # SUMO removed it (an error of its own): out of service from now on
                    self.active[j] = False
                    self.plan[j], self.sent[j], self.customers[j] = [], [], set()
                    self.retry.pop(j, None)
                    self.vanished.append((t, j))
                continue
            self.pos[j] = self._position(j)
            self.odo[j] = float(sim.vehicle.getDistance(tid))
            if not self.active[j]:
                self.active[j] = True
                batch.append(Event(t, EventKind.JOIN, j))
                self._row(t, EVENT_NAMES[EventKind.JOIN], j, -1, None)
            road = sim.vehicle.getRoadID(tid)
            self._traverse(t, j, road)
            if road and road != self.last_road[j]:  # "" while parked off the lane at a stop
                prev = self.edge_index.get(self.last_road[j])
                if prev is not None and self.policy.node_arrival_epochs:
                    node = self.sn.head_node(prev)
                    batch.append(Event(t, EventKind.NODE, j, -1, node))
                    self._row(t, EVENT_NAMES[EventKind.NODE], j, -1, node_point(node))
                if road in self.edge_index and "->" not in road:
                    self.last_edge[j] = self.edge_index[road]
                self.last_road[j] = road
            now_in = sorted(int(pid[1:]) for pid in sim.vehicle.getPersonIDList(tid))
            for i in [k for k in self.onboard[j] if k not in now_in]:
                batch.append(self._dropoff(t, j, i))
            for i in [k for k in now_in if k not in self.onboard[j]]:
                batch.append(self._pickup(t, j, i))
        for r in sim.person.getTaxiReservations(1):
            i = int(r.persons[0][1:])
            self.res_id[i] = r.id
            if self.state[i] == UNSEEN:
                o, r = self.requests.origin[i], self.requests.destination[i]
                direct = (self.travel.distance(t, o, r) / self.travel.v_ref
                          if math.isfinite(self.limits.max_delay_s) else math.nan)
                self.led.request(i, direct)
                batch.append(Event(t, EventKind.REQUEST, -1, i, o.node))
                self._row(float(self.requests.time[i]), EVENT_NAMES[EventKind.REQUEST], -1, i, o)
        # A pickup seen at the next step would be after the deadline: the engine rejects now.
        due = self.led.due(t + self.settings.step_s)
        for i in due:
            self._reject(t, i, AT_DEADLINE)
            batch.append(Event(t, EventKind.EXPIRE, -1, i, self.requests.origin[i].node))
            self._row(t, EVENT_NAMES[EventKind.EXPIRE], -1, i, self.requests.origin[i])
        if due:
            self._sync(t)
        batch += self._leaves(t)
        if self.wake_at is not None and t >= self.wake_at - 1e-9:
            self.wake_at = None
            batch.append(Event(t, EventKind.WAKE))
            self._row(t, EVENT_NAMES[EventKind.WAKE], -1, -1, None)
        batch.sort(key=lambda e: int(e.kind))  # δ, π, β, α, ζ, κ; stable within a kind
        return batch

    def _traverse(self, t: float, j: int, road: str) -> None:
        """Report taxi ``j``'s traversal of its edge when it drives onto the next normal edge.

        The junction's internal lanes count with the edge before them (an edge's time runs from entering
        it to entering the next), so the planning tables see the junction delays. For ``online`` with
        ``turn_waits`` the engine also says which turn it was and how long the junction took: the seconds the
        taxi stood still on the edge (a queue before a junction waits for the junction) and its time on
        the internal lanes.
        """
        if not road or road.startswith(":"):
            if not road:
                self.tt_clean[j] = False  # off the lane, at a stop
            elif not math.isfinite(self.tt_junction[j]):
                self.tt_junction[j] = t
            return
        e = self.edge_index.get(road, -1)
        if e == self.tt_edge[j]:
            if not self.sent[j]:
                self.tt_clean[j] = False  # idle: SUMO may stop it anywhere
            elif self.travel.learns_turns and float(self.sim.vehicle.getSpeed(f"t{j}")) < STOPPED_MPS:
                self.tt_stood[j] += self.settings.step_s
            return
        if self.tt_edge[j] >= 0 and self.tt_clean[j] and math.isfinite(self.tt_enter[j]):
            turn, junction = -1, 0.0
            if self.travel.learns_turns and e >= 0:
                turn = self.travel.turn_between.get((self.tt_edge[j], e), -1)
                crossed = self.tt_junction[j] if math.isfinite(self.tt_junction[j]) else t
                junction = t - crossed + self.tt_stood[j]
            self.travel.traversed(j, self.tt_edge[j], self.tt_enter[j], t, turn, junction)
        first = self.tt_edge[j] < 0 and not math.isfinite(self.tt_enter[j])  # the depart edge: entered mid-way
        self.tt_edge[j], self.tt_enter[j] = e, (math.nan if first else t)
        self.tt_clean[j] = e >= 0 and bool(self.sent[j])
        self.tt_stood[j], self.tt_junction[j] = 0.0, math.nan

    def _leaves(self, t: float) -> list[Event]:
        """γ of the vehicles due: at the leave time when empty, else at the last drop-off (as built-in).

        A vehicle with riders at its leave time keeps only the drops of its plan; pickups SUMO holds
        for it are released (:meth:`_sync`).
        """
        out: list[Event] = []
        marked = False
        for j in range(len(self.fleet)):
            if not self.active[j]:
                continue
            if self.leaving[j] and not self.onboard[j]:
                out.append(self._leave(t, j))
            elif not self.leaving[j] and t >= self.leave_at[j] - 1e-9:
                if self.onboard[j]:
                    self.leaving[j] = marked = True
                    self.plan[j] = [s for s in self.plan[j] if s.kind is StopKind.DROP]
                else:
                    out.append(self._leave(t, j))
        if marked:
            self._sync(t)
        return out

    def _leave(self, t: float, j: int) -> Event:
        """Taxi ``j`` leaves service empty: its waiting customers get their ride back, SUMO removes it."""
        self._row(t, EVENT_NAMES[EventKind.LEAVE], j, -1, None)
        held = [i for i in sorted(self.customers[j]) if self.state[i] == WAITING]
        for i in held:
            self._release(i)
        if held:
            for r in self.sim.person.getTaxiReservations(1):
                self.res_id[int(r.persons[0][1:])] = r.id
        self.active[j], self.leaving[j], self.left[j] = False, False, True
        self.plan[j], self.sent[j], self.customers[j] = [], [], set()
        self.retry.pop(j, None)
        self.sim.vehicle.remove(f"t{j}")
        return Event(t, EventKind.LEAVE, j, -1, self.pos[j].node)

    def _pickup(self, t: float, j: int, i: int) -> Event:
        if self.check and len(self.onboard[j]) >= int(self.fleet.capacity[j]):
            raise AssertionError(f"t={t}: pickup of {i} by taxi {j}: load {self.onboard[j]}")
        self.led.pickup(i, j, t)
        if Stop.pick(i) in self.plan[j]:
            self.plan[j].remove(Stop.pick(i))
        self._consume(j, i, StopKind.PICK)
        self.tt_clean[j] = False
        self.predictions.happened(StopKind.PICK, i, t)
        self._row(t, EVENT_NAMES[EventKind.PICKUP], j, i, self.requests.origin[i])
        return Event(t, EventKind.PICKUP, j, i, self.requests.origin[i].node)

    def _dropoff(self, t: float, j: int, i: int) -> Event:
        self.led.dropoff(i, j, t)
        self.customers[j].discard(i)
        if Stop.drop(i) in self.plan[j]:
            self.plan[j].remove(Stop.drop(i))
        self._consume(j, i, StopKind.DROP)
        self.tt_clean[j] = False
        self.predictions.happened(StopKind.DROP, i, t)
        self._row(t, EVENT_NAMES[EventKind.DROPOFF], j, i, self.requests.destination[i])
        return Event(t, EventKind.DROPOFF, j, i, self.requests.destination[i].node)

    def _consume(self, j: int, i: int, kind: StopKind) -> None:
        if (i, kind) in self.sent[j]:
            self.sent[j].remove((i, kind))

    # -------------------------------------------------------------------------------- decisions
    def _view(self, t: float) -> StateView:
        vehicles = {
            j: VehicleView(j, self.pos[j], len(self.onboard[j]), int(self.fleet.capacity[j]),
                           float(self.fleet.speed[j]), tuple(self.onboard[j]), tuple(self.plan[j]), self.leaving[j])
            for j in range(len(self.fleet)) if self.active[j]
        }
        waiting, onboard = self.led.views()
        return self.travel.view(StateView(t, self.net, MappingProxyType(vehicles), waiting, onboard))

    def _decide(self, t: float, batch: list[Event]) -> None:
        view = self._view(t)
        w0 = _time.perf_counter()
        decision = self.policy.decide(view, batch)
        wall = _time.perf_counter() - w0
        if decision is None:
            return
        checked = validate_decision(view, decision, policy=self.policy.name, n_passengers=len(self.requests),
                                    describe=self.led.describe)
        for i in checked.reject:
            self._reject(t, i, BY_METHOD)
            self._row(t, EVENT_NAMES[EventKind.REJECT], -1, i, self.requests.origin[i])
        self._apply(t, checked)
        self.decisions.append(decision_row(len(self.decisions), t, decision, len(batch), wall))

    def _reject(self, t: float, i: int, reason: str) -> None:
        """``i``, waiting, leaves for good: out of the ledger's waiting, out of every plan, out of SUMO.

        A taxi that holds it as a customer is released of it first (:meth:`_release`), so that its stops
        no longer name the person; the next :meth:`_sync` dispatches that taxi again.
        """
        self.led.reject(i, t, reason)
        stops = (Stop.pick(i), Stop.drop(i))
        for j in range(len(self.fleet)):
            self.plan[j] = [x for x in self.plan[j] if x not in stops]
            if i in self.customers[j]:
                self._release(i)
                self.customers[j].discard(i)
                self.sent[j] = [x for x in self.sent[j] if x[0] != i]
        self.sim.person.remove(f"p{i}")
        self.res_id.pop(i, None)
        self.predictions.forget(i)

    def _sumo_list(self, j: int) -> list[tuple[int, StopKind]]:
        """The stops SUMO is to serve for taxi ``j``: its plan, riders passed on the way, the other riders."""
        plan, net = self.plan[j], self.net
        req = self.requests
        out: list[tuple[int, StopKind]] = []
        in_plan = {s.passenger for s in plan if s.kind is StopKind.DROP}
        rest = [k for k in self.onboard[j] if k not in in_plan]
        if plan and rest:
            first = plan[0]
            target = req.origin[first.passenger] if first.kind is StopKind.PICK else req.destination[first.passenger]
            segs = net.route(self.pos[j], target)
            passed: list[tuple[float, int]] = []
            done = 0.0
            for e, a, b in segs:
                for k in rest:
                    r = req.destination[k]
                    if r.edge == e and a < r.offset <= b:
                        passed.append((done + r.offset - a, k))
                    elif r.edge < 0 and b >= float(net.edge_length[e]) - 1e-9 and int(net.edge_to[e]) == r.node:
                        passed.append((done + b - a, k))
                done += b - a
            for _, k in sorted(passed):
                if k in rest:
                    out.append((k, StopKind.DROP))
                    rest.remove(k)
        picked: list[int] = []
        for s in plan:
            out.append((s.passenger, s.kind))
            if s.kind is StopKind.PICK:
                picked.append(s.passenger)
        dropped = {i for i, kind in out if kind is StopKind.DROP}
        # Riders not dropped by the plan, then passengers picked without a drop: nearest first.
        here = req.destination[plan[-1].passenger] if plan and plan[-1].kind is StopKind.DROP else (
            req.origin[plan[-1].passenger] if plan else self.pos[j])
        todo = rest + [i for i in picked if i not in dropped]
        while todo:
            k = min(todo, key=lambda x: (net.distance(here, req.destination[x]), x))
            out.append((k, StopKind.DROP))
            here = req.destination[k]
            todo.remove(k)
        return out

    def _apply(self, t: float, checked: Checked) -> None:
        for j, plan in checked.plans.items():
            self.plan[j] = list(plan)
        if checked.wake_at is not None:
            self.wake_at = checked.wake_at if math.isfinite(checked.wake_at) else None
        self._sync(t)

    def _sync(self, t: float) -> None:
        """Dispatch every taxi whose list of stops for SUMO changed with its plan."""
        wanted = {j: self._sumo_list(j) for j in range(len(self.fleet)) if self.active[j]}
        changed = [j for j, lst in wanted.items() if lst != self.sent[j]]
        if not changed:
            return
        holder = {i: j for j, lst in wanted.items() for i, kind in lst if kind is StopKind.PICK}
        # Release pickups SUMO holds for a taxi that no longer plans them (see the module docstring).
        released: set[int] = set()
        for j in wanted:
            for i in sorted(self.customers[j]):
                if self.state[i] == WAITING and holder.get(i) != j:
                    self._release(i)
                    self.customers[j].discard(i)
                    released.add(j)
        if released:
            for r in self.sim.person.getTaxiReservations(1):
                self.res_id[int(r.persons[0][1:])] = r.id
        for j in sorted(set(changed) | released):
            self._dispatch(t, j, wanted[j])
            if not wanted[j] and j in released:
                self._park(j)

    def _park(self, j: int) -> None:
        """Stop a taxi that lost its last customer on a normal edge ahead (:func:`.parking.park_ahead`)."""
        last = self.last_edge[j]
        done = park_ahead(self.sim, self.net, self.edge_index, f"t{j}",
                          lambda: edges_ahead(self.net, last, self.sn.turns) if last >= 0 else [], self.refused)
        if done is Parked.PARKED:
            self.n_park += 1
        elif done is Parked.REFUSED:
            self.park_failures += 1
        elif done is Parked.REROUTE_REFUSED:
            self.reroute_failures += 1

    def _release(self, i: int) -> None:
        self.n_release += 1
        pid = f"p{i}"
        stage = self.sim.person.getStage(pid, 0)
        self.sim.person.appendStage(pid, stage)
        self.sim.person.removeStage(pid, 0)
        self.predictions.forget(i)

    def _dispatch(self, t: float, j: int, lst: list[tuple[int, StopKind]]) -> None:
        self.sent[j] = list(lst)
        if not lst:
            return  # nothing assigned and no one on board: SUMO's idle algorithm stops the taxi
        ids = [self.res_id[i] for i, _ in lst]
        self.n_dispatch += 1
        try:
            self.sim.vehicle.dispatchTaxi(f"t{j}", ids)
        except self.refused as exc:  # an unreachable stop or a refused re-dispatch
            self.dispatch_failures += 1
            if len(self.failure_notes) < 5:
                self.failure_notes.append(f"t={t:g} s: dispatch of taxi {j} failed ({str(exc)[:160]})")
            return
        self.customers[j] = {i for i, _ in lst}
        acts = " ".join(st.actType for st in self.sim.vehicle.getStops(f"t{j}"))
        missing = [i for i, kind in lst
                   if f"{'pickup' if kind is StopKind.PICK else 'dropOff'} p{i} ({self.res_id[i]})" not in acts]
        if missing:  # SUMO could not place a stop (too close ahead to brake for): dispatch again next step
            self.unplaced += 1
            road = self.sim.vehicle.getRoadID(f"t{j}")
            req = self.requests
            places = {self.sn.sumo_place(req.origin[i] if k is StopKind.PICK else req.destination[i])[0]
                      for i, k in lst if i in missing}
            if road in places and road in self.edge_index:
                # A stop behind the taxi on its own edge: SUMO assigns it to this pass and fails. Drive on
                # to the next edge first; the next step's dispatch routes round to it.
                nxt = edges_ahead(self.net, self.edge_index[road], self.sn.turns)
                if nxt:
                    try:
                        self.sim.vehicle.changeTarget(f"t{j}", nxt[0])
                    except self.refused:  # the next step's dispatch is tried all the same
                        self.reroute_failures += 1
            self.retry[j] = self.retry.get(j, 0) + 1
            self.sent[j] = []
        else:
            self.retry.pop(j, None)
        # Predicted stop times on the run's travel-time model, stop after stop.
        req = self.requests
        self.predictions.plan(t, self.pos[j], float(self.fleet.speed[j]),
                              [(i, kind, req.origin[i] if kind is StopKind.PICK else req.destination[i])
                               for i, kind in lst])
        self._check_route(t, j, lst[0])

    def _check_route(self, t: float, j: int, first: tuple[int, StopKind]) -> None:
        """Count whether SUMO's route to the first stop is the one the travel model plans (docs/traveltimes.md)."""
        i, kind = first
        target = self.requests.origin[i] if kind is StopKind.PICK else self.requests.destination[i]
        planned = [self.net.edge_ids[e] for e, _, _ in self.travel.route(t, self.pos[j], target)]
        planned = [e for e in planned if "->" not in e]
        if not planned:
            return
        tid = f"t{j}"
        at = max(int(self.sim.vehicle.getRouteIndex(tid)), 0)
        if self.sim.vehicle.getRoadID(tid).startswith(":"):
            at += 1  # on a junction SUMO's index still names the road behind; the plan starts past it
        route = list(self.sim.vehicle.getRoute(tid))[at:]
        self.route_checks += 1
        if route[:len(planned)] != planned:
            self.route_differs += 1

    def _weights(self, t: float) -> None:
        """Give SUMO's router the model's edge times, so that its taxis drive the routes the methods plan.

        Not under ``free``: SUMO's own minimum travel times then route, as before the travel model.
        """
        if self.travel.identity:
            return
        pnet = self.travel.network_at(t)
        if pnet is self.weights_key:
            return
        self.weights_key = pnet
        times = self.travel.road_times_at(t)
        for e, eid in enumerate(self.net.edge_ids):
            if "->" not in eid:
                self.sim.edge.adaptTraveltime(eid, float(times[e]))

    # -------------------------------------------------------------------------------- loop
    def observe(self, t: float, present: set[str]) -> int:
        """This step's events (:class:`~rsopt.engines.sumo.steps.Stepper`); the measured deliveries so far."""
        self.now = t
        self._batch = self._observe(t, present)
        return len(self.measured)

    def act(self, t: float) -> None:
        """The policy's decision on this step's events, and the dispatches SUMO could not place last step."""
        self._weights(t)
        if self._batch:
            self._decide(t, self._batch)
        for j in [k for k, n in self.retry.items() if n <= MAX_RETRIES and self.active[k]]:
            self._dispatch(t, j, self._sumo_list(j))
        if self.check:
            self.led.check(t, self.fleet.capacity)

    def run(self, cmd: list[str], folder: Path) -> RunResult:
        """Start SUMO with ``cmd`` (outputs in ``folder``), run to the stop rule, and return the result."""
        wall0 = _time.perf_counter()
        self.policy.start(RunSetup(self.travel.network_at(0.0), self.fleet, self.objective.planning(), False,
                                   self.seed, self.limits))
        steps = run_steps(self.sim, cmd, folder, stepper=self, stop=self.stop, tally=self.tally,
                          settings=self.settings, requests=self.requests, monitor=self.monitor)
        self.now, self.teleports = steps.end_time, steps.teleports
        notes = steps.notes + short_note(self.stop, len(self.measured), steps.end_reason) + self.tally.notes()
        return self._result(notes, steps.end_reason, wall0)

    def _result(self, notes: list[str], end_reason: EndReason, wall0: float) -> RunResult:
        end_t = self.now
        for j in range(len(self.fleet)):
            self._row(end_t, "end", j, -1, None)
        measured = self.tally.measured(self.led.sigma)
        notes += self._robustness_notes()
        notes += self.travel.notes() + self.predictions.notes()
        if self.route_checks:
            notes.append(f"sumo: {self.route_differs} of {self.route_checks} dispatched routes differ from the route "
                         f"planned on the travel-time model ({self.route_differs / self.route_checks:.0%})")
        events = pd.DataFrame(self.log, columns=EVENT_COLUMNS)
        events = events.sort_values("time", kind="mergesort").reset_index(drop=True)
        return RunResult(
            events=events, decisions=decision_table(self.decisions), requests=self.requests, fleet=self.fleet,
            network=self.net, objective=self.objective, stop=self.stop, policy=self.policy.name, seed=self.seed,
            end_reason=end_reason, end_time=end_t, measured=measured,
            notes=tuple(notes), wall_s=_time.perf_counter() - wall0,
            travel={**self.travel.figures(), **self.predictions.figures(), "route_checks": self.route_checks,
                    "route_differs": self.route_differs},
            traversals=self.travel.traversal_table(),
            limits=self.limits, service=self.led.service_table(),
            service_counts=self.led.figures() if self.limits.active else {},
        )

    def _robustness_notes(self) -> list[str]:
        out = [f"sumo: step {self.settings.step_s:g} s, pickup dwell {self.settings.pickup_dwell_s:g} s, "
               f"drop-off dwell {self.settings.dropoff_dwell_s:g} s, "
               f"{'connection-aware' if self.sn.turns else 'junction-level'} network; {self.n_dispatch} dispatches, "
               f"{self.n_release} pickups released from a taxi, {self.n_park} idle stops placed"]
        if self.teleports:
            out.append(f"sumo: {self.teleports} teleports (vehicles jumped ahead after being stuck)")
        if self.vanished:
            out.append(f"sumo: {len(self.vanished)} taxis were removed by SUMO during the run (first: taxi "
                       f"{self.vanished[0][1]} at t={self.vanished[0][0]:g} s); their riders stay on board")
        if self.unplaced:
            given_up = sum(1 for n in self.retry.values() if n > MAX_RETRIES)
            out.append(f"sumo: {self.unplaced} dispatches left a stop SUMO could not place (too close ahead to "
                       f"brake, or behind the taxi on the same edge); each was dispatched again the next step"
                       + (f"; {given_up} taxis gave up after {MAX_RETRIES} tries" if given_up else ""))
        if self.reroute_failures:
            out.append(f"sumo: {self.reroute_failures} route changes SUMO refused (changeTarget); those taxis kept "
                       "their routes")
        n_left = sum(self.left)
        if n_left:
            out.append(f"sumo: {n_left} taxis left service (removed from SUMO at their leave time or last drop-off)")
        if self.park_failures:
            out.append(f"sumo: {self.park_failures} idle stops could not be placed; SUMO's idle algorithm placed them")
        if self.dispatch_failures:
            out.append(f"sumo: {self.dispatch_failures} dispatches failed; first: " + "; ".join(self.failure_notes))
        due = self.requests.time <= self.now - 2 * self.settings.step_s
        unseen = int((due & (self.state == UNSEEN)).sum())
        if unseen:
            out.append(f"sumo: {unseen} persons never made a reservation (unreachable or refused by SUMO)")
        return out
