"""MILP-R2 and MILP-R1 (docs/formulation.md, "The subproblem") in cvxpy, solved by HiGHS: formulate -> solve -> decode.

Columns of ``x``: one per pair (in pair order), then one IDLE column per vehicle. Rows, all built as
sparse matrices times ``x`` (no Python loop of constraints):

- assignment ``Σ_{g ∈ S_j⁺} x_{j,g} = 1`` per vehicle, and ``x_{j,IDLE} = 0`` for a vehicle without IDLE;
- exclusivity ``Σ_j x_{j,pick i} <= 1`` per shared pickup;
- R1 only: ``z <= x``, ``earlier + (A-1) z <= A-1`` and ``x - z <= earlier``, where
  ``earlier_{j,g} = Σ_{(q,h) ∈ E(j,g)} x_{q,h}`` sums the other vehicles' pairs before ``(j,g)`` in ≺.

By default (``r1_earlier="explicit"``) ``earlier`` is the literal sparse matrix ``E`` times ``x``, with
up to ``|Π|²/2`` nonzeros. ``"prefix"`` computes the same sums from a continuous prefix-sum vector ``y``
over the pairs in ≺ order (``y_t = y_{t-1} + x_{(t)}``, one row each) minus the vehicle's own earlier
pairs, which keeps the rows linear in ``|Π|`` and gives the same feasible set in ``(x, z)``; HiGHS was
measured 1.5 to 8 times slower on it (38-vehicle fleet subproblems), so it is only the low-memory option.
Either way MILP-R1 is hard for branch and bound (its big-M rows relax weakly: about 0.3 s at 38
vehicles, seconds at 100); the exact fast path for R1 is the assignment decomposition.

Lexicographic minimum: fix-and-resolve (docs/formulation.md, "Ties"), the fixes entering as a parameter lower bound on
``x`` so that cvxpy compiles the problem once and only re-solves.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from rsopt.core.native import start_highs_quietly
from rsopt.core.status import SolveStatus
from rsopt.solvers.subproblem import (
    RewardMode,
    Solution,
    Subproblem,
    lexmin_by_fixing,
    register_solver,
)

start_highs_quietly()

#: cvxpy statuses that can enter here, mapped to the project's own.
_STATUS = {
    cp.OPTIMAL: SolveStatus.OPTIMAL,
    cp.INFEASIBLE: SolveStatus.INFEASIBLE,
    cp.INFEASIBLE_INACCURATE: SolveStatus.INFEASIBLE,
}

# mip_rel_gap = mip_abs_gap = 0: the tolerance of the lexicographic rule (1e-9 relative) is far below
# HiGHS's default gaps (1e-4 relative, 1e-6 absolute), so the optimum must be proven exactly. For the
# same reason the feasibility tolerances (default 1e-7, 1e-6 for integrality) are tightened, so that
# two choices whose values differ by more than about 1e-9 are told apart.
_HIGHS_OPTIONS: dict[str, Any] = {
    "mip_rel_gap": 0.0,
    "mip_abs_gap": 0.0,
    "mip_feasibility_tolerance": 1e-9,
    "primal_feasibility_tolerance": 1e-9,
    "dual_feasibility_tolerance": 1e-9,
    "output_flag": False,
}


def map_status(status: str | None) -> SolveStatus:
    """The project's status for a cvxpy status (anything but optimal or infeasible is an error)."""
    return _STATUS.get(status or "", SolveStatus.ERROR)


@dataclass(frozen=True)
class Formulation:
    """A formulated MILP (or its LP relaxation) of one subproblem.

    Attributes
    ----------
    problem
        The cvxpy problem (maximisation).
    x
        Option columns: pairs, then one IDLE column per vehicle.
    z
        R1 earliest-event binaries, one per pair (None for R2).
    lower
        Parameter lower bound on ``x`` used to fix options (None unless built ``fixable``).
    """

    problem: cp.Problem
    x: cp.Variable
    z: cp.Variable | None
    lower: cp.Parameter | None


def formulate(
    sub: Subproblem, *, relax: bool = False, fixable: bool = False, r1_earlier: str = "explicit"
) -> Formulation:
    """Build MILP-R2 or MILP-R1 (by ``sub.reward_mode``) for a subproblem with at least one pair.

    Parameters
    ----------
    sub
        The subproblem.
    relax
        Continuous ``0 <= x, z <= 1`` instead of binaries (the LP relaxation).
    fixable
        Add a parameter lower bound on ``x`` for fix-and-resolve.
    r1_earlier
        ``"explicit"`` or ``"prefix"``: how the R1 sums over earlier pairs are written (module docstring).
    """
    if r1_earlier not in ("prefix", "explicit"):
        raise ValueError(f"r1_earlier must be 'prefix' or 'explicit', got {r1_earlier!r}")
    if sub.n_pairs == 0:
        raise ValueError("formulate: the subproblem has no pairs (every vehicle is IDLE)")
    n, A = sub.n_pairs, sub.n_vehicles
    pv = sub.pair_vehicle
    N = n + A
    if relax:
        x = cp.Variable(N, name="x", bounds=[0.0, 1.0])
    else:
        x = cp.Variable(N, name="x", boolean=True)
    assign = sp.csr_array((np.ones(N), (np.concatenate([pv, np.arange(A)]), np.arange(N))), shape=(A, N))
    cons: list[cp.Constraint] = [assign @ x == 1]
    no_idle = np.flatnonzero(sub.options == sub.pair_count)  # vehicles that must take a pair
    if len(no_idle):
        cons.append(x[n + no_idle] == 0)
    groups = sub.exclusivity_groups()
    if groups:
        cols = np.concatenate(groups)
        rows = np.repeat(np.arange(len(groups)), [len(g) for g in groups])
        excl = sp.csr_array((np.ones(len(cols)), (rows, cols)), shape=(len(groups), N))
        cons.append(excl @ x <= 1)
    lower = None
    if fixable:
        lower = cp.Parameter(N, name="lower", nonneg=True, value=np.zeros(N))
        cons.append(x >= lower)
    z = None
    pairs = x[:n]
    if sub.reward_mode is RewardMode.R2:
        objective = (sub.r + sub.F) @ pairs
    else:
        z = cp.Variable(n, name="z", bounds=[0.0, 1.0]) if relax else cp.Variable(n, name="z", boolean=True)
        earlier = _earlier_explicit(sub) @ pairs if r1_earlier == "explicit" else _earlier(sub, pairs, cons)
        big_m = A - 1  # at most A-1 other vehicles select a pair
        cons += [z <= pairs, earlier + big_m * z <= big_m, pairs - z <= earlier]
        objective = sub.F @ pairs + sub.r @ z
    return Formulation(cp.Problem(cp.Maximize(objective), cons), x, z, lower)


def _earlier(sub: Subproblem, pairs: cp.Expression, cons: list[cp.Constraint]) -> cp.Expression:
    """``Σ_{E(j,g)} x`` per pair via prefix sums in ≺ order, minus the vehicle's own earlier pairs."""
    n = sub.n_pairs
    rank = sub.pair_rank
    order = np.argsort(rank)
    y = cp.Variable(n, name="prefix")  # y_t = Σ of x over the first t+1 pairs in ≺
    diff = sp.eye_array(n, format="csr") - sp.eye_array(n, k=-1, format="csr")
    perm = sp.csr_array((np.ones(n), (np.arange(n), order)), shape=(n, n))
    cons.append(diff @ y == perm @ pairs)
    select = sp.csr_array((np.ones(n), (np.arange(n), rank)), shape=(n, n))
    ci, m = _own_pairs(sub)
    keep = rank[m] <= rank[ci]  # own pairs up to and including this one
    own = sp.csr_array((np.ones(int(keep.sum())), (ci[keep], m[keep])), shape=(n, n))
    return select @ y - own @ pairs


def _earlier_explicit(sub: Subproblem) -> sp.csr_array:
    """The literal ``E`` matrix: row ``(j,g)`` has a 1 for every other vehicle's earlier pair."""
    pv, rank = sub.pair_vehicle, sub.pair_rank
    mask = (rank[None, :] < rank[:, None]) & (pv[None, :] != pv[:, None])
    rows, cols = np.nonzero(mask)
    return sp.csr_array((np.ones(len(rows)), (rows, cols)), shape=(sub.n_pairs, sub.n_pairs))


def _own_pairs(sub: Subproblem) -> tuple[np.ndarray, np.ndarray]:
    """All (pair, pair of the same vehicle) index pairs, the pair itself included."""
    cnt = sub.pair_count[sub.pair_vehicle]
    ci = np.repeat(np.arange(sub.n_pairs), cnt)
    start = np.repeat(sub.pair_offset[sub.pair_vehicle], cnt)
    within = np.arange(len(ci)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    return ci, start + within


@register_solver("milp")
class CvxpyMilpSolver:
    """The reference MILP formulations (docs/formulation.md), through cvxpy and HiGHS.

    Parameters
    ----------
    r1_earlier
        ``"explicit"`` (default) or ``"prefix"``: how the R1 linking rows are written (module docstring).
    time_limit
        HiGHS time limit per solve in seconds (None: no limit); hitting it gives status ERROR.
    """

    name = "milp"

    def __init__(self, r1_earlier: str = "explicit", time_limit: float | None = None) -> None:
        if r1_earlier not in ("prefix", "explicit"):
            raise ValueError(f"CvxpyMilpSolver: r1_earlier must be 'prefix' or 'explicit', got {r1_earlier!r}")
        if time_limit is not None and not time_limit > 0:
            raise ValueError(f"CvxpyMilpSolver: time_limit must be > 0 seconds, got {time_limit!r}")
        self.r1_earlier = r1_earlier
        self.time_limit = time_limit

    def solve(self, problem: Subproblem, *, lexmin: bool = False) -> Solution:
        if problem.n_pairs == 0:  # nothing to choose: every vehicle is IDLE
            return Solution(np.full(problem.n_vehicles, -1, dtype=np.int64), 0.0, stats={"milp_solves": 0})
        t0 = time.perf_counter()
        form = formulate(problem, fixable=lexmin, r1_earlier=self.r1_earlier)
        stats: dict[str, Any] = {"milp_solves": 0, "milp_solver_s": 0.0}
        status, value, choice = self._run(problem, form, stats)
        if choice is not None and lexmin:
            try:
                choice, value, stats["resolves"] = lexmin_by_fixing(
                    problem, lambda fixed: self.solve_with_fixes(problem, form, fixed, stats), choice, value
                )
            except _ResolveFailed as exc:
                status = exc.status
        stats["milp_total_s"] = time.perf_counter() - t0
        if status is not SolveStatus.OPTIMAL or choice is None:
            # No choice is known; the caller must not apply it (the status says why).
            return Solution(np.full(problem.n_vehicles, -1, dtype=np.int64), float("nan"), status, stats)
        return Solution(choice, value, status, stats)

    def solve_with_fixes(
        self, problem: Subproblem, form: Formulation, fixed: np.ndarray, stats: dict[str, Any] | None = None
    ) -> tuple[float, np.ndarray | None]:
        """Optimum with ``fixed[j]`` (a pair index, -1 for IDLE, or FREE) imposed; None if infeasible."""
        if form.lower is None:
            raise ValueError("solve_with_fixes needs a formulation built with fixable=True")
        lower = np.zeros(problem.n_pairs + problem.n_vehicles)
        pairs = fixed[fixed >= 0]
        lower[pairs] = 1.0
        lower[problem.n_pairs + np.flatnonzero(fixed == -1)] = 1.0
        form.lower.value = lower
        status, value, choice = self._run(problem, form, stats if stats is not None else {})
        if status is SolveStatus.OPTIMAL:
            return value, choice
        if status is SolveStatus.INFEASIBLE:
            return -np.inf, None
        raise _ResolveFailed(status)

    def _run(
        self, problem: Subproblem, form: Formulation, stats: dict[str, Any]
    ) -> tuple[SolveStatus, float, np.ndarray | None]:
        """Solve, map the status where it enters, decode ``x`` into a choice vector."""
        opts = dict(_HIGHS_OPTIONS)
        if self.time_limit is not None:
            opts["time_limit"] = float(self.time_limit)
        try:
            form.problem.solve(solver=cp.HIGHS, **opts)
        except cp.SolverError as exc:
            stats["cvxpy_status"] = f"solver error: {exc}"
            return SolveStatus.ERROR, float("nan"), None
        stats["milp_solves"] = stats.get("milp_solves", 0) + 1
        stats["milp_solver_s"] = stats.get("milp_solver_s", 0.0) + (form.problem.solver_stats.solve_time or 0.0)
        stats["cvxpy_status"] = form.problem.status
        status = map_status(form.problem.status)
        if status is not SolveStatus.OPTIMAL:
            return status, float("nan"), None
        choice = decode(problem, np.asarray(form.x.value))
        return status, problem.value(choice), choice


class _ResolveFailed(Exception):
    """A re-solve of fix-and-resolve ended neither optimal nor infeasible."""

    def __init__(self, status: SolveStatus) -> None:
        super().__init__(status.value)
        self.status = status


def decode(problem: Subproblem, x: np.ndarray) -> np.ndarray:
    """Choice vector (pair index per vehicle, -1 = IDLE) of an integral solution ``x``."""
    n = problem.n_pairs
    chosen = np.flatnonzero(x[:n] > 0.5)
    choice = np.full(problem.n_vehicles, -1, dtype=np.int64)
    choice[problem.pair_vehicle[chosen]] = chosen
    if len(np.unique(problem.pair_vehicle[chosen])) != len(chosen):
        raise RuntimeError("MILP solution selects two options for one vehicle")
    return choice
