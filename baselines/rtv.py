"""Trip-vehicle assignment (Alonso-Mora, Samaranayake, Wallar, Frazzoli, Rus, PNAS 114(3), 2017): method ``rtv``.

Every ``batch_s`` seconds the waiting requests (those assigned but not yet picked up included, so they
may change vehicle) are assigned to vehicles as whole *trips*; riders on board stay where they are:

1. RV and RTV graphs (:mod:`rsopt.baselines.rtv_trips`): the trips every vehicle can serve within the
   waiting limit ``Ω`` of their requests and the delay limit ``Δ`` of its riders, each with its best
   stop order and its cost ``c(T, v) = J(plan) − J(empty trip)``, where ``J`` is the ω-weighted
   waiting of the picks and riding of the riders, the terms of WS (``rsopt.baselines.insertion``).
2. The ILP over binaries ``ε_{T,v}`` and ``χ_r`` (request left unassigned)::

       min  Σ c(T,v) ε_{T,v} + Σ_r c_ko,r χ_r
       s.t. Σ_T ε_{T,v} ≤ 1  ∀v    (else v keeps its empty trip: its riders' drops)
            Σ_{(T,v) ∋ r} ε_{T,v} + χ_r = 1  ∀r
       c_ko,r = μ_w (unassigned_s + (1 + age_weight)(t − φ_r))

   solved by HiGHS through ``highspy`` directly, warm-started from the greedy assignment (trips by size
   descending, then cost, then vehicle and request ids, taken while their vehicle and requests are free).
   ``highspy`` rather than cvxpy: on the largest batch of a ``nyc-midtown-1000`` run (6,584 trips,
   ``benchmarks/bench_rtv.py --ilp``, ``benchmarks/results/rtv_midtown_1000.txt``) highspy took 0.32 s
   and cvxpy 3.14 s for the same optimum. Both end in the same HiGHS, so the difference is cvxpy's own
   work of building and canonicalizing the problem, and cvxpy passes HiGHS no MIP start; the model here
   already is a sparse matrix, so passing it is all that is
   needed. ``solver=cvxpy`` keeps the cvxpy path for that comparison. A solve that fails or stops at
   its time limit falls back to the greedy assignment (``fallback`` in the decision log, counted in
   the run's ``fallbacks``).
   Ties: every trip's coefficient carries ``tie_s · (1 + rank/n)`` weighted seconds, ``rank`` its
   place in the order (vehicle id, trip size, request ids), so that of equal assignments the one with
   lower vehicles and requests wins, the same for every solver.
3. Rebalancing (``rebalance``): idle vehicles (nothing planned) are matched to the requests still
   unassigned at least total travel time, ``min(#idle, #unassigned)`` pairs; the matching LP is
   totally unimodular, and solved exactly as the assignment problem it is
   (``scipy.optimize.linear_sum_assignment``). rsopt moves a vehicle only toward a stop, so a matched
   vehicle is sent to pick the request up; the request stays waiting, so the next batch may give it
   to another vehicle.

No request is lost: a request no vehicle can reach by ``φ_r + Ω`` even driving straight to it has no
waiting limit from then on, and its ``c_ko`` grows with its wait (``age_weight``); a rider whose ``Δ`` its vehicle's
current drop order already misses gets that order's arrival as its deadline. Both are counted
(``relaxed_requests``, ``relaxed_riders`` in the decision log). Between batches a pickup gets its drop
inserted at the cheapest position, as in GH and ``fh-milp``.

**Service guarantees** (``RunSetup.limits``, ``rsopt run --max-wait/--max-delay``). Without them (the
default) everything above holds as written. With them:

- Deadlines: a request's pickup deadline ``L_r`` is the run's (``PassengerView.pickup_deadline``) when
  the run sets a maximum wait, and it is never relaxed; a rider's drop deadline ``D_i`` is the run's
  (``PassengerView.dropoff_deadline``) when the run sets a maximum delay (a rider whose drop the current
  drop order already misses still gets that arrival as its deadline: it is on board, it cannot be
  rejected). ``max_wait_s`` and ``max_delay_s`` then mean nothing in the dimension the run bounds: the
  run's limit wins, also over a value given explicitly (which logs a warning at the start), since the
  run's guarantees are what every method is held to. In a dimension the run leaves unbounded (only
  ``--max-delay``, say) the parameter keeps its role above, relaxed as above.
- Rejection (only with a run maximum wait): at a batch, a request the assignment leaves unassigned is
  rejected (``Decision.reject``) when no vehicle has a feasible trip with it (it is in no RTV edge,
  and no size cap, ``max_vehicles`` or ``max_requests``, cut an edge that might have had one: such a
  request is retried instead), or when its pickup deadline comes no later than the next batch (it
  cannot be assigned in time any more). Between batches (a request arriving, a pickup) the second
  rule rejects a request no plan picks whose deadline comes before the next batch. Otherwise an
  unassigned request is retried at the next batch, as without limits.
- Rebalancing sends an idle vehicle only to a request it reaches by its pickup deadline.
- A pickup's drop is inserted by :func:`rsopt.baselines.insertion.insert_missing_drops` with ``deadlines``
  (the cheapest position at which every stop is on time, else one that keeps every pick on time with
  the least lateness of the drops), as in every method.

Under the free travel model a planned pick is made by its deadline, so few requests expire (the
engine's ``rejected_at_deadline``): only those a drop insertion had to delay.
"""

from __future__ import annotations

import logging
import math
import time as _time
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import highspy
import numpy as np
import scipy.sparse as sp
from scipy.optimize import linear_sum_assignment

from rsopt.baselines.insertion import changed_plans, insert_missing_drops
from rsopt.baselines.rtv_trips import (
    VehicleTrips,
    batch_limits,
    drop_list,
    rr_edges,
    rv_candidates,
    too_late,
    vehicle_trips,
)
from rsopt.core.errors import InputError
from rsopt.core.model import (
    NO_LIMITS,
    Decision,
    Event,
    Objective,
    Plan,
    RunSetup,
    ServiceLimits,
    StateView,
    Stop,
    StopKind,
    round_time,
)
from rsopt.core.native import start_highs_quietly
from rsopt.core.params import as_dict, check_range, configure
from rsopt.core.status import SolveStatus
from rsopt.core.tolerance import tolerances

start_highs_quietly()

log = logging.getLogger(__name__)

#: The ILP's backends.
SOLVERS = ("highspy", "cvxpy")

#: HiGHS's model statuses mapped to the project's own, at the one point where they enter.
_HIGHS_STATUS = {
    highspy.HighsModelStatus.kOptimal: SolveStatus.OPTIMAL,
    highspy.HighsModelStatus.kInfeasible: SolveStatus.INFEASIBLE,
}
#: cvxpy's statuses mapped likewise.
_CVXPY_STATUS = {
    cp.OPTIMAL: SolveStatus.OPTIMAL,
    cp.INFEASIBLE: SolveStatus.INFEASIBLE,
}


#: The bounds of :class:`RTVParams`' durations (seconds; a low of 0 is excluded), and why.
_BOUNDS = (
    ("batch_s", 1.0, 3600.0, "batches less than a second apart come faster than the clock's 1e-6 s rounding "
     "keeps apart; more than an hour apart, the run's requests wait for a batch it never reaches"),
    ("max_wait_s", 0.0, 86400.0, "a limit beyond a day is no limit"),
    ("max_delay_s", 0.0, 86400.0, "a limit beyond a day is no limit"),
    ("unassigned_s", 0.0, 86400.0, "a huge cost reaches HiGHS's infinity, 1e20, and breaks the ILP"),
    ("time_limit_s", 0.0, 86400.0, "a limit beyond a day is no limit"),
)


@dataclass(frozen=True)
class RTVParams:
    """Settings of ``rtv``.

    Attributes
    ----------
    batch_s
        Seconds between batches (the paper: 30), in [1, 3600]: batches less than a second apart come
        faster than the clock's 1e-6 s rounding keeps apart (1e-9 never moves the next batch past now)
        and slow a run a hundredfold; more than an hour apart, a run's requests wait for a batch it
        never reaches.
    max_wait_s
        ``Ω``: latest pickup ``φ_r + Ω`` (the paper's experiments: 2, 4, 5 or 7 min; 5 min here), in
        (0, 86400] s (a limit beyond a day is none). Not used when the run sets a maximum wait: its
        pickup deadlines are the constraint.
    max_delay_s
        ``Δ``: latest drop-off of a rider, ``φ_i + τ(o_i, d_i) + Δ`` (the paper: ``Δ = 2Ω``), in
        (0, 86400] s. Not used when the run sets a maximum delay: its drop-off deadlines are the constraint.
    max_vehicles
        RV edges kept per request: its nearest vehicles by direct time (ties by id).
    max_requests
        RV edges kept per vehicle: its nearest requests by direct time (ties by id), besides the
        requests assigned to it, which it always may keep.
    max_trips
        Budget: trips of size ≥ 2 kept per vehicle, least ``J − Σ c_ko`` first; ``none`` for no budget.
    exact_size
        Trips of up to this many pickups get every stop order; larger ones insertion.
    unassigned_s
        ``c_ko``: an unassigned request costs its weighted wait as if picked this many seconds from
        now..., in (0, 86400] s (HiGHS takes a cost of 1e20 for infinite: a huge one breaks the ILP).
    age_weight
        ``α``: ...plus ``α`` times its wait so far, so that a request that has waited long is preferred to
        new ones when not all can be served (and ranks nearer by ``α`` times its age in ``max_requests``);
        in [0, 100] (at 100 the age alone ranks; far beyond, the costs reach HiGHS's infinity).
    rebalance
        Send idle vehicles toward the requests left unassigned.
    solver
        ``highspy`` or ``cvxpy`` (both HiGHS).
    time_limit_s
        HiGHS's time limit per batch, in (0, 86400] s; reaching it falls back to the greedy assignment
        (a tiny limit makes every batch a counted fallback).
    tie_s
        The tie-breaking perturbation, in weighted seconds per trip (see the module docstring), in
        [0, 1]: a larger one outweighs the costs it should only break ties between.
    """

    batch_s: float = 30.0
    max_wait_s: float = 300.0
    max_delay_s: float = 600.0
    max_vehicles: int = 30
    max_requests: int = 30
    max_trips: int | None = 60
    exact_size: int = 3
    unassigned_s: float = 3600.0
    age_weight: float = 1.0
    rebalance: bool = True
    solver: str = "highspy"
    time_limit_s: float = 10.0
    tie_s: float = 1e-4

    def __post_init__(self) -> None:
        for name, low, high, why in _BOUNDS:
            check_range(getattr(self, name), low, high, what=f"rtv: {name}", why=why, low_open=low == 0.0,
                        param=name)
        for name, low in (("max_vehicles", 1), ("max_requests", 1), ("exact_size", 1)):
            v = getattr(self, name)
            if not (isinstance(v, int | np.integer) and not isinstance(v, bool) and v >= low):
                raise InputError(f"rtv: {name} {v!r} is not an integer >= {low}", param=name)
        if self.max_trips is not None and not (
            isinstance(self.max_trips, int | np.integer) and not isinstance(self.max_trips, bool)
            and self.max_trips >= 0
        ):
            raise InputError(f"rtv: max_trips {self.max_trips!r} is not an integer >= 0 or none", param="max_trips")
        if self.solver not in SOLVERS:
            raise InputError(f"rtv: solver {self.solver!r} is not one of {', '.join(SOLVERS)}", param="solver")
        check_range(self.age_weight, 0.0, 100.0, what="rtv: age_weight", unit="", param="age_weight",
                    why="at 100 the age alone ranks the requests")
        check_range(self.tie_s, 0.0, 1.0, what="rtv: tie_s", param="tie_s",
                    why="a larger perturbation outweighs the costs it only breaks ties between")
        if not isinstance(self.rebalance, bool):
            raise InputError(f"rtv: rebalance {self.rebalance!r} is not true or false", param="rebalance")


# ---------------------------------------------------------------------------------------- the ILP
@dataclass(frozen=True, eq=False)
class TripTable:
    """The RTV edges of one batch, in canonical order (vehicle id, trip size, request ids).

    Attributes
    ----------
    vehicle, trips, coef, plans
        One entry per RTV edge: vehicle id, requests, ``c(T, v)`` and the plan.
    requests, penalty
        The waiting requests (ascending) and their ``c_ko``.
    """

    vehicle: np.ndarray
    trips: tuple[tuple[int, ...], ...]
    coef: np.ndarray
    plans: tuple[Plan, ...]
    requests: np.ndarray
    penalty: np.ndarray

    def __len__(self) -> int:
        return len(self.vehicle)

    def objective(self, chosen: Sequence[int] | np.ndarray) -> float:
        """``Σ c(T, v)`` over ``chosen`` plus ``c_ko`` of every request they leave out."""
        chosen = np.asarray(chosen, dtype=np.int64)
        served = {q for k in chosen.tolist() for q in self.trips[k]}
        out = float(np.sum(self.coef[chosen])) if len(chosen) else 0.0
        return out + float(sum(p for q, p in zip(self.requests.tolist(), self.penalty.tolist(), strict=True)
                               if q not in served))


def trip_table(per_vehicle: Sequence[VehicleTrips], requests: np.ndarray, penalty: np.ndarray) -> TripTable:
    """All vehicles' trips in canonical order, with ``c(T, v)`` relative to each vehicle's empty trip."""
    rows = []
    for vt in sorted(per_vehicle, key=lambda x: x.vehicle):
        for k, trip in enumerate(vt.trips):
            rows.append((vt.vehicle, len(trip), trip, float(vt.cost[k]) - vt.empty_cost, vt.plans[k]))
    rows.sort(key=lambda r: (r[0], r[1], r[2]))
    return TripTable(
        vehicle=np.array([r[0] for r in rows], dtype=np.int64),
        trips=tuple(r[2] for r in rows),
        coef=np.array([r[3] for r in rows], dtype=np.float64),
        plans=tuple(r[4] for r in rows),
        requests=np.asarray(requests, dtype=np.int64),
        penalty=np.asarray(penalty, dtype=np.float64),
    )


def greedy(table: TripTable) -> np.ndarray:
    """The paper's greedy assignment: trips by size descending, then cost ascending, then canonical order,
    each taken while its vehicle and requests are free and it costs less than leaving its requests out."""
    pen = dict(zip(table.requests.tolist(), table.penalty.tolist(), strict=True))
    gain = np.array([table.coef[k] - sum(pen[q] for q in table.trips[k]) for k in range(len(table))])
    sizes = np.array([len(t) for t in table.trips], dtype=np.int64)
    order = np.lexsort((np.arange(len(table)), table.coef, -sizes))
    used_v: set[int] = set()
    used_r: set[int] = set()
    chosen = []
    for k in order.tolist():
        j, trip = int(table.vehicle[k]), table.trips[k]
        if j in used_v or used_r.intersection(trip) or gain[k] >= 0:
            continue
        used_v.add(j)
        used_r.update(trip)
        chosen.append(k)
    return np.array(sorted(chosen), dtype=np.int64)


@dataclass(frozen=True)
class Assignment:
    """The ILP's answer: chosen trips (indices into the table), objective, status, sizes and time."""

    chosen: np.ndarray
    objective: float
    status: SolveStatus
    raw_status: str
    columns: int
    rows: int
    solve_s: float


def _model(table: TripTable, tie_s: float, scale: float) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray, np.ndarray]:
    """Constraint matrix (vehicle rows, then request rows; ε columns, then χ), costs and row bounds."""
    n, m = len(table), len(table.requests)
    vehicles = np.unique(table.vehicle)
    sizes = np.array([len(t) for t in table.trips], dtype=np.int64)
    flat = np.fromiter((q for t in table.trips for q in t), dtype=np.int64, count=int(sizes.sum()))
    v_rows = np.searchsorted(vehicles, table.vehicle)
    r_rows = len(vehicles) + np.searchsorted(table.requests, flat)
    rows = np.concatenate([v_rows, r_rows, len(vehicles) + np.arange(m)])
    cols = np.concatenate([np.arange(n), np.repeat(np.arange(n), sizes), n + np.arange(m)])
    mat = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(vehicles) + m, n + m))
    cost = np.concatenate([table.coef / scale + tie_s * (1.0 + np.arange(n) / max(n, 1)), table.penalty / scale])
    lower = np.concatenate([np.zeros(len(vehicles)), np.ones(m)])
    upper = np.ones(len(vehicles) + m)
    return mat, cost, lower, upper


def _warm(table: TripTable, chosen: np.ndarray) -> np.ndarray:
    x = np.zeros(len(table) + len(table.requests))
    x[chosen] = 1.0
    served = {q for k in chosen.tolist() for q in table.trips[k]}
    x[len(table):] = [0.0 if q in served else 1.0 for q in table.requests.tolist()]
    return x


def solve_ilp(table: TripTable, *, solver: str = "highspy", time_limit_s: float = 10.0, tie_s: float = 1e-4,
              scale: float = 1.0, warm: np.ndarray | None = None) -> Assignment:
    """Solve the assignment ILP; raises ``RuntimeError`` unless HiGHS reports an optimum.

    ``scale`` divides every cost (the policy passes ``max(μ_w, μ_y)``, so that costs are weighted seconds
    and ``tie_s`` means seconds); ``warm`` is a starting assignment (indices into the table).
    """
    if len(table.requests) == 0:
        return Assignment(np.zeros(0, dtype=np.int64), 0.0, SolveStatus.OPTIMAL, "empty", 0, 0, 0.0)
    mat, cost, lower, upper = _model(table, tie_s, scale)
    start = _time.perf_counter()
    if solver == "highspy":
        x, status, raw = _solve_highspy(mat, cost, lower, upper, time_limit_s,
                                        None if warm is None else _warm(table, warm))
    elif solver == "cvxpy":
        x, status, raw = _solve_cvxpy(mat, cost, lower, upper, time_limit_s)
    else:
        raise InputError(f"rtv: solver {solver!r} is not one of {', '.join(SOLVERS)}", param="solver")
    solve_s = _time.perf_counter() - start
    if status is not SolveStatus.OPTIMAL or x is None:
        raise RuntimeError(f"rtv: HiGHS ({solver}) returned status {raw!r} on {len(table)} trips")
    chosen = np.flatnonzero(x[: len(table)] > 0.5)
    return Assignment(chosen, table.objective(chosen), status, raw, mat.shape[1], mat.shape[0], solve_s)


def _solve_highspy(mat: sp.csc_matrix, cost: np.ndarray, lower: np.ndarray, upper: np.ndarray, time_limit_s: float,
                   warm: np.ndarray | None) -> tuple[np.ndarray | None, SolveStatus, str]:
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("time_limit", float(time_limit_s))
    h.setOptionValue("mip_rel_gap", 0.0)
    h.setOptionValue("mip_abs_gap", 0.0)
    # No "threads" option: HiGHS's thread scheduler is global to the process and set by the first solve;
    # asking another count later makes run() fail (status "Not Set"), e.g. after fh-milp's cvxpy solves.
    h.setOptionValue("random_seed", 0)
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = mat.shape[1], mat.shape[0]
    lp.col_cost_ = cost
    lp.col_lower_ = np.zeros(mat.shape[1])
    lp.col_upper_ = np.ones(mat.shape[1])
    lp.row_lower_, lp.row_upper_ = lower, upper
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = mat.indptr.astype(np.int32)
    lp.a_matrix_.index_ = mat.indices.astype(np.int32)
    lp.a_matrix_.value_ = mat.data
    lp.integrality_ = [highspy.HighsVarType.kInteger] * mat.shape[1]
    h.passModel(lp)
    if warm is not None:
        sol = highspy.HighsSolution()
        sol.col_value = list(warm)
        h.setSolution(sol)
    h.run()
    ms = h.getModelStatus()
    status = _HIGHS_STATUS.get(ms, SolveStatus.ERROR)
    x = np.asarray(h.getSolution().col_value, dtype=np.float64) if status is SolveStatus.OPTIMAL else None
    return x, status, h.modelStatusToString(ms)


def _solve_cvxpy(mat: sp.csc_matrix, cost: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 time_limit_s: float) -> tuple[np.ndarray | None, SolveStatus, str]:
    x = cp.Variable(mat.shape[1], boolean=True)
    problem = cp.Problem(cp.Minimize(cost @ x), [mat @ x >= lower, mat @ x <= upper])
    problem.solve(solver=cp.HIGHS, mip_rel_gap=0.0, mip_abs_gap=0.0, time_limit=float(time_limit_s),
                  output_flag=False)
    status = _CVXPY_STATUS.get(problem.status, SolveStatus.ERROR)
    return (None if x.value is None else np.asarray(x.value)), status, str(problem.status)


# ---------------------------------------------------------------------------------------- rebalancing
def rebalance(state: StateView, plans: Mapping[int, Plan], unassigned: Sequence[int],
              deadline: Mapping[int, float] | None = None) -> dict[int, Plan]:
    """Idle vehicles (in service, not leaving, nothing planned) matched to unassigned requests at least
    total travel time; every matched vehicle is sent to pick its request up. Ties: lower ids first.

    With ``deadline`` (by request: the run's pickup deadlines) a vehicle is matched only to a request it
    reaches by its deadline.
    """
    idle = [j for j in sorted(state.vehicles) if not plans[j] and not state.vehicles[j].leaving
            and state.vehicles[j].capacity > state.vehicles[j].load]
    reqs = sorted(int(q) for q in unassigned)
    if not idle or not reqs:
        return {}
    dist = state.network.distance_matrix([state.vehicles[j].position for j in idle],
                                         [state.waiting[q].origin for q in reqs])
    tau = dist / np.array([state.vehicles[j].speed for j in idle])[:, None]
    finite = np.isfinite(tau)
    if deadline is not None:
        dl = np.array([deadline[q] for q in reqs], dtype=np.float64)
        finite &= float(state.time) + tau <= dl[None, :] + tolerances(dl)[None, :]
    big = (float(tau[finite].max()) + 1.0) * (len(idle) + len(reqs)) if finite.any() else 1.0
    rows, cols = linear_sum_assignment(np.where(finite, tau, big))
    return {idle[r]: (Stop.pick(reqs[c]),) for r, c in zip(rows.tolist(), cols.tolist(), strict=True) if finite[r, c]}


# ---------------------------------------------------------------------------------------- the policy
@dataclass(frozen=True, eq=False)
class Batch:
    """What one batch built: the trip table, per-vehicle trips and the counts for the decision log."""

    table: TripTable
    vehicles: tuple[VehicleTrips, ...]
    relaxed_requests: tuple[int, ...]
    rv_edges: int
    rr_edges: int
    #: With the run's pickup deadlines: the requests no vehicle has a trip with, no size cap having cut
    #: an RV edge of theirs (the policy rejects them). Empty without.
    unservable: tuple[int, ...] = ()


def build_batch(state: StateView, plans: Mapping[int, Plan], objective: Objective, params: RTVParams,
                run: ServiceLimits = NO_LIMITS) -> Batch:
    """The RV and RTV graphs of one batch and the ILP's table (``plans`` hold every rider's drop).

    ``run``: the run's service guarantees; each limit it sets replaces ``Ω`` or ``Δ`` (module docstring).
    """
    t = float(state.time)
    run_wait, run_delay = math.isfinite(run.max_wait_s), math.isfinite(run.max_delay_s)
    limits = batch_limits(state, params.max_wait_s, run_deadlines=run_wait)
    rr = rr_edges(state, limits)
    current = {j: {s.passenger for s in plans[j] if s.kind is StopKind.PICK} for j in limits.vehicles}
    cands = rv_candidates(state, limits, params.max_vehicles, params.max_requests, current, params.age_weight)
    dl = dict(zip(limits.requests.tolist(), limits.pick_deadline.tolist(), strict=True))
    col = {q: c for c, q in enumerate(limits.requests.tolist())}
    phi = np.array([state.waiting[int(q)].request_time for q in limits.requests], dtype=np.float64)
    penalty = objective.mu_w * (params.unassigned_s + (1.0 + params.age_weight) * (t - phi))
    value = dict(zip(limits.requests.tolist(), penalty.tolist(), strict=True))
    out = []
    for j in sorted(state.vehicles):
        drops = drop_list(plans[j])
        if state.vehicles[j].leaving:
            out.append(vehicle_trips(state, j, drops, [], dl, None, objective, max_delay_s=params.max_delay_s,
                                     exact_size=params.exact_size, max_trips=params.max_trips, run_delay=run_delay))
            continue
        qs = cands[j]
        ix = np.array([col[q] for q in qs], dtype=np.int64)
        out.append(vehicle_trips(state, j, drops, qs, dl, rr[np.ix_(ix, ix)], objective,
                                 max_delay_s=params.max_delay_s, exact_size=params.exact_size,
                                 max_trips=params.max_trips, value=value, run_delay=run_delay))
    table = trip_table(out, limits.requests, penalty)
    return Batch(table, tuple(out), tuple(int(q) for q in limits.requests[limits.relaxed]),
                 sum(len(v) for v in cands.values()), int(rr.sum()) // 2,
                 _unservable(t, limits.requests, limits.pick_deadline, limits.tau, limits.vehicles, cands, table)
                 if run_wait else ())


def _unservable(t: float, requests: np.ndarray, deadline: np.ndarray, tau: np.ndarray, vehicles: Sequence[int],
                cands: Mapping[int, Sequence[int]], table: TripTable) -> tuple[int, ...]:
    """The requests in no trip of ``table`` that every vehicle reaching them in time had as a candidate."""
    in_trip = {q for trip in table.trips for q in trip}
    reach = np.isfinite(tau) & (t + tau <= deadline[None, :] + tolerances(deadline)[None, :])
    offered = {j: set(cands[j]) for j in vehicles}
    return tuple(int(q) for c, q in enumerate(requests.tolist()) if q not in in_trip
                 and all(q in offered[vehicles[row]] for row in np.flatnonzero(reach[:, c]).tolist()))



class RTVPolicy:
    """Trip-vehicle assignment as a dispatch policy (method name ``rtv``).

    Parameters
    ----------
    params
        Settings; defaults in :class:`RTVParams`.
    given
        The names of the settings given explicitly (``make_rtv``'s overrides): one the run's limits
        override is named in a warning.
    """

    name = "rtv"
    node_arrival_epochs = False

    def __init__(self, params: RTVParams | None = None, given: Collection[str] = ()) -> None:
        self.params = params if params is not None else RTVParams()
        self._given = frozenset(given)
        self._limits = NO_LIMITS
        self._rejected = 0
        self._objective: Objective | None = None
        self._next: float | None = None
        self._faults = 0
        self._relaxed: set[int] = set()
        self._relaxed_riders: set[int] = set()
        self._cut = 0

    @property
    def parameters(self) -> dict[str, Any]:
        """The settings (recorded with every run)."""
        return as_dict(self.params)

    @property
    def counters(self) -> dict[str, int]:
        """Run totals: failed solves, requests and riders with a relaxed limit, trips cut by the budget
        (and, with service guarantees, the requests rejected)."""
        out = {"fallbacks": self._faults, "relaxed_requests": len(self._relaxed),
               "relaxed_riders": len(self._relaxed_riders), "cut_trips": self._cut}
        if self._limits.active:
            out["rejections"] = self._rejected
        return out

    def start(self, setup: RunSetup) -> None:
        self._limits = setup.limits
        self._rejected = 0
        for name, run in (("max_wait_s", setup.limits.max_wait_s), ("max_delay_s", setup.limits.max_delay_s)):
            if name in self._given and math.isfinite(run) and getattr(self.params, name) != run:
                log.warning("rtv: %s=%g is overridden by the run's limit of %g s",
                            name, getattr(self.params, name), run)
        self._objective = setup.objective
        self._next = None
        self._faults = 0
        self._relaxed = set()
        self._relaxed_riders = set()
        self._cut = 0

    def solve(self, table: TripTable, warm: np.ndarray, scale: float) -> Assignment:
        """The ILP of one batch (a seam for the tests, which make it fail)."""
        p = self.params
        return solve_ilp(table, solver=p.solver, time_limit_s=p.time_limit_s, tie_s=p.tie_s, scale=scale, warm=warm)

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        if self._objective is None:
            raise InputError("rtv: decide() called before start()")
        obj = self._objective
        t = float(state.time)
        plans = {j: v.plan for j, v in state.vehicles.items()}
        limits = self._limits
        run_wait = math.isfinite(limits.max_wait_s)
        drops, _ = insert_missing_drops(state, plans, obj, deadlines=limits.active)
        if self._next is not None and t < self._next - 1e-6:
            late = too_late(state, plans, self._next) if run_wait else []
            if not drops and not late:
                return None
            self._rejected += len(late)
            stats: dict[str, Any] = {"drops_inserted": drops, **({"rejected": len(late)} if run_wait else {})}
            return Decision(controls=changed_plans(state, plans), kind="insert-drop" if drops else "reject",
                            stats=stats, reject=late)

        self._next = round_time(t + self.params.batch_s)
        start = _time.perf_counter()
        batch = build_batch(state, plans, obj, self.params, limits)
        build_s = _time.perf_counter() - start
        table = batch.table
        warm = greedy(table)
        stats = {}
        try:
            choice = self.solve(table, warm, max(obj.mu_w, obj.mu_y))
            chosen = choice.chosen
            stats.update(status=choice.status.value, objective=choice.objective, solve_s=choice.solve_s,
                         rows=choice.rows, columns=choice.columns)
        except Exception as exc:  # noqa: BLE001 - a failed solve (status, time limit, crash) is counted, not fatal
            fault = f"HiGHS solve failed ({type(exc).__name__}: {(str(exc).strip() or '-').splitlines()[0][:200]})"
            self._faults += 1
            log.log(logging.WARNING if self._faults == 1 else logging.INFO,
                    "rtv at t=%g: %s; the greedy assignment is used", t, fault)
            chosen = warm
            stats.update(fallback="greedy", fault=fault, objective=table.objective(warm))
        new_plans = {vt.vehicle: vt.empty_plan for vt in batch.vehicles}
        for k in chosen.tolist():
            new_plans[int(table.vehicle[k])] = table.plans[k]
        served = {q for k in chosen.tolist() for q in table.trips[k]}
        unassigned = [q for q in table.requests.tolist() if q not in served]
        reject: list[int] = []
        if run_wait:
            cannot = set(batch.unservable)
            reject = [q for q in unassigned if q in cannot]
            offer = [q for q in unassigned if q not in cannot]
            deadline = {q: state.waiting[q].pickup_deadline for q in offer}
            moved = rebalance(state, new_plans, offer, deadline) if self.params.rebalance else {}
            new_plans.update(moved)
            reject = sorted({*reject, *too_late(state, new_plans, self._next)})
            self._rejected += len(reject)
            stats["rejected"] = len(reject)
        else:
            moved = rebalance(state, new_plans, unassigned) if self.params.rebalance else {}
            new_plans.update(moved)
        controls = changed_plans(state, new_plans)

        riders = {i for vt in batch.vehicles for i in vt.relaxed_riders}
        cut = sum(vt.cut for vt in batch.vehicles)
        self._relaxed.update(batch.relaxed_requests)
        self._relaxed_riders.update(riders)
        self._cut += cut
        sizes = np.bincount([len(tr) for tr in table.trips], minlength=2)[1:] if len(table) else np.zeros(1, int)
        stats.update(
            waiting=len(state.waiting), rv_edges=batch.rv_edges, rr_edges=batch.rr_edges, trips=len(table),
            trips_by_size="/".join(str(int(x)) for x in sizes), cut_trips=cut,
            budget_vehicles=sum(vt.budget_hit for vt in batch.vehicles),
            sequences=sum(vt.sequences for vt in batch.vehicles), build_s=build_s,
            greedy_objective=table.objective(warm), assigned=len(served), unassigned=len(unassigned),
            rebalanced=len(moved), relaxed_requests=len(batch.relaxed_requests), relaxed_riders=len(riders),
            relaxed_requests_total=len(self._relaxed), relaxed_riders_total=len(self._relaxed_riders),
            drops_inserted=drops,
        )
        return Decision(controls=controls, wake_at=self._next, kind="batch", stats=stats, reject=reject)


def make_rtv(**overrides: Any) -> RTVPolicy:
    """``rtv``: trip-vehicle assignment with :class:`RTVParams` defaults changed by ``overrides``."""
    return RTVPolicy(configure(RTVParams, overrides, method="rtv"), given=overrides)
