"""Service guarantees in ``rtv`` and ``fh-milp``: hand-made cases with a known answer (rejections, the
deadline-keeping drop insertion, columns and trips that keep the riders' drop-off deadlines), random small
runs under ``--check`` semantics, and the runs without limits pinned to today's passengers."""

from __future__ import annotations

import hashlib
import logging
import math

import numpy as np
import pytest

from rsopt.baselines.fh_milp import FixedHorizonConfig, build_columns
from rsopt.baselines.insertion import insert_missing_drops
from rsopt.baselines.rtv import RTVParams, build_batch, make_rtv
from rsopt.core.methods import make_policy
from rsopt.core.metrics import passenger_table
from rsopt.core.model import Fleet, Objective, PassengerView, RunSetup, ServiceLimits, StateView, Stop
from rsopt.core.network import node_point
from rsopt.core.records import RunResult
from rsopt.engines.base import RunOptions, load_engine
from rsopt.engines.conformance import Scenario, grid_scenario, one_vehicle, two_vehicles
from tests.support.insertion import ORACLE, state, veh
from tests.support.networks import line_graph

P, D = Stop.pick, Stop.drop
METHODS = ("rtv", "fh-milp")
#: A line of 11 junctions 10 m apart: at 1 m/s, 10 s an edge.
LINE = line_graph(11, length=10.0)
FLEET = Fleet(np.array([4]), np.array([1.0]), (node_point(0),))


def run(scenario: Scenario, method: str, *, max_wait_s: float | None = None,
        max_delay_s: float | None = None) -> RunResult:
    """``method`` on ``scenario`` in the built-in engine with ``--check``, under the given limits."""
    opts = RunOptions(check=True, max_wait_s=max_wait_s, max_delay_s=max_delay_s)
    return load_engine("builtin")(scenario, scenario.fleet, scenario.requests, make_policy(method), Objective(),
                                  stop=scenario.stop, seed=1, opts=opts, monitor=None)


def pick_waiting(i: int, at: int, *, deadline: float = math.inf) -> PassengerView:
    return PassengerView(i, 0.0, node_point(at), None, pickup_deadline=deadline)


def rider(i: int, dest: int, vehicle: int, *, deadline: float = math.inf) -> PassengerView:
    return PassengerView(i, 0.0, node_point(0), node_point(dest), vehicle, 0.0, dropoff_deadline=deadline)


# ---------------------------------------------------------------------------------------- hand-made runs
@pytest.mark.parametrize("method", METHODS)
def test_a_request_no_vehicle_reaches_in_time_is_rejected_by_the_method(method: str) -> None:
    # Passenger 0 (at 5 s, deadline 65 s) is 76.5 s from the nearer vehicle: no one reaches it in time.
    # Passenger 1 (at 20 s, deadline 80 s) is 45 s from vehicle 1.
    res = run(two_vehicles(), method, max_wait_s=60.0, max_delay_s=600.0)
    tab = passenger_table(res).set_index("passenger")
    assert tab.loc[0, "status"] == "rejected" and tab.loc[0, "reason"] == "method"
    assert tab.loc[0, "rejected_s"] <= tab.loc[0, "pickup_deadline_s"]
    assert tab.loc[1, "status"] == "delivered"
    assert tab.loc[1, "pickup_s"] <= tab.loc[1, "pickup_deadline_s"]


@pytest.mark.parametrize("method", METHODS)
def test_without_limits_the_unreachable_request_is_served(method: str) -> None:
    tab = passenger_table(run(two_vehicles(), method))
    assert set(tab["status"]) == {"delivered"}


@pytest.mark.parametrize("method", METHODS)
def test_a_request_whose_deadline_comes_before_the_next_batch_is_rejected_at_its_request(method: str) -> None:
    # Batches (epochs) at 0 s and 30 s; passenger 0 asks at 5 s with 20 s to wait: none can assign it.
    res = run(one_vehicle(), method, max_wait_s=20.0)
    tab = passenger_table(res).set_index("passenger")
    assert tab.loc[0, "reason"] == "method"
    assert tab.loc[0, "rejected_s"] == tab.loc[0, "request_s"] == 5.0


def test_an_explicit_wait_the_run_contradicts_is_overridden_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    pol = make_rtv(max_wait_s=60.0)
    with caplog.at_level(logging.WARNING, logger="rsopt.baselines.rtv"):
        pol.start(RunSetup(LINE, FLEET, ORACLE, limits=ServiceLimits(120.0, 600.0)))
    assert "max_wait_s=60 is overridden by the run's limit of 120 s" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="rsopt.baselines.rtv"):
        make_rtv().start(RunSetup(LINE, FLEET, ORACLE, limits=ServiceLimits(120.0, 600.0)))
    assert caplog.text == ""


# ---------------------------------------------------------------------------------------- hand-made states
def test_the_drop_of_a_new_rider_does_not_make_a_later_pick_miss_its_deadline() -> None:
    # Vehicle at junction 5 with rider 1 (to 3) just picked, then pick 2 at 8 by 30 s. Dropping first is
    # cheaper (20 + 70 against 30 + 80 weighted seconds) but reaches 8 at 70 s.
    s = state(LINE, [veh(0, 5, onboard=[1], plan=(P(2),))], [pick_waiting(2, 8, deadline=30.0)], [rider(1, 3, 0)])
    cheapest = {0: s.vehicles[0].plan}
    insert_missing_drops(s, cheapest, ORACLE)
    assert cheapest[0] == (D(1), P(2))
    in_time = {0: s.vehicles[0].plan}
    assert insert_missing_drops(s, in_time, ORACLE, deadlines=True) == (1, 2)
    assert in_time[0] == (P(2), D(1))


def test_the_drop_of_a_new_rider_keeps_the_other_riders_drop_off_deadlines() -> None:
    # Rider 3 (to 8) must be dropped by 30 s; rider 1 (to 3), just picked, is dropped after it.
    s = state(LINE, [veh(0, 5, onboard=[1, 3], plan=(D(3),))], [],
              [rider(1, 3, 0), rider(3, 8, 0, deadline=30.0)])
    cheapest = {0: s.vehicles[0].plan}
    insert_missing_drops(s, cheapest, ORACLE)
    assert cheapest[0] == (D(1), D(3))
    in_time = {0: s.vehicles[0].plan}
    insert_missing_drops(s, in_time, ORACLE, deadlines=True)
    assert in_time[0] == (D(3), D(1))


def test_a_full_vehicle_whose_picks_are_late_already_still_places_the_drop() -> None:
    # Capacity 2, riders 1 (to 9) and 3 (just picked, to 6); the plan picks 2 at 8 (deadline 1 s: late
    # whatever happens) before dropping 1. The seats force drop 3 before pick 2: the insertion that loses
    # the fewest picks (one, whichever position) with the least drop lateness, not an error (it was one).
    s = state(LINE, [veh(0, 5, onboard=[1, 3], plan=(P(2), D(1)), capacity=2)], [pick_waiting(2, 8, deadline=1.0)],
              [rider(1, 9, 0), rider(3, 6, 0)])
    plans = {0: s.vehicles[0].plan}
    assert insert_missing_drops(s, plans, ORACLE, deadlines=True)[0] == 1
    assert plans[0] == (D(3), P(2), D(1))


def _rider_first_state(deadline: float) -> StateView:
    # Vehicle at 5 with rider 3 (to 8, drop-off deadline ``deadline``); request 2 waits at 3.
    return state(LINE, [veh(0, 5, onboard=[3], plan=(D(3),))], [pick_waiting(2, 3, deadline=300.0)],
                 [rider(3, 8, 0, deadline=deadline)])


def test_fh_milp_columns_keep_the_riders_drop_off_deadlines() -> None:
    # Picking 2 first delays rider 3 to 70 s: the cheaper column without deadlines, refused by 30 s.
    s = _rider_first_state(30.0)
    plans = {0: s.vehicles[0].plan}
    free = build_columns(s, plans, ORACLE, FixedHorizonConfig())
    assert free.plans == ((P(2), D(3)),)
    kept = build_columns(s, plans, ORACLE, FixedHorizonConfig(), deadlines=True)
    assert kept.plans == ((D(3), P(2)),)
    assert kept.capped == frozenset()


def test_fh_milp_columns_keep_the_pickup_deadlines() -> None:
    # Request 2 at 3 (20 s away) by 15 s: no column, and not for want of a place in the pool.
    s = state(LINE, [veh(0, 5)], [pick_waiting(2, 3, deadline=15.0)])
    assert len(build_columns(s, {0: ()}, ORACLE, FixedHorizonConfig())) == 1
    cols = build_columns(s, {0: ()}, ORACLE, FixedHorizonConfig(), deadlines=True)
    assert len(cols) == 0 and cols.capped == frozenset()


def test_rtv_trips_keep_the_run_deadlines_and_name_what_no_vehicle_can_serve() -> None:
    s = _rider_first_state(30.0)
    plans = {0: s.vehicles[0].plan}
    own = build_batch(s, plans, ORACLE, RTVParams())  # rtv's own Δ = 600 s: picking 2 first is allowed
    assert own.table.plans == ((P(2), D(3)),) and own.unservable == ()
    batch = build_batch(s, plans, ORACLE, RTVParams(), ServiceLimits(300.0, 600.0))
    assert batch.table.plans == ((D(3), P(2)),) and batch.unservable == ()
    # Request 2 by 15 s: no trip, and no cap cut one, so the policy rejects it.
    late = state(LINE, [veh(0, 5)], [pick_waiting(2, 3, deadline=15.0)])
    assert build_batch(late, {0: ()}, ORACLE, RTVParams(), ServiceLimits(15.0)).unservable == (2,)
    # Its own Ω relaxes the same request instead (it is served however long it waits).
    assert build_batch(late, {0: ()}, ORACLE, RTVParams()).unservable == ()


# ---------------------------------------------------------------------------------------- random runs
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("capacity", [1, 3])
def test_random_runs_keep_the_deadlines(method: str, seed: int, capacity: int) -> None:
    scenario = grid_scenario(seed, end_s=600.0, vehicles=3, capacity=capacity, rate_per_min=10.0)
    res = run(scenario, method, max_wait_s=120.0, max_delay_s=300.0)
    tab = passenger_table(res)
    picked = tab[tab["pickup_s"].notna()]
    assert (picked["pickup_s"] <= picked["pickup_deadline_s"] + 1e-6).all()
    rejected = tab[tab["status"] == "rejected"]
    assert len(rejected) > 0  # the fleet is overloaded: the method had to reject
    assert set(rejected["reason"]) == {"method"}  # planned pickups are made: none merely expires
    assert (rejected["rejected_s"] <= rejected["pickup_deadline_s"]).all()
    counts = tab["status"].value_counts().to_dict()
    assert sum(counts.values()) == len(tab) == int((scenario.requests.time <= res.end_time).sum())
    if capacity == 1:  # no sharing: a rider goes straight to its destination, in time since wait <= delay
        assert not tab["late_dropoff"].any()


# ---------------------------------------------------------------------------------------- without limits
#: SHA-1 (12 digits) of ``passenger, vehicle, pickup_s, dropoff_s`` of grid scenario 2 without limits: the
#: passengers of the code before the service guarantees (computed with that code).
TODAY = {"rtv": "fc9e9636e737", "fh-milp": "7509ebe3f48f"}


@pytest.mark.parametrize("method", METHODS)
def test_without_limits_the_passengers_are_todays(method: str) -> None:
    tab = passenger_table(run(grid_scenario(2, vehicles=3, capacity=3, rate_per_min=10.0), method))
    text = tab[["passenger", "vehicle", "pickup_s", "dropoff_s"]].round(6).to_csv(index=False)
    assert hashlib.sha1(text.encode()).hexdigest()[:12] == TODAY[method]
    assert "reason" not in tab.columns and set(tab["status"]) <= {"delivered", "onboard", "waiting"}

