"""Per-batch wall time of ``rtv`` at city scale, against its batch period, and the trips its budget cuts.

Not a test. One run of ``rtv`` (parameters as in ``--method``) on ``nyc-midtown-1000`` (1,000 vehicles,
5,000 requests/hour) in the built-in engine: ``--warmup-s`` simulated seconds (default 600) and then
``--sim-s`` more (default 600). It prints one line per number: the git commit it ran on, the batches
after the warm-up, their wall time (max, p95, median; build and solve parts), how many took longer than
``batch_s``, the trips cut by the budget and the vehicles whose budget was reached, the fallbacks and
the relaxed limits.

With ``--ilp`` it also keeps the largest batch's trip table and solves it with both ILP backends
(``solver=highspy`` and ``solver=cvxpy``, ``--repeat`` times each), printing their times: the
measurement behind the choice of backend in ``baselines/rtv.py``.

Usage::

    python benchmarks/bench_rtv.py                                    # the default case
    python benchmarks/bench_rtv.py --method rtv:max_trips=30 --ilp
    python benchmarks/bench_rtv.py --vehicles 100 --warmup-s 120 --sim-s 120 --ilp   # a quick look
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def commit() -> str:
    """The git commit of the working tree this file is in, ``+dirty`` when it has uncommitted changes."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--instance", default="nyc-midtown-1000")
    ap.add_argument("--method", default="rtv", help="rtv with parameters, e.g. rtv:max_trips=30")
    ap.add_argument("--vehicles", type=int, default=None, help="fleet size (default: the instance's)")
    ap.add_argument("--rate", type=float, default=None,
                    help="requests per minute (default: the instance's, scaled with --vehicles)")
    ap.add_argument("--warmup-s", type=float, default=600.0)
    ap.add_argument("--sim-s", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--ilp", action="store_true", help="also time both ILP backends on the largest batch")
    ap.add_argument("--repeat", type=int, default=3, help="solves per backend with --ilp")
    a = ap.parse_args(argv)

    from rsopt import instances
    from rsopt.baselines.rtv import RTVPolicy, TripTable, solve_ilp
    from rsopt.core.methods import make_policy, parse_variant
    from rsopt.core.model import Objective
    from rsopt.core.records import StopRule
    from rsopt.engines.builtin import simulate

    variant = parse_variant(a.method)
    policy = make_policy(variant.method, variant.overrides)
    if not isinstance(policy, RTVPolicy):
        print(f"bench_rtv: {a.method!r} is not an rtv method", file=sys.stderr)
        return 2
    largest: list[tuple[TripTable, np.ndarray, float]] = []
    if a.ilp:
        solve = policy.solve

        def keep(table: TripTable, warm: np.ndarray, scale: float):  # type: ignore[no-untyped-def]
            if not largest or len(table) > len(largest[0][0]):
                largest[:] = [(table, warm, scale)]
            return solve(table, warm, scale)

        policy.solve = keep  # type: ignore[method-assign]
    inst = instances.get(a.instance)
    end = a.warmup_s + a.sim_s
    fleet = inst.make_fleet(a.seed, vehicles=a.vehicles)
    rate = a.rate if a.rate is not None else inst.rate_per_min * len(fleet) / inst.vehicles
    requests = inst.make_requests(a.seed, rate_per_min=rate, until_s=end + 600.0)
    print(f"commit {commit()}")
    print(f"instance {a.instance}")
    print(f"method {a.method}")
    print(f"vehicles {len(fleet)}")
    print(f"rate_per_min {rate:g}")
    print(f"seed {a.seed}")
    print(f"warmup_s {a.warmup_s:g}")
    print(f"sim_s {a.sim_s:g}")
    t0 = time.perf_counter()
    res = simulate(inst.network, fleet, requests, policy, Objective(),
                   stop=StopRule(end_time=end, warmup=a.warmup_s), seed=a.seed)
    print(f"run_wall_s {time.perf_counter() - t0:.1f}")
    d = res.decisions
    batches = d[(d["kind"] == "batch") & (d["time"] >= a.warmup_s)]
    wall = batches["wall_s"].to_numpy(dtype=float)
    batch_s = float(policy.params.batch_s)
    print(f"batch_s {batch_s:g}")
    print(f"batches {len(batches)}")
    if len(wall):
        print(f"batch_wall_max_s {wall.max():.3f}")
        print(f"batch_wall_p95_s {np.percentile(wall, 95):.3f}")
        print(f"batch_wall_median_s {np.median(wall):.3f}")
        print(f"batch_build_max_s {batches['build_s'].max():.3f}")
        if "solve_s" in batches and batches["solve_s"].notna().any():
            print(f"batch_solve_max_s {batches['solve_s'].max():.3f}")
        print(f"batches_over_batch_s {int((wall > batch_s).sum())}")
        print(f"waiting_max {int(batches['waiting'].max())}")
        print(f"trips_max {int(batches['trips'].max())}")
        print(f"cut_trips_total {int(batches['cut_trips'].sum())}")
        print(f"cut_trips_max {int(batches['cut_trips'].max())}")
        print(f"budget_vehicles_max {int(batches['budget_vehicles'].max())}")
        print(f"fallbacks {int(batches['fallback'].notna().sum()) if 'fallback' in batches else 0}")
    print(f"relaxed_requests_total {policy.counters['relaxed_requests']}")
    print(f"relaxed_riders_total {policy.counters['relaxed_riders']}")
    print(f"delivered {int((res.events['event'] == 'dropoff').sum())}")
    if a.ilp and largest:
        table, warm, scale = largest[0]
        print(f"ilp_trips {len(table)}")
        print(f"ilp_requests {len(table.requests)}")
        p = policy.params
        for backend in ("highspy", "cvxpy"):
            times, objectives = [], []
            for _ in range(a.repeat):
                t1 = time.perf_counter()
                got = solve_ilp(table, solver=backend, time_limit_s=max(p.time_limit_s, 300.0), tie_s=p.tie_s,
                                scale=scale, warm=warm)
                times.append(time.perf_counter() - t1)
                objectives.append(got.objective)
            print(f"ilp_{backend}_median_s {np.median(times):.3f}")
            print(f"ilp_{backend}_objective {objectives[0]:.9g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
