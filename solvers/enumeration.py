"""Exhaustive enumeration of the joint choices (the paper's method, and the tests' oracle; docs/formulation.md).

Joint choices are numbered in mixed radix over the vehicles that have options, vehicle 0 most
significant and each vehicle's digit running over its pairs in stored order with IDLE last. That
numbering *is* the lexicographic order of the keys (docs/formulation.md, Conventions; a vehicle without
IDLE has only its pairs as digits), so the lexicographic-minimum optimal decision is
the smallest number whose value is within ``ε`` of the optimum. Values are computed with numpy over
chunks of consecutive numbers; a first pass finds the optimum and each chunk's maximum, a second
pass recomputes only the first chunk that holds an optimal choice.
"""

from __future__ import annotations

import numpy as np

from rsopt.core.tolerance import tolerance
from rsopt.solvers.subproblem import (
    RewardMode,
    Solution,
    Subproblem,
    SubproblemTooLarge,
    register_solver,
)

_CHUNK_CELLS = 1 << 21  # digits per chunk (vehicles x choices): bounds each temporary to ~16 MB


@register_solver("enum")
class EnumerationSolver:
    """Scores every joint choice in ``×_j (S_j ∪ {IDLE})`` under exclusivity.

    Always returns the lexicographic-minimum optimal decision, whether or not ``lexmin`` is asked.

    Parameters
    ----------
    limit
        Largest number of joint choices ``Π_j (|S_j| + 1)`` to enumerate; larger subproblems raise
        :class:`~rsopt.solvers.subproblem.SubproblemTooLarge`.
    """

    name = "enum"

    def __init__(self, limit: int = 2_000_000) -> None:
        if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 1:
            raise ValueError(f"EnumerationSolver: limit must be an integer >= 1, got {limit!r}")
        self.limit = int(limit)

    def solve(self, problem: Subproblem, *, lexmin: bool = False) -> Solution:
        total = problem.joint_choices
        if total > self.limit:
            raise SubproblemTooLarge(
                f"enumeration: subproblem has {total:.3g} joint choices ({problem.n_vehicles} vehicles, "
                f"{problem.n_pairs} pairs), over the limit of {self.limit:,}"
            )
        table = _Tables(problem)
        if table.m == 0:
            return Solution(np.full(problem.n_vehicles, -1, dtype=np.int64), 0.0, stats={"joint_choices": 1})
        step = max(1, _CHUNK_CELLS // table.m)
        starts = range(0, total, step)
        maxima = np.array([table.values(s, min(s + step, total)).max() for s in starts])
        best = float(maxima.max())
        threshold = best - tolerance(best)
        first = int(np.argmax(maxima >= threshold))
        start = starts[first]
        vals = table.values(start, min(start + step, total))
        index = start + int(np.argmax(vals >= threshold))
        choice = table.decode(index)
        value = float(vals[index - start])
        return Solution(choice, value, stats={"joint_choices": total, "chunks": len(starts)})


class _Tables:
    """Per-vehicle option tables of the vehicles that have pairs (rows), padded to the widest one."""

    def __init__(self, problem: Subproblem) -> None:
        self.problem = problem
        # Vehicles with a pair; a vehicle without IDLE has no IDLE digit (its pairs only).
        self.active = np.flatnonzero(problem.pair_count > 0)
        self.m = len(self.active)
        self.radix = problem.options[self.active]
        width = int(self.radix.max()) if self.m else 0
        col = np.arange(width)
        is_pair = col[None, :] < problem.pair_count[self.active][:, None]
        pair = np.where(is_pair, problem.pair_offset[self.active][:, None] + col[None, :], -1)
        self.pair = pair  # pair index of (row, digit), -1 for IDLE and padding
        safe = np.where(is_pair, pair, 0)
        self.rows = np.arange(self.m)[:, None]
        if problem.reward_mode is RewardMode.R2:
            self.total = np.where(is_pair, problem.r[safe] + problem.F[safe], 0.0)
        else:
            self.future = np.where(is_pair, problem.F[safe], 0.0)
            self.reward = np.where(is_pair, problem.r[safe], 0.0)
            # IDLE ranks after every pair, so an all-IDLE choice picks some IDLE cell: reward 0.
            self.rank = np.where(is_pair, problem.pair_rank[safe], problem.n_pairs)
        # Exclusivity: (row, digit) cells of each shared pickup.
        row_of = np.full(problem.n_vehicles, -1, dtype=np.int64)
        row_of[self.active] = np.arange(self.m)
        self.groups = [
            (row_of[problem.pair_vehicle[g]], g - problem.pair_offset[problem.pair_vehicle[g]])
            for g in problem.exclusivity_groups()
        ]

    def digits(self, start: int, stop: int) -> np.ndarray:
        index = np.arange(start, stop, dtype=np.int64)
        return np.stack(np.unravel_index(index, tuple(int(k) for k in self.radix)))

    def values(self, start: int, stop: int) -> np.ndarray:
        """Objective of joint choices ``start..stop-1``; ``-inf`` where exclusivity is violated."""
        d = self.digits(start, stop)
        if self.problem.reward_mode is RewardMode.R2:
            vals = self.total[self.rows, d].sum(axis=0)
        else:
            first = self.rank[self.rows, d].argmin(axis=0)
            vals = self.future[self.rows, d].sum(axis=0) + self.reward[first, d[first, np.arange(d.shape[1])]]
        for rows, digit in self.groups:
            clash = (d[rows] == digit[:, None]).sum(axis=0) > 1
            vals[clash] = -np.inf
        return vals

    def decode(self, index: int) -> np.ndarray:
        d = self.digits(index, index + 1)[:, 0]
        choice = np.full(self.problem.n_vehicles, -1, dtype=np.int64)
        choice[self.active] = self.pair[np.arange(self.m), d]
        return choice
