"""rhc's promised drop-off (``promise_factor``): a target that would break a rider's promise is not admissible.

A rider picked up at ``ρ_i`` is promised its drop-off by ``ρ_i + promise_factor·τ_i``, ``τ_i`` its direct trip
on the controller's network (docs/formulation.md, "Promised drop-offs"). The rule is the one the drop-off
deadlines of the service guarantees use, so the fast build, the reference build and the three solvers
must agree on it as they do there.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rsopt.core.errors import InputError
from rsopt.core.metrics import passenger_table
from rsopt.core.model import NO_LIMITS, Fleet, Objective, PassengerView, RunSetup, StateView, Stop, VehicleView
from rsopt.core.network import grid_network, node_point
from rsopt.engines.conformance import conformance_grid, grid_scenario, run_scenario
from rsopt.solvers.rhc import CHOSEN, PAPER, RHCParams, RHCPolicy
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.context import DEADLINE_TOL_S, PICK
from tests.support.rhc_states import rhc_state
from tests.support.solvers import assert_same_optimum, fast_build_equals_reference


def _rider_and_pickup() -> StateView:
    """At 100 s a vehicle at junction 0 (10 m/s) carries rider 0, picked up at 90 s at junction 5, to junction
    12 (45 s straight from here); passenger 1 waits 50 m ahead on edge 0to1, from where junction 12 is 70 s
    away: picking it first drops rider 0 at 175 s."""
    net = conformance_grid()
    rider = PassengerView(0, 50.0, node_point(5), node_point(12), 0, 90.0)
    waiting = PassengerView(1, 95.0, net.edge_point(net.edge_index("0to1"), 50.0), None)
    return StateView(100.0, net, {0: VehicleView(0, node_point(0), 1, 2, 10.0, (0,), ())}, {1: waiting}, {0: rider})


@pytest.mark.parametrize("solver", ["fast", "enum", "milp"])
def test_a_pickup_that_breaks_a_riders_promise_is_not_chosen(solver: str) -> None:
    """Promised by 160 s (between the straight drop at 145 s and 175 s after the pickup), the vehicle drops
    rider 0 first; without a promise, or with one that 175 s keeps, it picks passenger 1 first."""
    state = _rider_and_pickup()
    direct = state.network.distance(node_point(5), node_point(12)) / 10.0
    tight = (160.0 - 90.0) / direct
    loose = (180.0 - 90.0) / direct
    assert 1.0 <= tight < loose
    fleet = Fleet(np.array([2]), np.array([10.0]), (node_point(0),))
    for factor, first in ((None, Stop.pick(1)), (loose, Stop.pick(1)), (tight, Stop.drop(0))):
        policy = RHCPolicy(CHOSEN.replace(promise_factor=factor, lexmin=True), solver)
        policy.start(RunSetup(state.network, fleet, Objective(), False, 1, NO_LIMITS))
        assert policy.decide(state, []).controls == {0: (first,)}, factor


def test_a_rider_past_its_promise_is_dropped_before_any_new_pickup() -> None:
    """Promised by 140 s, rider 0 cannot make it even straight (145 s): it still binds, so the vehicle drops it
    first; a broken promise does not free the vehicle to take passenger 1 (as a lost deadline would)."""
    state = _rider_and_pickup()
    direct = state.network.distance(node_point(5), node_point(12)) / 10.0
    factor = (140.0 - 90.0) / direct
    assert factor >= 1.0
    sp, info = build_subproblem(state, CHOSEN.replace(promise_factor=factor), Objective())
    assert math.isinf(info.context.d_vw[0, 0]) and not (sp.pair_kind == PICK).any()




@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), n_veh=st.integers(1, 4), n_wait=st.integers(0, 7),
       preset=st.sampled_from(["chosen", "paper"]), factor=st.sampled_from([1.0, 1.5, 3.0]))
def test_promises_give_one_subproblem_in_both_builds_and_every_solver_the_same_optimum(
        seed: int, n_veh: int, n_wait: int, preset: str, factor: float) -> None:
    """On random states: the fast build equals the reference bit for bit; no pickup pair breaks a rider's
    promise (a rider past it allows no pickup at all); the three solvers agree."""
    rng = np.random.default_rng(seed)
    net = grid_network(3, 4, 1.0)
    state = rhc_state(rng, net, n_veh, n_wait, plans=True)
    params = dataclasses.replace(CHOSEN if preset == "chosen" else PAPER, D_m=10.0, promise_factor=factor)
    obj = Objective(omega=0.5, w_max=10.0, y_max=10.0, horizon_T=100.0)
    sp_f, _ = fast_build_equals_reference(state, params, obj)
    t = state.time
    for j, kind, i in zip(sp_f.pair_vehicle.tolist(), sp_f.pair_kind.tolist(), sp_f.pair_passenger.tolist(),
                          strict=True):
        if kind != PICK:
            continue
        v, origin = state.vehicles[j], state.waiting[i].origin
        at_origin = t + net.distance(v.position, origin) / v.speed
        for r in v.onboard:
            p = state.onboard[r]
            promise = p.pickup_time + factor * net.distance(p.origin, p.destination) / v.speed
            # every rider binds, even one whose promise is out of reach already: then no pickup passes
            assert at_origin + net.distance(origin, p.destination) / v.speed <= promise + DEADLINE_TOL_S
    if sp_f.joint_choices <= 20_000:
        assert_same_optimum(sp_f)


def test_a_promise_that_never_binds_changes_no_decision() -> None:
    """promise_factor = 100 on a small grid: every promise is far beyond any ride, so the run is the default's."""
    scenario = grid_scenario(2, end_s=600.0, vehicles=4, rate_per_min=6.0)
    runs = [passenger_table(run_scenario(scenario, RHCPolicy(CHOSEN.replace(promise_factor=f)), "builtin", check=True))
            for f in (None, 100.0)]
    cols = ["passenger", "status", "vehicle", "pickup_s", "dropoff_s"]
    assert runs[1][cols].equals(runs[0][cols])


def test_a_tight_promise_shortens_the_longest_ride_of_a_busy_run() -> None:
    """On a busy grid (3 vehicles, 8 requests/min) a promise of 1.5 trips keeps the worst ride over the direct
    trip below the default's, every invariant holding (``check``)."""
    scenario = grid_scenario(3, end_s=900.0, vehicles=3, rate_per_min=8.0)
    worst = []
    for factor in (None, 1.5):
        table = passenger_table(run_scenario(scenario, RHCPolicy(CHOSEN.replace(promise_factor=factor)), "builtin",
                                             check=True))
        done = table[table["status"] == "delivered"]
        direct = np.array([scenario.network.distance(o, d) for o, d in zip(
            [scenario.requests.origin[i] for i in done["passenger"]],
            [scenario.requests.destination[i] for i in done["passenger"]], strict=True)]) / 10.0
        worst.append(float(((done["dropoff_s"] - done["pickup_s"]).to_numpy() / direct).max()))
    assert worst[1] < worst[0]


@pytest.mark.parametrize("bad", [0.5, 0.0, -1.0, math.inf, math.nan, 1e9])
def test_a_promise_outside_its_range_is_refused_in_one_line(bad: float) -> None:
    with pytest.raises(InputError, match="RHC promise_factor"):
        RHCParams(promise_factor=bad)
