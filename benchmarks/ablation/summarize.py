"""Summarize an ablation sweep: per variant and instance, the paired ratio WS / WS(gh).

Usage: python benchmarks/ablation/summarize.py RUNS_DIR [--baseline gh]
Prints a markdown table: geometric mean per instance, their mean, and the mean ratio with its 95%
interval per instance; variants sorted by the mean of the geometric means (the rule of docs/ablation.md).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pandas as pd

from rsopt.experiment.report import paired_ratios, ratio_summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs_dir")
    ap.add_argument("--baseline", default="gh")
    args = ap.parse_args()
    runs = pd.read_csv(Path(args.runs_dir) / "runs.csv")
    bad = runs[runs["status"] != "ok"]
    rs = ratio_summary(paired_ratios(runs, args.baseline))
    rs["instance"] = rs["setting"].str.split(",").str[0]
    insts = list(dict.fromkeys(rs["instance"]))
    rows = []
    for var, g in rs.groupby("variant", sort=False):
        by = g.set_index("instance")
        gm = [float(by.loc[i, "ratio_geomean"]) if i in by.index else math.nan for i in insts]
        cells = []
        for i in insts:
            if i in by.index:
                r = by.loc[i]
                cells.append(f"{r.ratio_geomean:.3f} ({r.ratio_mean:.3f} [{r.ci_low:.3f}, {r.ci_high:.3f}])")
            else:
                cells.append("–")
        unfinished = int((bad["variant"] == var).sum())
        rows.append((sum(gm) / len(gm), var, cells, unfinished))
    rows.sort()
    print("| variant | " + " | ".join(insts) + " | mean of geometric means | runs not finished |")
    print("|---|" + "---|" * (len(insts) + 2))
    for mean, var, cells, unfinished in rows:
        print(f"| `{var}` | " + " | ".join(cells) + f" | {mean:.3f} | {unfinished} |")
    print(f"\n{len(runs)} runs, {len(bad)} not finished; cells: geometric mean (mean [95% interval]) of the "
          f"per-seed ratio to `{args.baseline}`.")


if __name__ == "__main__":
    main()
