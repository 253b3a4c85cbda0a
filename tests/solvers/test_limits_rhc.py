"""rhc and rhc-paper under service guarantees (maximum wait, maximum delay, rejection).

Hand-made cases with a known answer (a request no vehicle can reach in time is rejected by the method at
once; a pickup that would make a rider's drop-off late is not chosen), hypothesis checks that the
restricted subproblem is the same in both builds and that every solver finds the same optimum of it (on
states with deadlines and on random subproblems cut by deadlines), and small runs under limits with the
engine's invariant checks (no late pickup, conservation); limits that never bind change no decision.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rsopt.core.metrics import passenger_table
from rsopt.core.model import (
    NO_LIMITS,
    Fleet,
    Objective,
    PassengerView,
    Requests,
    RunSetup,
    ServiceLimits,
    StateView,
    Stop,
    VehicleView,
)
from rsopt.core.network import grid_network, node_point
from rsopt.core.records import RunResult, StopRule
from rsopt.engines.conformance import Scenario, conformance_grid, grid_scenario, run_scenario
from rsopt.engines.ledger import BY_METHOD
from rsopt.solvers.random_subproblems import fleet_subproblem
from rsopt.solvers.rhc import CHOSEN, PAPER, make_rhc, make_rhc_enum, make_rhc_milp, make_rhc_paper
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.context import DEADLINE_TOL_S, PICK
from tests.support.rhc_states import rhc_state
from tests.support.solvers import assert_same_optimum, fast_build_equals_reference

LIMITS = ServiceLimits(300.0, 600.0)


def _run(scenario: Scenario, policy: object, limits: ServiceLimits) -> RunResult:
    return run_scenario(scenario, policy, "builtin", check=True, limits=limits)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------ hand-made cases
def _far_and_near() -> Scenario:
    """One vehicle at junction 0 (10 m/s); passenger 0 asks at 5 s at the far corner (900 m, 90 s away),
    passenger 1 at 10 s 100 m away."""
    net = conformance_grid()
    fleet = Fleet(np.array([2]), np.array([10.0]), (node_point(0),))
    requests = Requests(np.array([5.0, 10.0]), (node_point(15), net.edge_point(net.edge_index("0to1"), 100.0)),
                        (node_point(3), node_point(12)), source="hand-made")
    return Scenario("far-and-near", net, fleet, requests, StopRule(end_time=400.0))


@pytest.mark.parametrize("make", [make_rhc, make_rhc_paper], ids=["rhc", "rhc-paper"])
def test_a_request_no_vehicle_can_reach_in_time_is_rejected_by_the_method(make: object) -> None:
    """90 s away with a 60 s maximum wait: rejected at its request (reason "method"); the other is served."""
    res = _run(_far_and_near(), make(), ServiceLimits(60.0, 600.0))  # type: ignore[operator]
    assert res.service is not None
    svc = res.service.set_index("passenger")
    assert svc.at[0, "reason"] == BY_METHOD and svc.at[0, "rejected_s"] == 5.0
    assert svc.at[1, "reason"] == ""
    assert res.service_counts["delivered"] == 1 and res.service_counts["late_pickups"] == 0
    # Without the limit the far passenger is served: the rejection is the limit's doing.
    free = passenger_table(_run(_far_and_near(), make(), NO_LIMITS))  # type: ignore[operator]
    assert (free["status"] == "delivered").all()


def _rider_and_pickup(dropoff_deadline: float) -> StateView:
    """At 100 s a vehicle at junction 0 carries rider 0 to junction 12 (450 m, 45 s straight); passenger 1
    waits 50 m ahead on edge 0to1, from where junction 12 is 700 m away (75 s after now in all)."""
    net = conformance_grid()
    rider = PassengerView(0, 50.0, node_point(5), node_point(12), 0, 90.0, math.inf, dropoff_deadline)
    waiting = PassengerView(1, 95.0, net.edge_point(net.edge_index("0to1"), 50.0), None, pickup_deadline=395.0)
    vehicle = VehicleView(0, node_point(0), 1, 2, 10.0, (0,), ())
    return StateView(100.0, net, {0: vehicle}, {1: waiting}, {0: rider})


@pytest.mark.parametrize("make", [make_rhc, make_rhc_enum, make_rhc_milp, make_rhc_paper],
                         ids=["rhc", "rhc-enum", "rhc-milp", "rhc-paper"])
def test_a_pickup_that_makes_a_rider_late_is_not_chosen(make: object) -> None:
    """Rider 0 must be off by 150 s: picking passenger 1 first (drop at 175 s) is not admissible, so the
    vehicle drops rider 0 first; with no deadline it picks passenger 1 first (the nearer target)."""
    fleet = Fleet(np.array([2]), np.array([10.0]), (node_point(0),))
    for limits, deadline, first in ((LIMITS, 150.0, Stop.drop(0)), (NO_LIMITS, math.inf, Stop.pick(1))):
        policy = make()  # type: ignore[operator]
        policy.start(RunSetup(conformance_grid(), fleet, Objective(), False, 1, limits))
        decision = policy.decide(_rider_and_pickup(deadline), [])
        assert decision.controls == {0: (first,)} and tuple(decision.reject) == ()


def test_a_target_out_of_time_is_no_candidate_but_the_passenger_stays_for_another_vehicle() -> None:
    """Passenger 0 at junction 3 may wait 40 s: vehicle 0 (450 m, 45 s away) has no pair for it, vehicle 1
    (150 m) has; no rejection, since vehicle 1 is in time."""
    net = conformance_grid()
    vehicles = {0: VehicleView(0, node_point(0), 0, 2, 10.0, (), ()),
                1: VehicleView(1, node_point(7), 0, 2, 10.0, (), ())}
    state = StateView(100.0, net, vehicles, {0: PassengerView(0, 100.0, node_point(3), None, pickup_deadline=140.0)},
                      {})
    for reference in (False, True):
        sp, info = build_subproblem(state, CHOSEN, Objective(), reference=reference, deadlines=True)
        assert [(int(v), int(k)) for v, k in zip(sp.pair_vehicle, sp.pair_kind, strict=True)] == [(1, PICK)]
        assert info.context.rejected == () and math.isinf(info.context.d_vw[0, 0])
    sp, _ = build_subproblem(state, CHOSEN, Objective())  # without deadlines both vehicles may go
    assert sorted(int(v) for v in sp.pair_vehicle) == [0, 1]


# ------------------------------------------------------------------------------------ hypothesis: builds and solvers
def _with_deadlines(state: StateView, rng: np.random.Generator) -> StateView:
    """``state`` with random deadlines: pickups 0-12 s from now, drop-offs 0-16 s (a trip takes 0-14 s)."""
    t = state.time
    waiting = {i: dataclasses.replace(p, pickup_deadline=t + float(rng.integers(0, 13)))
               for i, p in state.waiting.items()}
    onboard = {i: dataclasses.replace(p, dropoff_deadline=t + float(rng.integers(0, 17)))
               for i, p in state.onboard.items()}
    return StateView(t, state.network, state.vehicles, waiting, onboard)




@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), n_veh=st.integers(1, 4), n_wait=st.integers(0, 7),
       preset=st.sampled_from(["chosen", "paper"]))
def test_deadlines_give_one_subproblem_in_both_builds_and_every_solver_the_same_optimum(
        seed: int, n_veh: int, n_wait: int, preset: str) -> None:
    """On random states with deadlines: the fast build equals the reference bit for bit; every pickup pair
    and every pickup of a simulated route is in time; the rejected cannot be reached in time; the three
    solvers agree."""
    rng = np.random.default_rng(seed)
    net = grid_network(3, 4, 1.0)
    state = _with_deadlines(rhc_state(rng, net, n_veh, n_wait, plans=True), rng)
    params = dataclasses.replace(CHOSEN if preset == "chosen" else PAPER, D_m=10.0)
    obj = Objective(omega=0.5, w_max=10.0, y_max=10.0, horizon_T=100.0)
    sp_f, info_f = fast_build_equals_reference(state, params, obj, deadlines=True)
    ctx = info_f.context
    for i in ctx.rejected:  # nobody with a free seat reaches it in time (full vehicles: after a drop-off)
        p = state.waiting[i]
        for v in state.vehicles.values():
            if v.load < v.capacity and not v.leaving:
                assert state.time + net.distance(v.position, p.origin) / v.speed > p.pickup_deadline
    deadline = {i: p.pickup_deadline for i, p in state.waiting.items()}
    picks = sp_f.pair_kind == PICK
    for i, tau in zip(sp_f.pair_passenger[picks].tolist(), sp_f.tau[picks].tolist(), strict=True):
        assert tau <= deadline[i] + DEADLINE_TOL_S
    for steps in info_f.routes.values():
        for s in steps:
            if s.stop.kind == PICK:
                assert s.tau <= deadline[s.stop.passenger] + DEADLINE_TOL_S
    if sp_f.joint_choices <= 20_000:
        assert_same_optimum(sp_f)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), n_veh=st.integers(1, 5), mode=st.sampled_from(["r1", "r2"]),
       loaded_never_idle=st.booleans())
def test_solvers_agree_on_random_subproblems_cut_by_deadlines(seed: int, n_veh: int, mode: str,
                                                              loaded_never_idle: bool) -> None:
    sp = fleet_subproblem(np.random.default_rng(seed), n_veh, reward_mode=mode, max_options=4,
                          loaded_never_idle=loaded_never_idle, deadlines=True)
    assert_same_optimum(sp)


def test_deadlines_cut_pickup_options_of_random_subproblems() -> None:
    """The deadline draws do cut pickups (so the cross-check above sees sparser subproblems)."""
    picks = [int((fleet_subproblem(np.random.default_rng(s), 10, deadlines=d).pair_kind == PICK).sum())
             for s in range(5) for d in (False, True)]
    assert sum(picks[1::2]) < sum(picks[0::2])


# ------------------------------------------------------------------------------------ runs under limits
@pytest.mark.parametrize("make", [make_rhc, make_rhc_paper], ids=["rhc", "rhc-paper"])
def test_a_run_under_limits_picks_everyone_in_time_and_conserves_passengers(make: object) -> None:
    """A busy grid run (3 vehicles, 8 requests/min, 3 min wait): the engine's checks pass at every event (no
    pickup after its deadline, conservation); the method rejects what it cannot serve, and rejects far more
    than merely expire. (Drop-offs can be late: a rider's destination is unknown until its pickup, and two
    riders' deadlines can conflict; the hand-made case above checks the rule that keeps them in time.)"""
    scenario = grid_scenario(3, end_s=900.0, vehicles=3, rate_per_min=8.0)
    res = _run(scenario, make(), ServiceLimits(180.0, 300.0))  # type: ignore[operator]
    c = res.service_counts
    assert c["late_pickups"] == 0
    assert c["requested"] == c["delivered"] + c["rejected"] + c["onboard_at_end"] + c["waiting_at_end"]
    assert c["rejected_by_method"] > 0 and c["rejected_by_method"] >= 5 * c["rejected_at_deadline"]


def test_limits_that_never_bind_change_no_decision() -> None:
    """With limits far beyond the run (active, never binding) rhc serves everyone as without limits."""
    scenario = grid_scenario(2, end_s=600.0, vehicles=4, rate_per_min=6.0)
    free = passenger_table(_run(scenario, make_rhc(), NO_LIMITS))
    loose = passenger_table(_run(scenario, make_rhc(), ServiceLimits(1e7, 1e7)))
    cols = ["passenger", "status", "vehicle", "pickup_s", "dropoff_s"]
    assert loose[cols].equals(free[cols])
