"""The fast exact path: R2 as one weighted bipartite assignment, R1 by the ``|Π|+1`` decomposition.

Both are defined in docs/formulation.md, "The subproblem and its three solvers".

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

Vehicles without IDLE (``Subproblem.idle``, from ``loaded_never_idle``) keep their pairs worth
``<= 0``, have no IDLE in their private column (no private column at all when they have no private
pair), and an assignment that cannot give each of them a pair is infeasible (``-inf``); in R1 all-IDLE
is then no candidate. Nothing else changes, so the path stays exact.

Lexicographic minimum: the fix-and-resolve of docs/formulation.md ("Ties",
:func:`~rsopt.solvers.subproblem.lexmin_by_fixing`) over these exact solves, which handle fixes natively.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import min_weight_full_bipartite_matching

from rsopt.core.status import SolveStatus
from rsopt.solvers.subproblem import (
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
        # Without fixes a choice always exists: all-IDLE, or each vehicle without IDLE on a drop of its own.
        if choice is None:
            return Solution(np.full(problem.n_vehicles, -1, dtype=np.int64), float("nan"), SolveStatus.INFEASIBLE,
                            stats=stats)
        if lexmin:
            choice, value, resolves = lexmin_by_fixing(
                problem, lambda fixed: solve_fixed(problem, fixed, stats), choice, value
            )
            stats["resolves"] = resolves
        return Solution(choice, float(problem.value(choice)), stats=stats)


def r1_candidate_values(problem: Subproblem) -> np.ndarray:
    """Values of all ``|Π|+1`` candidates of the R1 decomposition, unbounded (an oracle for tests).

    Entry ``k < |Π|`` is the best value with pair ``k`` the earliest selected pair (``-inf`` when no
    such choice exists), the last entry is all-IDLE (0; ``-inf`` when some vehicle has no IDLE).
    """
    out = np.empty(problem.n_pairs + 1)
    out[-1] = 0.0 if problem.all_idle_allowed else -np.inf
    free = np.full(problem.n_vehicles, FREE, dtype=np.int64)
    for k in range(problem.n_pairs):
        out[k] = _r1_candidate(problem, free, k, {})[0]
    return out


# --- the assignment core ------------------------------------------------------------------------------


def max_assignment(
    problem: Subproblem, weight: np.ndarray, allowed: np.ndarray, must: np.ndarray | None = None
) -> tuple[float, np.ndarray | None]:
    """Best choice with every vehicle IDLE (weight 0) or on one allowed pair, pickups exclusive.

    Parameters
    ----------
    problem
        Supplies the pairs' vehicles, kinds and passengers.
    weight
        Value of each pair.
    allowed
        Which pairs may be chosen.
    must
        Vehicles that may not be IDLE (no IDLE option, not fixed); none if omitted.

    Returns
    -------
    value, choice
        The optimum (sum of chosen weights) and a choice attaining it; ``(-inf, None)`` when the
        vehicles in ``must`` cannot all be given an allowed pair.
    """
    pv, pk, pp = problem.pair_vehicle, problem.pair_kind, problem.pair_passenger
    must = np.zeros(problem.n_vehicles, dtype=bool) if must is None else must
    choice = np.full(problem.n_vehicles, -1, dtype=np.int64)
    # A pair worth <= 0 never beats IDLE, unless its vehicle has no IDLE.
    use = np.flatnonzero(allowed & ((weight > 0) | must[pv]))
    if len(use) == 0:
        return (0.0, choice) if not must.any() else (-np.inf, None)
    # A pickup is shared when more than one vehicle may choose it; all other pairs are private.
    pick = pk[use] == 1
    _, inverse, counts = np.unique(pp[use][pick], return_inverse=True, return_counts=True)
    shared = np.zeros(len(use), dtype=bool)
    shared[pick] = counts[inverse] > 1
    # Best private option per vehicle (IDLE = 0 included where the vehicle may idle).
    priv = use[~shared]
    best = np.where(must, -np.inf, 0.0)
    np.maximum.at(best, pv[priv], weight[priv])
    top = priv[weight[priv] == best[pv[priv]]]
    choice[pv[top]] = top
    sh = use[shared]
    rows, row_of = np.unique(pv[sh], return_inverse=True)
    if np.any(must & ~np.isfinite(best) & ~np.isin(np.arange(problem.n_vehicles), rows)):
        return -np.inf, None  # a vehicle that must move has no allowed pair at all
    if len(sh) == 0:
        return float(best.sum()), choice
    _, col_of = np.unique(pp[sh], return_inverse=True)
    n_rows, n_cols = len(rows), int(col_of.max()) + 1
    # Columns: shared pickups, then one private column per row (its best private value or IDLE),
    # absent for a row that must move and has no private pair.
    has_private = np.isfinite(best[rows])
    r_idx = np.concatenate([row_of, np.arange(n_rows)[has_private]])
    c_idx = np.concatenate([col_of, n_cols + np.arange(n_rows)[has_private]])
    w = np.concatenate([weight[sh], best[rows][has_private]])
    try:
        if n_rows * (n_cols + n_rows) <= DENSE_CELLS:
            mat = np.full((n_rows, n_cols + n_rows), -np.inf)
            mat[r_idx, c_idx] = w
            ri, ci = linear_sum_assignment(mat, maximize=True)
        else:
            # LAPJVsp needs nonzero weights: minimise (K - w) > 0; every row is matched, so this is exact.
            K = float(w.max()) + 1.0
            mat = sp.csr_array((K - w, (r_idx, c_idx)), shape=(n_rows, n_cols + n_rows))
            ri, ci = min_weight_full_bipartite_matching(mat)
    except ValueError:  # no full matching: some row that must move is left without a pair
        return -np.inf, None
    on_shared = ci < n_cols
    veh = rows[ri[on_shared]]
    # Map each matched (row, shared column) cell back to its pair.
    key = row_of.astype(np.int64) * n_cols + col_of
    order = np.argsort(key)
    chosen = sh[order[np.searchsorted(key[order], ri[on_shared] * n_cols + ci[on_shared])]]
    choice[veh] = chosen
    value = float(best[np.isfinite(best)].sum() - best[veh][np.isfinite(best[veh])].sum() + weight[chosen].sum())
    return value, choice


# --- R2 and R1 under fixes ----------------------------------------------------------------------------


def _must(problem: Subproblem, fixed: np.ndarray) -> np.ndarray:
    """The free vehicles that have no IDLE option."""
    return (problem.options == problem.pair_count) & (fixed == FREE)


def _fixed_parts(problem: Subproblem, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Fixed pairs, the mask of pairs free vehicles may choose, and whether the fixes clash."""
    pk, pp = problem.pair_kind, problem.pair_passenger
    fp = fixed[fixed >= 0]
    taken = pp[fp][pk[fp] == 1]
    # Two vehicles fixed on one pickup, or a vehicle without IDLE fixed IDLE.
    clash = len(np.unique(taken)) != len(taken) or bool(np.any((fixed == -1) & (problem.options == problem.pair_count)))
    free_pairs = fixed[problem.pair_vehicle] == FREE
    free_pairs &= ~((pk == 1) & np.isin(pp, taken))
    return fp, free_pairs, clash


def _r2_fixed(problem: Subproblem, fixed: np.ndarray, stats: dict[str, int]) -> tuple[float, np.ndarray | None]:
    fp, free_pairs, clash = _fixed_parts(problem, fixed)
    if clash:
        return -np.inf, None
    stats["assignments"] += 1
    value, choice = max_assignment(problem, problem.r + problem.F, free_pairs, _must(problem, fixed))
    if choice is None:
        return -np.inf, None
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
    value, choice = max_assignment(problem, problem.F, free_pairs & (rank > rank[k]), _must(problem, trial))
    if choice is None:
        return -np.inf, None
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
    elif problem.all_idle_allowed:
        best, best_choice = 0.0, fixed.copy()
        best_choice[best_choice == FREE] = -1
        cand = np.flatnonzero(free_pairs)
    else:  # some vehicle must take a pair, so all-IDLE is not a candidate
        best, best_choice = -np.inf, None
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
    cnt = problem.pair_count[v]
    ci = np.repeat(np.arange(len(cand)), cnt)
    start = np.repeat(problem.pair_offset[v], cnt)
    within = np.arange(len(ci)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    return ci, start + within
