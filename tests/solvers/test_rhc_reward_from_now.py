"""rhc's ``reward_from_now``: rewards count a passenger's time from the decision on, not from its request.

The literal reward of a pickup reached at ``τ`` is ``μ_w(T − (τ − φ_i))``: of two passengers as far away, the
one who has waited longer is worth less. With ``reward_from_now`` it is ``μ_w(T − (τ − t_k))`` for both
(docs/formulation.md, "Rewards from now"). A change of the rewards only: the fast build, the reference
build and the three solvers must agree on it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rsopt.core.metrics import passenger_table
from rsopt.core.model import Objective, PassengerView, StateView, VehicleView
from rsopt.core.network import grid_network, node_point
from rsopt.engines.conformance import conformance_grid, grid_scenario, run_scenario
from rsopt.solvers.rhc import CHOSEN, PAPER, RHCParams, RHCPolicy
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.context import PICK
from tests.support.rhc_states import rhc_state
from tests.support.solvers import assert_same_optimum, fast_build_equals_reference


def _two_waiting(t: float = 600.0) -> StateView:
    """An empty vehicle at junction 5 between passengers 0 (at junction 4, asked 10 s ago) and 1 (at junction
    6, asked 500 s ago): the same distance away."""
    net = conformance_grid()
    waiting = {0: PassengerView(0, t - 10.0, node_point(4), None), 1: PassengerView(1, t - 500.0, node_point(6), None)}
    return StateView(t, net, {0: VehicleView(0, node_point(5), 0, 2, 10.0, (), ())}, waiting, {})


@pytest.mark.parametrize("reference", [False, True], ids=["fast", "reference"])
def test_the_older_passenger_is_worth_less_only_in_the_literal_reward(reference: bool) -> None:
    state = _two_waiting()
    net = state.network
    assert net.distance(node_point(5), node_point(4)) == pytest.approx(net.distance(node_point(5), node_point(6)))
    for from_now in (False, True):
        sp, _ = build_subproblem(state, CHOSEN.replace(reward_from_now=from_now), Objective(), reference=reference)
        picks = {int(i): float(r) for i, k, r in zip(sp.pair_passenger, sp.pair_kind, sp.r, strict=True) if k == PICK}
        assert set(picks) == {0, 1}
        if from_now:
            assert picks[0] == pytest.approx(picks[1], rel=1e-12)
        else:
            assert picks[0] > picks[1]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), n_veh=st.integers(1, 4), n_wait=st.integers(0, 7),
       preset=st.sampled_from(["chosen", "paper"]), promise=st.sampled_from([None, 2.0]))
def test_rewards_from_now_give_one_subproblem_in_both_builds_and_every_solver_the_same_optimum(
        seed: int, n_veh: int, n_wait: int, preset: str, promise: float | None) -> None:
    rng = np.random.default_rng(seed)
    state = rhc_state(rng, grid_network(3, 4, 1.0), n_veh, n_wait, plans=True)
    params = dataclasses.replace(CHOSEN if preset == "chosen" else PAPER, D_m=10.0, reward_from_now=True,
                                 promise_factor=promise)
    obj = Objective(omega=0.5, w_max=10.0, y_max=10.0, horizon_T=100.0)
    sp_f, _ = fast_build_equals_reference(state, params, obj)
    if sp_f.joint_choices <= 20_000:
        assert_same_optimum(sp_f)


def test_a_run_with_rewards_from_now_keeps_every_invariant_and_differs() -> None:
    """A busy grid run (3 vehicles, 8 requests/min) passes the engine's checks at every event, serves as many,
    and takes other decisions than the literal reward."""
    scenario = grid_scenario(3, end_s=900.0, vehicles=3, rate_per_min=8.0)
    tables = [passenger_table(run_scenario(scenario, RHCPolicy(CHOSEN.replace(reward_from_now=f)), "builtin",
                                           check=True)) for f in (False, True)]
    cols = ["passenger", "status", "vehicle", "pickup_s", "dropoff_s"]
    assert not tables[1][cols].equals(tables[0][cols])
    assert len(tables[1]) == len(tables[0])


def test_reward_from_now_is_a_yes_or_no() -> None:
    with pytest.raises(Exception, match="RHC reward_from_now"):
        RHCParams(reward_from_now="maybe")  # type: ignore[arg-type]


def test_the_readings_at_their_old_values_leave_the_recorded_parameters_and_keys_as_before() -> None:
    """A run of plain ``rhc`` records no ``promise_factor`` or ``reward_from_now``, so its key is that of the
    runs recorded before they existed (the committed ``reproduce`` records are reused, test_reproduce); a
    variant that turns one on records it."""
    from rsopt.core.methods import parse_variant

    plain = parse_variant("rhc").parameters
    assert "promise_factor" not in plain and "reward_from_now" not in plain and "mu" in plain
    on = parse_variant("rhc:reward_from_now=true+promise_factor=2").parameters
    assert on["reward_from_now"] is True and on["promise_factor"] == 2.0
