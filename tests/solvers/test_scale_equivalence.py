"""The fast paths (RHC subproblem building, GH pruning) take the reference mode's decisions exactly."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rsopt import instances
from rsopt.core.errors import InputError
from rsopt.core.methods import make_policy
from rsopt.core.metrics import passenger_table
from rsopt.core.model import Objective, StateView
from rsopt.core.network import RoadNetwork, grid_network
from rsopt.core.records import RunResult, StopRule
from rsopt.engines.builtin import simulate
from rsopt.solvers.rhc import CHOSEN, PAPER
from rsopt.solvers.rhc.build import build_subproblem
from tests.support.rhc_states import rhc_state

#: Columns of the decision log that hold wall-clock times (the only ones allowed to differ).
TIMING = ("wall_s", "build_s", "solve_s")

#: (instance, fleet size or None for the instance's, rate per minute or None, stop rule).
CASES = [
    ("grid-11", None, None, StopRule(deliveries=15, warmup=0.0)),
    ("nyc-10x10", None, None, StopRule(deliveries=15, warmup=0.0)),
    ("aa-downtown", None, None, StopRule(deliveries=15, warmup=0.0)),
    ("nyc-midtown", 100, 12.0, StopRule(end_time=240.0, warmup=0.0)),
]


def _run(instance: str, method: str, reference: bool, vehicles: int | None, rate: float | None,
         stop: StopRule, seed: int) -> RunResult:
    inst = instances.get(instance)
    policy = make_policy(method)
    policy.reference = reference  # type: ignore[attr-defined]
    return simulate(inst.network, inst.make_fleet(seed, vehicles=vehicles),
                    inst.make_requests(seed, rate_per_min=rate, until_s=3 * 3600.0), policy, Objective(),
                    stop=stop, seed=seed)


@pytest.mark.parametrize("method", ["rhc", "rhc-paper", "gh"])
@pytest.mark.parametrize(("instance", "vehicles", "rate", "stop"), CASES, ids=[c[0] for c in CASES])
def test_fast_equals_reference(instance: str, vehicles: int | None, rate: float | None, stop: StopRule,
                               method: str) -> None:
    """A seeded short run gives the same event log, decision log and passenger table in both modes."""
    seed = 3
    fast = _run(instance, method, False, vehicles, rate, stop, seed)
    ref = _run(instance, method, True, vehicles, rate, stop, seed)
    assert len(ref.decisions) > 10  # the run exercises the policy
    assert fast.events.equals(ref.events)
    keep = [c for c in ref.decisions.columns if c not in TIMING]
    assert fast.decisions[keep].equals(ref.decisions[keep])
    assert passenger_table(fast).to_csv(index=False) == passenger_table(ref).to_csv(index=False)


def test_reference_flag_is_not_a_recorded_parameter() -> None:
    """The reference mode is a switch of the implementation, not of the method: runs keep their keys."""
    for method in ("rhc", "rhc-paper", "gh"):
        fast, ref = make_policy(method), make_policy(method)
        ref.reference = True  # type: ignore[attr-defined]
        assert fast.parameters == ref.parameters


# ---------------------------------------------------------------------------------------- single builds
def _grid_with_spur(rows: int, cols: int, spacing: float, *, spur: bool) -> RoadNetwork:
    """A two-way grid; with ``spur``, plus a one-way street into a dead end, nothing reachable from it.

    Built with the ``RoadNetwork`` constructor: ``build_network`` keeps the largest strongly connected
    part of a network and would drop the spur.
    """
    grid = grid_network(rows, cols, spacing)
    if not spur:
        return grid
    n = grid.n_nodes
    return RoadNetwork("spur", (*grid.node_ids, "spur"), np.vstack([grid.node_xy, [[-spacing, 0.0]]]),
                       (*grid.edge_ids, "to-spur"), np.append(grid.edge_from, 0), np.append(grid.edge_to, n),
                       np.append(grid.edge_length, 1.5 * spacing), np.append(grid.edge_speed, 10.0))


def _random_state(seed: int, side: int, n_veh: int, n_wait: int) -> StateView:
    """A state with plans, leaving vehicles, maybe a dead end, and exact ties (quarter offsets, integer times)."""
    rng = np.random.default_rng(seed)
    net = _grid_with_spur(side, side + 1, float(rng.choice([1.0, 2.0])), spur=bool(rng.random() < 0.5))
    return rhc_state(rng, net, n_veh, n_wait, plans=True)


PRESETS = {"paper": PAPER, "chosen": CHOSEN,
           "chosen+ride": dataclasses.replace(CHOSEN, ride_charge=1.0, discount_scale=5.0)}


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**31), side=st.integers(2, 5), n_veh=st.integers(1, 12), n_wait=st.integers(0, 15),
       preset=st.sampled_from(sorted(PRESETS)), omega=st.sampled_from([0.05, 0.5, 0.95]),
       D=st.sampled_from([3.0, 10.0]), discount=st.sampled_from(["none", "exp"]))
def test_fast_build_equals_reference(seed: int, side: int, n_veh: int, n_wait: int, preset: str, omega: float,
                                     D: float, discount: str) -> None:
    """On random states the fast build gives the reference's subproblem bit for bit, and the same sets."""
    state = _random_state(seed, side, n_veh, n_wait)
    params = dataclasses.replace(PRESETS[preset], D_m=D, discount=discount)
    obj = Objective(omega=omega, w_max=10.0, y_max=10.0, horizon_T=100.0)
    try:
        sp_r, info_r = build_subproblem(state, params, obj, reference=True)
    except (InputError, ValueError):
        # A simulated route into the dead end has an infinite time and no finite coefficient: both
        # builds refuse such a state (real networks are strongly connected: build_network sees to it).
        with pytest.raises((InputError, ValueError)):
            build_subproblem(state, params, obj)
        return
    sp_f, info_f = build_subproblem(state, params, obj)
    for field in ("vehicles", "pair_vehicle", "pair_kind", "pair_passenger", "r", "F", "tau", "idle"):
        a, b = getattr(sp_f, field), getattr(sp_r, field)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), field
    assert sp_f.reward_mode is sp_r.reward_mode
    assert info_f.H == info_r.H or (math.isinf(info_f.H) and math.isinf(info_r.H))
    assert info_f.horizon_points == info_r.horizon_points
    assert info_f.raw_active == info_r.raw_active
    assert info_f.active == info_r.active
    assert info_f.future == info_r.future
    assert info_f.ranks == info_r.ranks
    assert info_f.routes == info_r.routes
    assert info_f.tau == info_r.tau
