"""Service guarantees in GH and nearest: hand-checked insertions and rejections, seeded runs, runs without limits."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from rsopt.baselines.gh import GreedyInsertionPolicy, best_pick_insertion, make_gh, make_gh_paper
from rsopt.baselines.insertion import insertion_deadlines, insertion_deltas, stop_table
from rsopt.baselines.nearest import NearestPolicy
from rsopt.core.metrics import passenger_table
from rsopt.core.model import (
    Event,
    EventKind,
    Fleet,
    Objective,
    PassengerView,
    Policy,
    RunSetup,
    ServiceLimits,
    StateView,
    Stop,
    VehicleView,
)
from rsopt.core.network import RoadNetwork, node_point
from rsopt.core.records import RunResult
from rsopt.engines.builtin import Simulator
from rsopt.engines.conformance import Scenario, grid_scenario, two_vehicles
from tests.support.networks import line_graph

OBJ = Objective(omega=0.95, w_max=10.0, y_max=10.0, horizon_T=100.0)
P, D = Stop.pick, Stop.drop
LIMITS = ServiceLimits(300.0, 600.0)


def _line_state(rider_deadline: float, pick_deadline: float) -> tuple[RoadNetwork, StateView]:
    """Line 0..5 (1 m, v = 1): vehicle at 2 carrying rider 1 to node 4; request 2 at node 0, made at 0 s.

    Picking 2 first reaches 0 at 2 s and drops 1 at 6 s; dropping 1 first drops it at 2 s and picks 2 at 6 s.
    At ω = 0.95 picking first is cheaper (tests/baselines/test_gh.py, test_vehicle_with_passenger_on_board).
    """
    net = line_graph(6)
    v = VehicleView(0, node_point(2), 1, 4, 1.0, (1,), (D(1),))
    new = PassengerView(2, 0.0, node_point(0), None, pickup_deadline=pick_deadline)
    rider = PassengerView(1, 0.0, node_point(0), node_point(4), 0, 0.0, dropoff_deadline=rider_deadline)
    return net, StateView(0.0, net, {0: v}, {2: new}, {1: rider})


def _gh(net: RoadNetwork, limits: ServiceLimits) -> GreedyInsertionPolicy:
    pol = GreedyInsertionPolicy()
    pol.start(RunSetup(net, Fleet(np.array([4]), np.array([1.0]), (node_point(2),)), OBJ, limits=limits))
    return pol


def test_insertion_that_makes_a_rider_late_is_not_taken() -> None:
    net, s = _line_state(rider_deadline=5.0, pick_deadline=10.0)
    table = stop_table(s, 0, (D(1), P(2)), OBJ)
    _, free = insertion_deltas(table, [0], 1)
    _, timed = insertion_deltas(table, [0], 1, deadline=insertion_deadlines(s, table, [0]))
    assert free[0] < free[1] and np.isfinite(free).all()  # without limits: pick 2 first
    assert math.isinf(timed[0]) and timed[1] == free[1]  # with them: rider 1 would arrive at 6 s > 5 s
    d = _gh(net, LIMITS).decide(s, [Event(0.0, EventKind.REQUEST, passenger=2)])
    assert d is not None and d.controls == {0: (D(1), P(2))} and tuple(d.reject) == ()
    d = _gh(net, ServiceLimits()).decide(s, [Event(0.0, EventKind.REQUEST, passenger=2)])
    assert d is not None and d.controls == {0: (P(2), D(1))}


def test_request_no_insertion_serves_in_time_is_rejected_at_once() -> None:
    net, s = _line_state(rider_deadline=5.0, pick_deadline=5.0)  # picked at 2 s makes 1 late, at 6 s is late
    choice, _ = best_pick_insertion(s, {0: (D(1),)}, 2, OBJ, deadlines=True)
    assert choice is None
    pol = _gh(net, LIMITS)
    d = pol.decide(s, [Event(0.0, EventKind.REQUEST, passenger=2)])
    assert d is not None and tuple(d.reject) == (2,) and d.controls == {} and pol.queue == ()


def test_known_destination_is_planned_with_its_drop_in_time() -> None:
    """Destination known: the drop comes with the pick, after the drop of 1 when 1 would be late otherwise."""
    net = line_graph(6)
    v = VehicleView(0, node_point(2), 1, 4, 1.0, (1,), (D(1),))
    new = PassengerView(2, 0.0, node_point(0), node_point(1), pickup_deadline=10.0, dropoff_deadline=20.0)
    rider = PassengerView(1, 0.0, node_point(0), node_point(4), 0, 0.0, dropoff_deadline=5.0)
    s = StateView(0.0, net, {0: v}, {2: new}, {1: rider})
    d = _gh(net, LIMITS).decide(s, [Event(0.0, EventKind.REQUEST, passenger=2)])
    assert d is not None and d.controls == {0: (D(1), P(2), D(2))}


def _nearest(net: RoadNetwork, limits: ServiceLimits) -> NearestPolicy:
    pol = NearestPolicy()
    fleet = Fleet(np.array([1, 1]), np.array([1.0, 1.0]), (node_point(0), node_point(5)))
    pol.start(RunSetup(net, fleet, OBJ, limits=limits))
    return pol


def test_nearest_takes_only_a_vehicle_in_time_and_rejects_the_unreachable() -> None:
    """Line 0..9: idle vehicle 0 at node 0; vehicle 1 at node 5, on its way to pick 3 at node 6 (1 s away).

    Request 2 at node 9 (deadline 5 s): vehicle 0 is 9 s away; vehicle 1 is free at 1 s and 3 s further, so
    2 waits for it. Request 4 at node 8 (deadline 2 s): no vehicle before 3 s, so it is rejected.
    """
    net = line_graph(10)
    vs = {0: VehicleView(0, node_point(0), 0, 1, 1.0, (), ()), 1: VehicleView(1, node_point(5), 0, 1, 1.0, (), (P(3),))}
    wait = {3: PassengerView(3, 0.0, node_point(6), None, pickup_deadline=50.0),
            2: PassengerView(2, 0.0, node_point(9), None, pickup_deadline=5.0),
            4: PassengerView(4, 0.0, node_point(8), None, pickup_deadline=2.0)}
    s = StateView(0.0, net, vs, dict(sorted(wait.items())), {})
    batch = [Event(0.0, EventKind.REQUEST, passenger=i) for i in (2, 4)]
    d = _nearest(net, LIMITS).decide(s, batch)
    assert d is not None and tuple(d.reject) == (4,) and d.controls == {}
    d = _nearest(net, ServiceLimits()).decide(s, batch)  # without limits: vehicle 0 goes to the first in line
    assert d is not None and tuple(d.reject) == () and d.controls == {0: (P(2),)}


def _run(scenario: Scenario, policy: Policy, limits: ServiceLimits, *, dest_known: bool = False) -> RunResult:
    return Simulator(scenario.network, scenario.fleet, scenario.requests, policy, Objective(), stop=scenario.stop,
                     seed=1, check=True, dest_known_at_request=dest_known, limits=limits).run()


@pytest.mark.parametrize("make", [make_gh, NearestPolicy], ids=["gh", "nearest"])
def test_request_no_vehicle_reaches_is_rejected_by_the_method_at_its_request(make: type) -> None:
    """Two vehicles ~700 m (70 s) from passenger 0's origin, 30 s to wait: rejected when it asks, at 5 s."""
    sc = two_vehicles()
    t = passenger_table(_run(sc, make(), ServiceLimits(30.0, 600.0)))
    row = t.set_index("passenger").loc[0]
    assert row.status == "rejected" and row.reason == "method" and row.rejected_s == row.request_s
    served = t[t.status == "delivered"]
    assert (served.pickup_s <= served.pickup_deadline_s + 1e-6).all()


@pytest.mark.parametrize("dest_known", [False, True])
@pytest.mark.parametrize("make", [make_gh, make_gh_paper], ids=["gh", "gh-paper"])
def test_gh_under_limits_on_random_grids(make: type, dest_known: bool) -> None:
    """Seeded grids: no pickup late, every rejection by GH at the request, everyone accounted for; with known
    destinations no drop-off late (free travel: the planned schedule is the one driven)."""
    late_drops = 0
    for seed in range(1, 7):
        sc = grid_scenario(seed, end_s=600.0, vehicles=3, capacity=3, rate_per_min=4.0)
        limits = ServiceLimits(float(120 + 30 * seed), float(150 + 40 * seed))
        t = passenger_table(_run(sc, make(), limits, dest_known=dest_known))
        assert len(t) == len(sc.requests)
        assert set(t.status) <= {"delivered", "rejected", "onboard", "waiting"}
        picked = t[t.pickup_s.notna()]
        assert (picked.pickup_s <= picked.pickup_deadline_s + 1e-6).all()
        rej = t[t.status == "rejected"]
        assert (rej.reason == "method").all() and (rej.rejected_s == rej.request_s).all()
        assert rej.pickup_s.isna().all()
        late_drops += int(t.late_dropoff.sum())
        assert len(rej) and (t.status == "delivered").any()  # the limits bind and some are served
    if dest_known:
        assert late_drops == 0


def test_nearest_under_limits_on_random_grids() -> None:
    """Seeded grids: nearest rejects what it cannot reach (here none merely expires), no drop-off late."""
    for seed in range(1, 5):
        sc = grid_scenario(seed, end_s=600.0, vehicles=4, capacity=2, rate_per_min=3.0)
        t = passenger_table(_run(sc, NearestPolicy(), ServiceLimits(150.0, 400.0)))
        rej = t[t.status == "rejected"]
        assert len(rej) and (rej.reason == "method").all()
        assert not t.late_dropoff.astype(bool).any()  # one rider, straight home, max wait < max delay


@pytest.mark.parametrize("make", [make_gh, make_gh_paper, NearestPolicy],
                         ids=["gh", "gh-paper", "nearest"])
def test_no_limits_is_todays_run(make: type) -> None:
    """``ServiceLimits()`` given explicitly is the run without any: same passengers, same decision log."""
    sc = grid_scenario(3, end_s=600.0, vehicles=3, capacity=3, rate_per_min=4.0)
    a = _run(sc, make(), ServiceLimits())
    b = Simulator(sc.network, sc.fleet, sc.requests, make(), Objective(), stop=sc.stop, seed=1, check=True).run()
    pd.testing.assert_frame_equal(passenger_table(a), passenger_table(b))
    pd.testing.assert_frame_equal(a.decisions.drop(columns="wall_s"), b.decisions.drop(columns="wall_s"))
    assert "rejected" not in a.decisions.columns
