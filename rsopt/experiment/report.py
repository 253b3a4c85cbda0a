"""The statistics and the report of a sweep: per-method tables, paired ratios with intervals, figures.

Seeds are paired: the same seed gives every method the same requests and the same fleet, so a
method is compared with the reference by the ratio of their weighted sums *on the same seed*, and
those per-seed ratios are summarized by their mean with a Student-t 95% interval (and their
geometric mean, which is symmetric in which method is the reference). Only seeds on which both runs
finished (``status == "ok"``) enter a ratio.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from rsopt.experiment.files import atomic_path


def t_interval(x: Sequence[float] | np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """Mean of ``x`` and its two-sided Student-t interval (``nan`` bounds for fewer than two values)."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    if len(a) == 0:
        return math.nan, math.nan, math.nan
    m = float(a.mean())
    if len(a) < 2:
        return m, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + level / 2, len(a) - 1) * a.std(ddof=1) / math.sqrt(len(a)))
    return m, m - half, m + half


def paired_ratios(runs: pd.DataFrame, baseline: str, metric: str = "weighted_sum") -> pd.DataFrame:
    """Per setting, variant and seed: ``metric`` of the variant over the baseline's on the same seed."""
    ok = runs[(runs["status"] == "ok") & runs[metric].notna()]
    base = ok[ok["variant"] == baseline][["setting", "seed", metric]].rename(columns={metric: "base"})
    joined = ok.merge(base, on=["setting", "seed"], how="inner")
    joined = joined[joined["variant"] != baseline].copy()
    joined["ratio"] = joined[metric].astype(float) / joined["base"].astype(float)
    return joined[["setting", "variant", "seed", metric, "base", "ratio"]].reset_index(drop=True)


def ratio_summary(ratios: pd.DataFrame) -> pd.DataFrame:
    """Per setting and variant: seeds paired, mean ratio with its 95% interval, geometric mean, wins."""
    rows = []
    for (setting, var), g in ratios.groupby(["setting", "variant"], sort=False):
        r = g["ratio"].to_numpy(dtype=float)
        m, lo, hi = t_interval(r)
        pos = r[r > 0]
        gm = float(np.exp(np.log(pos).mean())) if len(pos) == len(r) and len(r) else math.nan
        rows.append({"setting": setting, "variant": var, "pairs": len(r), "ratio_mean": m, "ci_low": lo,
                     "ci_high": hi, "ratio_geomean": gm, "better_on": int((r < 1).sum())})
    return pd.DataFrame(rows, columns=["setting", "variant", "pairs", "ratio_mean", "ci_low", "ci_high",
                                       "ratio_geomean", "better_on"])


def method_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per setting and variant, over seeds: means (with the standard deviation of WS) of every metric."""
    rows = []
    for (setting, var), g in runs.groupby(["setting", "variant"], sort=False):
        ok = g[g["status"] == "ok"]

        def mean(col: str, ok: pd.DataFrame = ok) -> float:
            v = pd.to_numeric(ok[col], errors="coerce").dropna()
            return float(v.mean()) if len(v) else math.nan

        ws = pd.to_numeric(ok["weighted_sum"], errors="coerce").dropna()
        rows.append({
            "setting": setting, "variant": var, "runs": len(g), "ok": len(ok),
            "W_min": mean("mean_wait_min"), "Y_min": mean("mean_travel_min"),
            "WS": float(ws.mean()) if len(ws) else math.nan,
            "WS_sd": float(ws.std(ddof=1)) if len(ws) > 1 else math.nan,
            "detour": mean("mean_detour"), "occupancy": mean("occupancy"), "served": mean("served"),
            "waiting_at_end": mean("waiting_at_end"), "empty_km": mean("empty_km"), "decisions": mean("decisions"),
            "ms_median": mean("decision_ms_median"), "ms_p95": mean("decision_ms_p95"),
            "ms_max": float(pd.to_numeric(ok["decision_ms_max"], errors="coerce").max()) if len(ok) else math.nan,
            "wall_s": mean("wall_s"),
        })
    return pd.DataFrame(rows)


def _f(x: Any, nd: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{nd}f}"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "-", text).strip("-")[:80]


def setting_sections(runs: pd.DataFrame, baseline: str | None, fig_dir: str | None = "figures") -> dict[str, str]:
    """The markdown of every setting's comparison (method table, paired ratios, decision times)."""
    out: dict[str, str] = {}
    mt = method_table(runs)
    rs = ratio_summary(paired_ratios(runs, baseline)) if baseline else pd.DataFrame()
    for setting in dict.fromkeys(runs["setting"]):
        parts = []
        m = mt[mt["setting"] == setting]
        seeds = sorted(runs[runs["setting"] == setting]["seed"].unique())
        parts.append(f"Seeds {_seed_text(seeds)}; means over the runs that finished.\n")
        parts.append(_md_table(
            ["method", "ok/runs", "W (min)", "Y (min)", "WS", "WS sd", "detour", "occupancy", "served",
             "waiting at end", "empty km"],
            [[r.variant, f"{r.ok}/{r.runs}", _f(r.W_min, 2), _f(r.Y_min, 2), _f(r.WS, 4), _f(r.WS_sd, 4),
              _f(r.detour, 2), _f(r.occupancy, 2), _f(r.served, 1), _f(r.waiting_at_end, 1), _f(r.empty_km, 1)]
             for r in m.itertuples()]))
        if baseline:
            r_here = rs[rs["setting"] == setting] if len(rs) else rs
            if baseline not in set(runs[runs["setting"] == setting]["variant"]):
                parts.append(f"\nNo paired ratios: the reference method `{baseline}` is not in this comparison.")
            elif len(r_here):
                parts.append(f"\nPaired ratio of WS to `{baseline}` on the same seeds (below 1: better than "
                             f"`{baseline}`); mean with its 95% t-interval, geometric mean, seeds on which the "
                             "method was better.\n")
                parts.append(_md_table(
                    ["method", "pairs", "mean ratio", "95% interval", "geometric mean", "better on"],
                    [[r.variant, str(r.pairs), _f(r.ratio_mean), f"[{_f(r.ci_low)}, {_f(r.ci_high)}]",
                      _f(r.ratio_geomean), f"{r.better_on}/{r.pairs}"] for r in r_here.itertuples()]))
        parts.append("\nDecision wall time (ms; mean over runs of each run's median and p95, max over runs) and "
                     "run wall time (s):\n")
        parts.append(_md_table(
            ["method", "decisions", "median", "p95", "max", "run wall s"],
            [[r.variant, _f(r.decisions, 0), _f(r.ms_median, 2), _f(r.ms_p95, 2), _f(r.ms_max, 1), _f(r.wall_s, 1)]
             for r in m.itertuples()]))
        bad = runs[(runs["setting"] == setting) & (runs["status"] != "ok")]
        if len(bad):
            parts.append("\nRuns that did not finish:\n")
            parts += [f"- `{r.variant}` seed {r.seed}: {r.status}" for r in bad.itertuples()]
        if fig_dir is not None:
            s = slug(setting)
            parts.append(f"\n![waiting and travel times]({fig_dir}/{s}-times.png)")
            if baseline and len(rs) and len(rs[rs["setting"] == setting]):
                parts.append(f"![paired ratios]({fig_dir}/{s}-ratios.png)")
        out[str(setting)] = "\n".join(parts) + "\n"
    return out


def _seed_text(seeds: Sequence[int]) -> str:
    seeds = sorted(int(s) for s in seeds)
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def write_figures(out: Path, runs: pd.DataFrame, passengers: pd.DataFrame, baseline: str | None) -> list[Path]:
    """Per setting: histograms of measured waiting and travel times per method, and the paired ratios."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    written: list[Path] = []
    ratios = paired_ratios(runs, baseline) if baseline else pd.DataFrame()
    for setting in dict.fromkeys(runs["setting"]):
        s = slug(str(setting))
        if len(passengers):
            p = passengers[(passengers["setting"] == setting) & passengers["measured"].astype(bool)]
            groups = [(str(v), g) for v, g in p.groupby("variant", sort=False)]
            panels = (("wait_s", "waiting time (min)"), ("travel_s", "travel time (min)"))
            if len(groups) <= 6:  # histograms, like the paper's figures
                fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
                for ax, (col, name) in zip(axes, panels, strict=True):
                    vals = p[col].to_numpy(dtype=float) / 60 if len(p) else np.zeros(0)
                    top = float(np.nanpercentile(vals, 99)) if len(vals) else 1.0
                    bins = np.linspace(0, max(top, 1e-6), 30)
                    for var, g in groups:
                        ax.hist(g[col].to_numpy(dtype=float) / 60, bins=bins, histtype="step", density=True,
                                label=var, linewidth=1.4)
                    ax.set_xlabel(name)
                    ax.set_ylabel("density")
                axes[1].legend(fontsize=7)
            else:  # too many curves for one histogram: a box per method
                fig, axes = plt.subplots(1, 2, figsize=(11, 0.28 * len(groups) + 1.5), sharey=True)
                for ax, (col, name) in zip(axes, panels, strict=True):
                    ax.boxplot([g[col].to_numpy(dtype=float) / 60 for _, g in groups], vert=False,
                               showfliers=False, widths=0.6)
                    ax.set_xlabel(name)
                axes[0].set_yticks(range(1, len(groups) + 1))
                axes[0].set_yticklabels([v for v, _ in groups], fontsize=7)
                axes[0].invert_yaxis()
            fig.suptitle(str(setting), fontsize=9)
            written.append(_save(plt, fig, fig_dir / f"{s}-times.png"))
        r = ratios[ratios["setting"] == setting] if len(ratios) else ratios
        if len(r):
            variants = list(dict.fromkeys(r["variant"]))
            fig, ax = plt.subplots(figsize=(min(16.0, max(4.0, 0.6 * len(variants) + 2)), 4.2))
            for k, var in enumerate(variants):
                v = r[r["variant"] == var]["ratio"].to_numpy(dtype=float)
                jitter = np.linspace(-0.15, 0.15, len(v)) if len(v) > 1 else np.zeros(len(v))
                ax.plot(k + jitter, v, "o", alpha=0.6, markersize=4)
                m, lo, hi = t_interval(v)
                if math.isfinite(lo):
                    ax.errorbar([k + 0.3], [m], yerr=[[m - lo], [hi - m]], fmt="s", color="black", capsize=3)
                else:
                    ax.plot([k + 0.3], [m], "s", color="black")
            ax.axhline(1.0, color="grey", linestyle="--", linewidth=1)
            ax.set_xticks(range(len(variants)))
            ax.set_xticklabels(variants, rotation=35, ha="right", fontsize=7)
            ax.set_ylabel(f"WS / WS of {baseline} (same seed)")
            ax.set_title(str(setting), fontsize=9)
            written.append(_save(plt, fig, fig_dir / f"{s}-ratios.png"))
    return written


def _save(plt: Any, fig: Any, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:  # a killed sweep leaves no half-written figure
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def report_markdown(runs: pd.DataFrame, baseline: str | None, *, title: str, command: str,
                    versions: dict[str, str], figures: bool = True, preface: str = "") -> str:
    """The whole ``report.md`` of a comparison."""
    lines = [f"# {title or 'Comparison'}", "", f"Command: `{command}`", ""]
    n_ok = int((runs["status"] == "ok").sum())
    lines.append(f"{len(runs)} runs, {n_ok} finished. Every run can be repeated alone with the `rsopt run` "
                 "command recorded in its `runs/*.json`; wall-time columns aside, the numbers do not depend "
                 "on the number of workers or the scheduler.")
    lines.append("")
    vers = ", ".join(f"{k} {v}" for k, v in versions.items())
    lines.append(f"Versions: {vers}.")
    lines.append("")
    if preface:
        lines += [preface, "", "# Every setting in detail", ""]
    for setting, body in setting_sections(runs, baseline, "figures" if figures else None).items():
        lines += [f"## {setting}", "", body]
    return "\n".join(lines)
