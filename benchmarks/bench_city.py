"""City-scale speed: rhc, gh and rtv on ``nyc-midtown-1000`` with service limits, per simulated hour.

Not a test. Every case runs in a fresh subprocess (so its peak resident memory is its own): the midtown
network with 500, 1,000 and 2,000 vehicles, demand 5,000 requests/hour per 1,000 vehicles (and the
2,000-vehicle fleet also at the 1,000-vehicle rate), with ``--max-wait 300 --max-delay 600`` by default.
A run simulates ``--warmup-s`` and then ``--sim-s`` seconds; what a line reports is measured over the
``--sim-s`` after the warm-up and scaled to one simulated hour (``wall_per_sim_h_s``,
``cpu_per_sim_h_s``, ``decisions_per_h``), and the line records both durations. ``speedup_vs_real`` is
3,600 s over the wall time per simulated hour. CPU time is given next to wall time because a shared
machine stretches the wall time of a single-threaded run.

``--before REV`` runs every case a second time on the code of git revision ``REV`` (exported with
``git archive`` into a temporary directory that is put first on ``PYTHONPATH``), in the same invocation,
so the file holds the ratios of one run; the two runs must give the same passenger table (``same``).

Usage::

    python benchmarks/bench_city.py --sim-s 600 --warmup-s 600 --jsonl benchmarks/results/city_speed.jsonl
    python benchmarks/bench_city.py --cases mid-1000 --methods rhc,gh,rtv --before HEAD --jsonl out.jsonl
    python benchmarks/bench_city.py --table benchmarks/results/city_speed.jsonl      # markdown, docs/benchmarks.md
    python benchmarks/bench_city.py --figure benchmarks/results/city_speed.jsonl --out docs/figures/city-speed.png

``--before`` exports a revision's files under their folder names: it measures revisions of the same
package layout as the current one (from a338a1a on, the folders install as ``rsopt.solvers`` and so on).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: name -> (vehicles, requests per minute), all on ``nyc-midtown-1000``.
CASES = {
    "mid-500": (500, 5000 / 60 * 0.5),
    "mid-1000": (1000, 5000 / 60),
    "mid-2000-83": (2000, 5000 / 60),
    "mid-2000": (2000, 5000 / 60 * 2),
}
INSTANCE = "nyc-midtown-1000"
ROOT = Path(__file__).resolve().parents[1]


def run_one(case: str, method: str, sim_s: float, warmup_s: float, seed: int, max_wait_s: float,
            max_delay_s: float) -> dict:
    """One run in this process; its line (without the commit and the code it ran)."""
    from rsopt import instances
    from rsopt.core.methods import make_policy
    from rsopt.core.metrics import passenger_table
    from rsopt.core.model import Objective, ServiceLimits
    from rsopt.core.records import StopRule
    from rsopt.engines.builtin import Simulator

    vehicles, rate = CASES[case]
    inst = instances.get(INSTANCE)
    end = warmup_s + sim_s
    fleet = inst.make_fleet(seed, vehicles=vehicles)
    requests = inst.make_requests(seed, rate_per_min=rate, until_s=end + 600.0)
    limits = ServiceLimits(max_wait_s, max_delay_s)
    mark: dict[str, float] = {}

    def monitor(t: float, _delivered: int) -> None:  # the clocks when the warm-up ends
        if t >= warmup_s and "wall" not in mark:
            mark["wall"], mark["cpu"] = time.perf_counter(), time.process_time()

    w0, c0 = time.perf_counter(), time.process_time()
    res = Simulator(inst.network, fleet, requests, make_policy(method), Objective(),
                    stop=StopRule(end_time=end, warmup=warmup_s), seed=seed, limits=limits, monitor=monitor).run()
    w1, c1 = time.perf_counter(), time.process_time()
    wall, cpu = w1 - mark.get("wall", w0), c1 - mark.get("cpu", c0)
    dec = res.decisions
    after = dec[dec["time"] >= warmup_s] if len(dec) else dec
    ms = np.asarray(after["wall_s"], dtype=np.float64) * 1e3 if len(after) else np.zeros(1)
    table = passenger_table(res).to_csv(index=False)
    return {
        "case": case, "instance": INSTANCE, "vehicles": vehicles, "rate_per_min": rate, "method": method,
        **limits.as_dict(), "sim_s": sim_s, "warmup_s": warmup_s, "seed": seed,
        "scaled": f"measured over {sim_s:g} s after a {warmup_s:g} s warm-up, scaled to one simulated hour",
        "decisions": len(after), "decisions_per_h": len(after) * 3600.0 / sim_s,
        "p50_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)), "max_ms": float(ms.max()),
        "wall_s": wall, "wall_per_sim_h_s": wall * 3600.0 / sim_s, "cpu_per_sim_h_s": cpu * 3600.0 / sim_s,
        "speedup_vs_real": sim_s / wall if wall > 0 else math.inf,
        "total_wall_s": w1 - w0,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "passengers_sha1": hashlib.sha1(table.encode()).hexdigest(),
    }


def _export(rev: str, into: Path) -> str:
    """The tree of git revision ``rev`` under ``into``; returns the full commit id."""
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", rev], check=True, capture_output=True,
                            text=True).stdout.strip()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return commit


def _rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


#: What each method must reach, as times faster than real time (x), per case: the city-scale targets.
TARGETS = {("mid-1000", "rhc"): 10.0, ("mid-1000", "rtv"): 20.0, ("mid-1000", "gh"): 50.0,
           ("mid-2000", "rhc"): 5.0, ("mid-2000", "rtv"): 5.0, ("mid-2000", "gh"): 5.0}


def table(rows: list[dict]) -> str:
    """Markdown: one line per case and method, the current code against the revision measured before it."""
    before = {(r["case"], r["method"]): r for r in rows if r.get("code") == "before"}
    lines = ["| vehicles | requests/min | method | wall s per simulated hour | x real time | target | CPU s per "
             "simulated hour | before: wall, CPU | decisions per hour | p50 / p95 ms | peak MB |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r.get("code") != "current":
            continue
        b = before.get((r["case"], r["method"]))
        target = TARGETS.get((r["case"], r["method"]))
        x = r["speedup_vs_real"]
        verdict = "–" if target is None else f"{target:g}x: {'met' if x >= target else 'not met'}"
        old = "–" if b is None else f"{b['wall_per_sim_h_s']:,.0f}, {b['cpu_per_sim_h_s']:,.0f}"
        lines.append(f"| {r['vehicles']:,} | {r['rate_per_min']:.1f} | `{r['method']}` | "
                     f"{r['wall_per_sim_h_s']:,.0f} | {x:.1f} | {verdict} | {r['cpu_per_sim_h_s']:,.0f} | {old} | "
                     f"{r['decisions_per_h']:,.0f} | "
                     f"{r['p50_ms']:.1f} / {r['p95_ms']:.1f} | {r['peak_rss_mb']:,.0f} |")
    return "\n".join(lines)


def figure(rows: list[dict], out: Path) -> None:
    """Wall and CPU seconds per simulated hour against the fleet (demand scaled with it), one line per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for ax, key, title in ((axes[0], "wall_per_sim_h_s", "wall time"), (axes[1], "cpu_per_sim_h_s", "CPU time")):
        for code, style in (("current", "-o"), ("before", ":x")):
            for k, method in enumerate(sorted({r["method"] for r in rows})):
                pts = sorted((r["vehicles"], r[key]) for r in rows if r.get("code") == code and r["method"] == method
                             and not r["case"].endswith("-83"))
                if pts:
                    ax.plot(*zip(*pts, strict=True), style, color=f"C{k}", label=f"{method} ({code})")
        ax.axhline(3600.0, color="grey", lw=0.8)
        ax.axhline(360.0, color="grey", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("vehicles (5,000 requests/h per 1,000)")
        ax.set_title(title)
    axes[0].set_ylabel("seconds per simulated hour")
    axes[1].legend(fontsize=7, loc="lower right")
    fig.suptitle("nyc-midtown-1000 with limits 300 s / 600 s (grey: real time; dashed: 10x)", fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=600.0, help="simulated seconds measured, after the warm-up")
    ap.add_argument("--warmup-s", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of: {', '.join(CASES)}")
    ap.add_argument("--methods", default="rhc,gh,rtv")
    ap.add_argument("--max-wait", type=float, default=300.0, metavar="SECONDS", help="inf: no limit")
    ap.add_argument("--max-delay", type=float, default=600.0, metavar="SECONDS", help="inf: no limit")
    ap.add_argument("--before", metavar="REV", help="also run every case on the code of this git revision")
    ap.add_argument("--jsonl", type=Path, help="append one JSON line per run here")
    ap.add_argument("--table", type=Path, metavar="JSONL", help="print a results file's markdown table")
    ap.add_argument("--figure", type=Path, metavar="JSONL", help="draw wall and CPU time against vehicles (--out)")
    ap.add_argument("--out", type=Path, help="the figure's file (with --figure)")
    ap.add_argument("--one", nargs=2, metavar=("CASE", "METHOD"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.table is not None:
        print(table(_rows(a.table)))
        return 0
    if a.figure is not None:
        if a.out is None:
            ap.error("--figure needs --out FILE")
        figure(_rows(a.figure), a.out)
        return 0
    if a.one is not None:
        print(json.dumps(run_one(a.one[0], a.one[1], a.sim_s, a.warmup_s, a.seed, a.max_wait, a.max_delay)))
        return 0
    from rsopt.experiment.runner import source_commit

    for case in a.cases.split(","):
        if case not in CASES:
            ap.error(f"unknown case {case!r}")
    with tempfile.TemporaryDirectory() as tmp:
        codes: list[tuple[str, str, dict[str, str]]] = [("current", source_commit(), dict(os.environ))]
        if a.before is not None:
            old = _export(a.before, Path(tmp))
            env = dict(os.environ, PYTHONPATH=os.pathsep.join([tmp, os.environ.get("PYTHONPATH", "")]))
            codes.append(("before", old, env))
        for case in a.cases.split(","):
            for method in a.methods.split(","):
                rows = []
                for code, commit, env in codes:
                    cmd = [sys.executable, __file__, "--one", case, method, "--sim-s", str(a.sim_s),
                           "--warmup-s", str(a.warmup_s), "--seed", str(a.seed), "--max-wait", str(a.max_wait),
                           "--max-delay", str(a.max_delay)]
                    done = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
                    row = json.loads(done.stdout.strip().splitlines()[-1]) | {"code": code, "commit": commit}
                    rows.append(row)
                    print(f"{case} {method} [{code}]: {row['decisions_per_h']:.0f} decisions/h, "
                          f"p50 {row['p50_ms']:.1f} ms, p95 {row['p95_ms']:.1f} ms, max {row['max_ms']:.0f} ms, wall "
                          f"{row['wall_per_sim_h_s']:.0f} s / sim h ({row['speedup_vs_real']:.1f}x real time), "
                          f"cpu {row['cpu_per_sim_h_s']:.0f} s / sim h, peak {row['peak_rss_mb']:.0f} MB",
                          file=sys.stderr)
                if len(rows) == 2:
                    now, old_row = rows
                    same = now["passengers_sha1"] == old_row["passengers_sha1"]
                    for r in rows:
                        r["same"] = same
                    now["wall_ratio_before"] = old_row["wall_per_sim_h_s"] / now["wall_per_sim_h_s"]
                    now["cpu_ratio_before"] = old_row["cpu_per_sim_h_s"] / now["cpu_per_sim_h_s"]
                    print(f"  before / current: wall {now['wall_ratio_before']:.2f}x, cpu "
                          f"{now['cpu_ratio_before']:.2f}x, same passengers: {same}", file=sys.stderr)
                if a.jsonl is not None:
                    with a.jsonl.open("a") as fh:
                        for r in rows:
                            fh.write(json.dumps(r) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
