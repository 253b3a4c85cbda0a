"""Hashes of passenger tables and decision logs of fixed runs: the check that a refactoring changed nothing.

Not a test. Runs each method on a fixed set of settings (seed 1) and prints, per run, the SHA-1 of its
passenger table and of its decision log with the wall-time columns dropped. Run it on two commits
and compare (``--compare``): an exact change (a fast path, a cleanup) must leave every hash alone.

With ``--engine sumo`` the runs go through the ``sumo`` engine (``rsopt.experiment.runner.run``) on
a few small settings instead, and each run also hashes its event log (SUMO's dispatchers have no
decision log).

Usage::

    python benchmarks/equivalence_hashes.py --methods rhc,rhc-paper --out after.json
    python benchmarks/equivalence_hashes.py --methods rhc,rhc-paper --out after.json --compare before.json
    python benchmarks/equivalence_hashes.py --engine sumo --methods gh,rhc,nearest,sumo-greedyClosest \
        --out after.json --compare before.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

from rsopt import instances
from rsopt.core.methods import make_policy
from rsopt.core.metrics import passenger_table
from rsopt.core.model import Objective
from rsopt.core.records import StopRule
from rsopt.engines.base import RunOptions
from rsopt.engines.builtin import simulate
from rsopt.experiment.runner import run

#: Columns of the decision log that hold wall-clock times.
TIMING = ("wall_s", "build_s", "solve_s")

#: (instance, fleet size or None for the instance's, rate per minute or None, end time in s).
SETTINGS = [
    ("nyc-10x10", None, None, 1800.0), ("aa-downtown", None, None, 1800.0), ("grid-11", None, None, 1800.0),
    ("nyc-midtown", 100, 10.0, 600.0), ("nyc-midtown-1000", 300, 25.0, 150.0), ("nyc-10x10", None, 16.0, 900.0),
]

#: The same for ``--engine sumo``: small settings, SUMO's step costs more than a built-in event.
SUMO_SETTINGS = [("nyc-10x10", None, None, 600.0), ("grid-11", None, None, 600.0), ("aa-downtown", None, None, 600.0)]


def _sha(text: str) -> str:
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default=None, help="comma-separated (default rhc,rhc-paper,gh; with --engine "
                    "sumo gh,rhc,nearest,sumo-greedyClosest)")
    ap.add_argument("--engine", choices=("builtin", "sumo"), default="builtin")
    ap.add_argument("--out", type=Path, required=True, help="write the hashes here (JSON)")
    ap.add_argument("--compare", type=Path, help="hashes of another commit: report every run that differs")
    args = ap.parse_args()
    sumo = args.engine == "sumo"
    methods = args.methods or ("gh,rhc,nearest,sumo-greedyClosest" if sumo else "rhc,rhc-paper,gh")
    out: dict[str, list[str]] = {}
    for name, vehicles, rate, end in SUMO_SETTINGS if sumo else SETTINGS:
        inst = instances.get(name)
        for method in methods.split(","):
            t0 = time.perf_counter()
            if sumo:
                res = run(inst, method, seed=1, objective=Objective(),
                          opts=RunOptions(engine="sumo", vehicles=vehicles, rate_per_min=rate, end_time_s=end,
                                          warmup_s=0.0))
            else:
                res = simulate(inst.network, inst.make_fleet(1, vehicles=vehicles),
                               inst.make_requests(1, rate_per_min=rate, until_s=end + 600.0), make_policy(method),
                               Objective(), stop=StopRule(end_time=end, warmup=0.0), seed=1)
            keep = [c for c in res.decisions.columns if c not in TIMING]
            key = f"{args.engine + ':' if sumo else ''}{name}:{vehicles}:{rate}:{end:g}:{method}"
            out[key] = [_sha(passenger_table(res).to_csv(index=False)), _sha(res.decisions[keep].to_csv(index=False))]
            if sumo:
                out[key].append(_sha(res.events.to_csv(index=False)))
            print(key, *out[key], f"{time.perf_counter() - t0:.1f}s", len(res.decisions), flush=True)
    args.out.write_text(json.dumps(out, indent=1))
    if args.compare is None:
        return 0
    other = json.loads(args.compare.read_text())
    differ = [k for k in out if other.get(k) != out[k]]
    print(f"compared {len(out)} runs with {args.compare}: {len(differ)} differ" + "".join(f"\n  {k}" for k in differ))
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
