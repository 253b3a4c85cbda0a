"""The RV and RTV graphs of trip-vehicle assignment (Alonso-Mora et al., PNAS 2017; ``docs/rtv.md``).

One batch sees the waiting requests ``R`` (assigned ones included) and the vehicles with their riders.
rsopt learns a destination only at the pickup (A17), so a trip ``T ⊆ R`` is a set of *pickups*: a
vehicle's plan for ``T`` interleaves the picks of ``T`` with the drops of its riders, the riders' drops
kept in their current order, and a picked passenger keeps its seat to the end of the plan (A31). A
plan is *feasible* when the load stays within the capacity at every stop, every pick ``q`` is reached
by its deadline ``L_q`` and every rider's drop ``i`` by its deadline ``D_i`` (:class:`Limits`).

* **RV graph.** ``(v, r)`` when ``v`` can serve ``{r}``; before any stop table is built, pairs with
  ``t + τ_v(x_v, o_r) > L_r`` are pruned (exact, by the triangle inequality) and every request keeps
  only its ``max_vehicles`` nearest vehicles and every vehicle its ``max_requests`` nearest requests (by
  direct time, ties by id; not exact, size caps).
  ``(r1, r2)`` when a virtual empty vehicle at one origin at time ``t``, at the fleet's top speed, can
  pick both by their deadlines (exact: any vehicle serving both is no earlier).
* **RTV graph, by size.** Size 1 is the RV edges of ``v``; a candidate of size ``k ≥ 2`` is kept only
  if every sub-trip of size ``k−1`` is a trip of ``v`` (and, at ``k = 2``, an RR edge joins the two),
  and then only if ``v`` can serve it. Removing a pick from a feasible plan keeps it feasible (every
  later stop comes no later, the load is lower), so the pruning loses no trip.
* **Stop order.** Up to ``exact_size`` picks every order of the picks at every interleaving with the
  drops is evaluated (exact given the riders' order); beyond, the missing pick of each sub-trip of size
  ``k−1`` is inserted at every position of that sub-trip's best plan (insertion, not exact).
  Ties go to the first order in that enumeration (picks in lexicographic order, earliest interleaving).
* **Budget.** At most ``max_trips`` trips of size ≥ 2 per vehicle: at each size the feasible trips are
  kept by least ``J − Σ_{r∈T} value_r`` first (``value`` the ILP's cost of leaving a request out, so
  the trips the ILP would gain most from; ties by request ids) until the budget is spent; the rest are
  counted as cut and
  no larger trip of that vehicle is generated.

Everything is vectorized per vehicle and trip size over :func:`rsopt.baselines.insertion.evaluate`, with the
distances from ``state.network.distance_matrix`` (the planning network, which under the sumo engine is
not the instance's graph).

**The run's deadlines** (service guarantees, ``RunSetup.limits``): with ``run_deadlines`` the deadlines
are the passengers' own (``PassengerView.pickup_deadline`` and ``dropoff_deadline``) instead of ``Ω``
and ``Δ``, and a pickup deadline is never relaxed (the policy rejects what cannot meet it). The drop
insertion at a pickup that keeps those deadlines is the one of every method:
:func:`rsopt.baselines.insertion.insert_missing_drops` with ``deadlines``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from rsopt.baselines.insertion import StopTable, evaluate, fill, interleavings, stop_table
from rsopt.core.model import Objective, Plan, StateView, Stop, StopKind
from rsopt.core.tolerance import tolerances


@dataclass(frozen=True, eq=False)
class Limits:
    """The deadlines of one batch.

    Attributes
    ----------
    requests
        Waiting request ids, ascending.
    pick_deadline
        ``L_r`` of every request (aligned with ``requests``): ``φ_r + Ω``, or ``inf`` for a request no
        vehicle can reach by then even driving straight to it, ``t + min_v τ_v(x_v, o_r) > φ_r + Ω``: it
        has no waiting limit any more, and its cost of staying unassigned grows with its wait (the
        relaxed rule of ``docs/rtv.md``).
    relaxed
        Which requests had their waiting limit relaxed at this batch.
    tau
        Direct travel times ``τ_v(x_v, o_r)``, shape ``(vehicles, requests)``, rows in ``vehicles``.
    vehicles
        The vehicle ids of ``tau``'s rows: vehicles in service and not leaving, ascending.
    """

    requests: np.ndarray
    pick_deadline: np.ndarray
    relaxed: np.ndarray
    tau: np.ndarray
    vehicles: tuple[int, ...]


def batch_limits(state: StateView, max_wait_s: float, *, run_deadlines: bool = False) -> Limits:
    """Waiting deadlines of every waiting request, relaxed where no vehicle can meet them.

    With ``run_deadlines`` they are the run's (``PassengerView.pickup_deadline``), never relaxed, and
    ``max_wait_s`` is not used.
    """
    t = float(state.time)
    req = np.array(sorted(state.waiting), dtype=np.int64)
    vids = tuple(j for j in sorted(state.vehicles) if not state.vehicles[j].leaving)
    if len(req) == 0 or not vids:
        tau = np.zeros((len(vids), len(req)))
    else:
        dist = state.network.distance_matrix([state.vehicles[j].position for j in vids],
                                             [state.waiting[int(q)].origin for q in req])
        speed = np.array([state.vehicles[j].speed for j in vids], dtype=np.float64)
        tau = dist / speed[:, None]
    if run_deadlines:
        deadline = np.array([state.waiting[int(q)].pickup_deadline for q in req], dtype=np.float64)
        return Limits(req, deadline, np.zeros(len(req), dtype=bool), tau, vids)
    phi = np.array([state.waiting[int(q)].request_time for q in req], dtype=np.float64)
    deadline = phi + max_wait_s
    earliest = t + (tau.min(axis=0) if len(vids) else np.full(len(req), np.inf))
    relaxed = np.isfinite(earliest) & (earliest > deadline + tolerances(deadline))
    deadline = np.where(relaxed, np.inf, deadline)
    return Limits(req, deadline, relaxed, tau, vids)


def rr_edges(state: StateView, limits: Limits) -> np.ndarray:
    """``(R, R)`` booleans: a virtual empty vehicle at one origin at time ``t`` can pick up both.

    The virtual vehicle drives at the fleet's top speed, so no real vehicle serves a pair it cannot.
    """
    n = len(limits.requests)
    if n == 0:
        return np.zeros((0, 0), dtype=bool)
    speeds = [v.speed for v in state.vehicles.values()]
    top = max(speeds) if speeds else 1.0
    origins = [state.waiting[int(q)].origin for q in limits.requests]
    tau = state.network.distance_matrix(origins, origins) / top
    t = float(state.time)
    dl = limits.pick_deadline
    # Order a -> b: pick a at t (its deadline is never before t), then b at t + τ(a, b).
    ab = t + tau <= dl[None, :] + tolerances(dl)[None, :]
    out = ab | ab.T
    np.fill_diagonal(out, False)
    return out


def rider_deadlines(state: StateView, vehicle: int, drops: Sequence[Stop], max_delay_s: float, *,
                    run_deadlines: bool = False) -> np.ndarray:
    """``φ_i + τ(o_i, d_i) + Δ`` of every rider's drop in ``drops``: the nominal drop deadlines.

    With ``run_deadlines`` they are the run's (``PassengerView.dropoff_deadline``), and ``max_delay_s``
    is not used.
    """
    if run_deadlines:
        return np.array([state.onboard[s.passenger].dropoff_deadline for s in drops], dtype=np.float64)
    v = state.vehicles[vehicle]
    out = np.empty(len(drops))
    for k, s in enumerate(drops):
        p = state.onboard[s.passenger]
        assert p.destination is not None  # a rider's destination is known
        out[k] = p.request_time + state.network.distance(p.origin, p.destination) / v.speed + max_delay_s
    return out


@dataclass(frozen=True, eq=False)
class VehicleTrips:
    """The trips of one vehicle and its empty trip.

    Attributes
    ----------
    vehicle
        The vehicle id.
    trips
        Request ids of every trip, ascending within a trip; trips by size, then in the order kept.
    cost
        ``J`` of every trip's best plan (weighted waiting of its picks and riding of the riders).
    plans
        The best plan of every trip.
    empty_plan, empty_cost
        The empty trip: the riders' drops in their current order, and its ``J``.
    relaxed_riders
        Riders whose drop deadline was relaxed to their arrival in the empty trip.
    cut
        Feasible trips left out by the budget.
    budget_hit
        Whether the budget stopped the generation.
    candidates
        Candidate trips evaluated (stop tables' sequences are counted in ``sequences``).
    sequences
        Stop sequences evaluated.
    """

    vehicle: int
    trips: tuple[tuple[int, ...], ...]
    cost: np.ndarray
    plans: tuple[Plan, ...]
    empty_plan: Plan
    empty_cost: float
    relaxed_riders: tuple[int, ...]
    cut: int
    budget_hit: bool
    candidates: int
    sequences: int


@lru_cache(maxsize=16)
def _permutations(k: int) -> np.ndarray:
    out = np.array(list(itertools.permutations(range(k))), dtype=np.int64).reshape(-1, k)
    out.setflags(write=False)
    return out


def _deadlines(table: StopTable, n: int, rider_dl: np.ndarray, pick_dl: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Deadlines of the table's stops (riders' drops first, then picks); relax riders the empty trip misses."""
    base = evaluate(table, np.arange(n)[None]) if n else None
    dl = np.concatenate([rider_dl, pick_dl]).astype(np.float64)
    relaxed: list[int] = []
    if base is not None:
        keep = base.arrival[0]
        late = keep > rider_dl + tolerances(rider_dl)
        for k in np.flatnonzero(late):
            relaxed.append(table.stops[int(k)].passenger)
        dl[:n] = np.where(late, keep, rider_dl)
    return dl, relaxed


def best_sequences(table: StopTable, deadline: np.ndarray, seqs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For sequences of shape ``(C, S, L)``: the index of each candidate's best feasible one and its ``J``.

    ``inf`` cost (and index 0) where a candidate has no feasible sequence. Ties within tolerance go to
    the first sequence.
    """
    c, s, length = seqs.shape
    if c == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    ev = evaluate(table, seqs.reshape(-1, length))
    dl = deadline[seqs.reshape(-1, length)]
    ok = ev.feasible & np.all(ev.arrival <= dl + tolerances(dl), axis=1) & np.isfinite(ev.cost)
    cost = np.where(ok, ev.cost, np.inf).reshape(c, s)
    low = cost.min(axis=1)
    finite = np.isfinite(low)
    best = np.argmax(cost <= np.where(finite, low + tolerances(low), np.inf)[:, None], axis=1)
    return np.where(finite, best, 0), np.where(finite, low, np.inf)


def vehicle_trips(
    state: StateView,
    vehicle: int,
    drops: Plan,
    candidates: Sequence[int],
    pick_deadline: Mapping[int, float],
    rr: np.ndarray | None,
    objective: Objective,
    *,
    max_delay_s: float,
    exact_size: int,
    max_trips: int | None,
    value: Mapping[int, float] | None = None,
    run_delay: bool = False,
) -> VehicleTrips:
    """Every trip of ``vehicle`` over the requests ``candidates`` (ascending), built by size.

    ``rr[a, b]`` tells whether candidates ``a`` and ``b`` (positions in ``candidates``) share an RR edge;
    ``None`` accepts every pair (the exhaustive check of the tests). ``drops`` are the riders' drops in
    their current order. ``value`` (by request, default 0) ranks the trips the budget keeps. With
    ``run_delay`` the riders' drop deadlines are the run's (:func:`rider_deadlines`).
    """
    v = state.vehicles[vehicle]
    cands = [int(q) for q in candidates]
    n, m = len(drops), len(cands)
    table = stop_table(state, vehicle, (*drops, *(Stop.pick(q) for q in cands)), objective)
    rider_dl = rider_deadlines(state, vehicle, drops, max_delay_s, run_deadlines=run_delay)
    deadline, relaxed = _deadlines(table, n, rider_dl, np.array([pick_deadline[q] for q in cands], dtype=np.float64))
    base = np.arange(n, dtype=np.int64)
    empty_cost = float(evaluate(table, base[None]).cost[0]) if n else 0.0
    trips: list[tuple[int, ...]] = []
    costs: list[float] = []
    plans: list[Plan] = []
    best_seq: dict[tuple[int, ...], np.ndarray] = {}
    cut = n_cand = n_seq = 0
    budget_hit = False
    left = math.inf if max_trips is None else max_trips
    worth = np.array([0.0 if value is None else value.get(q, 0.0) for q in cands], dtype=np.float64)
    level: list[tuple[int, ...]] = [(x,) for x in range(m)]
    singles: list[int] = []
    for k in range(1, int(v.capacity) + 1):
        if not level:
            break
        cand = np.array(level, dtype=np.int64).reshape(len(level), k)
        if k <= exact_size:
            template = interleavings(n, k)
            new = (n + cand)[:, _permutations(k)].reshape(-1, k)  # (C·k!, k): every order of the picks
            seqs = fill(template, base, new).reshape(len(cand), -1, n + k)
        else:
            seqs = _insertion_sequences(cand, best_seq, n)
        n_cand += len(cand)
        n_seq += seqs.shape[0] * seqs.shape[1]
        idx, cost = best_sequences(table, deadline, seqs)
        feasible = np.flatnonzero(np.isfinite(cost))
        if k >= 2:
            # Most useful to the ILP first, ties by the trip's requests (level is in lexicographic order).
            net = cost[feasible] - worth[cand[feasible]].sum(axis=1)
            feasible = feasible[np.lexsort((feasible, net))]
            if len(feasible) > left:
                cut += int(len(feasible) - left)
                budget_hit = True
                feasible = np.sort(feasible[: int(left)])
            left -= len(feasible)
        kept: list[tuple[int, ...]] = []
        for r in feasible.tolist():
            local = level[r]
            seq = seqs[r, idx[r]]
            best_seq[local] = seq
            kept.append(local)
            trips.append(tuple(cands[x] for x in local))
            costs.append(float(cost[r]))
            plans.append(table.plan(seq))
        if k == 1:
            singles = [t[0] for t in kept]
        if budget_hit or left <= 0:
            budget_hit = budget_hit or (left <= 0 and k < v.capacity)
            break
        level = _next_level(kept, singles, rr)
    return VehicleTrips(
        vehicle=vehicle, trips=tuple(trips), cost=np.array(costs, dtype=np.float64), plans=tuple(plans),
        empty_plan=tuple(drops), empty_cost=empty_cost, relaxed_riders=tuple(relaxed), cut=cut,
        budget_hit=budget_hit, candidates=n_cand, sequences=n_seq,
    )


def _next_level(kept: list[tuple[int, ...]], singles: list[int], rr: np.ndarray | None) -> list[tuple[int, ...]]:
    """Candidates of the next size: a kept trip plus a larger single, every sub-trip kept (and RR at size 2)."""
    have = set(kept)
    out: list[tuple[int, ...]] = []
    for trip in kept:
        for x in singles:
            if x <= trip[-1]:
                continue
            if len(trip) == 1:
                if rr is not None and not rr[trip[0], x]:
                    continue
            elif any(trip[:i] + trip[i + 1:] + (x,) not in have for i in range(len(trip))):
                continue
            out.append((*trip, x))
    out.sort()
    return out


def _insertion_sequences(cand: np.ndarray, best_seq: Mapping[tuple[int, ...], np.ndarray], n: int) -> np.ndarray:
    """For each candidate, its missing pick inserted at every position of each sub-trip's best plan."""
    c, k = cand.shape
    out = np.empty((c, k * (n + k), n + k), dtype=np.int64)
    template = interleavings(n + k - 1, 1)
    for r in range(c):
        trip = tuple(int(x) for x in cand[r])
        for i in range(k):
            sub = trip[:i] + trip[i + 1:]
            out[r, i * (n + k):(i + 1) * (n + k)] = fill(template, best_seq[sub], np.array([[n + trip[i]]]))[0]
    return out


def rv_candidates(state: StateView, limits: Limits, max_vehicles: int, max_requests: int,
                  current: Mapping[int, set[int]], age_weight: float = 0.0) -> dict[int, list[int]]:
    """The RV graph before the stop tables: for every vehicle, the requests it may reach in time.

    A request keeps its ``max_vehicles`` nearest vehicles that reach its origin by its deadline (direct
    time, ties by id), and a vehicle keeps at most ``max_requests`` of those edges: the requests of least
    ``τ_v(x_v, o_r) − age_weight · (t − φ_r)`` (ties by id), so that under overload a request that has
    waited long is not always beaten by nearer new ones (the same trade as the ILP's ``c_ko``). A vehicle
    also keeps the requests assigned to it (``current``) that it can reach in time, beyond both caps, so
    that it may keep them.
    """
    t = float(state.time)
    out: dict[int, list[int]] = {j: [] for j in limits.vehicles}
    if len(limits.requests) == 0 or not limits.vehicles:
        return out
    dl = limits.pick_deadline
    reach = np.isfinite(limits.tau) & (t + limits.tau <= dl[None, :] + tolerances(dl)[None, :])
    edges = np.zeros_like(reach)
    vrank = np.arange(len(limits.vehicles))
    for c in range(len(limits.requests)):
        rows = np.flatnonzero(reach[:, c])
        if len(rows) > max_vehicles:
            rows = rows[np.lexsort((vrank[rows], limits.tau[rows, c]))[:max_vehicles]]
        edges[rows, c] = True
    col = {int(q): c for c, q in enumerate(limits.requests)}
    age = t - np.array([state.waiting[int(q)].request_time for q in limits.requests], dtype=np.float64)
    for row, j in enumerate(limits.vehicles):
        cols = np.flatnonzero(edges[row])
        if len(cols) > max_requests:
            rank = limits.tau[row, cols] - age_weight * age[cols]
            cols = cols[np.lexsort((cols, rank))[:max_requests]]
        keep = set(cols.tolist())
        keep.update(col[q] for q in current.get(j, ()) if q in col and reach[row, col[q]])
        out[j] = [int(limits.requests[c]) for c in sorted(keep)]
    return out


def drop_list(plan: Plan) -> Plan:
    """The drops of a plan in order: the empty trip of its vehicle."""
    return tuple(s for s in plan if s.kind is StopKind.DROP)


def too_late(state: StateView, plans: Mapping[int, Plan], next_batch: float) -> list[int]:
    """Waiting requests no plan picks whose pickup deadline comes no later than ``next_batch``, ascending:
    no batch (or epoch) can assign them in time any more, since at that time the engine rejects them first
    (its pickup-deadline rejections come before the decision)."""
    picked = {s.passenger for plan in plans.values() for s in plan if s.kind is StopKind.PICK}
    return sorted(q for q, p in state.waiting.items() if q not in picked and p.pickup_deadline <= next_batch)


__all__ = [
    "Limits",
    "VehicleTrips",
    "batch_limits",
    "best_sequences",
    "drop_list",
    "rider_deadlines",
    "rr_edges",
    "rv_candidates",
    "too_late",
    "vehicle_trips",
]
