"""The tails of each method's cohort in record folders: waits and rides pooled over the seeds.

Not a test. For every folder and variant: the cohort passengers of all seeds together (``measured`` in
``passengers.csv``, the same passengers for every method of a seed), how many were not delivered by the
drain limit, and the median, 95th percentile and maximum of their waits and rides, in minutes (an
undelivered passenger's wait or ride counts up to the end of its run, so its tail is a lower bound).

Usage::

    python benchmarks/real_times_tails.py docs/records/confirm-real-free docs/records/confirm-real-calibrated \\
        docs/records/confirm-real-sumo > benchmarks/results/real_times_tails.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd


def tails(folder: Path) -> list[str]:
    path = folder / "passengers.csv"
    p = pd.read_csv(path if path.is_file() else folder / "passengers.csv.gz")
    m = p[p["measured"].astype(bool)]
    rows = []
    for variant, g in m.groupby("variant", sort=False):
        end = g["dropoff_s"].isna()
        wait = g["wait_s"].to_numpy(dtype=float) / 60.0
        ride = g["travel_s"].to_numpy(dtype=float) / 60.0
        q = [np.nanpercentile(x, (50, 95)).tolist() + [np.nanmax(x)] for x in (wait, ride)]
        rows.append(f"| {folder.name} | `{variant}` | {len(g)} | {int(end.sum())} | "
                    f"{q[0][0]:.1f} / {q[0][1]:.1f} / {q[0][2]:.1f} | {q[1][0]:.1f} / {q[1][1]:.1f} / {q[1][2]:.1f} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    a = ap.parse_args(argv)
    print("| record | method | cohort passengers | not delivered | wait p50 / p95 / max (min) | "
          "ride p50 / p95 / max (min) |")
    print("|---|---|---|---|---|---|")
    for f in a.folders:
        for line in tails(f):
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
