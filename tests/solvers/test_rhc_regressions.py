"""Behaviour found while comparing RHC with GH on the shipped instances (docs/formulation.md).

Under the literal reading of A21 only a vehicle's *own* first target leaves its future set
``T_{k,j}``. A waiting passenger held in vehicle ``q``'s future set is therefore counted twice when
another vehicle ``j`` takes it as its first target: once in ``r_{j,·}`` and once in every ``F_{q,·}``.
Each count is worth about ``μ_w T`` (``T`` is large), so this "steal" wins whatever the distance.
``exclusive_future`` (off by default) charges the stealing pair what the pickup earns its holder.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from rsopt.core.errors import InputError
from rsopt.core.model import Fleet, Requests, StateView, StopKind
from rsopt.core.network import node_point
from rsopt.core.records import StopRule
from rsopt.engines.builtin import simulate
from rsopt.solvers.registry import load_solvers
from rsopt.solvers.rhc import RHCParams, RHCPolicy
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.context import make_context
from rsopt.solvers.rhc.routes import held_pickup_charges
from rsopt.solvers.rhc.values import discount
from tests.support.rhc_oracles import OBJ, PAR, BruteForce, D, P, line, pair, riding, solve, state, veh, waiting
from tests.support.rhc_states import case_setup, cases


def _steal_state() -> StateView:
    """Vehicle 0 at node 2 carries passenger 1 to node 0; passenger 2 waits at node 3; vehicle 1 is at 20."""
    return state(line(21), [veh(0, 2, onboard=(1,)), veh(1, 20)], [waiting(2, 3)], [riding(1, 0, 0)])


def test_literal_reading_lets_the_far_vehicle_take_the_held_passenger() -> None:
    """Literal A21: pick 2 is in T_0; vehicle 1, 17 m away, takes it and vehicle 0 drops first.

    (drop 1, pick 2 by vehicle 1) = (4.90 + 4.75) + 4.15 = 13.80 beats (pick 2, IDLE) = 4.95 + 4.80
    = 9.75: passenger 2 is counted in F_{0, drop 1} and in r_{1, pick 2}.
    """
    sp, info = build_subproblem(_steal_state(), PAR, OBJ)
    assert info.active == {0: (D(1), P(2)), 1: (P(2),)}
    assert info.future == {0: (D(1), P(2)), 1: ()}
    k = pair(sp, 1, P(2))
    assert sp.r[k] == pytest.approx(4.15) and sp.F[k] == pytest.approx(0.0)
    value, stops = solve(sp)
    assert value == pytest.approx(13.80) and stops == [D(1), P(2)]


def test_exclusive_future_charges_the_holder_reward_and_the_near_vehicle_picks() -> None:
    """exclusive_future: vehicle 1's pair is charged rew(pick 2) at vehicle 0's direct arrival
    (t = 1: 0.05·99 = 4.95), so it nets 4.15 − 4.95 = −0.80 and (pick 2, IDLE) = 9.75 wins."""
    par = PAR.replace(exclusive_future=True)
    st = _steal_state()
    holder, charge = held_pickup_charges(make_context(st, par, OBJ), {0: ((0, 0), (1, 0)), 1: ()})
    assert holder.tolist() == [0] and charge.tolist() == pytest.approx([4.95])
    sp, _ = build_subproblem(st, par, OBJ)
    assert sp.F[pair(sp, 1, P(2))] == pytest.approx(-4.95)
    # The holder's own pairs are not charged.
    assert sp.F[pair(sp, 0, P(2))] == pytest.approx(4.80) and sp.F[pair(sp, 0, D(1))] == pytest.approx(4.75)
    value, stops = solve(sp)
    assert value == pytest.approx(9.75) and stops == [P(2), None]
    for name, factory in sorted(load_solvers().items()):
        sol = factory().solve(sp, lexmin=True)
        assert sol.value == pytest.approx(9.75), name
        assert sol.choice.tolist() == [pair(sp, 0, P(2)), -1], name


def test_exclusive_future_leaves_unheld_and_own_pickups_alone() -> None:
    """Oracle O3 (the passenger is in the near vehicle's T): the same values with the option on."""
    st = state(line(7), [veh(0, 0), veh(1, 6)], [waiting(0, 2)])
    plain, _ = build_subproblem(st, PAR, OBJ)
    excl, _ = build_subproblem(st, PAR.replace(exclusive_future=True), OBJ)
    assert excl.r.tolist() == pytest.approx(plain.r.tolist())
    # Vehicle 1's pick of the passenger held by vehicle 0 is charged 0.05·98 = 4.90.
    assert excl.F[pair(excl, 1, P(0))] == pytest.approx(plain.F[pair(plain, 1, P(0))] - 4.90)
    assert excl.F[pair(excl, 0, P(0))] == pytest.approx(plain.F[pair(plain, 0, P(0))])
    assert solve(excl)[1] == [P(0), None]


def test_exclusive_future_is_off_by_default_and_validated() -> None:
    """The literal reading stays the default; the flag must be a bool."""
    assert RHCParams().exclusive_future is False
    with pytest.raises(InputError, match="exclusive_future"):
        RHCParams(exclusive_future=1)  # type: ignore[arg-type]


def test_exclusive_future_run_keeps_the_simulation_invariants() -> None:
    """A whole run with the option on, every invariant checked at every event."""
    net = line(15)
    rng = np.random.default_rng(3)
    n = 12
    times = np.sort(rng.uniform(0.0, 30.0, n))
    orig = tuple(node_point(int(a)) for a in rng.integers(0, 15, n))
    dest = tuple(node_point(int((o.node + d) % 15)) for o, d in zip(orig, rng.integers(2, 12, n), strict=True))
    fleet = Fleet(np.array([2, 2]), np.array([1.0, 1.0]), (node_point(0), node_point(14)))
    pol = RHCPolicy(PAR.replace(exclusive_future=True, lexmin=False), solver=BruteForce())
    res = simulate(net, fleet, Requests(times, orig, dest), pol, OBJ, stop=StopRule(deliveries=n), check=True)
    assert str(res.end_reason) == f"{n} measured deliveries"


@settings(max_examples=40, deadline=None)
@given(case=cases)
def test_exclusive_future_changes_only_the_held_pickups_of_other_vehicles(case: dict) -> None:
    """On random states: r, τ̂, S and T are unchanged; F drops by the holder's charge exactly for the
    pickups held by another vehicle; every registered solver still finds the same optimum."""
    state, params, obj = case_setup(case)
    plain, info = build_subproblem(state, params, obj)
    excl, info_x = build_subproblem(state, params.replace(exclusive_future=True), obj)
    assert info_x.active == info.active and info_x.future == info.future
    assert excl.r.tolist() == plain.r.tolist() and excl.tau.tolist() == plain.tau.tolist()
    holder = {g.passenger: j for j, s in info.future.items() for g in s if g.kind is StopKind.PICK}
    ctx = info.context
    for c in range(len(excl.F)):
        j = int(excl.vehicles[excl.pair_vehicle[c]])
        i = int(excl.pair_passenger[c])
        if excl.pair_kind[c] == int(StopKind.PICK) and holder.get(i, j) != j:
            q = holder[i]
            tau = state.time + state.network.distance(state.vehicles[q].position, state.waiting[i].origin) / \
                state.vehicles[q].speed
            lam = discount(tau - state.time, ctx.lam_length)
            charge = lam * obj.mu_w * (obj.horizon_T - (tau - state.waiting[i].request_time))
            assert excl.F[c] == pytest.approx(plain.F[c] - charge, rel=1e-12, abs=1e-12)
        else:
            assert excl.F[c] == plain.F[c]
    values = {name: factory().solve(excl, lexmin=True) for name, factory in sorted(load_solvers().items())}
    ref = BruteForce().solve(excl, lexmin=True)
    for name, sol in values.items():
        assert sol.value == pytest.approx(ref.value, rel=1e-9, abs=1e-9), name
        assert sol.choice.tolist() == ref.choice.tolist(), name
