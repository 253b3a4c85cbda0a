"""The sumo engine: SUMO's re-dispatch rules pinned, every method on a small SUMO scenario, the peers' parser."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from rsopt.core.errors import InputError
from rsopt.core.metrics import PASSENGER_COLUMNS, passenger_table, summarize
from rsopt.core.model import Decision, Event, EventKind, Fleet, Objective, Requests, RunSetup, StateView, StopKind
from rsopt.core.records import EVENT_COLUMNS, RunResult, StopRule
from rsopt.engines.base import RunOptions
from rsopt.engines.sumo import (
    SumoNetwork,
    SumoSettings,
    parse_tripinfo,
    peer_events,
    sumo_engine,
    sumo_network,
    write_network,
    write_routes,
)
from rsopt.engines.sumo.session import close_sumo, start_sumo, sumo_command, sumo_module
from rsopt.experiment.runner import run
from tests.support.paths import TEST_DATA
from tests.support.sumo import GRID, SmallScenario

libsumo = pytest.importorskip("libsumo")
pytestmark = pytest.mark.sumo

DATA = TEST_DATA / "sumo"
PEERS = ["sumo-greedy", "sumo-greedyClosest", "sumo-greedyShared", "sumo-routeExtension"]
METHODS = ["nearest", "gh", "fh-milp", "rhc", "rhc-enum", *PEERS]


def check_invariants(result: RunResult) -> None:
    """Event order, request <= pickup <= drop-off by one vehicle, capacity, and load conservation."""
    ev = result.events
    t = ev["time"].to_numpy()
    assert np.all(np.diff(t) >= -1e-9), "event log out of time order"
    cap = result.fleet.capacity
    for j, g in ev[ev["vehicle"] >= 0].groupby("vehicle"):
        load = 0
        for r in g.itertuples():
            if r.event == "pickup":
                load += 1
            elif r.event == "dropoff":
                load -= 1
            if r.event in ("pickup", "dropoff"):
                assert r.load == load, f"vehicle {j}: logged load {r.load}, counted {load}"
            assert 0 <= load <= cap[int(j)]
        odo = g["odometer_m"].to_numpy(dtype=float)
        assert np.all(np.diff(odo[np.isfinite(odo)]) >= -1e-6), f"vehicle {j}: odometer went back"
    for _, g in ev[ev["passenger"] >= 0].groupby("passenger"):
        kinds = list(g["event"])
        assert kinds.count("request") == 1 and kinds.count("pickup") <= 1 and kinds.count("dropoff") <= 1
        times = dict(zip(g["event"], g["time"], strict=True))
        if "pickup" in times:
            assert times["request"] <= times["pickup"] + 1e-9
        if "dropoff" in times:
            assert times["pickup"] <= times["dropoff"]
            veh = dict(zip(g["event"], g["vehicle"], strict=True))
            assert veh["pickup"] == veh["dropoff"]


def run_small(method: str, **engine_options: Any) -> RunResult:
    opts = RunOptions(engine="sumo", check=True, engine_options=tuple((k, str(v)) for k, v in engine_options.items()))
    return run(SmallScenario(), method, seed=1, objective=Objective(), opts=opts)


# ------------------------------------------------------------------------------------------ SUMO's rules
@pytest.fixture(scope="module")
def toy_inputs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path]:
    folder = tmp_path_factory.mktemp("sumo-pin")
    sn = sumo_network(GRID, None, folder, turns=False)
    scen = SmallScenario()
    fleet = scen.make_fleet(1, vehicles=2)
    req = scen.make_requests(1).head(2)
    routes = folder / "routes.rou.xml"
    write_routes(routes, sn, fleet, req, SumoSettings())
    return sn, routes


def _start_toy(sn: Any, routes: Path, folder: Path) -> dict[str, str]:
    cmd = sumo_command(sn, routes, folder, SumoSettings(), seed=1, end_s=600)
    libsumo.start(cmd)
    res: dict[str, str] = {}
    while len(res) < 2:
        libsumo.simulationStep()
        res.update({r.persons[0]: r.id for r in libsumo.person.getTaxiReservations(1)})
    return res


def _stops(taxi: str) -> list[str]:
    return [s.actType for s in libsumo.vehicle.getStops(taxi) if s.actType != "idling"]


def test_sumo_redispatch_rules(toy_inputs: tuple[Any, Path], tmp_path: Path) -> None:
    """Pins SUMO's taxi re-dispatch: new-only lists append, partial lists fail, full lists replace."""
    sn, routes = toy_inputs
    res = _start_toy(sn, routes, tmp_path)
    try:
        libsumo.vehicle.dispatchTaxi("t0", [res["p0"]])
        libsumo.simulationStep()
        libsumo.vehicle.dispatchTaxi("t0", [res["p1"], res["p1"]])  # no current customer named: appended
        assert ["p0" in s for s in _stops("t0")] == [True, True, False, False]
        with pytest.raises(libsumo.TraCIException, match="failed to mention p0"):
            libsumo.vehicle.dispatchTaxi("t0", [res["p1"], res["p1"]])  # some named, p0 not: refused
        libsumo.vehicle.dispatchTaxi("t0", [res["p1"], res["p1"], res["p0"], res["p0"]])  # all named: replaced
        assert [s.split()[0] for s in _stops("t0")] == ["pickup", "dropOff", "pickup", "dropOff"]
        assert "p1" in _stops("t0")[0]
        libsumo.vehicle.dispatchTaxi("t1", [res["p0"]])  # a second taxi: both now plan p0
        assert any("p0" in s for s in _stops("t1")) and any("p0" in s for s in _stops("t0"))
    finally:
        libsumo.close()


def test_sumo_release_by_restaging(toy_inputs: tuple[Any, Path], tmp_path: Path) -> None:
    """Giving a waiting person its ride again cancels its reservation and clears the taxi's stops for it."""
    sn, routes = toy_inputs
    res = _start_toy(sn, routes, tmp_path)
    try:
        libsumo.vehicle.dispatchTaxi("t0", [res["p0"], res["p0"], res["p1"], res["p1"]])
        libsumo.simulationStep()
        stage = libsumo.person.getStage("p0", 0)
        libsumo.person.appendStage("p0", stage)
        libsumo.person.removeStage("p0", 0)
        fresh = {r.persons[0]: r.id for r in libsumo.person.getTaxiReservations(1)}
        assert set(fresh) == {"p0"} and fresh["p0"] != res["p0"]
        assert not any("p0" in s for s in _stops("t0")) and any("p1" in s for s in _stops("t0"))
        libsumo.vehicle.dispatchTaxi("t1", [fresh["p0"]])
        assert any("p0" in s for s in _stops("t1"))
    finally:
        libsumo.close()


# ------------------------------------------------------------------------------------------ every method
@pytest.fixture(scope="module")
def builtin_columns() -> list[str]:
    r = run(SmallScenario(), "nearest", seed=1, objective=Objective(), opts=RunOptions(check=True))
    return list(passenger_table(r).columns)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_runs_under_sumo(method: str, builtin_columns: list[str]) -> None:
    """Every request is served, the invariants hold, and the passengers table is the built-in one's."""
    r = run_small(method)
    check_invariants(r)
    p = passenger_table(r)
    assert list(p.columns) == builtin_columns == PASSENGER_COLUMNS
    assert len(p) == 6 and (p["status"] == "delivered").all(), p[["passenger", "status"]]
    assert (p["wait_s"] >= 0).all() and (p["travel_s"] > 0).all()
    s = summarize(r, p)
    assert s["measured"] == 6 and s["end_reason"] == "no more events"
    assert r.engine == "sumo"
    if method not in PEERS:
        assert any(n.startswith("prediction error, pickups") for n in r.notes)


def test_peers_refuse_the_builtin_engine() -> None:
    """A SUMO dispatcher under the built-in engine is a one-line InputError naming --engine sumo."""
    with pytest.raises(InputError, match="needs --engine sumo"):
        run(SmallScenario(), "sumo-greedy", seed=1, objective=Objective())


def test_junction_level_network_option() -> None:
    """``turns=false`` plans on the instance's own junction-level graph and still serves everyone."""
    r = run_small("gh", turns="false")
    assert r.network is GRID
    assert (passenger_table(r)["status"] == "delivered").all()
    assert any("junction-level" in n for n in r.notes)


# ------------------------------------------------------------------------------------------ robustness
class Exploding:
    """Fails at its third decision, like a buggy controller."""

    name = "exploding"
    node_arrival_epochs = False

    def __init__(self) -> None:
        self.calls = 0

    def start(self, setup: RunSetup) -> None:
        pass

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        self.calls += 1
        if self.calls == 3:
            raise RuntimeError("controller bug")
        return None


def test_failed_run_closes_sumo_and_the_next_run_works() -> None:
    """A policy error propagates, libsumo is closed in a finally, and a new run in the process works."""
    scen = SmallScenario()
    opts = RunOptions(engine="sumo")
    stop = StopRule(end_time=600.0)
    with pytest.raises(RuntimeError, match="controller bug"):
        sumo_engine(scen, scen.make_fleet(1), scen.make_requests(1), Exploding(), Objective(),
                    stop=stop, seed=1, opts=opts, monitor=None)
    r = run_small("nearest")
    assert (passenger_table(r)["status"] == "delivered").all()


def test_step_limit_ends_a_run() -> None:
    """``max_steps`` ends a run that would go on, and says so."""
    r = run_small("nearest", max_steps=30)
    assert str(r.end_reason) == "step limit reached" and r.end_time <= 31
    assert any("step limit" in n for n in r.notes)


def test_bad_settings_are_one_line_errors() -> None:
    """Unknown engine options and impossible values are InputErrors."""
    with pytest.raises(InputError, match="unknown parameter"):
        run_small("nearest", stepp_s=1)
    with pytest.raises(InputError, match="step_s"):
        run_small("nearest", step_s=0)


# ------------------------------------------------------------------------------------------ the peers' parser
def test_parse_tripinfo_hand_made() -> None:
    """Persons' request, pickup, drop-off and vehicle come from personinfo/ride; -1 is missing."""
    table, lengths = parse_tripinfo(DATA / "tripinfo_small.xml")
    t = table.set_index("person")
    assert list(t.index) == ["p0", "p1", "p2", "p3", "p4", "p5"]
    assert t.loc["p0", "vehicle"] == "t0" and t.loc["p0", "pickup_s"] == 50 and t.loc["p0", "dropoff_s"] == 160
    assert t.loc["p2", "depart_s"] == 30 and t.loc["p2", "wait_s"] == 50
    assert t.loc["p3", "pickup_s"] == 100 and math.isnan(t.loc["p3", "dropoff_s"])
    assert t.loc["p4", "vehicle"] == "" and math.isnan(t.loc["p4", "pickup_s"])
    assert t.loc["p5", "vehicle"] == "t1" and t.loc["p5", "pickup_s"] == 180  # the cancelled ride is skipped
    assert lengths == {"t0": 1500.0, "t1": 1800.5}


def test_peer_events_from_hand_made_tripinfo() -> None:
    """The parsed file becomes an event log the metrics read: loads, statuses, waits."""
    table, _ = parse_tripinfo(DATA / "tripinfo_small.xml")
    net = GRID
    pts = tuple(net.edge_point(0, 10.0 + k) for k in range(6))
    req = Requests(np.array([10.0, 20.0, 30.0, 40.0, 150.0, 155.0]), pts, pts)
    fleet = Fleet(np.array([2, 2]), np.array([10.0, 10.0]), (pts[0], pts[1]))
    ev = peer_events(table, req, fleet, [1.0, 1.0], {}, [1500.0, 1800.5], 300.0)
    assert list(ev.columns) == list(EVENT_COLUMNS)
    shared = ev[(ev["vehicle"] == 0) & ev["event"].isin(["pickup", "dropoff"])]
    assert list(shared["load"]) == [1, 2, 1, 0]
    res = RunResult(events=ev, decisions=pd.DataFrame(), requests=req, fleet=fleet, network=net,
                    objective=Objective(), stop=StopRule(end_time=300.0), policy="peer", seed=0,
                    end_reason="end", end_time=300.0, measured=(0, 1, 2, 5))
    p = passenger_table(res).set_index("passenger")
    assert list(p["status"]) == ["delivered", "delivered", "delivered", "onboard", "waiting", "delivered"]
    assert p.loc[0, "wait_s"] == 40.0 and p.loc[0, "travel_s"] == 110.0 and p.loc[5, "wait_s"] == 25.0


def test_cli_run_with_fcd(tmp_path: Path) -> None:
    """``rsopt run --engine sumo --sumo-fcd`` writes the run files, the trajectories and their network."""
    from rsopt.cli import main

    out, fcd = tmp_path / "run", tmp_path / "traj" / "fcd.xml"
    code = main(["run", "--instance", "grid-11", "--method", "nearest", "--engine", "sumo", "--vehicles", "2",
                 "--end-time", "300", "--warmup", "0", "--out", str(out), "--sumo-fcd", str(fcd)])
    assert code == 0
    assert (out / "passengers.csv").is_file() and (tmp_path / "traj" / "fcd.net.xml").is_file()
    assert "<timestep" in fcd.read_text()[:5000]


def test_cli_sumo_options_need_the_sumo_engine(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--sumo-gui`` without ``--engine sumo`` is a one-line error."""
    from rsopt.cli import main

    code = main(["run", "--instance", "grid-11", "--method", "nearest", "--sumo-gui", "--out", str(tmp_path)])
    assert code == 2 and "need --engine sumo" in capsys.readouterr().err


class Switcher:
    """Moves every waiting passenger's pickup to another taxi, or to none, for its first 12 decisions,
    then dispatches like ``nearest``: exercises releasing pickups from taxis under way."""

    name = "switcher"
    node_arrival_epochs = True

    def __init__(self) -> None:
        from rsopt.baselines.nearest import NearestPolicy

        self.calls = 0
        self.nearest = NearestPolicy()

    def start(self, setup: RunSetup) -> None:
        self.nearest.start(setup)

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        self.calls += 1
        if self.calls > 12:
            clear = {j: v.plan for j, v in state.vehicles.items()}
            if self.calls == 13:  # hand over with clean plans: drops for riders, no picks
                from rsopt.core.model import Stop

                clear = {j: tuple(Stop.drop(i) for i in v.onboard) for j, v in state.vehicles.items()}
                return Decision(clear, kind="handover")
            return self.nearest.decide(state, events)
        from rsopt.core.model import Stop

        ids = sorted(state.vehicles)
        plans: dict[int, tuple[Stop, ...]] = {j: tuple(Stop.drop(i) for i in state.vehicles[j].onboard) for j in ids}
        for k, i in enumerate(state.waiting):
            j = ids[(k + self.calls) % (len(ids) + 1)] if (k + self.calls) % (len(ids) + 1) < len(ids) else None
            if j is not None and len(plans[j]) + state.vehicles[j].load < state.vehicles[j].capacity:
                plans[j] = (Stop.pick(i), *plans[j])
        return Decision(plans, kind="switch")


def test_pickups_switched_between_taxis_are_released() -> None:
    """Pickups taken from a taxi under way (to another taxi or to none) are released; all are served."""
    scen = SmallScenario()
    r = sumo_engine(scen, scen.make_fleet(1), scen.make_requests(1), Switcher(), Objective(),
                    stop=StopRule(end_time=1500.0), seed=1, opts=RunOptions(engine="sumo", check=True), monitor=None)
    check_invariants(r)
    assert (passenger_table(r)["status"] == "delivered").all()
    note = next(n for n in r.notes if "pickups released" in n)
    assert int(note.split(" pickups released")[0].rsplit(", ", 1)[1]) > 0
    assert not any("removed by SUMO" in n for n in r.notes)


# ------------------------------------------------------------------------------------------ leaving service
@dataclass(frozen=True, eq=False)
class LeavingScenario(SmallScenario):
    """SmallScenario with taxi 0 leaving at 60 s (a rider on board then), taxi 1 at 150 s, taxi 2 staying."""

    name: str = "sumo-small-leaving"

    def make_fleet(self, seed: int, vehicles: int | None = None, capacity: int | None = None) -> Fleet:
        f = super().make_fleet(seed, vehicles, capacity)
        return Fleet(f.capacity, f.speed, f.start, leave_time=np.array([60.0, 150.0, np.inf])[: len(f)])


class Watcher:
    """``nearest``, recording every view's vehicles and every event kind it is given."""

    name = "watcher"
    node_arrival_epochs = False

    def __init__(self) -> None:
        from rsopt.baselines.nearest import NearestPolicy

        self.nearest = NearestPolicy()
        self.views: list[tuple[float, dict[int, Any]]] = []
        self.events: list[Event] = []

    def start(self, setup: RunSetup) -> None:
        self.nearest.start(setup)

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        self.views.append((state.time, dict(state.vehicles)))
        self.events += events
        return self.nearest.decide(state, events)


def test_leaving_vehicles_under_sumo() -> None:
    """Taxis leave at their leave time when empty, else at their last drop-off; no passenger is lost."""
    scen = LeavingScenario()
    fleet = scen.make_fleet(1)
    watcher = Watcher()
    r = sumo_engine(scen, fleet, scen.make_requests(1), watcher, Objective(), stop=StopRule(end_time=1500.0), seed=1,
                    opts=RunOptions(engine="sumo", check=True), monitor=None)
    check_invariants(r)
    ev = r.events
    leaves = ev[ev["event"] == "leave"]
    assert sorted(leaves["vehicle"]) == [0, 1] and (leaves["load"] == 0).all()
    left_at = dict(zip(leaves["vehicle"], leaves["time"], strict=True))
    assert left_at[0] > 60.0  # a rider on board at 60 s: taxi 0 left at its last drop-off
    assert left_at[0] in set(ev[(ev["event"] == "dropoff") & (ev["vehicle"] == 0)]["time"])
    assert {e.vehicle for e in watcher.events if e.kind is EventKind.LEAVE} == {0, 1}
    # Leaving: in the view as such, drops only, no pickup after the leave time; gone once it left.
    marked = [(t, vs[0]) for t, vs in watcher.views if 0 in vs and vs[0].leaving]
    assert marked and all(t >= 60.0 and all(st.kind is StopKind.DROP for st in v.plan) for t, v in marked)
    for j in (0, 1):
        picks = ev[(ev["event"] == "pickup") & (ev["vehicle"] == j)]["time"]
        assert (picks <= math.ceil(float(fleet.leave_time[j]))).all()
        assert all(j not in vs for t, vs in watcher.views if t > left_at[j])
    # Conservation: every request delivered (taxi 2 serves the rest), nobody left on board.
    p = passenger_table(r)
    assert len(p) == 6 and (p["status"] == "delivered").all(), p[["passenger", "status"]]
    assert any("2 taxis left service" in n for n in r.notes)


def test_sumo_dispatchers_refuse_leave_times() -> None:
    """SUMO's own dispatchers cannot keep a leaving taxi from new customers: a one-line InputError."""
    with pytest.raises(InputError, match="do not model vehicles leaving service"):
        run(LeavingScenario(), "sumo-greedy", seed=1, objective=Objective(), opts=RunOptions(engine="sumo"))


def test_corrupt_sumo_network_is_a_one_line_error(tmp_path: Path) -> None:
    """A SUMO network file netconvert cannot read ends the run with an InputError naming netconvert."""
    bad = tmp_path / "bad.net.xml"
    bad.write_text("<net><edge id=")
    scen = SmallScenario(sumo_net=bad)
    with pytest.raises(InputError, match=r"bad\.net\.xml'?: netconvert failed") as err:
        run(scen, "nearest", seed=1, objective=Objective(), opts=RunOptions(engine="sumo"))
    assert "\n" not in str(err.value)
    assert (passenger_table(run_small("nearest"))["status"] == "delivered").all()


def test_session_start_failure_and_close_without_start(tmp_path: Path) -> None:
    """A start SUMO refuses is a one-line InputError; closing a session never started is a no-op."""
    close_sumo(libsumo)
    sn = SumoNetwork(tmp_path / "missing.net.xml", GRID, False, {})
    cmd = sumo_command(sn, tmp_path / "missing.rou.xml", tmp_path, SumoSettings(), seed=1, end_s=10)
    with pytest.raises(InputError, match="SUMO did not start") as err:
        start_sumo(libsumo, cmd, tmp_path, False)
    assert "\n" not in str(err.value)
    close_sumo(libsumo)
    assert (passenger_table(run_small("nearest"))["status"] == "delivered").all()


# ------------------------------------------------------------------------------------------ turn restrictions
def _restricted_grid(folder: Path) -> Path:
    """GRID as a SUMO file with the turn 1to5 -> 5to6 deleted."""
    import subprocess

    from rsopt.engines.sumo.tools import sumo_env, sumo_home

    plain = write_network(GRID, None, folder)
    (folder / "no-turn.con.xml").write_text('<connections><delete from="1to5" to="5to6"/></connections>')
    out = folder / "restricted.net.xml"
    subprocess.run([str(sumo_home() / "bin" / "netconvert"), "-s", str(plain), "-x", str(folder / "no-turn.con.xml"),
                    "-o", str(out)], check=True, capture_output=True, env=sumo_env())
    return out


def test_connection_network_respects_a_deleted_turn(tmp_path: Path) -> None:
    """Without the turn, the connection-aware distance goes round the block; the junction graph does not."""
    from rsopt.engines.sumo.netfile import connection_network

    cn, via, _ = connection_network(_restricted_grid(tmp_path), name="restricted")
    a, b = cn.edge_point(cn.edge_index("1to5"), 75.0), cn.edge_point(cn.edge_index("5to6"), 75.0)
    ja, jb = GRID.edge_point(GRID.edge_index("1to5"), 75.0), GRID.edge_point(GRID.edge_index("5to6"), 75.0)
    assert GRID.distance(ja, jb) == pytest.approx(150.0)
    assert cn.distance(a, b) > 400.0
    assert "1to5->5to6" not in cn.edge_ids and "1to5->5to9" in cn.edge_ids
    assert set(via.values()) <= set(cn.edge_ids)


def test_engine_plans_on_the_restricted_file(tmp_path: Path) -> None:
    """A scenario whose SUMO file restricts a turn runs with every request served."""
    scen = SmallScenario(sumo_net=_restricted_grid(tmp_path))
    r = run(scen, "gh", seed=1, objective=Objective(), opts=RunOptions(engine="sumo", check=True))
    check_invariants(r)
    assert "1to5->5to6" not in r.network.edge_ids
    assert (passenger_table(r)["status"] == "delivered").all()


def test_midtown_connection_scc_is_473_edges() -> None:
    """On the shipped midtown network the connection-aware SCC keeps 473 of the 494 junction-level edges."""
    from rsopt.engines.sumo.netfile import connection_network
    from rsopt.instances.registry import MIDTOWN_NET, _data

    cn, via, after = connection_network(_data(MIDTOWN_NET), name="midtown")
    assert sum("->" not in e for e in cn.edge_ids) == 473
    # Turns split at an internal junction: their later lanes name the turn and the lane before them.
    assert after and not set(after) & set(via)
    assert all(c in cn.edge_ids and c in via.values() and before > 0 for c, before in after.values())


def test_gui_command_uses_sumo_gui(tmp_path: Path) -> None:
    """``gui=true`` starts sumo-gui (through TraCI) playing at once and closing at the end (not run here)."""
    sn = SumoNetwork(tmp_path / "n.net.xml", GRID, False, {})
    cmd = sumo_command(sn, tmp_path / "r.rou.xml", tmp_path, SumoSettings(gui=True), seed=1, end_s=100)
    assert cmd[0] == "sumo-gui" and "--start" in cmd and "--quit-on-end" in cmd
    assert sumo_module(True).__name__ == "traci"
