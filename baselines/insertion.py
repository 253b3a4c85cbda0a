"""Stop sequences of one vehicle: arrival times, load profile, cost and cheapest insertion.

GH and its cost are defined in docs/formulation.md, "The baselines".

A vehicle's sequences are built from a :class:`StopTable`: the stops they may contain, each with its
point, cost weight, load step and reference time, plus the distances between the vehicle's position
and all those points. A *sequence* is a row of indices into that table; many sequences of one length
are evaluated at once as a 2-D integer array, which is how the cheapest insertion of GH and the
column costs of the fixed-horizon MILP are computed.

For a sequence ``Σ`` started at time ``t`` from the vehicle's position ``x``::

    a(Σ_0) = t + d(x, c(Σ_0)) / v,   a(Σ_m) = a(Σ_{m-1}) + d(c(Σ_{m-1}), c(Σ_m)) / v
    load_m = N + Σ_{k<=m} (+1 for a pick, −1 for a drop)          (must stay in 0..C)
    J(Σ)   = Σ_{pick q} μ_w (a_q − φ_q) + Σ_{drop i} μ_y (a_i − ρ̃_i)

with ``ρ̃_i = ρ_i`` for a passenger on board and, for a passenger not yet picked up whose destination
is known (``dest_known_at_request``), the predicted arrival at ``pick i`` in the same sequence. A pick
whose drop is not in the sequence stays on board to the end, since the destination is unknown (A31).

Service guarantees (``ServiceLimits``): a stop's deadline (:func:`stop_deadlines`) is the passenger's
pickup deadline for a pick and its drop-off deadline for a drop. An insertion given deadlines
(:func:`insertion_deadlines`) keeps only the positions at which every stop of the new sequence arrives
by its deadline; a stop the current sequence already reaches late (a changed travel-time estimate, a
drop inserted as in :func:`insert_drop`) may not be delayed further. Without deadlines nothing of the
above is computed.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from rsopt.core.errors import InputError
from rsopt.core.model import Objective, Plan, StateView, Stop, StopKind
from rsopt.core.network import Point
from rsopt.core.tolerance import tolerance


def first_minimum(values: np.ndarray) -> int:
    """Index of the first entry within tolerance of the finite minimum, or -1 if none is finite.

    Costs that agree up to rounding are ties, and ties go to the earliest entry.
    """
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    if not finite.any():
        return -1
    best = float(values[finite].min())
    return int(np.flatnonzero(finite & (values <= best + tolerance(best)))[0])


@dataclass(frozen=True, eq=False)
class StopTable:
    """The stops one vehicle's sequences may contain, and the data needed to evaluate them.

    Attributes
    ----------
    stops
        The stops; a sequence refers to them by position in this tuple.
    time
        Start time of every sequence (s).
    speed
        Vehicle speed (m/s); ``τ = d / speed``.
    load, capacity
        Current load ``N_j`` and capacity ``C_j``.
    dist
        Distances (m), shape ``(S+1, S+1)``: index 0 is the vehicle's position, ``k+1`` is ``stops[k]``.
    weight
        ``μ_w`` for a pick, ``μ_y`` for a drop.
    ref
        Reference time of each stop's cost term: ``φ_q`` for a pick, ``ρ_i`` for a drop of a passenger
        on board, ``nan`` for a drop whose pick is in the table (then ``partner`` names it).
    step
        Load change at each stop: +1 pick, −1 drop.
    partner
        For a drop whose passenger is not yet on board, the table index of its pick; else -1.
    """

    stops: tuple[Stop, ...]
    time: float
    speed: float
    load: int
    capacity: int
    dist: np.ndarray
    weight: np.ndarray
    ref: np.ndarray
    step: np.ndarray
    partner: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.stops)
        dist = np.asarray(self.dist, dtype=np.float64)
        if dist.shape != (n + 1, n + 1):
            raise InputError(f"stop table: distances have shape {dist.shape}, expected {(n + 1, n + 1)}")
        arrays = {
            "weight": np.asarray(self.weight, dtype=np.float64),
            "ref": np.asarray(self.ref, dtype=np.float64),
            "step": np.asarray(self.step, dtype=np.int64),
            "partner": np.asarray(self.partner, dtype=np.int64),
        }
        for name, arr in arrays.items():
            if arr.shape != (n,):
                raise InputError(f"stop table: {name} has shape {arr.shape}, expected {(n,)}")
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise InputError(f"stop table: speed {self.speed!r} is not > 0")
        if not 0 <= self.load <= self.capacity:
            raise InputError(f"stop table: load {self.load} is not in 0..{self.capacity}")
        object.__setattr__(self, "dist", dist)
        for name, arr in arrays.items():
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return len(self.stops)

    def index(self, stop: Stop) -> int:
        """Position of ``stop`` in the table."""
        return self.stops.index(stop)

    def sequence(self, plan: Sequence[Stop]) -> np.ndarray:
        """The table indices of ``plan``'s stops."""
        return np.array([self.index(s) for s in plan], dtype=np.int64)

    def plan(self, seq: np.ndarray) -> Plan:
        """The stops of a sequence of table indices."""
        return tuple(self.stops[int(k)] for k in seq)


def stop_table(state: StateView, vehicle: int, stops: Sequence[Stop], objective: Objective) -> StopTable:
    """Build the :class:`StopTable` of ``vehicle`` over ``stops`` from a state view.

    A pick's point is the origin and its reference time the request time. A drop needs a known
    destination; its reference is the pickup time when the passenger is on board this vehicle, and
    otherwise the predicted arrival at the passenger's pick, which must then be in ``stops``.
    """
    try:
        v = state.vehicles[vehicle]
    except KeyError:
        raise InputError(f"stop table: vehicle {vehicle} is not active at t={state.time}") from None
    stops = tuple(stops)
    n = len(stops)
    points: list[Point] = [v.position]
    weight = np.empty(n)
    ref = np.empty(n)
    step = np.empty(n, dtype=np.int64)
    partner = np.full(n, -1, dtype=np.int64)
    for k, s in enumerate(stops):
        try:
            p = state.passenger(s.passenger)
        except KeyError:
            raise InputError(f"stop table: {s.kind.name.lower()} {s.passenger} is not a known passenger") from None
        if s.kind is StopKind.PICK:
            points.append(p.origin)
            weight[k], ref[k], step[k] = objective.mu_w, p.request_time, 1
            continue
        if p.destination is None:
            raise InputError(f"stop table: drop {s.passenger} has no known destination")
        points.append(p.destination)
        weight[k], step[k] = objective.mu_y, -1
        if p.vehicle == vehicle:
            ref[k] = p.pickup_time
        else:
            pick = Stop.pick(s.passenger)
            if pick not in stops:
                raise InputError(f"stop table: drop {s.passenger} is not on board vehicle {vehicle}")
            ref[k], partner[k] = math.nan, stops.index(pick)
    dist = state.network.distance_matrix(points, points)
    return StopTable(
        stops=stops,
        time=float(state.time),
        speed=float(v.speed),
        load=int(v.load),
        capacity=int(v.capacity),
        dist=dist,
        weight=weight,
        ref=ref,
        step=step,
        partner=partner,
    )


@dataclass(frozen=True, eq=False)
class SequenceEval:
    """Evaluation of a batch of equal-length sequences.

    Attributes
    ----------
    arrival
        Predicted arrival time at every stop, shape ``(B, L)``.
    load
        Load after every stop, shape ``(B, L)``.
    cost
        ``J(Σ)`` of every sequence, shape ``(B,)`` (``nan`` where a reference time is missing).
    feasible
        Load within ``0..C`` at every stop, every stop reachable, every drop of a passenger not on
        board after its pick; shape ``(B,)``.
    """

    arrival: np.ndarray
    load: np.ndarray
    cost: np.ndarray
    feasible: np.ndarray


def evaluate(table: StopTable, seqs: np.ndarray) -> SequenceEval:
    """Arrival times, load profiles, costs and capacity feasibility of sequences, vectorized.

    Parameters
    ----------
    seqs
        Table indices, shape ``(B, L)``; one sequence a row.
    """
    seqs = np.asarray(seqs, dtype=np.int64)
    if seqs.ndim != 2:
        raise InputError(f"sequences must be a 2-D array, got {seqs.ndim} dimensions")
    b, length = seqs.shape
    if seqs.size and (seqs.min() < 0 or seqs.max() >= len(table)):
        raise InputError(f"sequences name a stop outside the table of {len(table)}")
    if length == 0:
        empty = np.zeros((b, 0))
        return SequenceEval(empty, empty.astype(np.int64), np.zeros(b), np.ones(b, dtype=bool))
    nodes = seqs + 1  # row/column 0 of the distance table is the vehicle's position
    prev = np.concatenate([np.zeros((b, 1), dtype=np.int64), nodes[:, :-1]], axis=1)
    arrival = table.time + np.cumsum(table.dist[prev, nodes] / table.speed, axis=1)
    load = table.load + np.cumsum(table.step[seqs], axis=1)
    feasible = np.all((load <= table.capacity) & (load >= 0), axis=1) & np.isfinite(arrival[:, -1])
    ref = table.ref[seqs]
    for s in np.flatnonzero(table.partner >= 0):
        at_drop, at_pick = seqs == s, seqs == table.partner[s]
        has_drop, has_pick = at_drop.any(axis=1), at_pick.any(axis=1)
        pos_drop, pos_pick = np.argmax(at_drop, axis=1), np.argmax(at_pick, axis=1)
        feasible &= ~has_drop | (has_pick & (pos_pick < pos_drop))
        rows = np.flatnonzero(has_drop & has_pick)
        ref[rows, pos_drop[rows]] = arrival[rows, pos_pick[rows]]
    cost = np.sum(table.weight[seqs] * (arrival - ref), axis=1)
    return SequenceEval(arrival, load, cost, feasible)


def sequence_cost(table: StopTable, seq: Sequence[int] | np.ndarray) -> float:
    """``J(Σ)`` of one sequence of table indices."""
    return float(evaluate(table, np.asarray(seq, dtype=np.int64).reshape(1, -1)).cost[0])


@lru_cache(maxsize=256)
def _interleavings(n: int, k: int) -> np.ndarray:
    rows = []
    for slots in itertools.combinations(range(n + k), k):
        row = np.empty(n + k, dtype=np.int64)
        mask = np.zeros(n + k, dtype=bool)
        mask[list(slots)] = True
        row[mask] = -np.arange(1, k + 1)
        row[~mask] = np.arange(n)
        rows.append(row)
    out = np.array(rows, dtype=np.int64).reshape(-1, n + k)
    out.setflags(write=False)
    return out


def interleavings(n: int, k: int) -> np.ndarray:
    """Every way to place ``k`` new stops, in their given order, among ``n`` stops kept in order.

    Returns an array of shape ``(C(n+k, k), n+k)``: entries ``0..n-1`` are the existing stops,
    ``-1..-k`` the new ones (``-1`` first). Rows are in lexicographic order of the new stops'
    positions, so the earliest insertion comes first (the tie rule).
    """
    if n < 0 or k < 0:
        raise InputError(f"interleavings: n={n} and k={k} must be >= 0")
    return _interleavings(int(n), int(k))


def fill(template: np.ndarray, base: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Sequences from interleaving templates: shape ``(T, M, n+k)`` for ``T`` tuples of new stops.

    Parameters
    ----------
    template
        Output of :func:`interleavings`, shape ``(M, n+k)``.
    base
        Table indices of the existing stops, shape ``(n,)``.
    new
        Table indices of the new stops, one tuple a row, shape ``(T, k)``.
    """
    template = np.asarray(template, dtype=np.int64)
    base = np.asarray(base, dtype=np.int64)
    new = np.atleast_2d(np.asarray(new, dtype=np.int64))
    out = np.empty((new.shape[0], *template.shape), dtype=np.int64)
    old = template >= 0
    out[:, old] = base[template[old]]
    out[:, ~old] = new[:, -template[~old] - 1]
    return out


@dataclass(frozen=True)
class Insertion:
    """The cheapest feasible insertion of one stop into a sequence.

    Attributes
    ----------
    position
        Index of the new stop in the new sequence (``0..len(base)``).
    delta
        ``J(new) − J(base)``.
    sequence
        The new sequence (table indices).
    evaluated
        How many positions were evaluated.
    """

    position: int
    delta: float
    sequence: np.ndarray
    evaluated: int


def stop_deadlines(state: StateView, stops: Sequence[Stop]) -> np.ndarray:
    """Each stop's deadline (s): the pickup deadline of a pick, the drop-off deadline of a drop (``inf``: none)."""
    out = np.empty(len(stops))
    for k, s in enumerate(stops):
        p = state.passenger(s.passenger)
        out[k] = p.pickup_deadline if s.kind is StopKind.PICK else p.dropoff_deadline
    return out


def insertion_deadlines(state: StateView, table: StopTable, base: Sequence[int] | np.ndarray) -> np.ndarray:
    """The deadline of every stop of ``table`` that an insertion into ``base`` must keep.

    A stop's own (:func:`stop_deadlines`), except that a stop of ``base`` which ``base`` itself reaches
    after its deadline keeps its predicted arrival in ``base``: it may not be delayed further, and the
    insertion is not blamed for what it did not cause.
    """
    deadline = stop_deadlines(state, table.stops)
    base = np.asarray(base, dtype=np.int64).reshape(-1)
    if len(base):
        arrival = evaluate(table, base[None]).arrival[0]
        deadline[base] = np.maximum(deadline[base], arrival)
    return deadline


def _on_time(arrival: np.ndarray, seqs: np.ndarray, deadline: np.ndarray) -> np.ndarray:
    """Every stop of each sequence (rows of ``seqs``) arrives by its deadline."""
    return np.all(arrival <= deadline[seqs], axis=1)


def insertion_deltas(
    table: StopTable, base: Sequence[int] | np.ndarray, new: int, *, first: int = 0,
    deadline: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``J`` increase of inserting stop ``new`` at every position ``first..len(base)``.

    Returns the sequences, shape ``(len(base)+1−first, len(base)+1)``, and their cost increases
    (``inf`` where capacity or order is violated or a stop is unreachable, and, given ``deadline``
    (one per table stop, :func:`insertion_deadlines`), where a stop arrives after its deadline).
    """
    base = np.asarray(base, dtype=np.int64).reshape(-1)
    n = len(base)
    if not 0 <= first <= n:
        raise InputError(f"insertion: first position {first} is not in 0..{n}")
    seqs = fill(interleavings(n, 1)[first:], base, np.array([[new]]))[0]
    ev = evaluate(table, seqs)
    base_cost = sequence_cost(table, base)
    ok = ev.feasible & np.isfinite(ev.cost)
    if deadline is not None:
        ok &= _on_time(ev.arrival, seqs, deadline)
    delta = np.where(ok, ev.cost - base_cost, np.inf)
    return seqs, delta


def own_costs(
    table: StopTable, base: Sequence[int] | np.ndarray, new: int, *, first: int = 0,
    deadline: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The inserted stop's *own* cost at every position ``first..len(base)`` (the paper's GH read literally).

    For a pick that is ``μ_w (a_new − φ)``, the new passenger's predicted waiting; the delays it
    causes to the other stops are not counted. Returns the sequences and the costs (``inf`` where
    capacity or order is violated, a stop is unreachable or, given ``deadline``, late), as
    :func:`insertion_deltas` does.
    """
    base = np.asarray(base, dtype=np.int64).reshape(-1)
    n = len(base)
    if not 0 <= first <= n:
        raise InputError(f"insertion: first position {first} is not in 0..{n}")
    if table.partner[new] >= 0:
        raise InputError("insertion: the own cost of a drop whose pick is not on board is not defined")
    seqs = fill(interleavings(n, 1)[first:], base, np.array([[new]]))[0]
    ev = evaluate(table, seqs)
    at = np.arange(first, n + 1)  # row k holds the new stop at position first + k
    own = table.weight[new] * (ev.arrival[np.arange(len(at)), at] - table.ref[new])
    ok = ev.feasible & np.isfinite(own)
    if deadline is not None:
        ok &= _on_time(ev.arrival, seqs, deadline)
    return seqs, np.where(ok, own, np.inf)


def cheapest_insertion(
    table: StopTable, base: Sequence[int] | np.ndarray, new: int, *, first: int = 0, own: bool = False,
    deadline: np.ndarray | None = None,
) -> Insertion | None:
    """Cheapest feasible insertion of stop ``new`` into ``base`` (ties: earliest position).

    With ``own`` the cost is the new stop's own (:func:`own_costs`), otherwise the increase of
    ``J`` over the whole sequence (:func:`insertion_deltas`); with ``deadline`` only positions at
    which every stop is on time count. ``None`` when no position is feasible.
    """
    seqs, delta = (own_costs if own else insertion_deltas)(table, base, new, first=first, deadline=deadline)
    k = first_minimum(delta)
    if k < 0:
        return None
    return Insertion(position=first + k, delta=float(delta[k]), sequence=seqs[k], evaluated=len(delta))


def insert_missing_drops(
    state: StateView, plans: dict[int, Plan], objective: Objective, *, deadlines: bool = False
) -> tuple[int, int]:
    """Insert, in ``plans`` itself, the drop of every passenger of :func:`missing_drops` at its cheapest
    position (:func:`insert_drop`, ``deadlines`` as there); return the drops inserted and the insertions
    evaluated."""
    drops = evaluated = 0
    for j, i in missing_drops(state, plans):
        ins = insert_drop(state, j, plans[j], i, objective, deadlines=deadlines)
        plans[j] = (*plans[j][: ins.position], Stop.drop(i), *plans[j][ins.position :])
        drops += 1
        evaluated += ins.evaluated
    return drops, evaluated


def changed_plans(state: StateView, plans: Mapping[int, Plan]) -> dict[int, Plan]:
    """The plans that differ from the vehicles' current ones: the controls of a decision."""
    return {j: p for j, p in plans.items() if p != state.vehicles[j].plan}


def missing_drops(state: StateView, plans: Mapping[int, Plan]) -> list[tuple[int, int]]:
    """``(vehicle, passenger)`` for every passenger on board whose drop is not in the vehicle's plan.

    These are the passengers just picked up (π): the simulator removes ``pick i`` from the plan and
    the policy must add ``drop i`` now that the destination is known. In ascending ids.
    """
    out: list[tuple[int, int]] = []
    for j in sorted(state.vehicles):
        v = state.vehicles[j]
        if not v.onboard:  # most of a city fleet: nothing to look up
            continue
        plan = plans.get(j, v.plan)
        out.extend((j, i) for i in v.onboard if Stop.drop(i) not in plan)
    return out


def insert_drop(
    state: StateView, vehicle: int, plan: Plan, passenger: int, objective: Objective, *, deadlines: bool = False
) -> Insertion:
    """Cheapest insertion of ``drop passenger`` into ``plan`` (the vehicle's remaining sequence).

    With ``deadlines`` (service guarantees) the cheapest position at which every stop is on time
    (:func:`insertion_deadlines`); the passenger is on board and must be dropped somewhere, so when no
    position is on time, the one that makes the fewest picks late, then the least drop-off lateness
    (:func:`least_late_insertion`).

    Raises ``InputError`` if no position is feasible, which cannot happen for a passenger on board of
    a capacity-feasible plan (a drop only lowers the load after it).
    """
    table = stop_table(state, vehicle, (*plan, Stop.drop(passenger)), objective)
    base = np.arange(len(plan))
    if deadlines:
        deadline = insertion_deadlines(state, table, base)
        ins = cheapest_insertion(table, base, len(plan), deadline=deadline)
        if ins is None:
            ins = least_late_insertion(table, base, len(plan), deadline)
    else:
        ins = cheapest_insertion(table, base, len(plan))
    if ins is None:
        raise InputError(f"drop {passenger}: no feasible position in vehicle {vehicle}'s plan {plan}")
    return ins


def least_late_insertion(
    table: StopTable, base: Sequence[int] | np.ndarray, new: int, deadline: np.ndarray
) -> Insertion | None:
    """For when no position is on time: the feasible insertion of stop ``new`` into ``base`` that makes the
    fewest picks late (past ``deadline``), then has the least total drop-off lateness, then is cheapest
    (ties: the earliest).

    A pick is held to its deadline first because a late pick is a lost passenger (rejected at its
    deadline), a late drop-off only a late one. For a drop the last position makes no pick late unless
    the vehicle's seats force the drop before a pick (a full vehicle whose plan picks before it drops):
    then the position that loses the fewest. ``None`` when no position is feasible.
    """
    seqs, delta = insertion_deltas(table, base, new)
    late = np.maximum(evaluate(table, seqs).arrival - deadline[seqs], 0.0)
    is_pick = table.step[seqs] > 0
    ok = np.isfinite(delta)
    if not ok.any():
        return None
    missed = np.where(ok, np.sum(is_pick & (late > 0), axis=1), np.iinfo(np.int64).max)
    ok &= missed == missed.min()
    total = np.where(ok, np.sum(np.where(is_pick, 0.0, late), axis=1), np.inf)
    low = float(total[first_minimum(total)])
    k = first_minimum(np.where(total <= low + tolerance(low), delta, np.inf))
    return Insertion(position=k, delta=float(delta[k]), sequence=seqs[k], evaluated=len(delta))


def pick_and_drop(
    table: StopTable, base: Sequence[int] | np.ndarray, deadline: np.ndarray, *, own: bool = False
) -> Insertion | None:
    """Insert table stops ``len(base)`` (a pick) and ``len(base)+1`` (its drop) into ``base``, on time.

    The pick goes at its cheapest on-time position (:func:`cheapest_insertion`, ``own`` as there) among
    those from which the drop can still be inserted on time after it; the drop then at its cheapest
    on-time position. The result's position and delta are the pick's (so vehicles compare as with the
    pick alone), its sequence holds both, its count is that of the pick positions tried.
    """
    n = len(np.asarray(base).reshape(-1))
    seqs, delta = (own_costs if own else insertion_deltas)(table, base, n, deadline=deadline)
    delta = delta.copy()
    while (k := first_minimum(delta)) >= 0:
        drop = cheapest_insertion(table, seqs[k], n + 1, first=k + 1, deadline=deadline)
        if drop is not None:
            return Insertion(position=k, delta=float(delta[k]), sequence=drop.sequence, evaluated=len(delta))
        delta[k] = np.inf
    return None
