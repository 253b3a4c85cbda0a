"""Other readings added as RHCParams options (docs/formulation.md), each off in ``rhc-paper``.

- ``ride_charge`` (A31's other reading): a planned pickup's own ride is charged, at the mean direct
  ride of the passengers on board (``D/2`` when nobody is), discounted like the rest of ``F``.
- ``loaded_never_idle``: a vehicle with passengers on board has no IDLE option; it gets one of its
  own drops in ``S_j`` if it has none, so the subproblem stays feasible.

Both only change ``F`` or the IDLE options, so every registered solver must keep the same optimum.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from rsopt.core.errors import InputError
from rsopt.core.model import Objective, StopKind
from rsopt.solvers.registry import load_solvers
from rsopt.solvers.rhc import CHOSEN, PAPER, RHCParams
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.context import make_context, mean_ride_m
from rsopt.solvers.rhc.values import discount
from tests.support.rhc_oracles import OBJ, PAR, BruteForce, D, P, line, pair, riding, solve, state, veh, waiting
from tests.support.rhc_states import case_setup, cases


def test_new_readings_are_off_in_the_literal_preset_and_validated() -> None:
    """``rhc-paper`` keeps the literal readings; the fields are checked at construction."""
    assert PAPER.ride_charge == 0.0 and PAPER.loaded_never_idle is False
    assert CHOSEN.ride_charge == 0.0 and CHOSEN.loaded_never_idle is True  # chosen by the ablation (docs/ablation.md)
    for bad in (-0.5, float("inf"), "1", True):
        with pytest.raises(InputError, match="ride_charge"):
            RHCParams(ride_charge=bad)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="loaded_never_idle"):
        RHCParams(loaded_never_idle=1)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------- ride_charge
def test_ride_charge_o1_with_nobody_on_board() -> None:
    """O1 (vehicle at 0, a at 3): nobody rides, so Ŷ = D/2 / v = 5 s; F = −1·0.05·5 = −0.25, value 4.60."""
    st = state(line(6), [veh(0, 0)], [waiting(0, 3)])
    assert mean_ride_m(st, 10.0) == 5.0
    sp, _ = build_subproblem(st, PAR.replace(ride_charge=1.0), OBJ)
    assert sp.r.tolist() == pytest.approx([4.85]) and sp.F.tolist() == pytest.approx([-0.25])
    sp2, _ = build_subproblem(st, PAR.replace(ride_charge=2.0), OBJ)
    assert sp2.F.tolist() == pytest.approx([-0.5])


def test_ride_charge_o6_charges_every_pickup_once() -> None:
    """O6 at ω = 0.95 (vehicle at 2, 1 on board from node 0 to node 4, a waits at 0): Ŷ = 4 s, so each
    plan loses one charge μ_y·4 = 0.02: drop first 0.49 + (8.93 − 0.02) = 9.40, pick first
    9.31 + (−0.02 + 0.47) = 9.76; pick still wins (9.78 / 9.42 without the charge)."""
    obj = Objective(omega=0.95, w_max=10.0, y_max=10.0, horizon_T=100.0)
    st = state(line(5), [veh(0, 2, onboard=(1,))], [waiting(2, 0)], [riding(1, 4, 0)])
    assert mean_ride_m(st, 10.0) == 4.0
    sp, info = build_subproblem(st, PAR.replace(ride_charge=1.0), obj)
    kd, kp = pair(sp, 0, D(1)), pair(sp, 0, P(2))
    assert sp.r[kd] + sp.F[kd] == pytest.approx(9.40)
    assert sp.r[kp] + sp.F[kp] == pytest.approx(9.76)
    assert solve(sp) == (pytest.approx(9.76), [P(2)])
    # The route step of the future pickup records its reward net of the charge.
    (step,) = info.routes[(0, D(1))]
    assert step.stop == P(2) and step.reward == pytest.approx(8.91)


@settings(max_examples=40, deadline=None)
@given(case=cases)
def test_ride_charge_lowers_f_by_the_discounted_charge_of_every_planned_pickup(case: dict) -> None:
    """On random states: S, T, r, τ̂ and the routes' stops are unchanged; F drops by λ(τ − t)·c_j for the
    pair's own pickup and every pickup of its route; every solver still finds the same optimum."""
    st, params, obj = case_setup(case)
    plain, info = build_subproblem(st, params, obj)
    charged, info_c = build_subproblem(st, params.replace(ride_charge=1.5), obj)
    assert info_c.active == info.active and info_c.future == info.future
    assert charged.r.tolist() == plain.r.tolist() and charged.tau.tolist() == plain.tau.tolist()
    ctx = info_c.context
    for c in range(plain.n_pairs):
        k = int(plain.pair_vehicle[c])
        j = int(plain.vehicles[k])
        stop = P(int(plain.pair_passenger[c])) if plain.pair_kind[c] == 1 else D(int(plain.pair_passenger[c]))
        steps = info.routes[(j, stop)]
        assert [s.stop for s in info_c.routes[(j, stop)]] == [s.stop for s in steps]
        lam = [s.discount for s in steps if s.stop.kind is StopKind.PICK]
        if stop.kind is StopKind.PICK:
            lam.append(discount(float(plain.tau[c]) - st.time, ctx.lam_length))
        cost = 1.5 * obj.mu_y * mean_ride_m(st, ctx.D) / st.vehicles[j].speed
        assert charged.F[c] == pytest.approx(plain.F[c] - cost * sum(lam), rel=1e-9, abs=1e-9)
    _all_solvers_agree(charged)


# ------------------------------------------------------------------------------------- loaded_never_idle
def _pickup_only_state():
    """Vehicle 0 at node 2 carries 1 to node 10; passenger 2 waits at node 3, so S_0 = {pick 2} only."""
    return state(line(12), [veh(0, 2, onboard=(1,)), veh(1, 4)], [waiting(2, 3)], [riding(1, 10, 0)])


def test_loaded_vehicle_gets_its_own_drop_and_no_idle() -> None:
    """Literal: S_0 = {pick 2}, IDLE allowed. With the option: S_0 = {drop 1, pick 2}, no IDLE for
    vehicle 0 (it carries someone), IDLE kept for the empty vehicle 1."""
    st = _pickup_only_state()
    sp, info = build_subproblem(st, PAR, OBJ)
    assert info.active[0] == (P(2),) and sp.options.tolist() == [2, 2]
    sp2, info2 = build_subproblem(st, PAR.replace(loaded_never_idle=True), OBJ)
    assert info2.active[0] == (D(1), P(2)) and info2.active[1] == (P(2),)
    assert sp2.options.tolist() == [2, 2] and sp2.pair_count.tolist() == [2, 1]
    # The pairs' coefficients are those of the literal build (the drop is simply one more option).
    kp, kp2 = pair(sp, 0, P(2)), pair(sp2, 0, P(2))
    assert (sp2.r[kp2], sp2.F[kp2]) == (sp.r[kp], sp.F[kp])


def test_loaded_vehicle_drives_when_its_pickup_goes_to_another() -> None:
    """With vehicle 1 forced onto pick 2 (its only pair, no IDLE in a subproblem built by hand from
    this one), vehicle 0 must drop passenger 1 rather than stand still."""
    st = _pickup_only_state()
    sp, _ = build_subproblem(st, PAR.replace(loaded_never_idle=True), OBJ)
    from rsopt.solvers.subproblem import Subproblem

    forced = Subproblem(vehicles=sp.vehicles, pair_vehicle=sp.pair_vehicle, pair_kind=sp.pair_kind,
                        pair_passenger=sp.pair_passenger, r=sp.r, F=sp.F, tau=sp.tau, idle=[False, False])
    ref = BruteForce().solve(forced, lexmin=True)
    assert ref.choice.tolist() == [pair(sp, 0, D(1)), pair(sp, 1, P(2))]
    _all_solvers_agree(forced)


@settings(max_examples=40, deadline=None)
@given(case=cases)
def test_loaded_never_idle_on_random_states(case: dict) -> None:
    """On random states: every loaded vehicle with a reachable destination has a drop in S_j and no IDLE,
    every solver agrees, and in the optimum no such vehicle is IDLE; the other pairs are unchanged."""
    st, params, obj = case_setup(case)
    plain, info = build_subproblem(st, params, obj)
    sp, info2 = build_subproblem(st, params.replace(loaded_never_idle=True), obj)
    ctx = make_context(st, params, obj)
    for k, j in enumerate(sp.vehicles.tolist()):
        v = st.vehicles[j]
        reachable = [i for i in v.onboard if np.isfinite(st.network.distance(v.position, st.onboard[i].destination))]
        must = bool(v.load) and bool(reachable)
        assert (sp.options[k] == sp.pair_count[k]) == must
        if must:
            assert any(g.kind is StopKind.DROP for g in info2.active[j])
        added = set(info2.active[j]) - set(info.active[j])
        assert len(added) <= 1 and all(g.kind is StopKind.DROP for g in added)
    assert ctx.n_vehicles == sp.n_vehicles
    sols = _all_solvers_agree(sp)
    for sol in sols:
        assert np.all(sol.choice[sp.options == sp.pair_count] >= 0)


def _all_solvers_agree(sp):
    ref = BruteForce().solve(sp, lexmin=True)
    out = []
    for name, factory in sorted(load_solvers().items()):
        sol = factory().solve(sp, lexmin=True)
        assert sol.value == pytest.approx(ref.value, rel=1e-9, abs=1e-9), name
        assert sol.choice.tolist() == ref.choice.tolist(), name
        out.append(sol)
    return out


@settings(max_examples=20, deadline=None)
@given(case=cases)
def test_every_preset_with_every_new_reading_solvers_agree(case: dict) -> None:
    """On random states, the subproblems of each preset, alone and with both new readings on, in both
    reward modes: every registered solver gives the brute-force optimum and lexicographic minimum."""
    st, params, obj = case_setup(case)
    varying = {"mu": params.mu, "D_m": params.D_m, "b": params.b, "discount": params.discount, "lexmin": True}
    for base in (PAPER, CHOSEN):
        for extra in ({}, {"ride_charge": 1.0, "loaded_never_idle": True}):
            for mode in ("r2", "r1"):
                p = base.replace(**varying, **extra, reward_mode=mode)
                sp, _ = build_subproblem(st, p, obj)
                _all_solvers_agree(sp)
