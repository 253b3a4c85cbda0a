"""Soak: long runs of ``rhc`` and ``gh`` on ``nyc-midtown`` with every simulation invariant checked.

Usage: ``python benchmarks/soak.py [--hours 1] [--methods rhc,gh] [--seed 1] [--tracemalloc]``. Not in CI:
one simulated hour of the 38-vehicle instance takes minutes per method. Each method runs for the
instance's 1,200 s warm-up plus the given simulated duration, with ``check=True`` (the simulator raises
:class:`~rsopt.engines.builtin.InvariantError` at the first broken invariant, which is counted here and ends
that method's run). Prints one line per method: events processed, decisions, solver fallbacks,
invariant violations (must be 0), wall time, and peak memory (the maximum resident set of the fresh process
the method ran in, and
with ``--tracemalloc`` the peak of Python allocations during the run), and the commit it ran on. Exit
code 1 on any violation.
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import sys
import time
import tracemalloc
from concurrent.futures import ProcessPoolExecutor

from rsopt import instances
from rsopt.core.metrics import passenger_table, summarize
from rsopt.core.model import Objective
from rsopt.core.records import InvariantError
from rsopt.engines.base import RunOptions
from rsopt.experiment.runner import run, source_commit


def soak(method: str, *, duration_s: float, seed: int, warmup_s: float | None, trace: bool) -> dict[str, object]:
    inst = instances.get("nyc-midtown")  # built (and cached) before the clock and the tracing start
    warmup = inst.warmup_s if warmup_s is None else warmup_s
    opts = RunOptions(end_time_s=warmup + duration_s, warmup_s=warmup, check=True)
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    violations, events, decisions, fallbacks, end = 0, 0, 0, 0, ""
    try:
        result = run(inst, method, seed=seed, objective=Objective(), opts=opts)
        s = summarize(result, passenger_table(result))
        events, decisions, fallbacks, end = s["events"], s["decisions"], s["fallbacks"], s["end_reason"]
    except InvariantError as exc:
        violations, end = 1, f"invariant violated: {exc}"
    wall = time.perf_counter() - t0
    traced = tracemalloc.get_traced_memory()[1] / 2**20 if trace else None
    if trace:
        tracemalloc.stop()
    return {"method": method, "simulated_s": duration_s, "events": events, "decisions": decisions,
            "fallbacks": fallbacks, "violations": violations, "end": end, "wall_s": wall,
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "peak_traced_mib": traced,
            "commit": source_commit()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--hours", type=float, default=1.0, help="simulated duration after the warm-up (default 1)")
    ap.add_argument("--methods", default="rhc,gh")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--warmup", type=float, help="warm-up seconds (default: the instance's, 1200)")
    ap.add_argument("--tracemalloc", action="store_true", help="also trace Python allocations (slower)")
    args = ap.parse_args()
    if not args.hours > 0:
        ap.error("--hours must be > 0")
    instances.get("nyc-midtown")
    bad = 0
    for method in args.methods.split(","):
        # each method in a fresh process: the peak RSS is the process's own, not a previous method's
        with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
            r = pool.submit(soak, method.strip(), duration_s=args.hours * 3600.0, seed=args.seed,
                            warmup_s=args.warmup, trace=args.tracemalloc).result()
        traced = f", traced peak {r['peak_traced_mib']:.1f} MiB" if r["peak_traced_mib"] is not None else ""
        print(f"{r['method']}: {r['simulated_s']:g} simulated s after the warm-up, {r['events']} events, "
              f"{r['decisions']} decisions, {r['fallbacks']} fallbacks, {r['violations']} invariant violations "
              f"({r['end']}); wall {r['wall_s']:.1f} s, peak RSS {r['peak_rss_mib']:.0f} MiB{traced}; "
              f"commit {r['commit']}", flush=True)
        bad += int(r["violations"])  # type: ignore[call-overload]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
