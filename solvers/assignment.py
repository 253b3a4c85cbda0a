"""The fast exact path (spec §3): R2 as one weighted bipartite assignment, R1 by the ``|Π|+1`` decomposition.

R2. Only pickups couple vehicles, and a pickup only couples the vehicles that list it. A vehicle's
options that no other vehicle lists (its drops, unshared pickups, IDLE) are therefore worth only
their best, and options worth ``<= 0`` are never better than IDLE. What remains is a maximum-weight
assignment of the vehicles that list a shared pickup to (shared pickups + one private column per
vehicle carrying its best private value). Small ones go to ``scipy.optimize.linear_sum_assignment``
on a dense matrix, large ones to the sparse LAPJVsp of
``scipy.sparse.csgraph.min_weight_full_bipartite_matching`` (see :data:`DENSE_CELLS`).

R1. For each candidate earliest pair ``(j*, g*)``: fix it, allow the other vehicles IDLE or pairs
later in ≺ (not ``g*``'s passenger), and solve that F-only assignment; the answer is the best of these
and all-IDLE. Candidates are visited by decreasing upper bound (``r + F`` of the candidate plus every
other vehicle's best later ``F``, exclusivity ignored) and the visit stops once no bound beats the
best value found, so usually only a few assignments are solved; the result is still exact.

Lexicographic minimum: spec §3 fix-and-resolve (:func:`~solvers.subproblem.lexmin_by_fixing`) over
these exact solves, which handle fixes natively.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import min_weight_full_bipartite_matching

from solvers.subproblem import (
    FREE,
    RewardMode,
    Solution,
    Subproblem,
    lexmin_by_fixing,
    register_solver,
)

#: Assignment matrices up to this many cells go to the dense ``linear_sum_assignment``, larger ones to the
#: sparse matching. Measured on fleet subproblems (2-core Xeon): dense 0.10 ms vs sparse 0.26 ms at ~400
#: cells, 0.25 vs 0.36 ms at ~17k, 0.44 vs 0.40 ms at ~42k, 0.74 vs 0.45 ms at ~71k.
DENSE_CELLS = 30_000


@register_solver("fast")
class AssignmentSolver:
    """Exact solver by assignment: one assignment for R2, a bounded ``|Π|+1`` decomposition for R1."""

    name = "fast"

    def solve(self, problem: Subproblem, *, lexmin: bool = False) -> Solution:
        free = np.full(problem.n_vehicles, FREE, dtype=np.int64)
        solve_fixed = _r2_fixed if problem.reward_mode is RewardMode.R2 else _r1_fixed
        stats: dict[str, int] = {"assignments": 0}
        value, choice = solve_fixed(problem, free, stats)
        assert choice is not None  # all-IDLE is always feasible without fixes
        if lexmin:
            choice, value, resolves = lexmin_by_fixing(
                problem, lambda fixed: solve_fixed(problem, fixed, stats), choice, value
            )
            stats["resolves"] = resolves
        return Solution(choice, float(problem.value(choice)), stats=stats)


def r1_candidate_values(problem: Subproblem) -> np.ndarray:
    """Values of all ``|Π|+1`` candidates of the R1 decomposition, unbounded (an oracle for tests).

    Entry ``k < |Π|`` is the best value with pair ``k`` the earliest selected pair (``-inf`` when no
    such choice exists), the last entry is all-IDLE (0).
    """
    out = np.empty(problem.n_pairs + 1)
    out[-1] = 0.0
    free = np.full(problem.n_vehicles, FREE, dtype=np.int64)
    for k in range(problem.n_pairs):
        out[k] = _r1_candidate(problem, free, k, {})[0]
    return out


# --- the assignment core ------------------------------------------------------------------------------


def max_assignment(problem: Subproblem, weight: np.ndarray, allowed: np.ndarray) -> tuple[float, np.ndarray]:
    """Best choice with every vehicle IDLE (weight 0) or on one allowed pair, pickups exclusive.

    Parameters
    ----------
    problem
        Supplies the pairs' vehicles, kinds and passengers.
    weight
        Value of each pair.
    allowed
        Which pairs may be chosen.

    Returns
    -------
    value, choice
        The optimum (sum of chosen weights) and a choice attaining it.
    """
    pv, pk, pp = problem.pair_vehicle, problem.pair_kind, problem.pair_passenger
    choice = np.full(problem.n_vehicles, -1, dtype=np.int64)
    use = np.flatnonzero(allowed & (weight > 0))  # a pair worth <= 0 never beats IDLE
    if len(use) == 0:
        return 0.0, choice
    # A pickup is shared when more than one vehicle may choose it; all other pairs are private.
    pick = pk[use] == 1
    _, inverse, counts = np.unique(pp[use][pick], return_inverse=True, return_counts=True)
    shared = np.zeros(len(use), dtype=bool)
    shared[pick] = counts[inverse] > 1
    # Best private option per vehicle (IDLE = 0 included).
    priv = use[~shared]
    best = np.zeros(problem.n_vehicles)
    np.maximum.at(best, pv[priv], weight[priv])
    top = priv[weight[priv] == best[pv[priv]]]
    choice[pv[top]] = top
    sh = use[shared]
    if len(sh) == 0:
        return float(best.sum()), choice
    rows, row_of = np.unique(pv[sh], return_inverse=True)
    _, col_of = np.unique(pp[sh], return_inverse=True)
    n_rows, n_cols = len(rows), int(col_of.max()) + 1
    # Columns: shared pickups, then one private column per row (its best private value or IDLE).
    r_idx = np.concatenate([row_of, np.arange(n_rows)])
    c_idx = np.concatenate([col_of, n_cols + np.arange(n_rows)])
    w = np.concatenate([weight[sh], best[rows]])
    if n_rows * (n_cols + n_rows) <= DENSE_CELLS:
        mat = np.full((n_rows, n_cols + n_rows), -np.inf)
        mat[r_idx, c_idx] = w
        ri, ci = linear_sum_assignment(mat, maximize=True)
    else:
        # LAPJVsp needs nonzero weights: minimise (K - w) > 0; every row is matched, so this is exact.
        K = float(w.max()) + 1.0
        mat = sp.csr_array((K - w, (r_idx, c_idx)), shape=(n_rows, n_cols + n_rows))
        ri, ci = min_weight_full_bipartite_matching(mat)
    on_shared = ci < n_cols
    veh = rows[ri[on_shared]]
    # Map each matched (row, shared column) cell back to its pair.
    key = row_of.astype(np.int64) * n_cols + col_of
    order = np.argsort(key)
    chosen = sh[order[np.searchsorted(key[order], ri[on_shared] * n_cols + ci[on_shared])]]
    choice[veh] = chosen
    value = float(best.sum() - best[veh].sum() + weight[chosen].sum())
    return value, choice


# --- R2 and R1 under fixes ----------------------------------------------------------------------------


def _fixed_parts(problem: Subproblem, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Fixed pairs, the mask of pairs free vehicles may choose, and whether the fixes clash."""
    pk, pp = problem.pair_kind, problem.pair_passenger
    fp = fixed[fixed >= 0]
    taken = pp[fp][pk[fp] == 1]
    clash = len(np.unique(taken)) != len(taken)
    free_pairs = fixed[problem.pair_vehicle] == FREE
    free_pairs &= ~((pk == 1) & np.isin(pp, taken))
    return fp, free_pairs, clash


def _r2_fixed(problem: Subproblem, fixed: np.ndarray, stats: dict[str, int]) -> tuple[float, np.ndarray | None]:
    fp, free_pairs, clash = _fixed_parts(problem, fixed)
    if clash:
        return -np.inf, None
    stats["assignments"] += 1
    value, choice = max_assignment(problem, problem.r + problem.F, free_pairs)
    fixed_veh = fixed != FREE
    choice[fixed_veh] = fixed[fixed_veh]
    return value + float(np.sum(problem.r[fp] + problem.F[fp])), choice


def _r1_candidate(
    problem: Subproblem, fixed: np.ndarray, k: int, stats: dict[str, int]
) -> tuple[float, np.ndarray | None]:
    """Best R1 value with pair ``k`` the earliest selected pair, under ``fixed``."""
    rank = problem.pair_rank
    j = int(problem.pair_vehicle[k])
    if fixed[j] not in (FREE, k):
        return -np.inf, None
    trial = fixed.copy()
    trial[j] = k
    fp, free_pairs, clash = _fixed_parts(problem, trial)
    if clash or np.any(rank[fp] < rank[k]):
        return -np.inf, None
    stats["assignments"] = stats.get("assignments", 0) + 1
    value, choice = max_assignment(problem, problem.F, free_pairs & (rank > rank[k]))
    fixed_veh = trial != FREE
    choice[fixed_veh] = trial[fixed_veh]
    return value + float(problem.r[k] + np.sum(problem.F[fp])), choice


def _r1_fixed(problem: Subproblem, fixed: np.ndarray, stats: dict[str, int]) -> tuple[float, np.ndarray | None]:
    """Exact R1 optimum under fixes: the decomposition, candidates visited by decreasing upper bound."""
    rank, r, F = problem.pair_rank, problem.r, problem.F
    fp, free_pairs, clash = _fixed_parts(problem, fixed)
    if clash:
        return -np.inf, None
    if len(fp):
        best, best_choice = -np.inf, None
        first_fixed = fp[np.argmin(rank[fp])]
        cand = np.flatnonzero(free_pairs & (rank < rank[first_fixed]))
        cand = np.append(cand, first_fixed)
    else:
        best, best_choice = 0.0, fixed.copy()
        best_choice[best_choice == FREE] = -1
        cand = np.flatnonzero(free_pairs)
    if len(cand) == 0:
        return best, best_choice
    bound = r[cand] + F[cand] + np.sum(F[fp]) - np.where(np.isin(cand, fp), F[cand], 0.0)
    bound += _later_future_bound(problem, free_pairs & (F > 0), cand)
    for i in np.argsort(-bound, kind="stable"):
        # The bound is a float sum: keep candidates it puts a hair (far below ε) under the best.
        if bound[i] < best - 1e-12 * max(1.0, abs(best)):
            break
        val, choice = _r1_candidate(problem, fixed, int(cand[i]), stats)
        if choice is not None and val > best:
            best, best_choice = val, choice
    return best, best_choice


def _later_future_bound(problem: Subproblem, usable: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """For each candidate pair, ``Σ_{q ≠ its vehicle} max(0, max F of q's usable pairs later in ≺)``."""
    pv, rank, F = problem.pair_vehicle, problem.pair_rank, problem.F
    # Sweep usable pairs from the latest: per vehicle the running max of F, summed over vehicles.
    u = np.flatnonzero(usable)
    if len(u) == 0:
        return np.zeros(len(cand))
    u = u[np.argsort(-rank[u])]
    running = np.zeros(len(u))
    prev = np.zeros(len(u))
    # Per-vehicle running max in that order: a vehicle has few pairs, so loop over their positions.
    by_vehicle = np.lexsort((-rank[u], pv[u]))
    veh_sorted = pv[u][by_vehicle]
    pos = np.arange(len(u)) - np.searchsorted(veh_sorted, veh_sorted)
    runmax = F[u][by_vehicle].copy()
    for p in range(1, int(pos.max()) + 1):
        at = np.flatnonzero(pos == p)
        runmax[at] = np.maximum(runmax[at], runmax[at - 1])
    prev_sorted = np.where(pos > 0, np.roll(runmax, 1), 0.0)
    running[by_vehicle] = runmax
    prev[by_vehicle] = prev_sorted
    cum = np.cumsum(running - prev)  # Σ over vehicles of the running max, pairs with rank >= this one
    # Later-than-candidate total: usable pairs with rank > rank[c] are a prefix of u.
    n_later = np.searchsorted(-rank[u], -rank[cand], side="left")
    total = np.where(n_later > 0, cum[np.maximum(n_later - 1, 0)], 0.0)
    # Remove the candidate's own vehicle: its best usable F later than the candidate.
    own = np.zeros(len(cand))
    ci, m = _same_vehicle_pairs(problem, cand)
    ok = usable[m] & (rank[m] > rank[cand[ci]])
    np.maximum.at(own, ci[ok], F[m[ok]])
    return total - own


def _same_vehicle_pairs(problem: Subproblem, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (candidate position, pair of the same vehicle) index pairs."""
    v = problem.pair_vehicle[cand]
    cnt = problem.options[v] - 1
    ci = np.repeat(np.arange(len(cand)), cnt)
    start = np.repeat(problem.pair_offset[v], cnt)
    within = np.arange(len(ci)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    return ci, start + within
