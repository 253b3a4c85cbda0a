"""A time-driven fixed-horizon MILP baseline, in the spirit of Chen, Miao, Pappas, Preciado 2017.

Defined in docs/formulation.md, "The baselines".

Every ``Δ`` seconds all waiting passengers, those assigned but not yet picked up included, are
re-assigned over a fixed horizon ``H``. A *column* is an ordered tuple of up to ``κ`` new pickups for
one vehicle, drawn from its pool of the ``K`` nearest waiting requests (by travel time), inserted in
that order into the vehicle's drop list at the cheapest positions::

    cost_{j,ξ} = min over feasible insertions [ μ_w Σ_{q∈ξ}(a_q − φ_q) + μ_y Σ_{i∈O_j}(a_i^new − a_i^old) ]
    π_q       = μ_w (t + H − φ_q)                          (penalty: request not served in the horizon)
    min  Σ (cost_{j,ξ} − Σ_{q∈ξ} π_q − η·[ξ keeps a current assignment]) y_{j,ξ}
    s.t. Σ_ξ y_{j,ξ} ≤ 1  ∀j,   Σ_{(j,ξ)∋q} y_{j,ξ} ≤ 1  ∀q,   y binary

Feasible insertions keep the load within capacity at every stop (new pickups stay on board to the
end) and reach every new pickup by ``t + H``. The MILP is formulated with cvxpy over a sparse
incidence matrix and solved by HiGHS. Between epochs vehicles execute their plans; at a pickup
outside an epoch the drop is inserted by cheapest insertion, as in GH.

**Service guarantees** (``RunSetup.limits``, ``rsopt run --max-wait/--max-delay``). Without them the
above holds exactly. With them the deadlines are constraints of every column, so the MILP itself is
unchanged (the set packing above, over feasible columns only):

- a new pickup ``q`` is reached by ``min(t + H, L_q)``, ``L_q`` its pickup deadline
  (``PassengerView.pickup_deadline``), and only requests a vehicle reaches by ``L_q`` driving straight
  there enter its pool of ``K``;
- every rider's drop is reached by its drop-off deadline ``D_i`` (``PassengerView.dropoff_deadline``),
  or, when the drop list already misses ``D_i``, no later than in the drop list (a rider on board
  cannot be rejected, so its vehicle keeps serving it first);
- a rejection (``Decision.reject``), only where the run sets a maximum wait: at an epoch, a request
  the MILP leaves unassigned that is in no column (no vehicle can serve it within the deadlines; a
  request some vehicle reaches in time but did not have in its pool of ``K`` is retried instead), and
  at any decision, a request no plan picks whose pickup deadline comes no later than the next epoch
  (no epoch can assign it in time any more);
- a pickup's drop is inserted by :func:`rsopt.baselines.insertion.insert_missing_drops` with ``deadlines``
  (the cheapest position at which every stop is on time, else one that keeps every pick on time with
  the least lateness of the drops), as in every method.

Destinations are known only at the pickup (A31), so a new pickup's own drop-off deadline is not in its
column: it binds from the pickup on.
"""

from __future__ import annotations

import itertools
import logging
import math
import time as _time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from rsopt.baselines.insertion import changed_plans, evaluate, fill, insert_missing_drops, interleavings, stop_table
from rsopt.baselines.rtv_trips import too_late
from rsopt.core.errors import InputError
from rsopt.core.model import (
    NO_LIMITS,
    Decision,
    Event,
    Objective,
    Plan,
    RunSetup,
    StateView,
    Stop,
    StopKind,
    round_time,
)
from rsopt.core.native import start_highs_quietly
from rsopt.core.params import as_dict, check_range, configure
from rsopt.core.status import SolveStatus
from rsopt.core.tolerance import tolerance, tolerances

start_highs_quietly()

log = logging.getLogger(__name__)

#: cvxpy's statuses mapped to the project's own, at the one point where they enter.
_STATUS = {
    cp.OPTIMAL: SolveStatus.OPTIMAL,
    cp.OPTIMAL_INACCURATE: SolveStatus.OPTIMAL,
    cp.INFEASIBLE: SolveStatus.INFEASIBLE,
    cp.INFEASIBLE_INACCURATE: SolveStatus.INFEASIBLE,
}


def _is_int(x: object) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


@dataclass(frozen=True)
class FixedHorizonConfig:
    """Settings of the fixed-horizon MILP.

    Attributes
    ----------
    period
        ``Δ``: seconds between epochs, in [1, 3600]: epochs less than a second apart come faster than
        the clock's 1e-6 s rounding keeps apart (1e-9 never moves the next epoch past now); more than
        an hour apart, a run's requests wait for an epoch it never reaches.
    horizon
        ``H``: a new pickup must be reached within ``t + H``; unserved requests cost ``π_q``. In
        [1, 86400] s: within less than a second no pickup is reached, and a huge ``H`` makes ``π_q``
        reach HiGHS's infinite cost (1e20), which fails every solve.
    pool_size
        ``K``: candidate requests per vehicle, nearest by travel time (ties by id). A vehicle's
        current assignments are added to its pool, so that it can keep them.
    max_pickups
        ``κ``: new pickups per column (1..3; the default is 2).
    keep_bonus
        ``η``: bonus for a column that keeps at least one of the vehicle's current assignments, in
        [0, 86400] weighted seconds (a huge one reaches HiGHS's infinite cost and fails every solve).
    mip_gap
        HiGHS's relative and absolute MIP gap, >= 0; 0 solves to proven optimality.
    """

    period: float = 30.0
    horizon: float = 600.0
    pool_size: int = 10
    max_pickups: int = 2
    keep_bonus: float = 0.01
    mip_gap: float = 0.0

    def __post_init__(self) -> None:
        check_range(self.period, 1.0, 3600.0, what="fh-milp: period", param="period",
                    why="epochs less than a second apart come faster than the clock's 1e-6 s rounding keeps "
                    "apart; more than an hour apart, the run's requests wait for an epoch it never reaches")
        check_range(self.horizon, 1.0, 86400.0, what="fh-milp: horizon", param="horizon",
                    why="within less than a second no pickup is reached; a huge horizon makes the penalty of "
                    "an unserved request HiGHS's infinite cost")
        if not (_is_int(self.pool_size) and self.pool_size >= 1):
            raise InputError(f"fh-milp: pool_size {self.pool_size!r} is not an integer >= 1")
        if not (_is_int(self.max_pickups) and 1 <= self.max_pickups <= 3):
            raise InputError(f"fh-milp: max_pickups {self.max_pickups!r} is not an integer in 1..3")
        object.__setattr__(self, "pool_size", int(self.pool_size))
        object.__setattr__(self, "max_pickups", int(self.max_pickups))
        check_range(self.keep_bonus, 0.0, 86400.0, what="fh-milp: keep_bonus", unit="weighted seconds",
                    param="keep_bonus", why="a huge bonus reaches HiGHS's infinite cost, 1e20")
        if not (math.isfinite(self.mip_gap) and self.mip_gap >= 0):
            raise InputError(f"fh-milp: mip_gap {self.mip_gap!r} is not >= 0")


@dataclass(frozen=True, eq=False)
class Columns:
    """The MILP's columns, one a row.

    Attributes
    ----------
    vehicle
        Vehicle id of every column.
    passengers
        The column's new pickups, in visiting order.
    cost
        ``cost_{j,ξ}``: the increase of weighted waiting and travel over the drop list.
    penalty
        ``Σ_{q∈ξ} π_q``.
    keep
        Whether the column keeps a current assignment of its vehicle.
    coef
        The objective coefficient ``cost − penalty − η·keep``.
    plans
        The vehicle's plan if the column is chosen.
    capped
        With deadlines: the waiting requests some vehicle reaches in time but that are in no column of
        it for want of a seat now or of a place in its pool of ``K`` (they may have one next epoch).
        Empty without.
    """

    vehicle: np.ndarray
    passengers: tuple[tuple[int, ...], ...]
    cost: np.ndarray
    penalty: np.ndarray
    keep: np.ndarray
    coef: np.ndarray
    plans: tuple[Plan, ...]
    capped: frozenset[int] = frozenset()

    def __len__(self) -> int:
        return len(self.vehicle)


def drop_list(plan: Plan) -> Plan:
    """The drops of a plan, in order: what a vehicle keeps when it loses its pickups."""
    return tuple(s for s in plan if s.kind is StopKind.DROP)


def build_columns(
    state: StateView, plans: Mapping[int, Plan], objective: Objective, config: FixedHorizonConfig,
    *, deadlines: bool = False,
) -> Columns:
    """All feasible columns of one epoch with their costs, vectorized per vehicle and column size.

    ``plans`` are the vehicles' current plans (drops of everyone on board included); their drops
    form the drop lists and their picks are the current assignments. With ``deadlines`` every column
    also keeps the passengers' deadlines (module docstring).
    """
    t = float(state.time)
    deadline = t + config.horizon
    waiting = sorted(state.waiting)
    veh: list[int] = []
    pax: list[tuple[int, ...]] = []
    cost: list[float] = []
    pen: list[float] = []
    keep: list[bool] = []
    out_plans: list[Plan] = []
    capped: set[int] = set()
    if not waiting:
        return _columns(veh, pax, cost, pen, keep, out_plans, objective, config)
    origins = [state.waiting[q].origin for q in waiting]
    phi = {q: state.waiting[q].request_time for q in waiting}
    vids = [j for j in sorted(state.vehicles) if not state.vehicles[j].leaving]
    if not vids:
        return _columns(veh, pax, cost, pen, keep, out_plans, objective, config)
    dist = state.network.distance_matrix([state.vehicles[j].position for j in vids], origins)
    waiting_ix = np.array(waiting)
    pick_dl = np.array([state.waiting[q].pickup_deadline for q in waiting], dtype=np.float64)
    for row, j in enumerate(vids):
        v = state.vehicles[j]
        room = v.capacity - v.load
        if deadlines:
            tau = dist[row] / v.speed
            reachable = np.flatnonzero(np.isfinite(tau) & (t + tau <= pick_dl + tolerances(pick_dl)))
            if room <= 0:  # a full vehicle has no column now, but may have a seat at the next epoch
                capped.update(int(q) for q in waiting_ix[reachable])
                continue
        elif room <= 0:
            continue
        plan = plans[j]
        drops = drop_list(plan)
        current = {s.passenger for s in plan if s.kind is StopKind.PICK and s.passenger in state.waiting}
        if not deadlines:
            tau = dist[row] / v.speed
            reachable = np.flatnonzero(np.isfinite(tau))
        order = reachable[np.lexsort((waiting_ix[reachable], np.round(tau[reachable], 6)))]
        pool = [int(waiting_ix[k]) for k in order[: config.pool_size]]
        if deadlines:
            capped.update(int(waiting_ix[k]) for k in order[config.pool_size:])
        pool += sorted(current.difference(pool))
        table = stop_table(state, j, (*drops, *(Stop.pick(q) for q in pool)), objective)
        n = len(drops)
        base = np.arange(n)
        base_ev = evaluate(table, base[None])
        base_cost = float(base_ev.cost[0])
        phi_pool = np.array([phi[q] for q in pool])
        if deadlines:
            # Per stop of the table: drops by D_i (or their arrival in the drop list, if later), picks by L_q.
            drop_dl = np.array([state.onboard[s.passenger].dropoff_deadline for s in drops], dtype=np.float64)
            stop_dl = np.concatenate([np.maximum(drop_dl, base_ev.arrival[0]),
                                      np.minimum(deadline, np.array([state.waiting[q].pickup_deadline for q in pool],
                                                                    dtype=np.float64))])
        for k in range(1, min(config.max_pickups, room, len(pool)) + 1):
            tuples = np.array(list(itertools.permutations(range(len(pool)), k)), dtype=np.int64)
            template = interleavings(n, k)
            seqs = fill(template, base, n + tuples)  # (T, M, n+k)
            ev = evaluate(table, seqs.reshape(-1, n + k))
            is_new = np.broadcast_to(template < 0, seqs.shape).reshape(ev.arrival.shape)
            if deadlines:
                dl = stop_dl[seqs.reshape(-1, n + k)]
                in_time = np.all(ev.arrival <= dl + tolerances(dl), axis=1)
            else:
                in_time = np.all(~is_new | (ev.arrival <= deadline + tolerance(deadline)), axis=1)
            delta = np.where(ev.feasible & in_time, ev.cost - base_cost, np.inf).reshape(len(tuples), -1)
            # Ties within tolerance go to the earliest insertion (templates are in that order).
            low = delta.min(axis=1, keepdims=True)
            best = np.argmax(delta <= low + tolerances(low), axis=1)
            best_delta = delta[np.arange(len(tuples)), best]
            for r in np.flatnonzero(np.isfinite(best_delta)):
                qs = tuple(pool[c] for c in tuples[r])
                veh.append(j)
                pax.append(qs)
                cost.append(float(best_delta[r]))
                pen.append(float(np.sum(objective.mu_w * (deadline - phi_pool[tuples[r]]))))
                keep.append(bool(current.intersection(qs)))
                out_plans.append(table.plan(seqs[r, best[r]]))
    return _columns(veh, pax, cost, pen, keep, out_plans, objective, config, capped)


def _columns(
    veh: list[int],
    pax: list[tuple[int, ...]],
    cost: list[float],
    pen: list[float],
    keep: list[bool],
    plans: list[Plan],
    objective: Objective,
    config: FixedHorizonConfig,
    capped: set[int] | None = None,
) -> Columns:
    c, p, kp = np.array(cost, dtype=float), np.array(pen, dtype=float), np.array(keep, dtype=bool)
    return Columns(
        vehicle=np.array(veh, dtype=np.int64),
        passengers=tuple(pax),
        cost=c,
        penalty=p,
        keep=kp,
        coef=c - p - config.keep_bonus * kp,
        plans=tuple(plans),
        capped=frozenset(capped or ()),
    )


@dataclass(frozen=True)
class ColumnChoice:
    """The MILP's answer: chosen column indices, objective value, status and sizes."""

    chosen: np.ndarray
    objective: float
    status: SolveStatus
    raw_status: str
    columns: int
    rows: int
    solve_s: float


def incidence(columns: Columns) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """The constraint matrix: one row per vehicle, then one per passenger, a column per column.

    Returns the matrix and the vehicle and passenger ids of its rows.
    """
    n = len(columns)
    vehicles = np.unique(columns.vehicle)
    passengers = np.unique(np.fromiter((q for qs in columns.passengers for q in qs), dtype=np.int64))
    col_v = np.arange(n)
    row_v = np.searchsorted(vehicles, columns.vehicle)
    sizes = np.array([len(qs) for qs in columns.passengers], dtype=np.int64)
    col_p = np.repeat(np.arange(n), sizes)
    flat = np.fromiter((q for qs in columns.passengers for q in qs), dtype=np.int64, count=int(sizes.sum()))
    row_p = len(vehicles) + np.searchsorted(passengers, flat)
    rows = np.concatenate([row_v, row_p])
    cols = np.concatenate([col_v, col_p])
    mat = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(vehicles) + len(passengers), n))
    return mat, vehicles, passengers


def solve_columns(columns: Columns, *, mip_gap: float = 0.0) -> ColumnChoice:
    """Choose at most one column per vehicle and per passenger, minimising the coefficient sum.

    Columns with a non-negative coefficient are left out: dropping one from a solution never makes
    it worse. Raises ``RuntimeError`` if HiGHS does not report an optimum.
    """
    useful = np.flatnonzero(columns.coef < 0)
    if len(useful) == 0:
        return ColumnChoice(np.zeros(0, dtype=np.int64), 0.0, SolveStatus.OPTIMAL, "empty", 0, 0, 0.0)
    sub = Columns(
        vehicle=columns.vehicle[useful],
        passengers=tuple(columns.passengers[k] for k in useful),
        cost=columns.cost[useful],
        penalty=columns.penalty[useful],
        keep=columns.keep[useful],
        coef=columns.coef[useful],
        plans=tuple(columns.plans[k] for k in useful),
    )
    mat, _, _ = incidence(sub)
    y = cp.Variable(len(useful), boolean=True)
    problem = cp.Problem(cp.Minimize(sub.coef @ y), [mat @ y <= 1])
    start = _time.perf_counter()
    problem.solve(solver=cp.HIGHS, mip_rel_gap=mip_gap, mip_abs_gap=mip_gap, output_flag=False)
    solve_s = _time.perf_counter() - start
    status = _STATUS.get(problem.status, SolveStatus.ERROR)
    if status is not SolveStatus.OPTIMAL or y.value is None:
        raise RuntimeError(f"fh-milp: HiGHS returned status {problem.status!r} on {len(useful)} columns")
    chosen = useful[np.flatnonzero(np.asarray(y.value) > 0.5)]
    return ColumnChoice(
        chosen=chosen,
        objective=float(np.sum(columns.coef[chosen])),
        status=status,
        raw_status=str(problem.status),
        columns=len(useful),
        rows=mat.shape[0],
        solve_s=solve_s,
    )


class FixedHorizonMilpPolicy:
    """The fixed-horizon MILP as a dispatch policy (method name ``fh-milp``).

    Parameters
    ----------
    config
        Settings; defaults are those of docs/formulation.md, "The baselines".
    """

    name = "fh-milp"
    node_arrival_epochs = False

    def __init__(self, config: FixedHorizonConfig | None = None) -> None:
        self.config = config if config is not None else FixedHorizonConfig()
        self._objective: Objective | None = None
        self._next_epoch: float | None = None
        self._faults = 0
        self._limits = NO_LIMITS

    @property
    def parameters(self) -> dict[str, Any]:
        """The settings (recorded with every run)."""
        return as_dict(self.config)

    def start(self, setup: RunSetup) -> None:
        self._objective = setup.objective
        self._next_epoch = None
        self._faults = 0
        self._limits = setup.limits

    def _is_epoch(self, t: float) -> bool:
        return self._next_epoch is None or t >= self._next_epoch - 1e-6

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        if self._objective is None:
            raise InputError("fh-milp: decide() called before start()")
        obj = self._objective
        t = float(state.time)
        plans = {j: v.plan for j, v in state.vehicles.items()}
        limits = self._limits
        run_wait = math.isfinite(limits.max_wait_s)
        drops, _ = insert_missing_drops(state, plans, obj, deadlines=limits.active)

        if not self._is_epoch(t):
            assert self._next_epoch is not None  # set at the first decision, which is an epoch
            late = too_late(state, plans, self._next_epoch) if run_wait else []
            if not drops and not late:
                return None
            stats: dict[str, Any] = {"drops_inserted": drops, **({"rejected": len(late)} if limits.active else {})}
            return Decision(controls=changed_plans(state, plans), kind="insert-drop" if drops else "reject",
                            stats=stats, reject=late)

        start = _time.perf_counter()
        columns = build_columns(state, plans, obj, self.config, deadlines=limits.active)
        build_s = _time.perf_counter() - start
        self._next_epoch = round_time(t + self.config.period)
        try:
            choice = solve_columns(columns, mip_gap=self.config.mip_gap)
        except Exception as exc:  # noqa: BLE001 - a failed solve (status, crash, no HiGHS) is counted, not fatal
            # The safe decision: every vehicle keeps its plan (drops of new riders inserted); the
            # passengers still waiting are offered again at the next epoch.
            fault = f"HiGHS solve failed ({type(exc).__name__}: {(str(exc).strip() or '-').splitlines()[0][:200]})"
            self._faults += 1  # the first is a warning, the rest are counted in the summary
            log.log(logging.WARNING if self._faults == 1 else logging.INFO,
                    "fh-milp at t=%g: %s; every vehicle keeps its current plan", t, fault)
            controls = changed_plans(state, plans)
            stats = {"columns_built": len(columns), "build_s": build_s, "waiting": len(state.waiting),
                     "drops_inserted": drops, "fallback": "keep", "fault": fault}
            reject = self._rejections(state, plans, columns) if run_wait else []
            if limits.active:
                stats["rejected"] = len(reject)
            return Decision(controls=controls, wake_at=self._next_epoch, kind="periodic", stats=stats, reject=reject)
        new_plans = {j: drop_list(p) for j, p in plans.items()}
        for k in choice.chosen:
            new_plans[int(columns.vehicle[k])] = columns.plans[k]
        controls = changed_plans(state, new_plans)
        stats = {
            "columns": choice.columns,
            "columns_built": len(columns),
            "rows": choice.rows,
            "solve_s": choice.solve_s,
            "build_s": build_s,
            "objective": choice.objective,
            "status": choice.status.value,
            "assigned": int(sum(len(columns.passengers[k]) for k in choice.chosen)),
            "waiting": len(state.waiting),
            "drops_inserted": drops,
        }
        reject = self._rejections(state, new_plans, columns) if run_wait else []
        if limits.active:
            stats["rejected"] = len(reject)
        return Decision(controls=controls, wake_at=self._next_epoch, kind="periodic", stats=stats, reject=reject)

    def _rejections(self, state: StateView, plans: Mapping[int, Plan], columns: Columns) -> list[int]:
        """The waiting requests ``plans`` leave out that are in no column and in every pool that could
        hold them, or whose pickup deadline comes no later than the next epoch (ascending)."""
        assert self._next_epoch is not None
        picked = {s.passenger for plan in plans.values() for s in plan if s.kind is StopKind.PICK}
        offered = {q for qs in columns.passengers for q in qs}
        cannot = [q for q in state.waiting if q not in picked and q not in offered and q not in columns.capped]
        return sorted({*cannot, *too_late(state, plans, self._next_epoch)})


def make_fh_milp(**overrides: Any) -> FixedHorizonMilpPolicy:
    """``fh-milp``: the fixed-horizon MILP with :class:`FixedHorizonConfig` defaults changed by ``overrides``."""
    return FixedHorizonMilpPolicy(configure(FixedHorizonConfig, overrides, method="fh-milp"))
