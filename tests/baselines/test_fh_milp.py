"""The fixed-horizon MILP baseline: column costs by hand, the MILP against brute force, epochs, simulator runs."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rsopt.baselines.fh_milp import (
    Columns,
    FixedHorizonConfig,
    FixedHorizonMilpPolicy,
    build_columns,
    drop_list,
    incidence,
    solve_columns,
)
from rsopt.baselines.insertion import evaluate, sequence_cost, stop_table
from rsopt.core.errors import InputError
from rsopt.core.model import Event, EventKind, Fleet, Objective, Plan, RunSetup, StateView, Stop
from rsopt.core.network import RoadNetwork, grid_network
from rsopt.core.records import StopRule
from rsopt.engines.builtin import simulate
from tests.support.insertion import ORACLE, random_requests, random_state, riding, state, veh, waiting
from tests.support.networks import line_graph, random_point

P, D = Stop.pick, Stop.drop


def columns_by_passengers(cols: Columns) -> dict[tuple[int, tuple[int, ...]], int]:
    return {(int(cols.vehicle[k]), cols.passengers[k]): k for k in range(len(cols))}


def fh(net: RoadNetwork, objective: Objective = ORACLE, **cfg: object) -> FixedHorizonMilpPolicy:
    pol = FixedHorizonMilpPolicy(FixedHorizonConfig(**cfg)) if cfg else FixedHorizonMilpPolicy()  # type: ignore[arg-type]
    pol.start(RunSetup(net, Fleet([4], [1.0], (net.edge_point(0, 0.0),)), objective))
    return pol


def plans_of(s: StateView) -> dict[int, Plan]:
    return {j: v.plan for j, v in s.vehicles.items()}


# ------------------------------------------------------------------------------------- columns by hand
def onboard_case() -> StateView:
    """Line 0..6; vehicle at 0 carrying 1 to node 4; requests 2 at node 2 and 3 at node 6."""
    net = line_graph(7)
    return state(net, [veh(0, 0, onboard=[1], plan=(D(1),))], [waiting(2, 2), waiting(3, 6)], [riding(1, 4, 0)])


def test_column_costs_by_hand() -> None:
    """Singletons cost 0.05·2 (before the drop) and 0.05·6 (after it); the pair (2,3) is best as 2, drop, 3
    (0.05·(2+6)) and (3,2) as drop, 3, 2 (0.05·(6+10)); penalties 0.05·600 per request."""
    s = onboard_case()
    cols = build_columns(s, plans_of(s), ORACLE, FixedHorizonConfig())
    ix = columns_by_passengers(cols)
    assert set(ix) == {(0, (2,)), (0, (3,)), (0, (2, 3)), (0, (3, 2))}
    expect = {
        (2,): (0.1, (P(2), D(1))),
        (3,): (0.3, (D(1), P(3))),
        (2, 3): (0.4, (P(2), D(1), P(3))),
        (3, 2): (0.8, (D(1), P(3), P(2))),
    }
    for qs, (cost, plan) in expect.items():
        k = ix[(0, qs)]
        assert cols.cost[k] == pytest.approx(cost)
        assert cols.penalty[k] == pytest.approx(30.0 * len(qs))
        assert cols.coef[k] == pytest.approx(cost - 30.0 * len(qs))
        assert cols.plans[k] == plan
        assert not cols.keep[k]


@pytest.mark.parametrize(
    ("omega", "cost", "plan"),
    [
        (0.5, 0.30, (P(2), D(1))),  # 0.05·2 + 0.05·4 = 0.05·6: a tie, the earliest insertion
        (0.95, 0.21, (P(2), D(1))),  # before: 0.095·2 + 0.005·4; after: 0.095·6
        (0.05, 0.03, (D(1), P(2))),  # before: 0.005·2 + 0.095·4; after: 0.005·6
    ],
    ids=["0.5-tie-pick-first", "0.95-pick-first", "0.05-drop-first"],
)
def test_column_cost_weighs_onboard_delay(omega: float, cost: float, plan: Plan) -> None:
    """Vehicle at 2 carrying 1 to node 4, request at node 0: picking first delays 1 by 4, dropping first
    delays the pickup by 4; ω decides."""
    net = line_graph(6)
    obj = Objective(omega=omega, w_max=10.0, y_max=10.0, horizon_T=100.0)
    s = state(net, [veh(0, 2, onboard=[1], plan=(D(1),))], [waiting(2, 0)], [riding(1, 4, 0)])
    cols = build_columns(s, plans_of(s), obj, FixedHorizonConfig())
    assert cols.passengers == ((2,),)
    assert cols.cost[0] == pytest.approx(cost) and cols.plans[0] == plan


def test_horizon_removes_late_pickups() -> None:
    """With H=5 request 3 (reached at t=6 at best) has no column; the penalty of request 2 is 0.05·5."""
    s = onboard_case()
    cols = build_columns(s, plans_of(s), ORACLE, FixedHorizonConfig(horizon=5.0))
    assert cols.passengers == ((2,),)
    assert cols.penalty[0] == pytest.approx(0.25) and cols.coef[0] == pytest.approx(0.1 - 0.25)


def test_capacity_limits_column_size() -> None:
    """Room for one: only singletons; a full vehicle: no columns; a leaving vehicle: none either."""
    net = line_graph(7)
    w = [waiting(2, 2), waiting(3, 6)]
    s = state(net, [veh(0, 0, onboard=[1], plan=(D(1),), capacity=2)], w, [riding(1, 4, 0)])
    assert sorted(build_columns(s, plans_of(s), ORACLE, FixedHorizonConfig()).passengers) == [(2,), (3,)]
    s = state(net, [veh(0, 0, onboard=[1], plan=(D(1),), capacity=1)], w, [riding(1, 4, 0)])
    assert len(build_columns(s, plans_of(s), ORACLE, FixedHorizonConfig())) == 0
    s = state(net, [veh(0, 0, leaving=True)], w)
    assert len(build_columns(s, plans_of(s), ORACLE, FixedHorizonConfig())) == 0


def test_pool_is_nearest_plus_current_assignments() -> None:
    """With K=1 the pool is the nearest request, plus the one the vehicle is already assigned to."""
    net = line_graph(8)
    w = [waiting(1, 1), waiting(2, 3), waiting(3, 7)]
    s = state(net, [veh(0, 0, plan=(P(3),))], w)
    cols = build_columns(s, plans_of(s), ORACLE, FixedHorizonConfig(pool_size=1, max_pickups=1))
    assert sorted(cols.passengers) == [(1,), (3,)]
    assert cols.keep.tolist() == [q == (3,) for q in cols.passengers]


def test_keep_bonus() -> None:
    """Vehicles at nodes 0 and 10, request at node 5: equal costs, so the bonus η keeps it with its holder."""
    net = line_graph(11)
    for holder in (0, 1):
        vs = [veh(0, 0, plan=(P(5),) if holder == 0 else ()), veh(1, 10, plan=(P(5),) if holder == 1 else ())]
        s = state(net, vs, [waiting(5, 5)])
        cols = build_columns(s, plans_of(s), ORACLE, FixedHorizonConfig())
        ix = columns_by_passengers(cols)
        assert cols.coef[ix[(holder, (5,))]] == pytest.approx(0.25 - 30 - 0.01)
        assert cols.coef[ix[(1 - holder, (5,))]] == pytest.approx(0.25 - 30)
        d = fh(net).decide(s, [Event(0.0, EventKind.JOIN, vehicle=0)])
        assert d is not None and d.kind == "periodic"
        assert d.controls == {}  # the holder keeps it; nothing changes


def test_loser_gives_up_its_pickup() -> None:
    """Vehicle 0 holds request 5 at node 9, vehicle 1 stands at 10: 1 takes it (0.05 vs 0.45 − η), 0 idles."""
    net = line_graph(11)
    s = state(net, [veh(0, 0, plan=(P(5),)), veh(1, 10)], [waiting(5, 9)])
    d = fh(net).decide(s, [Event(0.0, EventKind.JOIN, vehicle=0)])
    assert d is not None and d.controls == {0: (), 1: (P(5),)}
    assert d.stats["assigned"] == 1 and d.stats["objective"] == pytest.approx(0.05 - 30)


# ------------------------------------------------------------------------------------- brute force
def all_insertions(drops: Plan, picks: tuple[Stop, ...]) -> list[Plan]:
    """Every plan keeping ``drops`` in order with ``picks`` inserted in order, by recursion (no templates)."""
    if not picks:
        return [drops]
    out = []
    for rest in all_insertions(drops, picks[1:]):
        # picks[0] must come before picks[1] (the first pick of ``rest`` that is new).
        limit = next((k for k, s in enumerate(rest) if s in picks[1:]), len(rest))
        out += [(*rest[:k], picks[0], *rest[k:]) for k in range(limit + 1)]
    return out


def test_column_costs_equal_full_reevaluation() -> None:
    """Every column's cost is the least J increase over all order-keeping insertions that fit and meet H."""
    net = grid_network(3, 3, 100.0)
    rng = np.random.default_rng(11)
    obj = Objective(omega=0.5, w_max=600.0, y_max=600.0)
    n_cols = 0
    for _ in range(20):
        s = random_state(rng, net)
        cfg = FixedHorizonConfig(horizon=float(rng.choice([20.0, 60.0, 600.0])), pool_size=3)
        cols = build_columns(s, plans_of(s), obj, cfg)
        for k in range(len(cols)):
            j, qs = int(cols.vehicle[k]), cols.passengers[k]
            drops = drop_list(s.vehicles[j].plan)
            base = stop_table(s, j, drops, obj)
            j0 = sequence_cost(base, base.sequence(drops))
            best = math.inf
            for plan in all_insertions(drops, tuple(P(q) for q in qs)):
                t = stop_table(s, j, plan, obj)
                ev = evaluate(t, t.sequence(plan)[None])
                at = {st: a for st, a in zip(plan, ev.arrival[0], strict=True)}
                if ev.feasible[0] and all(at[P(q)] <= s.time + cfg.horizon + 1e-9 for q in qs):
                    best = min(best, float(ev.cost[0]) - j0)
            assert cols.cost[k] == pytest.approx(best, abs=1e-12)
            t = stop_table(s, j, cols.plans[k], obj)
            assert sequence_cost(t, t.sequence(cols.plans[k])) - j0 == pytest.approx(best, abs=1e-12)
            n_cols += 1
    assert n_cols > 50


def brute_force(cols: Columns) -> tuple[float, list[tuple[int, ...]]]:
    """The best total coefficient over all choices of at most one column per vehicle, passenger-disjoint."""
    vehicles = sorted(set(cols.vehicle.tolist()))
    options = [[-1, *np.flatnonzero(cols.vehicle == j).tolist()] for j in vehicles]
    best, argbest = 0.0, [()]
    values: list[tuple[float, tuple[int, ...]]] = []
    for combo in itertools.product(*options):
        chosen = tuple(sorted(k for k in combo if k >= 0))
        pax = [q for k in chosen for q in cols.passengers[k]]
        if len(pax) != len(set(pax)):
            continue
        values.append((float(sum(cols.coef[k] for k in chosen)), chosen))
    best = min(v for v, _ in values)
    argbest = [c for v, c in values if v <= best + 1e-9 * max(1.0, abs(best))]
    return best, argbest


def test_milp_matches_brute_force() -> None:
    """On 40 random small epochs HiGHS finds the brute-force optimum, and the same columns when it is unique."""
    rng = np.random.default_rng(5)
    obj = Objective(omega=0.5, w_max=600.0, y_max=600.0)
    unique = 0
    for case in range(40):
        net = grid_network(3, int(rng.integers(3, 5)), 100.0)
        s = random_state(rng, net)
        cfg = FixedHorizonConfig(horizon=float(rng.choice([15.0, 30.0, 600.0])), pool_size=4,
                                 keep_bonus=float(rng.choice([0.0, 0.01])))
        cols = build_columns(s, plans_of(s), obj, cfg)
        if len(cols) == 0:
            continue
        got = solve_columns(cols)
        best, argbest = brute_force(cols)
        assert got.objective == pytest.approx(best, rel=1e-7, abs=1e-9), f"case {case}"
        assert float(np.sum(cols.coef[got.chosen])) == pytest.approx(got.objective)
        chosen = tuple(sorted(got.chosen.tolist()))
        assert chosen in argbest, f"case {case}"
        unique += len(argbest) == 1
    assert unique >= 20


def test_incidence_matrix() -> None:
    """One row per vehicle and per passenger; every column has one vehicle entry and one per pickup."""
    s = onboard_case()
    s = state(s.network, [*s.vehicles.values(), veh(1, 6)], list(s.waiting.values()), list(s.onboard.values()))
    cols = build_columns(s, plans_of(s), ORACLE, FixedHorizonConfig())
    mat, vehicles, passengers = incidence(cols)
    assert vehicles.tolist() == [0, 1] and passengers.tolist() == [2, 3]
    dense = mat.toarray()
    assert dense.shape == (4, len(cols))
    for k in range(len(cols)):
        assert dense[: 2, k].tolist() == [float(cols.vehicle[k] == 0), float(cols.vehicle[k] == 1)]
        assert dense[2:, k].tolist() == [float(2 in cols.passengers[k]), float(3 in cols.passengers[k])]


def test_no_useful_columns_skips_the_solver() -> None:
    """When every column costs more than its penalty saves, nothing is chosen and HiGHS is not called."""
    s = onboard_case()
    cols = build_columns(s, plans_of(s), ORACLE, FixedHorizonConfig(horizon=5.0))
    pricey = Columns(cols.vehicle, cols.passengers, cols.cost, cols.penalty, cols.keep, cols.coef * 0 + 1.0,
                     cols.plans)
    got = solve_columns(pricey)
    assert got.chosen.tolist() == [] and got.raw_status == "empty" and got.columns == 0


# ------------------------------------------------------------------------------------- epochs
def test_epochs_every_period_and_nowhere_else() -> None:
    """Epochs at the first call (t=0) and then at t+Δ; a request between epochs is ignored, a pickup between
    epochs only gets its drop inserted (kind insert-drop, the wake-up left alone)."""
    net = line_graph(7)
    pol = fh(net, period=30.0)
    s = state(net, [veh(0, 0)], [waiting(2, 2)])
    d = pol.decide(s, [Event(0.0, EventKind.JOIN, vehicle=0)])
    assert d is not None and d.kind == "periodic" and d.wake_at == 30.0 and d.controls == {0: (P(2),)}
    s = state(net, [veh(0, 1, plan=(P(2),))], [waiting(2, 2), waiting(3, 5, 10.0)], t=10.0)
    assert pol.decide(s, [Event(10.0, EventKind.REQUEST, passenger=3)]) is None
    s = state(net, [veh(0, 2, onboard=[2])], [waiting(3, 5, 10.0)], [riding(2, 6, 0, rho=20.0)], t=20.0)
    d = pol.decide(s, [Event(20.0, EventKind.PICKUP, vehicle=0, passenger=2)])
    assert d is not None and d.kind == "insert-drop" and d.wake_at is None and d.controls == {0: (D(2),)}
    s = state(net, [veh(0, 5, onboard=[2], plan=(D(2),))], [waiting(3, 5, 10.0)], [riding(2, 6, 0, rho=20.0)],
              t=29.0)
    assert pol.decide(s, [Event(29.0, EventKind.DROPOFF, vehicle=0, passenger=9)]) is None
    s = state(net, [veh(0, 5, onboard=[2], plan=(D(2),))], [waiting(3, 5, 10.0)], [riding(2, 6, 0, rho=20.0)],
              t=30.0)
    d = pol.decide(s, [Event(30.0, EventKind.WAKE)])
    assert d is not None and d.kind == "periodic" and d.wake_at == 60.0
    assert d.controls == {0: (P(3), D(2))}  # request 3 stands where the vehicle is: no delay for 2
    assert {"columns", "rows", "solve_s", "objective"} <= set(d.stats)


def test_config_validation() -> None:
    """Non-positive periods and horizons, empty pools, column sizes outside 1..3 and negative η are refused."""
    for bad in ({"period": 0.0}, {"horizon": -1.0}, {"horizon": math.inf}, {"pool_size": 0},
                {"max_pickups": 4}, {"max_pickups": 0}, {"keep_bonus": -0.1}, {"mip_gap": -1.0}):
        with pytest.raises(InputError, match="fh-milp"):
            FixedHorizonConfig(**bad)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="before start"):
        FixedHorizonMilpPolicy().decide(onboard_case(), [])


def test_three_pickups_per_column() -> None:
    """κ=3 builds ordered triples; on a line from node 0 the best triple visits 1, 2, 3 in order (0.05·6)."""
    net = line_graph(5)
    s = state(net, [veh(0, 0)], [waiting(1, 1), waiting(2, 2), waiting(3, 3)])
    cols = build_columns(s, plans_of(s), ORACLE, FixedHorizonConfig(max_pickups=3))
    triples = [k for k in range(len(cols)) if len(cols.passengers[k]) == 3]
    assert len(triples) == 6 and len(cols) == 3 + 6 + 6
    k = columns_by_passengers(cols)[(0, (1, 2, 3))]
    assert cols.cost[k] == pytest.approx(0.3)
    assert min(cols.coef[triples]) == pytest.approx(cols.coef[k])


# ------------------------------------------------------------------------------------- simulator runs
@pytest.mark.parametrize("seed", range(4))
def test_simulated_runs_hold_invariants(seed: int) -> None:
    """Random small grids with the simulator's checks on: all delivered, epochs exactly every Δ, nothing else
    but drop insertions in between."""
    rng = np.random.default_rng(100 + seed)
    net = grid_network(int(rng.integers(3, 5)), int(rng.integers(3, 5)), 100.0)
    n_veh = int(rng.integers(2, 5))
    fleet = Fleet(rng.integers(1, 5, n_veh), rng.uniform(5, 15, n_veh),
                  tuple(random_point(net, rng) for _ in range(n_veh)))
    req = random_requests(net, rng, 20, 500.0)
    period = float(rng.choice([30.0, 45.0]))
    pol = FixedHorizonMilpPolicy(FixedHorizonConfig(period=period))
    res = simulate(net, fleet, req, pol, Objective(omega=float(rng.choice([0.05, 0.5, 0.95]))),
                   stop=StopRule(end_time=1500.0), seed=seed, check=True, dest_known_at_request=bool(seed % 2))
    assert (res.events["event"] == "dropoff").sum() == len(req)
    dec = res.decisions
    periodic = dec[dec["kind"] == "periodic"]["time"].to_numpy()
    np.testing.assert_allclose(periodic, period * np.arange(len(periodic)))
    assert periodic[-1] >= 1500.0 - period
    assert set(dec["kind"]) == {"periodic", "insert-drop"}
    wakes = res.events[res.events["event"] == "wake"]["time"].to_numpy()
    np.testing.assert_allclose(wakes, period * np.arange(1, len(wakes) + 1))
