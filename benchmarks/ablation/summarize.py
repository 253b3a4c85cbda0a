"""Summarize an ablation sweep: per variant and instance, the paired ratio of WS to a reference.

Usage: python benchmarks/ablation/summarize.py SWEEP_DIR [--baseline gh] [--metric COLUMN]
Reads the sweep's records (as ``rsopt report`` does) and prints a markdown table: per instance the
geometric mean of the per-seed ratios with its 95% interval on the log scale adjusted for the m
comparisons of the table (Bonferroni, ``rsopt.experiment.stats``), the mean of the geometric means, and
the runs that did not finish; variants sorted by the mean of the geometric means (the selection rule of
docs/ablation.md). The metric is the one the sweep's report compares on unless ``--metric`` is given.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from rsopt.experiment.quote import Folder
from rsopt.experiment.report import report_stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("sweep_dir")
    ap.add_argument("--baseline", default="gh")
    ap.add_argument("--metric")
    args = ap.parse_args()
    folder = Folder.load(Path(args.sweep_dir))
    runs, metric = folder.runs, args.metric or folder.metric
    bad = runs[runs["status"] != "ok"]
    rs = report_stats(runs, args.baseline, metric=metric)
    rs["instance"] = rs["setting"].str.split(",").str[0]
    insts = list(dict.fromkeys(rs["instance"]))
    m = int(rs["m"].iloc[0]) if len(rs) else 0
    rows = []
    for var, g in rs.groupby("variant", sort=False):
        by = g.set_index("instance")
        gm = [float(by.loc[i, "geomean"]) if i in by.index else math.nan for i in insts]
        cells = [f"{by.loc[i, 'geomean']:.3f} [{by.loc[i, 'adj_low']:.3f}, {by.loc[i, 'adj_high']:.3f}]"
                 if i in by.index else "–" for i in insts]
        rows.append((sum(gm) / len(gm), str(var), cells, int((bad["variant"] == var).sum())))
    rows.sort()
    print("| variant | " + " | ".join(insts) + " | mean of geometric means | runs not finished |")
    print("|---|" + "---|" * (len(insts) + 2))
    for mean, var, cells, unfinished in rows:
        print(f"| `{var}` | " + " | ".join(cells) + f" | {mean:.3f} | {unfinished} |")
    print(f"\n{len(runs)} runs, {len(bad)} not finished; cells: geometric mean [interval adjusted for the m = {m} "
          f"comparisons of the table, log scale] of the per-seed ratio of {metric} to `{args.baseline}`.")


if __name__ == "__main__":
    main()
