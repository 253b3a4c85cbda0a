"""The ``sumo`` engine: the same policies, driven through a SUMO microsimulation (libsumo, in process).

From an instance the engine writes SUMO's inputs into a temporary folder (the instance's own SUMO
network cut to its edges, or one generated from its junction and edge lists; one taxi per vehicle with
the taxi device and the vehicle's capacity and speed; one person with a taxi ride per request, pickup
and drop-off dwell set explicitly), steps SUMO, turns what SUMO reports into the model's events, and
calls the policy at the same kinds of epochs as the built-in engine:

======================  ==========================================================================
model event             what SUMO reports
======================  ==========================================================================
α request               a new taxi reservation (``person.getTaxiReservations(1)``)
π pickup / δ drop-off   a person enters / leaves a taxi (``vehicle.getPersonIDList``)
β join                  the taxi is in the simulation after its depart step
ζ node arrival          a taxi leaves a normal edge (for policies with node-arrival epochs)
κ wake-up               the first step at or after the time the policy asked for
======================  ==========================================================================

Controls are carried out with ``vehicle.dispatchTaxi`` (``--device.taxi.dispatch-algorithm traci``).
SUMO's re-dispatch rules (pinned in ``tests/test_sumo_engine.py``): a list that mentions every
current customer of a taxi (waiting ones twice, riders once) replaces its stops; a list that names
none of them is *appended* to the old stops, one that names some but not all is refused, and a
second taxi dispatched to a customer of another serves it too. A pickup taken away from a taxi is therefore released
first by giving the person its ride again (``person.appendStage`` + ``removeStage``), which cancels
the old reservation, clears the taxi's stops for it and opens a new reservation.

Riders on board are always in a taxi's list (SUMO must know where to drop them): the drops of a
vehicle's plan come first in plan order; riders whose destination lies on the planned route to the
plan's first stop are dropped on the way (A32, as in the built-in engine); the others are dropped
after the plan, nearest first. An empty plan with riders on board therefore keeps driving them home.

libsumo objects never leave this module. The event log, the decision log and the run result have the
built-in engine's format, so the run files and the metrics come from the same code.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time as _time
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType, ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from rsopt.core.errors import InputError
from rsopt.core.model import (
    Event,
    EventKind,
    Fleet,
    Objective,
    PassengerView,
    Policy,
    Requests,
    RunSetup,
    StateView,
    Stop,
    StopKind,
    VehicleView,
    round_time,
)
from rsopt.core.network import Point, RoadNetwork, node_point
from rsopt.core.params import configure
from rsopt.core.records import EVENT_COLUMNS, EVENT_NAMES, EndKind, EndReason, Monitor, RunResult, StopRule
from rsopt.engines.contract import (
    Checked,
    decision_row,
    decision_table,
    measured_by_time,
    run_loop,
    short_note,
    validate_decision,
)
from rsopt.engines.sumo.netfile import connection_network, edge_lengths, sumo_env, sumo_home

if TYPE_CHECKING:
    from rsopt.core.instances import InstanceLike
    from rsopt.engines.base import RunOptions

#: Consecutive steps a dispatch whose stops SUMO could not all place is tried again.
MAX_RETRIES = 60

#: Edge speed written for generated networks whose edges have no speed limit (50 km/h).
DEFAULT_SPEED_MPS = 13.89


@dataclass(frozen=True)
class SumoSettings:
    """Settings of the ``sumo`` engine (``--engine-option name=value`` on ``rsopt run``).

    Attributes
    ----------
    step_s
        SUMO's step length; events are observed at the end of the step they happen in.
    pickup_dwell_s, dropoff_dwell_s
        Taxi stop durations (spec A34: 0 s; SUMO's own default drop-off dwell is 60 s).
    turns
        Plan on the connection-aware (turn-expanded) network SUMO drives, instead of the
        junction-level graph of the instance (``docs/instances.md``).
    gui
        Watch the run in ``sumo-gui`` (through TraCI; needs a display).
    fcd
        Write SUMO's floating-car data (every vehicle's position at every step) to this file.
    max_steps
        A step limit on top of the stop rule's time limit (``None``: the time limit's steps).
    keep_dir
        Keep SUMO's inputs and outputs in this folder instead of a temporary one.
    """

    step_s: float = 1.0
    pickup_dwell_s: float = 0.0
    dropoff_dwell_s: float = 0.0
    turns: bool = True
    gui: bool = False
    fcd: str | None = None
    max_steps: int | None = None
    keep_dir: str | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.step_s) and 0 < self.step_s <= 10):
            raise InputError(f"sumo engine: step_s {self.step_s} is not in (0, 10] seconds")
        for name in ("pickup_dwell_s", "dropoff_dwell_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"sumo engine: {name} {v} is not a number of seconds >= 0")
        if self.max_steps is not None and self.max_steps < 1:
            raise InputError(f"sumo engine: max_steps {self.max_steps} is not >= 1")

    @staticmethod
    def from_options(options: Mapping[str, Any]) -> SumoSettings:
        return configure(SumoSettings, options, method="sumo engine")


# ------------------------------------------------------------------------------------ the network
@dataclass(frozen=True, eq=False)
class SumoNetwork:
    """The SUMO network file of a run and the network the policy plans on, with the maps between them."""

    net_file: Path
    network: RoadNetwork
    turns: bool
    via: Mapping[str, str]  # internal lane id -> connection edge id (turns only)
    #: SUMO's length over the planning network's, per edge index, where they differ (junction-level
    #: plans on a cut file: netconvert's cut recomputes junction shapes).
    scale: Mapping[int, float] = field(default_factory=dict)

    def sumo_place(self, p: Point) -> tuple[str, float]:
        """The SUMO edge and position of a point (a junction: the end of an edge into it)."""
        net = self.network
        if p.edge >= 0:
            return net.edge_ids[p.edge], float(p.offset) * self.scale.get(p.edge, 1.0)
        if self.turns:
            nid = net.node_ids[p.node]
            edge_id, side = nid.rsplit("/", 1)
            return edge_id, float(net.edge_length[net.edge_index(edge_id)]) if side == "1" else 0.0
        incoming = [e for e in range(net.n_edges) if int(net.edge_to[e]) == p.node]
        e = max(incoming, key=lambda k: (float(net.edge_length[k]), -k))
        return net.edge_ids[e], float(net.edge_length[e]) * self.scale.get(e, 1.0)

    def head_node(self, edge: int) -> int:
        return int(self.network.edge_to[edge])


def _netconvert(args: list[str], what: str) -> None:
    cmd = [str(sumo_home() / "bin" / "netconvert"), *args, "--no-warnings"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=sumo_env(), timeout=600, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise InputError(f"sumo engine: netconvert could not run for {what} ({exc})") from None
    if proc.returncode != 0:
        err = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        raise InputError(f"sumo engine: netconvert failed for {what} ({err[0][:200] if err else proc.returncode})")


def write_network(base: RoadNetwork, source: Path | None, folder: Path) -> Path:
    """SUMO's network for ``base``: ``source`` cut to the edges of ``base``, or one generated from it.

    A generated network has one lane per edge, the edges' lengths and speed limits, and SUMO's default
    junctions (priority, turnarounds allowed, internal lanes).
    """
    out = folder / "net.net.xml"
    if source is not None:
        keep = folder / "keep-edges.txt"
        keep.write_text("\n".join(base.edge_ids) + "\n")
        _netconvert(["-s", str(source), "--keep-edges.input-file", str(keep), "-o", str(out)],
                    f"network {source.name}")
        return out
    nodes, edges = ET.Element("nodes"), ET.Element("edges")
    for nid, (x, y) in zip(base.node_ids, base.node_xy, strict=True):
        ET.SubElement(nodes, "node", id=nid, x=f"{x:.3f}", y=f"{y:.3f}")
    for e, eid in enumerate(base.edge_ids):
        speed = float(base.edge_speed[e])
        attrs = {"id": eid, "from": base.node_ids[int(base.edge_from[e])],
                 "to": base.node_ids[int(base.edge_to[e])], "numLanes": "1",
                 "speed": f"{speed if math.isfinite(speed) else DEFAULT_SPEED_MPS:.3f}",
                 "length": f"{float(base.edge_length[e]):.3f}"}
        if base.edge_shapes is not None and len(base.edge_shapes[e]) > 2:
            attrs["shape"] = " ".join(f"{x:.3f},{y:.3f}" for x, y in base.edge_shapes[e])
        ET.SubElement(edges, "edge", attrs)
    ET.ElementTree(nodes).write(folder / "plain.nod.xml")
    ET.ElementTree(edges).write(folder / "plain.edg.xml")
    _netconvert(["-n", str(folder / "plain.nod.xml"), "-e", str(folder / "plain.edg.xml"), "-o", str(out)],
                f"network {base.name}")
    return out


def sumo_network(base: RoadNetwork, source: Path | None, folder: Path, *, turns: bool) -> SumoNetwork:
    """Write SUMO's network for ``base`` and build the network the policy plans on."""
    net_file = write_network(base, source, folder)
    if not turns:
        lengths = edge_lengths(net_file)
        scale = {e: lengths[eid] / float(base.edge_length[e]) for e, eid in enumerate(base.edge_ids)
                 if eid in lengths and abs(lengths[eid] - float(base.edge_length[e])) > 1e-6}
        return SumoNetwork(net_file, base, False, {}, MappingProxyType(scale))
    net, via = connection_network(net_file, name=base.name)
    return SumoNetwork(net_file, net, True, via)


class _PointMap:
    """Points of the instance's network on the planning network; ends SUMO cannot use are moved."""

    def __init__(self, base: RoadNetwork, sn: SumoNetwork) -> None:
        self.base, self.sn = base, sn
        net = sn.network
        self.normal = [e for e in range(net.n_edges) if "->" not in net.edge_ids[e]]
        mids = []
        for e in self.normal:
            a, b = net.node_xy[int(net.edge_from[e])], net.node_xy[int(net.edge_to[e])]
            mids.append((a + b) / 2)
        self.mid = np.array(mids, dtype=np.float64).reshape(-1, 2)
        self.moved = 0
        self.edge_of = {eid: e for e, eid in enumerate(net.edge_ids)}
        self.node_of = {nid: n for n, nid in enumerate(net.node_ids)}

    def __call__(self, p: Point) -> Point:
        base, net = self.base, self.sn.network
        if not self.sn.turns:
            return p
        if p.edge >= 0:
            k = self.edge_of.get(base.edge_ids[p.edge])
            if k is not None:  # netconvert's cut may change lengths a little: keep the relative offset
                return net.edge_point(k, p.offset * float(net.edge_length[k]) / float(base.edge_length[p.edge]))
        else:
            for e in range(base.n_edges):
                if int(base.edge_to[e]) == p.node and f"{base.edge_ids[e]}/1" in self.node_of:
                    return node_point(self.node_of[f"{base.edge_ids[e]}/1"])
            for e in range(base.n_edges):
                if int(base.edge_from[e]) == p.node and f"{base.edge_ids[e]}/0" in self.node_of:
                    return node_point(self.node_of[f"{base.edge_ids[e]}/0"])
        # Not on an edge SUMO can reach and leave: the middle of the nearest one that it can.
        self.moved += 1
        xy = base.point_xy(p)
        k = self.normal[int(np.argmin(((self.mid - xy) ** 2).sum(axis=1)))]
        return net.edge_point(k, float(net.edge_length[k]) / 2)


# ------------------------------------------------------------------------------------ SUMO inputs
def write_routes(path: Path, sn: SumoNetwork, fleet: Fleet, requests: Requests, settings: SumoSettings) -> None:
    """Taxis (``t{j}``) and persons with one taxi ride each (``p{i}``), sorted by departure."""
    root = ET.Element("routes")
    types: dict[tuple[int, float], str] = {}
    for j in range(len(fleet)):
        key = (int(fleet.capacity[j]), float(fleet.speed[j]))
        if key in types:
            continue
        tid = types[key] = f"taxi{len(types)}"
        # vClass passenger: the networks keep the edges open to passenger cars. No speed deviation:
        # every taxi drives at the nominal speed the controllers predict with, where the limit allows.
        vt = ET.SubElement(root, "vType", id=tid, vClass="passenger", personCapacity=str(key[0]),
                           maxSpeed=f"{key[1]:.6g}", speedFactor="1", speedDev="0")
        for k, v in (("has.taxi.device", "true"), ("device.taxi.pickUpDuration", f"{settings.pickup_dwell_s:g}"),
                     ("device.taxi.dropOffDuration", f"{settings.dropoff_dwell_s:g}"),
                     ("device.taxi.parking", "true")):
            ET.SubElement(vt, "param", key=k, value=v)
    join = fleet.join_time if fleet.join_time is not None else np.zeros(len(fleet))
    items: list[tuple[float, int, ET.Element]] = []
    for j in range(len(fleet)):
        edge, pos = sn.sumo_place(fleet.start[j])
        el = ET.Element("trip", id=f"t{j}", type=types[(int(fleet.capacity[j]), float(fleet.speed[j]))],
                        depart=f"{float(join[j]):.6f}", departPos=f"{pos:.3f}", departSpeed="0",
                        line="taxi", to=edge)
        el.set("from", edge)
        items.append((float(join[j]), 0, el))
    for i in range(len(requests)):
        o_edge, o_pos = sn.sumo_place(requests.origin[i])
        d_edge, d_pos = sn.sumo_place(requests.destination[i])
        el = ET.Element("person", id=f"p{i}", depart=f"{float(requests.time[i]):.6f}", departPos=f"{o_pos:.3f}")
        ride = ET.SubElement(el, "ride", to=d_edge, arrivalPos=f"{d_pos:.3f}", lines="taxi")
        ride.set("from", o_edge)
        items.append((float(requests.time[i]), 1, el))
    items.sort(key=lambda x: (x[0], x[1]))
    for _, _, el in items:
        root.append(el)
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="unicode")


def sumo_command(
    sn: SumoNetwork, routes: Path, folder: Path, settings: SumoSettings, *, seed: int, end_s: float,
    algorithm: str = "traci", dispatch_period_s: float = 1.0, params: str = "",
) -> list[str]:
    """SUMO's command line for a run (the binary first)."""
    cmd = ["sumo-gui" if settings.gui else "sumo", "-n", str(sn.net_file), "-r", str(routes),
           "--begin", "0", "--end", f"{end_s:.3f}", "--step-length", f"{settings.step_s:g}",
           "--seed", str(int(seed)), "--no-step-log", "true", "--duration-log.disable", "true",
           "--error-log", str(folder / "sumo-errors.log"),
           "--device.taxi.dispatch-algorithm", algorithm,
           "--device.taxi.dispatch-period", f"{dispatch_period_s:g}",
           "--device.taxi.idle-algorithm", "stop",
           "--tripinfo-output", str(folder / "tripinfo.xml"), "--tripinfo-output.write-unfinished", "true",
           "--ignore-route-errors", "true", "--no-warnings", "true"]
    if params:
        cmd += ["--device.taxi.dispatch-algorithm.params", params]
    if settings.fcd:
        cmd += ["--fcd-output", str(Path(settings.fcd).resolve())]
    if settings.gui:
        cmd += ["--start", "--quit-on-end"]
    return cmd


def _sumo_module(gui: bool) -> ModuleType:
    if gui:
        import traci  # sumo-gui runs out of process; TraCI speaks to it over a socket

        return traci
    import libsumo

    return libsumo


def _start(sim: ModuleType, cmd: list[str], folder: Path, gui: bool) -> None:
    cmd = [str(sumo_home() / "bin" / cmd[0]), *cmd[1:]] if gui else cmd
    try:
        sim.start(cmd)
    except Exception as exc:
        log = folder / "sumo-errors.log"
        lines = [ln for ln in log.read_text().splitlines() if ln.strip()] if log.is_file() else []
        detail = lines[0] if lines else (str(exc).splitlines() or [type(exc).__name__])[0]
        raise InputError(f"sumo engine: SUMO did not start ({detail[:200]})") from None


@contextlib.contextmanager
def captured_stderr(path: Path) -> Iterator[None]:
    """Send what SUMO's C++ side writes to stderr (warnings, per-vehicle errors) to ``path``.

    libsumo prints into the process's file descriptor 2; the run counts those lines instead, so a run
    ends with its own one-line notes rather than pages of SUMO messages.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(path, "ab") as fh:
            os.dup2(fh.fileno(), 2)
            try:
                yield
            finally:
                os.dup2(saved, 2)
    finally:
        os.close(saved)


def sumo_messages(path: Path) -> tuple[int, str]:
    """The number of ``Error:`` lines SUMO wrote to ``path``, and the first of them."""
    if not path.is_file():
        return 0, ""
    errors = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.startswith("Error:")]
    return len(errors), errors[0][:200] if errors else ""


def _in_simulation(sim: ModuleType, present: set[str]) -> set[str]:
    """Vehicles departed and not arrived, after this step.

    Not ``vehicle.getIDList()``: a taxi at a parking stop (SUMO's taxi stops park off the lane by
    default) is missing from that list while it waits to re-enter traffic.
    """
    return (present | set(sim.simulation.getDepartedIDList())) - set(sim.simulation.getArrivedIDList())


def _close(sim: ModuleType) -> None:
    try:
        sim.close()
    except Exception:  # not started, or already closed after a failure: nothing left to close
        pass


# ------------------------------------------------------------------------------------ tripinfo
TRIPINFO_COLUMNS = ["person", "depart_s", "vehicle", "pickup_s", "dropoff_s", "wait_s", "ride_length_m"]


def parse_tripinfo(path: str | Path) -> tuple[pd.DataFrame, dict[str, float]]:
    """Persons' rides and taxis' driven distance from a SUMO tripinfo file.

    Returns one row per person (the last ride that had a vehicle; ``NaN`` times where the ride did
    not start or end, as ``-1`` in the file), and each vehicle's ``routeLength`` in meters.
    """
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise InputError(f"tripinfo file {str(path)!r}: unreadable ({exc})") from None

    def num(el: ET.Element, key: str) -> float:
        v = float(el.get(key, "-1"))
        return math.nan if v < 0 else v

    rows = []
    for p in root.iter("personinfo"):
        rides = [r for r in p.iter("ride") if r.get("vehicle", "NULL") != "NULL"]
        ride = rides[-1] if rides else None
        rows.append((p.get("id", ""), num(p, "depart"), ride.get("vehicle", "") if ride is not None else "",
                     num(ride, "depart") if ride is not None else math.nan,
                     num(ride, "arrival") if ride is not None else math.nan,
                     float(p.get("waitingTime", "nan")),
                     num(ride, "routeLength") if ride is not None else math.nan))
    lengths = {t.get("id", ""): float(t.get("routeLength", "nan")) for t in root.iter("tripinfo")}
    return pd.DataFrame(rows, columns=TRIPINFO_COLUMNS), lengths


# ------------------------------------------------------------------------------------ the run
class _Run:
    """One co-simulation run; all mutable state of the run lives here."""

    def __init__(
        self, sim: ModuleType, sn: SumoNetwork, fleet: Fleet, requests: Requests, policy: Policy,
        objective: Objective, stop: StopRule, seed: int, settings: SumoSettings, monitor: Monitor | None,
        check: bool,
    ) -> None:
        self.sim, self.sn, self.net = sim, sn, sn.network
        self.fleet, self.requests, self.policy, self.objective = fleet, requests, policy, objective
        self.stop, self.seed, self.settings, self.monitor, self.check = stop, seed, settings, monitor, check
        n, m = len(fleet), len(requests)
        self.log: list[tuple[Any, ...]] = []
        self.decisions: list[dict[str, Any]] = []
        self.active = [False] * n
        self.plan: list[list[Stop]] = [[] for _ in range(n)]
        self.onboard: list[list[int]] = [[] for _ in range(n)]
        self.customers: list[set[int]] = [set() for _ in range(n)]  # SUMO's: assigned and on board
        self.sent: list[list[tuple[int, StopKind]]] = [[] for _ in range(n)]  # the remaining dispatched list
        self.last_edge = [-1] * n
        self.last_road = [""] * n
        self.pos: list[Point] = list(fleet.start)
        self.odo = [0.0] * n
        self.state = np.full(m, -2, dtype=np.int64)  # -2 unseen, -1 waiting, j in taxi j, -3 delivered
        self.res_id: dict[int, str] = {}
        self.rho = np.full(m, np.nan)
        self.sigma = np.full(m, np.nan)
        self.waiting: dict[int, PassengerView] = {}
        self.riding: dict[int, PassengerView] = {}
        self.measured: list[int] = []
        self.wake_at: float | None = None
        self.now = 0.0
        self.predicted: dict[tuple[StopKind, int], tuple[float, float]] = {}
        self.errors: dict[StopKind, list[tuple[float, float, float]]] = {StopKind.PICK: [], StopKind.DROP: []}
        self.teleports = 0
        self.dispatch_failures = 0
        self.park_failures = 0
        self.n_dispatch = self.n_release = self.n_park = 0
        self.unplaced = 0
        self.retry: dict[int, int] = {}  # taxi -> consecutive dispatches that left a stop unplaced
        self.vanished: list[tuple[float, int]] = []
        self.failure_notes: list[str] = []
        self.edge_index = {eid: e for e, eid in enumerate(self.net.edge_ids)}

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
            c = self.sn.via.get(v.getLaneID(tid))
            if c is not None:
                ci = self.edge_index[c]
                length = float(self.net.edge_length[ci])
                return self.net.edge_point(ci, min(max(float(v.getLanePosition(tid)), 0.0), length))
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
            if self.state[i] == -2:
                self.state[i] = -1
                self.waiting[i] = PassengerView(i, float(self.requests.time[i]), self.requests.origin[i], None)
                batch.append(Event(t, EventKind.REQUEST, -1, i, self.requests.origin[i].node))
                self._row(float(self.requests.time[i]), EVENT_NAMES[EventKind.REQUEST], -1, i,
                          self.requests.origin[i])
        if self.wake_at is not None and t >= self.wake_at - 1e-9:
            self.wake_at = None
            batch.append(Event(t, EventKind.WAKE))
            self._row(t, EVENT_NAMES[EventKind.WAKE], -1, -1, None)
        batch.sort(key=lambda e: int(e.kind))  # δ, π, β, α, ζ, κ; stable within a kind
        return batch

    def _pickup(self, t: float, j: int, i: int) -> Event:
        if self.check and (self.state[i] != -1 or len(self.onboard[j]) >= int(self.fleet.capacity[j])):
            raise AssertionError(f"t={t}: pickup of {i} by taxi {j}: state {self.state[i]}, load {self.onboard[j]}")
        self.onboard[j] = sorted(self.onboard[j] + [i])
        self.state[i] = j
        self.waiting.pop(i, None)
        self.riding[i] = PassengerView(i, float(self.requests.time[i]), self.requests.origin[i],
                                       self.requests.destination[i], j, t)
        self.rho[i] = t
        if Stop.pick(i) in self.plan[j]:
            self.plan[j].remove(Stop.pick(i))
        self._consume(j, i, StopKind.PICK)
        self._record_error(StopKind.PICK, i, t)
        self._row(t, EVENT_NAMES[EventKind.PICKUP], j, i, self.requests.origin[i])
        return Event(t, EventKind.PICKUP, j, i, self.requests.origin[i].node)

    def _dropoff(self, t: float, j: int, i: int) -> Event:
        self.onboard[j].remove(i)
        self.customers[j].discard(i)
        self.state[i] = -3
        self.riding.pop(i, None)
        self.sigma[i] = t
        if Stop.drop(i) in self.plan[j]:
            self.plan[j].remove(Stop.drop(i))
        self._consume(j, i, StopKind.DROP)
        self._record_error(StopKind.DROP, i, t)
        if t >= self.stop.warmup and self.stop.deliveries is not None:
            self.measured.append(i)
        self._row(t, EVENT_NAMES[EventKind.DROPOFF], j, i, self.requests.destination[i])
        return Event(t, EventKind.DROPOFF, j, i, self.requests.destination[i].node)

    def _consume(self, j: int, i: int, kind: StopKind) -> None:
        if (i, kind) in self.sent[j]:
            self.sent[j].remove((i, kind))

    def _record_error(self, kind: StopKind, i: int, t: float) -> None:
        pred = self.predicted.pop((kind, i), None)
        if pred is not None:
            self.errors[kind].append((t, pred[1], pred[0]))

    # -------------------------------------------------------------------------------- decisions
    def _view(self, t: float) -> StateView:
        vehicles = {
            j: VehicleView(j, self.pos[j], len(self.onboard[j]), int(self.fleet.capacity[j]),
                           float(self.fleet.speed[j]), tuple(self.onboard[j]), tuple(self.plan[j]))
            for j in range(len(self.fleet)) if self.active[j]
        }
        onboard = {i: self.riding[i] for i in sorted(self.riding)}
        return StateView(t, self.net, MappingProxyType(vehicles), MappingProxyType(dict(sorted(self.waiting.items()))),
                         MappingProxyType(onboard))

    def _decide(self, t: float, batch: list[Event]) -> None:
        view = self._view(t)
        w0 = _time.perf_counter()
        decision = self.policy.decide(view, batch)
        wall = _time.perf_counter() - w0
        if decision is None:
            return
        checked = validate_decision(view, decision, policy=self.policy.name, n_passengers=len(self.requests))
        self._apply(t, checked)
        self.decisions.append(decision_row(len(self.decisions), t, decision, len(batch), wall))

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
        wanted = {j: self._sumo_list(j) for j in range(len(self.fleet)) if self.active[j]}
        changed = [j for j, lst in wanted.items() if lst != self.sent[j]]
        if not changed:
            return
        holder = {i: j for j, lst in wanted.items() for i, kind in lst if kind is StopKind.PICK}
        # Release pickups SUMO holds for a taxi that no longer plans them (see the module docstring).
        released: set[int] = set()
        for j in wanted:
            for i in sorted(self.customers[j]):
                if self.state[i] == -1 and holder.get(i) != j:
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

    def _next_edges(self, e: int) -> list[str]:
        """Normal edges a vehicle at the end of edge ``e`` can drive onto, longest first."""
        net, out = self.net, []
        for c in net.out_edges(int(net.edge_to[e])):
            if self.sn.turns:
                out += list(net.out_edges(int(net.edge_to[c])))
            else:
                out.append(c)
        return [net.edge_ids[k] for k in sorted(set(out), key=lambda k: (-float(net.edge_length[k]), k))]

    def _park(self, j: int) -> None:
        """Stop a taxi that lost its last customer on a normal edge ahead, where it can brake (A33).

        Left to itself, SUMO's idle algorithm may put the stop on a junction's internal lane, after
        which the next dispatch of that taxi fails and SUMO removes it from the simulation.
        """
        v, tid = self.sim.vehicle, f"t{j}"
        road, pos, speed = v.getRoadID(tid), float(v.getLanePosition(tid)), float(v.getSpeed(tid))
        ahead = pos + speed * speed / (2 * max(float(v.getDecel(tid)), 0.1)) + 2.0
        if road in self.edge_index and "->" not in road and ahead < float(self.net.edge_length[self.edge_index[road]]):
            places = [(road, ahead, int(v.getLaneIndex(tid)))]
        else:
            route, k = v.getRoute(tid), int(v.getRouteIndex(tid))
            nxt = [e for e in route[k + 1:] if e in self.edge_index and "->" not in e][:1]
            if not nxt and self.last_edge[j] >= 0:  # the route ends here: extend it by one edge
                nxt = self._next_edges(self.last_edge[j])[:1]
                if nxt:
                    try:
                        v.changeTarget(tid, nxt[0])
                    except Exception:
                        nxt = []
            if not nxt:
                return
            places = [(nxt[0], min(5.0, float(self.net.edge_length[self.edge_index[nxt[0]]])), 0)]
        for edge, at, lane in places:
            try:
                v.setStop(tid, edge, pos=at, laneIndex=lane, duration=1e9, flags=1)
                self.n_park += 1
                return
            except Exception:  # no room to stop there: SUMO's idle algorithm takes over
                self.park_failures += 1

    def _release(self, i: int) -> None:
        self.n_release += 1
        pid = f"p{i}"
        stage = self.sim.person.getStage(pid, 0)
        self.sim.person.appendStage(pid, stage)
        self.sim.person.removeStage(pid, 0)
        self.predicted.pop((StopKind.PICK, i), None)
        self.predicted.pop((StopKind.DROP, i), None)

    def _dispatch(self, t: float, j: int, lst: list[tuple[int, StopKind]]) -> None:
        self.sent[j] = list(lst)
        if not lst:
            return  # nothing assigned and no one on board: SUMO's idle algorithm stops the taxi
        ids = [self.res_id[i] for i, _ in lst]
        self.n_dispatch += 1
        try:
            self.sim.vehicle.dispatchTaxi(f"t{j}", ids)
        except Exception as exc:  # libsumo.TraCIException: an unreachable stop or a refused re-dispatch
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
                nxt = self._next_edges(self.edge_index[road])
                if nxt:
                    try:
                        self.sim.vehicle.changeTarget(f"t{j}", nxt[0])
                    except Exception:
                        pass
            self.retry[j] = self.retry.get(j, 0) + 1
            self.sent[j] = []
        else:
            self.retry.pop(j, None)
        # Predicted stop times: free flow at nominal speed along the planning network, stop after stop.
        here, clock, speed = self.pos[j], t, float(self.fleet.speed[j])
        for i, kind in lst:
            there = self.requests.origin[i] if kind is StopKind.PICK else self.requests.destination[i]
            clock += self.net.distance(here, there) / speed
            if kind is StopKind.PICK:
                clock += self.settings.pickup_dwell_s
            self.predicted[(kind, i)] = (t, clock)
            here = there

    # -------------------------------------------------------------------------------- loop
    def run(self, cmd: list[str], folder: Path) -> RunResult:
        wall0 = _time.perf_counter()
        sim = self.sim
        limit = self.stop.limit
        max_steps = self.settings.max_steps or int(math.ceil(limit / self.settings.step_s)) + 2
        self.policy.start(RunSetup(self.net, self.fleet, self.objective, False, self.seed))
        last_request = float(self.requests.time[-1]) if len(self.requests) else 0.0
        _start(sim, cmd, folder, self.settings.gui)
        present: set[str] = set()

        def loop() -> EndReason:
            nonlocal present
            for _ in range(max_steps):
                sim.simulationStep()
                t = round_time(sim.simulation.getTime())
                if t > limit + 1e-9:
                    return EndReason.at_limit(self.stop)
                self.now = t
                self.teleports += int(sim.simulation.getStartingTeleportNumber())
                present = _in_simulation(sim, present)
                batch = self._observe(t, present)
                if self.stop.deliveries is not None and len(self.measured) >= self.stop.deliveries:
                    del self.measured[self.stop.deliveries:]
                    return EndReason(EndKind.DELIVERIES, count=self.stop.deliveries)
                if batch:
                    self._decide(t, batch)
                for j in [k for k, n in self.retry.items() if n <= MAX_RETRIES and self.active[k]]:
                    self._dispatch(t, j, self._sumo_list(j))
                if self.monitor is not None:
                    self.monitor(t, len(self.measured))
                # Every person delivered, or gone from SUMO (refused routes): nothing more will happen.
                if t >= last_request + 2 * self.settings.step_s and sim.person.getIDCount() == 0:
                    return EndReason(EndKind.NO_MORE_EVENTS)
            return EndReason(EndKind.STEP_LIMIT)

        try:
            end_reason, notes = run_loop(loop, lambda: self.now)
        finally:
            _close(sim)
        if end_reason.kind is EndKind.NO_MORE_EVENTS and self.stop.end_time is not None:
            self.now = self.stop.end_time
        if end_reason.kind is EndKind.STEP_LIMIT:
            notes.append(f"stopped at the step limit ({max_steps} steps of {self.settings.step_s:g} s)")
        notes += short_note(self.stop, len(self.measured), end_reason)
        return self._result(notes, end_reason, wall0)

    def _result(self, notes: list[str], end_reason: EndReason, wall0: float) -> RunResult:
        end_t = self.now
        for j in range(len(self.fleet)):
            self._row(end_t, "end", j, -1, None)
        if self.stop.deliveries is None:
            self.measured = measured_by_time(self.sigma, self.stop.warmup)
        notes += self._robustness_notes()
        notes += prediction_notes(self.errors)
        events = pd.DataFrame(self.log, columns=EVENT_COLUMNS)
        events = events.sort_values("time", kind="mergesort").reset_index(drop=True)
        return RunResult(
            events=events, decisions=decision_table(self.decisions), requests=self.requests, fleet=self.fleet,
            network=self.net, objective=self.objective, stop=self.stop, policy=self.policy.name, seed=self.seed,
            end_reason=end_reason, end_time=end_t, measured=tuple(int(i) for i in self.measured),
            notes=tuple(notes), wall_s=_time.perf_counter() - wall0,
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
        if self.park_failures:
            out.append(f"sumo: {self.park_failures} idle stops could not be placed; SUMO's idle algorithm placed them")
        if self.dispatch_failures:
            out.append(f"sumo: {self.dispatch_failures} dispatches failed; first: " + "; ".join(self.failure_notes))
        due = self.requests.time <= self.now - 2 * self.settings.step_s
        unseen = int((due & (self.state == -2)).sum())
        if unseen:
            out.append(f"sumo: {unseen} persons never made a reservation (unreachable or refused by SUMO)")
        return out


def prediction_notes(errors: Mapping[StopKind, list[tuple[float, float, float]]]) -> list[str]:
    """One line per stop kind: how far actual times were from the last prediction before them."""
    out = []
    for kind, label in ((StopKind.PICK, "pickups"), (StopKind.DROP, "drop-offs")):
        rows = errors.get(kind, [])
        if not rows:
            continue
        a = np.array(rows, dtype=np.float64)
        err = a[:, 0] - a[:, 1]
        ahead = a[:, 1] - a[:, 2]
        ratio = (a[:, 0] - a[:, 2])[ahead > 1] / ahead[ahead > 1]
        out.append(f"prediction error, {label} (actual - predicted at the last dispatch, n={len(a)}): "
                   f"mean {err.mean():+.1f} s, mean |error| {np.abs(err).mean():.1f} s, "
                   f"median actual/predicted time ahead {float(np.median(ratio)) if len(ratio) else math.nan:.2f}")
    return out


# ------------------------------------------------------------------------------------ the peers
def run_peer(
    sim: ModuleType, sn: SumoNetwork, fleet: Fleet, requests: Requests, policy: Any, objective: Objective,
    stop: StopRule, seed: int, settings: SumoSettings, monitor: Monitor | None, cmd: list[str], folder: Path,
) -> RunResult:
    """SUMO's own dispatcher on the same inputs; passengers' times read from SUMO's tripinfo output.

    SUMO is stepped only to apply the stop rule (drop-offs are counted as persons leave taxis) and to
    read the taxis' odometers at pickups and drop-offs, for the distance metrics.
    """
    wall0 = _time.perf_counter()
    limit = stop.limit
    max_steps = settings.max_steps or int(math.ceil(limit / settings.step_s)) + 2
    n = len(fleet)
    onboard: list[set[str]] = [set() for _ in range(n)]
    odo_at: dict[tuple[str, int], float] = {}
    odo_end = [0.0] * n
    joined = [math.nan] * n
    delivered = 0
    teleports = 0
    now = 0.0
    _start(sim, cmd, folder, settings.gui)
    present: set[str] = set()

    def loop() -> EndReason:
        nonlocal present, delivered, teleports, now
        for _ in range(max_steps):
            sim.simulationStep()
            t = round_time(sim.simulation.getTime())
            if t > limit + 1e-9:
                return EndReason.at_limit(stop)
            now = t
            teleports += int(sim.simulation.getStartingTeleportNumber())
            present = _in_simulation(sim, present)
            for j in range(n):
                tid = f"t{j}"
                if tid not in present:
                    continue
                if math.isnan(joined[j]):
                    joined[j] = t
                odo = float(sim.vehicle.getDistance(tid))
                odo_end[j] = odo
                now_in = set(sim.vehicle.getPersonIDList(tid))
                for pid in now_in - onboard[j]:
                    odo_at[("pickup", int(pid[1:]))] = odo
                for pid in onboard[j] - now_in:
                    odo_at[("dropoff", int(pid[1:]))] = odo
                    if t >= stop.warmup:
                        delivered += 1
                onboard[j] = now_in
            if monitor is not None:
                monitor(t, delivered)
            if stop.deliveries is not None and delivered >= stop.deliveries:
                return EndReason(EndKind.DELIVERIES, count=stop.deliveries)
            last = float(requests.time[-1]) if len(requests) else 0.0
            if t >= last + 2 * settings.step_s and sim.person.getIDCount() == 0:
                return EndReason(EndKind.NO_MORE_EVENTS)
        return EndReason(EndKind.STEP_LIMIT)

    try:
        end_reason, notes = run_loop(loop, lambda: now)
    finally:
        _close(sim)  # SUMO writes tripinfo.xml on close
    if end_reason.kind is EndKind.NO_MORE_EVENTS and stop.end_time is not None:
        now = stop.end_time
    table, _ = parse_tripinfo(folder / "tripinfo.xml")
    events = peer_events(table, requests, fleet, joined, odo_at, odo_end, now)
    drops = events[(events["event"] == "dropoff") & (events["time"] >= stop.warmup)].sort_values(
        ["time", "passenger"], kind="mergesort")
    measured = [int(i) for i in drops["passenger"]]
    if stop.deliveries is not None:
        notes += short_note(stop, len(measured), end_reason)
        measured = measured[: stop.deliveries]
    notes.append(f"sumo: SUMO's own {policy.sumo_algorithm} dispatcher, period {policy.dispatch_period_s:g} s; "
                 f"times from tripinfo; step {settings.step_s:g} s, dwell {settings.pickup_dwell_s:g} s / "
                 f"{settings.dropoff_dwell_s:g} s")
    if teleports:
        notes.append(f"sumo: {teleports} teleports (vehicles jumped ahead after being stuck)")
    unserved = int(table["pickup_s"].isna().sum())
    if unserved:
        notes.append(f"sumo: {unserved} persons were not picked up by the end")
    return RunResult(
        events=events, decisions=decision_table([]),
        requests=requests, fleet=fleet, network=sn.network, objective=objective, stop=stop, policy=policy.name,
        seed=seed, end_reason=end_reason, end_time=now, measured=tuple(measured), notes=tuple(notes),
        wall_s=_time.perf_counter() - wall0,
    )


def peer_events(
    table: pd.DataFrame, requests: Requests, fleet: Fleet, joined: list[float],
    odo_at: Mapping[tuple[str, int], float], odo_end: list[float], end_t: float,
) -> pd.DataFrame:
    """An event log in the built-in engine's format from parsed tripinfo rows (loads recomputed)."""
    rows: list[tuple[Any, ...]] = []
    for j in range(len(fleet)):
        if not math.isnan(joined[j]):
            p = fleet.start[j]
            rows.append((joined[j], "join", j, -1, p.node, p.edge, p.offset, 0, 0.0))
    stops: list[tuple[float, int, int, int]] = []  # time, 0 drop / 1 pick, passenger, vehicle
    for r in table.itertuples(index=False):
        i = int(str(r.person)[1:])
        o = requests.origin[i]
        rows.append((float(requests.time[i]), "request", -1, i, o.node, o.edge, o.offset, -1, math.nan))
        if math.isfinite(r.pickup_s) and str(r.vehicle).startswith("t"):
            j = int(str(r.vehicle)[1:])
            stops.append((float(r.pickup_s), 1, i, j))
            if math.isfinite(r.dropoff_s):
                stops.append((float(r.dropoff_s), 0, i, j))
    stops.sort()
    load = [0] * len(fleet)
    for t, kind, i, j in stops:
        load[j] += 1 if kind == 1 else -1
        name = "pickup" if kind == 1 else "dropoff"
        p = requests.origin[i] if kind == 1 else requests.destination[i]
        rows.append((t, name, j, i, p.node, p.edge, p.offset, load[j], odo_at.get((name, i), math.nan)))
    for j in range(len(fleet)):
        if not math.isnan(joined[j]):
            rows.append((end_t, "end", j, -1, -1, -1, math.nan, load[j], odo_end[j]))
    events = pd.DataFrame(rows, columns=EVENT_COLUMNS)
    order = {"dropoff": 0, "pickup": 1, "join": 3, "request": 4, "end": 9}
    events["_k"] = events["event"].map(order)
    return events.sort_values(["time", "_k"], kind="mergesort").drop(columns="_k").reset_index(drop=True)


# ------------------------------------------------------------------------------------ solo rides
def solo_ride_times(
    network: RoadNetwork, source: Path | None, requests: Requests, speed_mps: float, *, turns: bool = True,
    seed: int = 0, step_s: float = 1.0,
) -> np.ndarray:
    """Each request driven alone in SUMO: the ride time of a car from origin to destination (s).

    One SUMO run with one car per request, departing at the request time from rest at the origin and
    arriving at the destination, on the network the ``sumo`` engine uses, at the fleet's speed. The cars
    share the roads (and the traffic lights) but, at taxi demand rates, barely meet. ``NaN`` where a car
    did not arrive.
    """
    with tempfile.TemporaryDirectory(prefix="rsopt-solo-") as tmp:
        folder = Path(tmp)
        sn = sumo_network(network, source, folder, turns=turns)
        remap = _PointMap(network, sn)
        root = ET.Element("routes")
        ET.SubElement(root, "vType", id="solo", vClass="passenger", maxSpeed=f"{speed_mps:.6g}", speedFactor="1",
                      speedDev="0")
        for i in range(len(requests)):
            o_edge, o_pos = sn.sumo_place(remap(requests.origin[i]))
            d_edge, d_pos = sn.sumo_place(remap(requests.destination[i]))
            el = ET.SubElement(root, "trip", id=f"s{i}", type="solo", depart=f"{float(requests.time[i]):.6f}",
                               departPos=f"{o_pos:.3f}", arrivalPos=f"{d_pos:.3f}", departSpeed="0", to=d_edge)
            el.set("from", o_edge)
        ET.ElementTree(root).write(folder / "solo.rou.xml", encoding="unicode")
        cmd = [str(sumo_home() / "bin" / "sumo"), "-n", str(sn.net_file), "-r", str(folder / "solo.rou.xml"),
               "--step-length", f"{step_s:g}", "--seed", str(int(seed)), "--no-step-log", "true",
               "--no-warnings", "true", "--ignore-route-errors", "true",
               "--tripinfo-output", str(folder / "solo.xml")]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=sumo_env(), check=False)
        if proc.returncode != 0:
            raise InputError(f"sumo engine: solo rides failed ({(proc.stderr.strip().splitlines() or ['?'])[0][:200]})")
        out = np.full(len(requests), np.nan)
        for t in ET.parse(folder / "solo.xml").getroot().iter("tripinfo"):
            out[int(t.get("id", "s-1")[1:])] = float(t.get("duration", "nan"))
        return out


# ------------------------------------------------------------------------------------ the engine
def sumo_engine(
    instance: InstanceLike, fleet: Fleet, requests: Requests, policy: Policy, objective: Objective, *,
    stop: StopRule, seed: int, opts: RunOptions, monitor: Monitor | None,
) -> RunResult:
    """The ``sumo`` engine (see the module docstring); settings from ``opts.engine_options``."""
    settings = SumoSettings.from_options(dict(getattr(opts, "engine_options", ()) or ()))
    if opts.speed_factor_sigma:
        raise InputError("--speed-factor-sigma is a built-in engine setting; SUMO has its own traffic")
    if fleet.leave_time is not None and np.isfinite(fleet.leave_time).any():
        raise InputError("the sumo engine does not model vehicles leaving service (fleet leave times)")
    algorithm = getattr(policy, "sumo_algorithm", None)
    tmp_ctx = None
    if settings.keep_dir:
        folder = Path(settings.keep_dir)
        folder.mkdir(parents=True, exist_ok=True)
    else:
        tmp_ctx = tempfile.TemporaryDirectory(prefix="rsopt-sumo-")
        folder = Path(tmp_ctx.name)
    try:
        source = getattr(instance, "sumo_net", None)
        sn = sumo_network(instance.network, Path(source) if source else None, folder, turns=settings.turns)
        remap = _PointMap(instance.network, sn)
        fleet2 = replace(fleet, start=tuple(remap(p) for p in fleet.start)) if sn.turns else fleet
        moved_fleet = remap.moved
        requests2 = (Requests(requests.time, tuple(remap(p) for p in requests.origin),
                              tuple(remap(p) for p in requests.destination), requests.source, requests.meta)
                     if sn.turns else requests)
        moved_ends = remap.moved - moved_fleet
        routes = folder / "routes.rou.xml"
        write_routes(routes, sn, fleet2, requests2, settings)
        if settings.fcd:  # a replay needs the network the trajectories ran on
            fcd = Path(settings.fcd)
            fcd.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(sn.net_file, fcd.with_name(fcd.name.split(".")[0] + ".net.xml"))
        limit = stop.end_time if stop.end_time is not None else stop.time_limit
        sim = _sumo_module(settings.gui)
        if algorithm is not None:
            cmd = sumo_command(sn, routes, folder, settings, seed=seed, end_s=limit + 10, algorithm=algorithm,
                               dispatch_period_s=policy.dispatch_period_s,  # type: ignore[attr-defined]
                               params=getattr(policy, "sumo_params", ""))
            with captured_stderr(folder / "sumo-stderr.log"):
                result = run_peer(sim, sn, fleet2, requests2, policy, objective, stop, seed, settings, monitor,
                                  cmd, folder)
        else:
            cmd = sumo_command(sn, routes, folder, settings, seed=seed, end_s=limit + 10)
            with captured_stderr(folder / "sumo-stderr.log"):
                result = _Run(sim, sn, fleet2, requests2, policy, objective, stop, seed, settings, monitor,
                              opts.check).run(cmd, folder)
        extra = []
        n_err, first = sumo_messages(folder / "sumo-stderr.log")
        if n_err:
            extra.append(f"sumo: {n_err} error messages from SUMO (all in sumo-stderr.log with --engine-option "
                         f"keep_dir=DIR); first: {first}")
        if moved_fleet or moved_ends:
            extra.append(f"sumo: {moved_fleet} taxi starts and {moved_ends} request ends lay on edges SUMO "
                         "cannot reach and leave under its turn rules; moved to the nearest edge it can")
        return replace(result, notes=tuple(extra) + result.notes)
    finally:
        if tmp_ctx is not None:
            tmp_ctx.cleanup()
        elif settings.keep_dir is None:
            shutil.rmtree(folder, ignore_errors=True)


__all__ = ["SumoNetwork", "SumoSettings", "parse_tripinfo", "peer_events", "sumo_engine", "sumo_network",
           "write_network", "write_routes"]
