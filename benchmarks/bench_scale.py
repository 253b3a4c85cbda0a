"""Decision time at scale: RHC and GH from 38 to 1,000 vehicles, fast path against the reference mode.

Not a test. Every case runs in a fresh subprocess (so its peak resident memory is its own), once with
the fast path and once with the reference mode (``RHCPolicy.reference``, ``GreedyInsertionPolicy.reference``),
on the same seed; the two runs must give the same passenger table, and the script says so.

Cases: the midtown network (``nyc-midtown-1000``) with 38, 100, 300, 1,000 and 2,000 vehicles, demand
scaled with the fleet (5,000 requests/hour per 1,000 vehicles), and the overload case
``nyc-10x10`` at 16 requests/min with its 8 vehicles. ``--max-wait`` / ``--max-delay`` run them with
service limits (what a row records as ``max_wait_s`` / ``max_delay_s``, ``null`` for none). A method
without a reference mode (``rtv``) runs once, fast.

Usage::

    python benchmarks/bench_scale.py --sim-s 300 --jsonl /tmp/scale.jsonl            # all cases
    python benchmarks/bench_scale.py --sim-s 120 --cases mid-1000 --jsonl /tmp/scale.jsonl
    python benchmarks/bench_scale.py --sim-s 300 --cases mid-38 --repeat 3            # medians of 3
    python benchmarks/bench_scale.py --sim-s 300 --warmup-s 300 --cases mid-1000 --methods rhc,gh,rtv \
        --max-wait 300 --max-delay 600 --no-reference                                 # with limits
    python benchmarks/bench_scale.py --table /tmp/scale.jsonl                         # markdown

``--sim-s`` is the simulated duration after ``--warmup-s`` (defaults: one hour, no warm-up); a short
duration from an empty start understates the load of a long run (fewer passengers waiting).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rsopt.experiment.runner import source_commit

#: name -> (instance, vehicles, requests per minute).
CASES = {
    "mid-38": ("nyc-midtown-1000", 38, 5000 / 60 * 38 / 1000),
    "mid-100": ("nyc-midtown-1000", 100, 5000 / 60 * 100 / 1000),
    "mid-300": ("nyc-midtown-1000", 300, 5000 / 60 * 300 / 1000),
    "mid-1000": ("nyc-midtown-1000", 1000, 5000 / 60),
    "mid-2000": ("nyc-midtown-1000", 2000, 5000 / 60 * 2),
    "overload": ("nyc-10x10", 8, 16.0),
}


def has_reference(method: str) -> bool:
    """Whether ``method``'s policy has a reference mode (a ``reference`` attribute)."""
    from rsopt.core.methods import make_policy

    return hasattr(make_policy(method), "reference")


def run_one(case: str, method: str, reference: bool, sim_s: float, warmup_s: float, seed: int,
            max_wait_s: float = math.inf, max_delay_s: float = math.inf) -> dict:
    """One run in this process; what the table reports."""
    from rsopt import instances
    from rsopt.core.methods import make_policy
    from rsopt.core.metrics import passenger_table
    from rsopt.core.model import Objective, ServiceLimits
    from rsopt.core.records import StopRule
    from rsopt.engines.builtin import Simulator

    name, vehicles, rate = CASES[case]
    inst = instances.get(name)
    policy = make_policy(method)
    if reference:
        policy.reference = True  # type: ignore[attr-defined]
    end = warmup_s + sim_s
    fleet = inst.make_fleet(seed, vehicles=vehicles)
    requests = inst.make_requests(seed, rate_per_min=rate, until_s=end + 600.0)
    limits = ServiceLimits(max_wait_s, max_delay_s)
    t0 = time.perf_counter()
    res = Simulator(inst.network, fleet, requests, policy, Objective(),
                    stop=StopRule(end_time=end, warmup=warmup_s), seed=seed, limits=limits).run()
    wall = time.perf_counter() - t0
    ms = np.asarray(res.decisions["wall_s"], dtype=np.float64) * 1e3 if len(res.decisions) else np.zeros(1)
    table = passenger_table(res).to_csv(index=False)
    return {
        "case": case, "instance": name, "vehicles": vehicles, "rate_per_min": rate, "method": method,
        "mode": "reference" if reference else "fast", "sim_s": sim_s, "warmup_s": warmup_s, "seed": seed,
        **limits.as_dict(),
        "decisions": len(res.decisions), "decisions_per_h": len(res.decisions) * 3600.0 / end,
        "p50_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)), "max_ms": float(ms.max()),
        "wall_s": wall, "wall_per_sim_h_s": wall * 3600.0 / end,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "passengers_sha1": hashlib.sha1(table.encode()).hexdigest(), "commit": source_commit(),
    }


def _median_rows(rows: list[dict]) -> dict[tuple[str, str, str], dict]:
    """Per (case, method, mode): the median of every measure over the repeats (the last run's others)."""
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["case"], r["method"], r["mode"]), []).append(r)
    out = {}
    for key, rs in groups.items():
        m = dict(rs[-1])
        for f in ("p50_ms", "p95_ms", "max_ms", "wall_s", "wall_per_sim_h_s", "peak_rss_mb"):
            m[f] = float(np.median([r[f] for r in rs]))
        m["repeats"] = len(rs)
        m["same"] = len({r["passengers_sha1"] for r in rs}) == 1
        out[key] = m
    return out


def table(rows: list[dict]) -> str:
    """Markdown: one line per case and method, fast against reference (medians over repeats)."""
    by = _median_rows(rows)
    out = ["| case | vehicles | rate /min | method | simulated s | decisions / sim h | p50 ms | p95 ms | max ms "
           "| wall s / sim h | peak MB | p95 ref ms | wall ref s / sim h | speed-up (wall) | same passengers | runs |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    seen = []
    for r in rows:
        key = (r["case"], r["method"])
        if key in seen:
            continue
        seen.append(key)
        f, ref = by.get((*key, "fast")), by.get((*key, "reference"))
        if f is None:
            continue
        cells = [f["case"], str(f["vehicles"]), f"{f['rate_per_min']:.1f}", f["method"], f"{f['sim_s']:.0f}",
                 f"{f['decisions_per_h']:.0f}", f"{f['p50_ms']:.1f}", f"{f['p95_ms']:.1f}", f"{f['max_ms']:.0f}",
                 f"{f['wall_per_sim_h_s']:.0f}", f"{f['peak_rss_mb']:.0f}"]
        if ref is not None:
            cells += [f"{ref['p95_ms']:.1f}", f"{ref['wall_per_sim_h_s']:.0f}",
                      f"{ref['wall_s'] / f['wall_s']:.1f}x",
                      "yes" if ref["passengers_sha1"] == f["passengers_sha1"] and f["same"] and ref["same"]
                      else "**no**"]
        else:
            cells += ["–", "–", "–", "–"]
        cells.append(str(f["repeats"]))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=3600.0, help="simulated seconds after the warm-up")
    ap.add_argument("--warmup-s", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--max-wait", type=float, default=math.inf, metavar="SECONDS", help="service limit (default none)")
    ap.add_argument("--max-delay", type=float, default=math.inf, metavar="SECONDS", help="service limit (default none)")
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of: {', '.join(CASES)}")
    ap.add_argument("--methods", default="rhc,gh")
    ap.add_argument("--no-reference", action="store_true", help="skip the reference-mode runs")
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs per mode, alternating which mode goes first (the table shows medians)")
    ap.add_argument("--jsonl", type=Path, help="append one JSON line per run here")
    ap.add_argument("--table", type=Path, metavar="JSONL", help="print the markdown table of a JSONL file")
    ap.add_argument("--one", nargs=3, metavar=("CASE", "METHOD", "MODE"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.table is not None:
        print(table([json.loads(line) for line in a.table.read_text().splitlines() if line.strip()]))
        return 0
    if a.one is not None:
        case, method, mode = a.one
        print(json.dumps(run_one(case, method, mode == "reference", a.sim_s, a.warmup_s, a.seed,
                                 a.max_wait, a.max_delay)))
        return 0
    rows = []
    for case in a.cases.split(","):
        if case not in CASES:
            ap.error(f"unknown case {case!r}")
        for method, rep in itertools.product(a.methods.split(","), range(a.repeat)):
            modes = ("fast",) if a.no_reference or not has_reference(method) else ("fast", "reference")
            for mode in modes if rep % 2 == 0 else modes[::-1]:
                cmd = [sys.executable, __file__, "--one", case, method, mode, "--sim-s", str(a.sim_s),
                       "--warmup-s", str(a.warmup_s), "--seed", str(a.seed),
                       "--max-wait", str(a.max_wait), "--max-delay", str(a.max_delay)]
                done = subprocess.run(cmd, check=True, capture_output=True, text=True)
                row = json.loads(done.stdout.strip().splitlines()[-1])
                rows.append(row)
                print(f"{case} {method} {mode}: {row['decisions']} decisions, p50 {row['p50_ms']:.1f} ms, "
                      f"p95 {row['p95_ms']:.1f} ms, max {row['max_ms']:.0f} ms, wall {row['wall_s']:.1f} s, "
                      f"peak {row['peak_rss_mb']:.0f} MB", file=sys.stderr)
                if a.jsonl is not None:
                    with a.jsonl.open("a") as fh:
                        fh.write(json.dumps(row) + "\n")
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
