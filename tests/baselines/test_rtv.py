"""Trip-vehicle assignment (rtv): trips against exhaustive enumeration, the ILP against brute force, ties,
fallbacks, rebalancing, relaxed limits, parameters, runs and the method checks."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rsopt.baselines.rtv import RTVParams, RTVPolicy, build_batch, greedy, make_rtv, rebalance, solve_ilp, trip_table
from rsopt.baselines.rtv_trips import VehicleTrips, batch_limits, drop_list, rr_edges, rv_candidates, vehicle_trips
from rsopt.cli import main
from rsopt.core.errors import InputError
from rsopt.core.metrics import summarize
from rsopt.core.model import (
    Event,
    EventKind,
    Fleet,
    Objective,
    Requests,
    RunSetup,
    StateView,
    Stop,
)
from rsopt.core.network import RoadNetwork, grid_network, node_point
from rsopt.core.records import StopRule
from rsopt.engines.builtin import simulate
from rsopt.experiment.check import Status, check_method
from tests.support.insertion import ORACLE, riding, state, veh, waiting
from tests.support.networks import line_graph, quarter_point
from tests.support.paths import ROOT
from tests.support.rtv import random_params, random_state

P, D = Stop.pick, Stop.drop
SEEDS = st.integers(0, 2**32 - 1)


def policy(net: RoadNetwork, objective: Objective = ORACLE, **params: object) -> RTVPolicy:
    pol = make_rtv(**params)
    pol.start(RunSetup(net, Fleet([4], [1.0], (node_point(0),)), objective))
    return pol


# ------------------------------------------------------------------------------ trips: exhaustive check
def exhaustive(s: StateView, j: int, pick_deadline: dict[int, float], objective: Objective,
               max_delay_s: float) -> dict[tuple[int, ...], float]:
    """Every trip of vehicle ``j`` over all waiting requests, by brute force over all stop orders (the
    riders' drops in their plan order), with its best ``J``; written apart from the module, leg by leg."""
    v, net, t = s.vehicles[j], s.network, float(s.time)
    drops = [st_.passenger for st_ in v.plan]

    def run(seq: list[Stop]) -> tuple[float, dict[int, float]]:
        at, now, load, cost, arr = v.position, t, v.load, 0.0, {}
        for stop in seq:
            p = s.passenger(stop.passenger)
            there = p.origin if stop.kind is Stop.pick(0).kind else p.destination
            assert there is not None
            now += net.distance(at, there) / v.speed
            at = there
            arr[stop.passenger] = now
            if stop.kind is Stop.pick(0).kind:
                load += 1
                cost += objective.mu_w * (now - p.request_time)
            else:
                load -= 1
                cost += objective.mu_y * (now - p.pickup_time)
            if load > v.capacity or not math.isfinite(now):
                return math.inf, arr
        return cost, arr

    _, keep = run([D(i) for i in drops])
    rider_dl = {}
    for i in drops:
        p = s.onboard[i]
        assert p.destination is not None
        nominal = p.request_time + net.distance(p.origin, p.destination) / v.speed + max_delay_s
        rider_dl[i] = max(nominal, keep[i]) if keep[i] > nominal + 1e-9 * max(1.0, nominal) else nominal
    out: dict[tuple[int, ...], float] = {}
    n = len(drops)
    for k in range(1, v.capacity + 1):
        for trip in itertools.combinations(sorted(s.waiting), k):
            best = math.inf
            for perm in itertools.permutations(trip):
                for slots in itertools.combinations(range(n + k), k):
                    seq, picks, rest = [], iter(perm), iter(drops)
                    for pos in range(n + k):
                        seq.append(P(next(picks)) if pos in slots else D(next(rest)))
                    cost, arr = run(seq)
                    if not math.isfinite(cost):
                        continue
                    late = any(arr[q] > pick_deadline[q] + 1e-9 * max(1.0, pick_deadline[q]) for q in trip) or any(
                        arr[i] > rider_dl[i] + 1e-9 * max(1.0, rider_dl[i]) for i in drops)
                    if not late:
                        best = min(best, cost)
            if math.isfinite(best):
                out[trip] = best
    return out


def incremental(s: StateView, params: RTVParams) -> tuple[dict[int, VehicleTrips], dict[int, float]]:
    limits = batch_limits(s, params.max_wait_s)
    rr = rr_edges(s, limits)
    cands = rv_candidates(s, limits, params.max_vehicles, params.max_requests, {})
    dl = dict(zip(limits.requests.tolist(), limits.pick_deadline.tolist(), strict=True))
    col = {q: c for c, q in enumerate(limits.requests.tolist())}
    out = {}
    for j in sorted(s.vehicles):
        ix = np.array([col[q] for q in cands[j]], dtype=np.int64)
        out[j] = vehicle_trips(s, j, drop_list(s.vehicles[j].plan), cands[j], dl, rr[np.ix_(ix, ix)], ORACLE,
                               max_delay_s=params.max_delay_s, exact_size=params.exact_size, max_trips=None)
    return out, dl


@settings(max_examples=500, deadline=None)
@given(SEEDS)
def test_trip_generation_equals_exhaustive_enumeration(seed: int) -> None:
    """The RV pruning, the RR edges and the sub-trip rule lose no trip: the trips built by size are exactly
    the trips a brute force over all subsets of waiting requests and all stop orders finds, at its cost."""
    rng = np.random.default_rng(seed)
    s = random_state(rng)
    params = random_params(rng)
    got, dl = incremental(s, params)
    for j, vt in got.items():
        want = exhaustive(s, j, dl, ORACLE, params.max_delay_s)
        have = dict(zip(vt.trips, vt.cost.tolist(), strict=True))
        assert set(have) == set(want), (j, sorted(have), sorted(want))
        for trip, cost in want.items():
            assert have[trip] == pytest.approx(cost, rel=1e-9, abs=1e-12)
        assert vt.cut == 0 and not vt.budget_hit


def test_rv_caps_keep_the_nearest_and_the_current() -> None:
    """max_vehicles keeps a request's nearest vehicles, max_requests a vehicle's nearest requests; a vehicle
    keeps the requests assigned to it beyond the caps."""
    net = line_graph(9)
    s = state(net, [veh(0, 0), veh(1, 4)], [waiting(1, 1), waiting(2, 3), waiting(3, 8)])
    limits = batch_limits(s, 300.0)
    assert rv_candidates(s, limits, 9, 9, {}) == {0: [1, 2, 3], 1: [1, 2, 3]}
    assert rv_candidates(s, limits, 1, 9, {}) == {0: [1], 1: [2, 3]}
    assert rv_candidates(s, limits, 9, 1, {}) == {0: [1], 1: [2]}
    assert rv_candidates(s, limits, 9, 1, {0: {3}}) == {0: [1, 3], 1: [2]}


def test_budget_cuts_and_counts() -> None:
    """With max_trips=1 a vehicle keeps only its best pair (cheapest, or of least cost minus value), counts
    the other pairs as cut and stops."""
    net = line_graph(6)
    s = state(net, [veh(0, 0, capacity=3)], [waiting(1, 1), waiting(2, 2), waiting(3, 3)])
    limits = batch_limits(s, 300.0)
    dl = dict(zip(limits.requests.tolist(), limits.pick_deadline.tolist(), strict=True))
    full = vehicle_trips(s, 0, (), [1, 2, 3], dl, None, ORACLE, max_delay_s=600.0, exact_size=3, max_trips=None)
    assert [len(t) for t in full.trips] == [1, 1, 1, 2, 2, 2, 3] and full.cut == 0
    cut = vehicle_trips(s, 0, (), [1, 2, 3], dl, None, ORACLE, max_delay_s=600.0, exact_size=3, max_trips=1)
    assert cut.trips == ((1,), (2,), (3,), (1, 2)) and cut.cut == 2 and cut.budget_hit
    # Ranked by J minus the requests' value (their c_ko), the pair with the valuable request 3 is kept.
    kept = vehicle_trips(s, 0, (), [1, 2, 3], dl, None, ORACLE, max_delay_s=600.0, exact_size=3, max_trips=1,
                         value={1: 0.0, 2: 0.0, 3: 100.0})
    assert kept.trips[-1] == (1, 3) and kept.cost[-1] == pytest.approx(0.05 * (1 + 3)) and kept.cut == 2


def test_insertion_beyond_exact_size() -> None:
    """Beyond exact_size a trip's order comes from inserting into a sub-trip's best order; on a line the
    order 1, 2, 3 is found either way, at 0.05·(1+2+3)."""
    net = line_graph(5)
    s = state(net, [veh(0, 0, capacity=3)], [waiting(1, 1), waiting(2, 2), waiting(3, 3)])
    limits = batch_limits(s, 300.0)
    dl = dict(zip(limits.requests.tolist(), limits.pick_deadline.tolist(), strict=True))
    for exact in (1, 3):
        vt = vehicle_trips(s, 0, (), [1, 2, 3], dl, None, ORACLE, max_delay_s=600.0, exact_size=exact, max_trips=None)
        k = vt.trips.index((1, 2, 3))
        assert vt.plans[k] == (P(1), P(2), P(3)) and vt.cost[k] == pytest.approx(0.3)


# ------------------------------------------------------------------------------ the ILP: brute force
def brute_force(table) -> float:  # type: ignore[no-untyped-def]
    by_vehicle: dict[int, list[int]] = {}
    for k, j in enumerate(table.vehicle.tolist()):
        by_vehicle.setdefault(j, []).append(k)
    best = table.objective([])
    for pick in itertools.product(*([None, *ks] for ks in by_vehicle.values())):
        chosen = [k for k in pick if k is not None]
        reqs = [q for k in chosen for q in table.trips[k]]
        if len(reqs) == len(set(reqs)):
            best = min(best, table.objective(chosen))
    return best


@settings(max_examples=500, deadline=None)
@given(SEEDS)
def test_ilp_equals_brute_force(seed: int) -> None:
    """On random small batches the ILP's assignment costs what the best of all assignments of feasible
    trips (at most one per vehicle, each request at most once, the rest at c_ko) costs; so does greedy's at
    least."""
    rng = np.random.default_rng(seed)
    s = random_state(rng)
    params = random_params(rng)
    batch = build_batch(s, {j: v.plan for j, v in s.vehicles.items()}, ORACLE, params)
    table = batch.table
    want = brute_force(table)
    scale = max(ORACLE.mu_w, ORACLE.mu_y)
    got = solve_ilp(table, tie_s=params.tie_s, scale=scale, warm=greedy(table))
    slack = 2 * params.tie_s * scale * len(s.vehicles) + 1e-9
    assert want - 1e-9 <= got.objective <= want + slack
    exact = solve_ilp(table, tie_s=0.0, scale=scale)
    assert exact.objective == pytest.approx(want, rel=1e-9, abs=1e-12)
    assert table.objective(greedy(table)) >= want - 1e-9
    vs = table.vehicle[got.chosen].tolist()
    reqs = [q for k in got.chosen.tolist() for q in table.trips[k]]
    assert len(vs) == len(set(vs)) and len(reqs) == len(set(reqs))


def test_both_backends_agree() -> None:
    """highspy and cvxpy (both HiGHS) choose the same trips on random batches."""
    rng = np.random.default_rng(5)
    for _ in range(10):
        s = random_state(rng)
        table = build_batch(s, {j: v.plan for j, v in s.vehicles.items()}, ORACLE, random_params(rng)).table
        a = solve_ilp(table, solver="highspy", scale=0.05)
        b = solve_ilp(table, solver="cvxpy", scale=0.05)
        assert a.chosen.tolist() == b.chosen.tolist()


def test_greedy_takes_large_trips_first() -> None:
    """Greedy: the pair before the singles (size descending), then the cheaper of the rest."""
    net = line_graph(6)
    s = state(net, [veh(0, 0, capacity=2), veh(1, 5, capacity=1)], [waiting(1, 1), waiting(2, 2)])
    table = build_batch(s, {0: (), 1: ()}, ORACLE, RTVParams()).table
    chosen = greedy(table)
    assert [(int(table.vehicle[k]), table.trips[k]) for k in chosen] == [(0, (1, 2))]


def test_ties_go_to_lower_ids() -> None:
    """Two identical vehicles and one request: vehicle 0 takes it; one seat and two requests at the same
    point: request 1 is taken; the same every time and for both backends."""
    net = line_graph(4)
    for solver in ("highspy", "cvxpy"):
        for _ in range(3):
            pol = policy(net, solver=solver, rebalance=False)
            s = state(net, [veh(0, 0), veh(1, 0)], [waiting(5, 2)])
            d = pol.decide(s, [Event(0.0, EventKind.REQUEST, passenger=5)])
            assert d is not None and d.controls == {0: (P(5),)}
            pol = policy(net, solver=solver, rebalance=False)
            s = state(net, [veh(0, 0, capacity=1)], [waiting(2, 2), waiting(1, 2)])
            d = pol.decide(s, [Event(0.0, EventKind.REQUEST, passenger=1)])
            assert d is not None and d.controls == {0: (P(1),)}


# ------------------------------------------------------------------------------ the policy
class FailingRTV(RTVPolicy):
    def solve(self, table, warm, scale):  # type: ignore[no-untyped-def]
        raise RuntimeError("forced")


def test_failed_solve_falls_back_to_greedy_and_is_counted() -> None:
    """A solve that raises gives the greedy assignment, a 'fallback' entry and a counted fallback."""
    net = line_graph(6)
    s = state(net, [veh(0, 0, capacity=2), veh(1, 5, capacity=1)], [waiting(1, 1), waiting(2, 4)])
    pol = FailingRTV(RTVParams(rebalance=False))
    pol.start(RunSetup(net, Fleet([4], [1.0], (node_point(0),)), ORACLE))
    d = pol.decide(s, [Event(0.0, EventKind.JOIN, vehicle=0)])
    table = build_batch(s, {0: (), 1: ()}, ORACLE, pol.params).table
    want = {int(table.vehicle[k]): table.plans[k] for k in greedy(table)}
    assert d is not None and d.stats["fallback"] == "greedy" and "forced" in d.stats["fault"]
    assert d.controls == want and pol.counters["fallbacks"] == 1
    ok = policy(net, rebalance=False).decide(s, [Event(0.0, EventKind.JOIN, vehicle=0)])
    assert ok is not None and "fallback" not in ok.stats


def test_time_limit_falls_back_to_greedy() -> None:
    """A solve stopped by HiGHS's time limit is a fallback to the greedy assignment, its status named."""
    net = line_graph(6)
    s = state(net, [veh(0, 0, capacity=2), veh(1, 5, capacity=1)], [waiting(1, 1), waiting(2, 4)])
    pol = policy(net, time_limit_s=1e-9, rebalance=False)
    d = pol.decide(s, [Event(0.0, EventKind.JOIN, vehicle=0)])
    table = build_batch(s, {0: (), 1: ()}, ORACLE, pol.params).table
    assert d is not None and d.stats["fallback"] == "greedy" and "Time limit" in d.stats["fault"]
    assert d.controls == {int(table.vehicle[k]): table.plans[k] for k in greedy(table)}
    assert pol.counters["fallbacks"] == 1


def test_fallbacks_reach_the_run_summary() -> None:
    """In a simulated run where every solve fails every batch is a fallback and everyone is still served."""
    rng = np.random.default_rng(3)
    net = grid_network(3, 3, 100.0)
    fleet = Fleet([2, 2], [10.0, 10.0], (node_point(0), node_point(8)))
    req = Requests(np.sort(rng.uniform(0, 200, 8)).round(), tuple(quarter_point(net, rng) for _ in range(8)),
                   tuple(quarter_point(net, rng) for _ in range(8)), source="random")
    pol = FailingRTV()
    res = simulate(net, fleet, req, pol, Objective(), stop=StopRule(end_time=900.0), seed=1, check=True)
    summary = summarize(res)
    assert summary["fallbacks"] == (res.decisions["kind"] == "batch").sum() == pol.counters["fallbacks"] > 0
    assert summary["delivered"] == len(req)


def test_batches_every_period_drops_between() -> None:
    """Batches at the first call and every batch_s after it (a wake-up asked each time); a request between
    batches waits, a pickup between batches gets its drop inserted."""
    net = line_graph(7)
    pol = policy(net, batch_s=30.0)
    d = pol.decide(state(net, [veh(0, 0)], [waiting(2, 2)]), [Event(0.0, EventKind.JOIN, vehicle=0)])
    assert d is not None and d.kind == "batch" and d.wake_at == 30.0 and d.controls == {0: (P(2),)}
    s = state(net, [veh(0, 1, plan=(P(2),))], [waiting(2, 2), waiting(3, 5, 10.0)], t=10.0)
    assert pol.decide(s, [Event(10.0, EventKind.REQUEST, passenger=3)]) is None
    s = state(net, [veh(0, 2, onboard=[2])], [waiting(3, 5, 10.0)], [riding(2, 6, 0, rho=20.0)], t=20.0)
    d = pol.decide(s, [Event(20.0, EventKind.PICKUP, vehicle=0, passenger=2)])
    assert d is not None and d.kind == "insert-drop" and d.wake_at is None and d.controls == {0: (D(2),)}
    s = state(net, [veh(0, 5, onboard=[2], plan=(D(2),))], [waiting(3, 5, 10.0)], [riding(2, 6, 0, rho=20.0)],
              t=30.0)
    d = pol.decide(s, [Event(30.0, EventKind.WAKE)])
    assert d is not None and d.kind == "batch" and d.wake_at == 60.0 and d.controls == {0: (P(3), D(2))}


def test_waiting_requests_move_riders_stay() -> None:
    """A request assigned to a far vehicle moves to a nearer one at the next batch; riders keep their drops."""
    net = line_graph(9)
    pol = policy(net, rebalance=False)
    s = state(net, [veh(0, 0, onboard=[7], plan=(D(7), P(1))), veh(1, 7)], [waiting(1, 8)], [riding(7, 2, 0)])
    d = pol.decide(s, [Event(0.0, EventKind.WAKE)])
    assert d is not None and d.controls == {0: (D(7),), 1: (P(1),)}


def test_rebalancing_sends_idle_vehicles() -> None:
    """A request the full vehicle next to it cannot take within Ω (it must drop its rider first) and the idle
    vehicle cannot reach within Ω is left unassigned; the idle vehicle is sent to it, unless rebalance=false."""
    net = line_graph(9)
    s = state(net, [veh(0, 1, onboard=[7], plan=(D(7),), capacity=1), veh(1, 8)], [waiting(1, 0)],
              [riding(7, 4, 0)])
    d = policy(net, max_wait_s=3.0).decide(s, [Event(0.0, EventKind.WAKE)])
    assert d is not None and d.controls == {1: (P(1),)} and d.stats["rebalanced"] == 1
    assert d.stats["unassigned"] == 1
    d = policy(net, max_wait_s=3.0, rebalance=False).decide(s, [Event(0.0, EventKind.WAKE)])
    assert d is not None and d.controls == {} and d.stats["rebalanced"] == 0
    assert rebalance(s, {0: (D(7),), 1: ()}, [1]) == {1: (P(1),)}


def test_limits_are_relaxed_and_counted() -> None:
    """A request no vehicle reaches within Ω loses its waiting limit and is still served; a rider whose Δ the current
    order misses gets that order's arrival; both counted."""
    net = line_graph(9)
    s = state(net, [veh(0, 0, onboard=[7], plan=(D(7),))], [waiting(1, 8)], [riding(7, 3, 0)], t=10.0)
    limits = batch_limits(s, 5.0)
    assert limits.relaxed.tolist() == [True] and limits.pick_deadline.tolist() == [math.inf]
    pol = policy(net, max_wait_s=5.0, max_delay_s=1.0)
    d = pol.decide(s, [Event(10.0, EventKind.WAKE)])
    assert d is not None and d.controls == {0: (D(7), P(1))}
    assert d.stats["relaxed_requests"] == 1 and d.stats["relaxed_riders"] == 1
    assert pol.counters["relaxed_requests"] == 1 and pol.counters["relaxed_riders"] == 1


def test_age_weight_prefers_the_long_waiting() -> None:
    """One seat, an old request 4 s away and a new one 1 s away: age_weight=0 takes the new one (it saves
    203 s of waiting against a c_ko 200 s higher), age_weight=1 the old one (its c_ko is 400 s higher)."""
    net = line_graph(9)
    s = state(net, [veh(0, 4, capacity=1)], [waiting(1, 0, phi=0.0), waiting(2, 5, phi=200.0)], t=200.0)
    for alpha, want in ((0.0, 2), (1.0, 1)):
        d = policy(net, age_weight=alpha, rebalance=False).decide(s, [Event(200.0, EventKind.WAKE)])
        assert d is not None and d.controls == {0: (P(want),)}


def test_overload_run_serves_everyone() -> None:
    """One two-seat vehicle and twenty requests in 100 s, Ω = 60 s: limits are relaxed and everyone served."""
    rng = np.random.default_rng(11)
    net = grid_network(3, 3, 100.0)
    req = Requests(np.sort(rng.uniform(0, 100, 20)).round(), tuple(quarter_point(net, rng) for _ in range(20)),
                   tuple(quarter_point(net, rng) for _ in range(20)), source="random")
    pol = make_rtv(max_wait_s=60.0)
    res = simulate(net, Fleet([2], [10.0], (node_point(4),)), req, pol, Objective(), stop=StopRule(end_time=3000.0),
                   seed=1, check=True)
    assert (res.events["event"] == "dropoff").sum() == len(req)
    assert pol.counters["relaxed_requests"] > 0


def test_parameters_by_name_and_refusals() -> None:
    """Text parameters are converted by type; bad ones are one-line InputErrors naming the parameter."""
    pol = make_rtv(max_wait_s="300", batch_s="15", rebalance="false", max_trips="none")
    assert (pol.params.max_wait_s, pol.params.batch_s, pol.params.rebalance, pol.params.max_trips) == (
        300.0, 15.0, False, None)
    for bad, name in (({"batch_s": "0"}, "batch_s"), ({"max_wait_s": "inf"}, "max_wait_s"),
                      ({"max_trips": "-1"}, "max_trips"), ({"solver": "cbc"}, "solver"),
                      ({"exact_size": "0"}, "exact_size"), ({"max_vehicles": "1.5"}, "max_vehicles"),
                      ({"max_requests": "0"}, "max_requests"),
                      ({"max_wiat_s": "1"}, "max_wiat_s"), ({"tie_s": "-1"}, "tie_s"),
                      ({"age_weight": "-1"}, "age_weight")):
        with pytest.raises(InputError, match=name) as info:
            make_rtv(**bad)
        assert "\n" not in str(info.value)
    with pytest.raises(InputError, match="before start"):
        RTVPolicy().decide(state(line_graph(2), [veh(0, 0)]), [])


def test_trip_table_is_canonical() -> None:
    """Trips are ordered by vehicle, size and requests whatever order the vehicles come in."""
    net = line_graph(6)
    s = state(net, [veh(0, 0, capacity=2), veh(1, 5, capacity=2)], [waiting(1, 1), waiting(2, 4)])
    batch = build_batch(s, {0: (), 1: ()}, ORACLE, RTVParams())
    again = trip_table(tuple(reversed(batch.vehicles)), batch.table.requests, batch.table.penalty)
    keys = [(int(j), len(t), t) for j, t in zip(batch.table.vehicle.tolist(), batch.table.trips, strict=True)]
    assert keys == sorted(keys) and again.trips == batch.table.trips


# ------------------------------------------------------------------------------ runs and checks
def test_rsopt_run_serves_everyone_and_is_reproducible(tmp_path: Path) -> None:
    """`rsopt run` of rtv on grid-11 twice with one seed writes the same passengers.csv; every passenger who
    requested in the first 600 s of the 1,200 s run was delivered."""
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        assert main(["run", "--instance", "grid-11", "--method", "rtv:batch_s=20", "--seed", "4", "--end-time",
                     "1200", "--warmup", "0", "--out", str(out)]) == 0
        outs.append((out / "passengers.csv").read_bytes())
    assert outs[0] == outs[1]
    import pandas as pd

    p = pd.read_csv(tmp_path / "run0" / "passengers.csv")
    early = p[p["request_s"] <= 600.0]
    assert len(early) > 10 and (early["status"] == "delivered").all()


def test_check_method_passes_under_both_engines() -> None:
    """`rsopt check-method rtv`: no check fails under the built-in engine and the sumo engine."""
    results = check_method("rtv")
    assert not [r.line() for r in results if r.status is Status.FAIL]
    assert any(r.case.startswith("builtin") and r.status is Status.OK for r in results)


def test_highspy_solves_after_another_highs_user_in_the_process() -> None:
    """HiGHS's thread scheduler is global to a process: rtv must solve after a cvxpy HiGHS solve with
    the default threads (as when fh-milp ran first in the same sweep worker), in a fresh process."""
    code = """
import cvxpy as cp, numpy as np
x = cp.Variable(3, boolean=True)
cp.Problem(cp.Minimize(np.array([1.0, 2.0, 3.0]) @ x), [cp.sum(x) >= 1]).solve(solver=cp.HIGHS)
from tests.support.insertion import ORACLE
from tests.support.rtv import random_params, random_state
from rsopt.baselines.rtv import build_batch, solve_ilp
rng = np.random.default_rng(5)
s = random_state(rng)
table = build_batch(s, {j: v.plan for j, v in s.vehicles.items()}, ORACLE, random_params(rng)).table
print(solve_ilp(table, solver="highspy", scale=0.05).status.value)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == "optimal"
