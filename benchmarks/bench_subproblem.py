"""Decision time of every subproblem solver against fleet size, written to ``docs/benchmarks.md``.

Subproblems come from :func:`rsopt.solvers.random_subproblems.fleet_subproblem` (each vehicle 1 to 6
options, pickups shared among nearby vehicles, 1 to 3 waiting passengers per vehicle), in both reward
modes. Each solver solves each instance once (``lexmin=False``, the production call), one solver at a
time over all instances of a size, and the wall time of ``solve`` is recorded. The table gives
medians and 95th percentiles in ms and the ratio of each median to the fastest solver's at that size.
Every instance's values are cross-checked between the solvers that solved it. Enumeration runs only
on instances within its limit; a solver whose time on one size exceeds the budget is not run on
larger sizes. The fast path is also timed with each of its two matching back ends forced
(``fast[dense]``, ``fast[sparse]``), which is how its size switch ``rsopt.solvers.assignment.DENSE_CELLS``
was chosen.

Usage::

    python benchmarks/bench_subproblem.py [--sizes 8 38 100 300 1000] [--out docs/benchmarks.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path

import numpy as np

import rsopt.solvers.assignment as assignment
from rsopt.core.status import SolveStatus
from rsopt.experiment.runner import source_commit
from rsopt.solvers.random_subproblems import fleet_subproblem
from rsopt.solvers.registry import load_solvers
from rsopt.solvers.subproblem import Subproblem, SubproblemSolver, SubproblemTooLarge

INSTANCES = {8: 30, 38: 30, 100: 20, 300: 12, 1000: 8}


@dataclass
class Cell:
    """Timings of one solver on one (mode, size)."""

    times: list[float] = field(default_factory=list)
    skipped: int = 0  # over the enumeration limit
    failed: int = 0  # not OPTIMAL (e.g. the MILP's time limit)
    note: str = ""


def forced(backend: str) -> Callable[[], SubproblemSolver]:
    """The fast solver with one matching back end forced."""

    class Forced(assignment.AssignmentSolver):
        name = f"fast[{backend}]"

        def solve(self, problem: Subproblem, *, lexmin: bool = False):  # type: ignore[no-untyped-def]
            saved = assignment.DENSE_CELLS
            assignment.DENSE_CELLS = 0 if backend == "sparse" else 1 << 62
            try:
                return super().solve(problem, lexmin=lexmin)
            finally:
                assignment.DENSE_CELLS = saved

    return Forced


def machine() -> list[str]:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    libs = ", ".join(f"{p} {version(p)}" for p in ("numpy", "scipy", "cvxpy", "highspy"))
    return [
        f"- CPU: {cpu}, {os.cpu_count()} logical cores (shared with other jobs while measured)",
        f"- Python {platform.python_version()} on {platform.system()} {platform.release()}; {libs}",
    ]


def run(sizes: list[int], seed: int, budget: float, milp_time_limit: float) -> tuple[list[str], str]:
    from rsopt.solvers.milp import CvxpyMilpSolver

    factories: dict[str, Callable[[], SubproblemSolver]] = dict(load_solvers())
    factories["milp"] = lambda: CvxpyMilpSolver(time_limit=milp_time_limit)
    factories["fast[dense]"] = forced("dense")
    factories["fast[sparse]"] = forced("sparse")
    order = ["fast", "fast[dense]", "fast[sparse]", "milp", "enum"]
    solvers = {name: factories[name]() for name in order}
    # Warm-up: first cvxpy/HiGHS calls import and cache.
    warm = fleet_subproblem(np.random.default_rng(0), 8)
    for s in solvers.values():
        try:
            s.solve(warm)
        except SubproblemTooLarge:
            pass
    rows = []
    for mode in ("r2", "r1"):
        stopped: dict[str, str] = {}
        for n in sizes:
            rng = np.random.default_rng([seed, n, mode == "r1"])
            problems = [fleet_subproblem(rng, n, reward_mode=mode) for _ in range(INSTANCES.get(n, 10))]
            cells = {name: Cell() for name in order}
            values: list[dict[str, float]] = [{} for _ in problems]
            # One solver at a time over all instances, as in a run that uses one solver: a solver
            # does not inherit another's cache and allocator state (enumeration's large chunks).
            for name in order:
                cell = cells[name]
                for i, p in enumerate(problems):
                    if name in stopped:
                        break
                    if cell.times and sum(cell.times) > budget:
                        cell.note = f"stopped after {len(cell.times)} instances (budget {budget:.0f} s)"
                        break
                    t0 = time.perf_counter()
                    try:
                        sol = solvers[name].solve(p)
                    except SubproblemTooLarge:
                        cell.skipped += 1
                        continue
                    dt = time.perf_counter() - t0
                    if sol.status is not SolveStatus.OPTIMAL:
                        cell.failed += 1
                        continue
                    cell.times.append(dt)
                    values[i][name] = sol.value
            for vals in values:
                ref = vals["fast"]
                for name, v in vals.items():
                    if abs(v - ref) > 1e-7 * max(1.0, abs(ref)):
                        raise AssertionError(f"{name} value {v} != fast {ref} ({mode}, {n} vehicles)")
            medians = {k: float(np.median(c.times)) for k, c in cells.items() if c.times}
            fastest = min(medians.values())
            pairs = int(np.median([p.n_pairs for p in problems]))
            for name in order:
                c = cells[name]
                if name in stopped:
                    rows.append(
                        f"| {mode.upper()} | {n} | {pairs} | {name} | 0/{len(problems)} | – | – | – | {stopped[name]} |"
                    )
                    continue
                notes = [c.note] if c.note else []
                if c.skipped:
                    notes.append(f"{c.skipped} over the enumeration limit")
                if c.failed:
                    notes.append(f"{c.failed} hit the {milp_time_limit:.0f} s time limit")
                if not c.times:
                    rows.append(
                        f"| {mode.upper()} | {n} | {pairs} | {name} | 0/{len(problems)} | – | – | – | "
                        f"{'; '.join(notes)} |"
                    )
                    if name == "enum":
                        stopped[name] = "over the enumeration limit at a smaller size"
                    continue
                med, p95 = medians[name] * 1e3, float(np.percentile(c.times, 95)) * 1e3
                rows.append(
                    f"| {mode.upper()} | {n} | {pairs} | {name} | {len(c.times)}/{len(problems)} | "
                    f"{med:.2f} | {p95:.2f} | {medians[name] / fastest:.1f} | {'; '.join(notes)} |"
                )
                if c.failed or c.note or medians[name] * INSTANCES.get(n, 10) > budget:
                    stopped.setdefault(name, f"not run: over the time budget at {n} vehicles")
            print("\n".join(rows[-len(order) :]), flush=True)
    header = [
        "| mode | vehicles | pairs (median) | solver | instances | median ms | p95 ms | × fastest | notes |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    return header + rows, f"seed {seed}, budget {budget:.0f} s per cell, MILP time limit {milp_time_limit:.0f} s"


SECTION = "## RHC subproblem: decision time per subproblem against fleet size"


def write_section(path: Path, section: list[str]) -> None:
    """Replace this benchmark's section of ``path`` (up to the next ``## `` heading), or append it."""
    old = path.read_text().splitlines() if path.exists() else ["# Benchmarks", ""]
    if SECTION in old:
        start = old.index(SECTION)
        end = next((i for i in range(start + 1, len(old)) if old[i].startswith("## ")), len(old))
        new = old[:start] + section + old[end:]
    else:
        new = old + ([""] if old and old[-1] else []) + section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(new).rstrip("\n") + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[8, 38, 100, 300, 1000])
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--budget", type=float, default=60.0, help="seconds per (solver, mode, size) cell")
    ap.add_argument("--milp-time-limit", type=float, default=60.0)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    table, settings = run(args.sizes, args.seed, args.budget, args.milp_time_limit)
    section = [
        SECTION,
        "",
        "Written by `benchmarks/bench_subproblem.py` "
        f"({settings}; {time.perf_counter() - t0:.0f} s in all; commit {source_commit()}). Subproblems from",
        "`rsopt.solvers.random_subproblems.fleet_subproblem`: each vehicle 1-6 options (own drops, nearest",
        "pickups), pickups shared among nearby vehicles, 1-3 waiting passengers per vehicle. One",
        "`solve(problem)` per instance and solver (`lexmin=False`, the production call), wall time;",
        "`× fastest` is the ratio of medians. Values of all solvers agree on every instance (rel 1e-7).",
        "`fast` is the production path (`rsopt.solvers.assignment`, switching between `fast[dense]`",
        "= `linear_sum_assignment` and `fast[sparse]` = `min_weight_full_bipartite_matching` at",
        f"`DENSE_CELLS` = {assignment.DENSE_CELLS:,} matrix cells); `milp` is cvxpy + HiGHS (compile",
        "included); `enum` is the numpy enumeration (limit 2,000,000 joint choices).",
        "",
        *machine(),
        "",
        *table,
        "",
    ]
    write_section(args.out, section)
    print("\n".join(section))
    return 0


if __name__ == "__main__":
    sys.exit(main())
