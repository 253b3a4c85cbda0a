"""Methods under both engines on one instance: W, Y, and Y against free-flow and simulated solo rides.

Usage: ``python benchmarks/sumo_compare.py --instance nyc-10x10 --methods rhc,gh,sumo-greedyClosest
--seeds 1-3``. Prints one markdown row per method and engine, means over the seeds, with the column
``rsopt compare`` does not have: each ride against a simulated solo ride in SUMO. SUMO's own
dispatchers run only under the sumo engine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rsopt import instances
from rsopt.core.metrics import passenger_table, summarize
from rsopt.core.model import Objective
from rsopt.engines.base import RunOptions, demand_until
from rsopt.engines.sumo.solo import solo_ride_times
from rsopt.experiment.runner import run, source_commit


def seeds_of(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--instance", default="nyc-10x10")
    ap.add_argument("--methods", default="rhc,gh,sumo-greedyClosest,sumo-greedyShared")
    ap.add_argument("--seeds", default="1-3")
    args = ap.parse_args()
    inst = instances.get(args.instance)
    rows: dict[tuple[str, str], list[dict[str, float]]] = {}
    solo: dict[int, np.ndarray] = {}
    for seed in seeds_of(args.seeds):
        req = inst.make_requests(seed, until_s=demand_until(inst, RunOptions()))
        solo[seed] = solo_ride_times(inst.network, inst.sumo_net, req, inst.speed_mps, seed=seed)
        for method in args.methods.split(","):
            for engine in ("builtin", "sumo"):
                if method.startswith("sumo-") and engine == "builtin":
                    continue
                w0 = time.perf_counter()
                r = run(inst, method, seed=seed, objective=Objective(), opts=RunOptions(engine=engine))
                wall = time.perf_counter() - w0
                p = passenger_table(r)
                s = summarize(r, p)
                m = p[p["measured"]]
                solo_m = solo[seed][m["passenger"].to_numpy()]
                rows.setdefault((method, engine), []).append({
                    "W": s["W_min"]["mean"] or np.nan, "Y": s["Y_min"]["mean"] or np.nan, "WS": s["WS"] or np.nan,
                    "Y_direct": float((m["travel_s"] / m["direct_s"]).mean()),
                    "Y_solo": float(np.nanmean(m["travel_s"].to_numpy() / solo_m)),
                    "sim_h": r.end_time / 3600, "wall": wall, "delivered": s["delivered"],
                })
                print(f"seed {seed} {method} {engine}: {s['end_reason']}, W {s['W_min']['mean']}, "
                      f"Y {s['Y_min']['mean']}, {wall:.1f} s", flush=True)
    print("\n| method | engine | W (min) | Y (min) | WS | Y / free-flow direct | Y / solo ride in SUMO | "
          "simulated h | wall s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (method, engine), rs in rows.items():
        def mean(k: str, rs: list[dict[str, float]] = rs) -> float:
            return float(np.mean([x[k] for x in rs]))
        print(f"| {method} | {engine} | {mean('W'):.2f} | {mean('Y'):.2f} | {mean('WS'):.4f} | "
              f"{mean('Y_direct'):.2f} | {mean('Y_solo'):.2f} | {mean('sim_h'):.2f} | {mean('wall'):.1f} |")
    ratio = [float(np.nanmedian(solo[s] / (np.array([inst.network.distance(o, d) for o, d in zip(
        r_.origin, r_.destination, strict=True)]) / inst.speed_mps))) for s in solo
        for r_ in [inst.make_requests(s, until_s=demand_until(inst, RunOptions()))]]
    print(f"\nmedian solo SUMO ride / free-flow direct time, per seed: {', '.join(f'{x:.2f}' for x in ratio)}")
    print(f"seeds {args.seeds}, each instance's default stop rule (first-k); commit {source_commit()}")


if __name__ == "__main__":
    main()
