"""`rsopt reproduce`: the paper's grid, its numbers, and the verdicts on its claims."""

from __future__ import annotations

import json
from dataclasses import replace

import pandas as pd
import pytest

from rsopt.core.instances import get_instance
from rsopt.engines.base import stop_rule
from rsopt.experiment.reproduce import (
    FLEETS,
    OMEGAS,
    PAPER,
    SWEEPS,
    VERSUS,
    PaperPreface,
    _setting_key,
    claims,
    cohort_settings,
    paper_report,
    plan,
    settings,
)
from rsopt.experiment.sweep import preface_from_json
from tests.support.paths import ROOT
from tests.support.sweeps import fake_runs


@pytest.mark.parametrize("row", PAPER, ids=lambda r: f"{r.table}-{r.setting}-{r.method}-{r.omega}")
def test_paper_rows_satisfy_ws(row) -> None:  # type: ignore[no-untyped-def]
    """Every paper row satisfies WS = (ωW + (1-ω)Y)/47 to within 0.0005."""
    assert abs((row.omega * row.W + (1 - row.omega) * row.Y) / 47 - row.WS) <= 0.0005


@pytest.mark.parametrize("quick", [True, False])
def test_plan_covers_every_table(quick: bool) -> None:
    """The grid has every setting the tables and claims need, each run once."""
    exp = plan(quick)
    specs = exp.specs()
    assert len({s.key for s in specs}) == len(specs)
    st = settings(quick)
    have = {(s.setting, s.variant.label) for s in specs}
    for name in SWEEPS.values():
        for w in OMEGAS:
            assert (_setting_key(st[name], w), "rhc") in have
    for name in VERSUS.values():
        for m in ("rhc", "rhc-paper", "gh", "gh-paper"):
            assert (_setting_key(st[name], 0.5), m) in have
    for pair in FLEETS.values():
        for name in pair:
            assert (_setting_key(st[name], 0.5), "rhc") in have
    assert {s.seed for s in specs} == ({1} if quick else {1, 2, 3})
    if quick:
        assert len(specs) <= 30


def test_the_full_grid_runs_every_setting_again_on_a_cohort() -> None:
    """Beside the paper's first-K runs (the same runs as without it), every one of them runs again on a
    cohort, with the same K sizing its window, the RHC-versus-GH settings first; the quick grid and
    --no-cohort run none."""
    first = plan(False, cohort=False).specs()
    full = plan(False).specs()
    assert [s.key for s in full[:len(first)]] == [s.key for s in first]
    extra = full[len(first):]
    assert {s.options.measure for s in first} == {"first-k"} and {s.options.measure for s in extra} == {"cohort"}
    st, co = settings(False), cohort_settings(settings(False))
    assert co.keys() == st.keys()
    for name in st:
        assert co[name].options == replace(st[name].options, measure="cohort")
    twin = {(s.instance, s.variant.label, s.seed, s.omega, replace(s.options, measure="cohort")) for s in first}
    assert [(s.instance, s.variant.label, s.seed, s.omega, s.options) for s in extra] == sorted(
        [(s.instance, s.variant.label, s.seed, s.omega, s.options) for s in extra],
        key=lambda t: t[3] != 0.5 or t[4] not in {co[n].options for n in VERSUS.values()})
    assert {(s.instance, s.variant.label, s.seed, s.omega, s.options) for s in extra} == twin
    assert len(extra) == len(first)
    versus = {_setting_key(co[name], 0.5) for name in VERSUS.values()}
    n_versus = len(VERSUS) * 5 * 3
    assert all(s.setting in versus for s in extra[:n_versus]) and not any(s.setting in versus
                                                                           for s in extra[n_versus:])
    windows = {name: stop_rule(get_instance(c.instance), c.options) for name, c in co.items()}
    assert {name: (w.warmup, w.window) for name, w in windows.items()} == {
        "AA-7": (1200.0, 600.0), "AA-4": (1200.0, 600.0), "NYC-8": (1200.0, 187.5), "NYC-28": (1200.0, 600.0),
        "NYC-38": (1200.0, 600.0), "NYC-38-1000": (0.0, 3888.0)}
    committed = json.loads((ROOT / "docs" / "records" / "reproduce" / "sweep.json")
                           .read_text())["runs"]
    assert {r["key"] for r in committed} >= {s.key for s in first}  # the committed first-K runs are reused
    assert all(s.options.measure == "first-k" for s in plan(True).specs())


def _with_cohort(runs: pd.DataFrame, rhc_ws: float, gh_ws: float) -> pd.DataFrame:
    """``runs`` and the cohort runs of the RHC-versus-GH settings, with cohort WS ``rhc_ws`` and ``gh_ws``."""
    co = cohort_settings(settings(False))
    rows = [dict(setting=_setting_key(co[name], 0.5), variant=m, seed=seed, status="ok", weighted_sum=0.5,
                 cohort_weighted_sum=ws * (1 + 0.01 * seed), cohort_size=30.0, cohort_unserved=1.0,
                 cohort_wait_min=6.0, cohort_travel_min=7.0, occupancy=2.0, mean_travel_min=5.0, mean_wait_min=5.0)
            for name in VERSUS.values() for m, ws in (("rhc", rhc_ws), ("gh", gh_ws), ("gh-paper", 2 * gh_ws))
            for seed in (1, 2, 3)]
    return pd.concat([runs, pd.DataFrame(rows).assign(wall_s=1.0, decision_ms_median=1.0, decision_ms_p95=2.0)],
                     ignore_index=True)


def test_the_report_shows_the_cohort_beside_the_paper_rule() -> None:
    """The cohort runs get a table beside the first-K figures and the RHC-versus-GH claim again on the
    cohort's WS, in the same family; runs without them say so and change nothing else."""
    plain = paper_report(fake_runs(0.1, 0.2, True), quick=False)
    assert "No cohort runs in these runs" in plain
    runs = _with_cohort(fake_runs(0.1, 0.2, True), 0.19, 0.2)
    text = paper_report(runs, quick=False)
    table = text.split("### The RHC-versus-GH settings on a cohort")[1].split("## The paper's claims")[0]
    assert "| T5 | NYC 10x10, TLC pairs at 16/min, 8 vehicles, 50 measured | `rhc` | 5.00 |" in table
    assert "| 30.0 | 1.0 | 6.00 | 7.00 | 0.19" in table
    versus = text.split("**RHC's")[1].split("**Occupancy")[0]
    first, cohort = versus.split("The same claim on the cohort")
    assert "`rhc` / `gh` | 0.500" in first and "does not hold" not in first
    # on the cohort rhc is at 0.95 of gh (does not hold) and at 0.475 of gh-paper (holds, the claim's own side)
    rows = {line.split(" | ")[2]: line for line in cohort.splitlines() if line.startswith("| T5 |")}
    assert "| 0.950 [" in rows["`rhc` / `gh`"] and "| does not hold |" in rows["`rhc` / `gh`"]
    assert "| 0.475 [" in rows["`rhc` / `gh-paper`"] and "| holds |" in rows["`rhc` / `gh-paper`"]
    # one family: the first-K comparisons, the cohort settings' against gh, and the cohort claims' against gh-paper
    plain_m = int(plain.split("adjusted for the m = ")[1].split(" ")[0])
    assert f"adjusted for the m = {plain_m + 2 * len(VERSUS) + len(VERSUS)} comparisons" in text
    assert len(runs[runs["setting"].str.contains("measure cohort")]) == 3 * 3 * len(VERSUS)
    head = "### The RHC-versus-GH settings on a cohort"
    assert plain.split(head)[0] == text.split(head)[0]  # the paper's tables and T9: the first-K runs alone


def _with_sweep_cohort(runs: pd.DataFrame, occ_up: bool, more_vehicles_ws: float) -> pd.DataFrame:
    """``runs`` and the cohort runs of the ω-sweep (``rhc``) and fleet (``rhc``, ``rhc-paper``) settings: cohort
    Y rising with ω, occupancy rising or falling, and the larger fleet's cohort WS at ``more_vehicles_ws`` of
    the smaller's."""
    co = cohort_settings(settings(False))
    rows = []
    for seed in (1, 2, 3):  # a setting in both tables keeps its fleet row (the first of a key is kept)
        jitter = 1 + 0.01 * seed
        for few, many in FLEETS.values():
            for name, ws in ((few, 0.2), (many, 0.2 * more_vehicles_ws)):
                rows += [dict(setting=_setting_key(co[name], 0.5), variant=m, seed=seed,
                              cohort_weighted_sum=ws * jitter, cohort_travel_min=7.0, occupancy=2.0)
                         for m in ("rhc", "rhc-paper")]
        for name in SWEEPS.values():
            for k, w in enumerate(OMEGAS):
                rows.append(dict(setting=_setting_key(co[name], w), variant="rhc", seed=seed,
                                 cohort_travel_min=6.0 + k, occupancy=(1.0 + k if occ_up else 3.0 - k),
                                 cohort_weighted_sum=0.2 * jitter))
    new = pd.DataFrame(rows).assign(status="ok", weighted_sum=0.5, cohort_size=30.0, cohort_unserved=0.0,
                                    cohort_wait_min=6.0, mean_travel_min=5.0, mean_wait_min=5.0, wall_s=1.0,
                                    decision_ms_median=1.0, decision_ms_p95=2.0)
    return pd.concat([new, runs], ignore_index=True).drop_duplicates(["setting", "variant", "seed"])


def test_the_report_shows_the_sweeps_and_fleets_on_a_cohort() -> None:
    """With the cohort runs of the ω sweeps and fleets, the report gets their table beside the first-K
    figures and every claim of those tables decided again on the cohort, in the same family; without them
    the report is the one of the RHC-versus-GH cohort alone."""
    versus_only = _with_cohort(fake_runs(0.1, 0.2, True), 0.19, 0.2)
    before = paper_report(versus_only, quick=False)
    assert "### The ω sweeps and the fleets on a cohort" not in before
    assert before.count("The same claim on the cohort") == 1
    runs = _with_sweep_cohort(versus_only, occ_up=False, more_vehicles_ws=0.5)
    text = paper_report(runs, quick=False)
    table = text.split("### The ω sweeps and the fleets on a cohort")[1].split("## The paper's claims")[0]
    assert ("| T4 | NYC 10x10, TLC pairs at 16/min, 8 vehicles, 50 measured | `rhc` | 0.95 | 5.00 | 7.00 | 3.00 | "
            "0.102 | 30.0 | 0.0 | 6.00 | 8.00 | 1.00 | 0.204 |") in table  # first-K W, Y, occ, WS; the cohort's
    assert "| T3 | Ann Arbor, 4 vehicles, 30 measured | `rhc-paper` | 0.5 | – | – | – | – | 30.0 |" in table
    assert "| T8 | NYC midtown, TLC pairs at 16/min, 38 vehicles, 160 measured | `rhc` | 0.5 |" in table
    occ = text.split("**Occupancy")[1].split("**Y rises")[0]
    first, cohort = occ.split("The same claim on the cohort")
    assert "does not hold" not in first and "the cohort runs' occupancy" in cohort
    assert sum("| does not hold |" in line for line in cohort.splitlines()) == len(SWEEPS)
    y = text.split("**Y rises")[1].split("**More vehicles")[0].split("The same claim on the cohort")[1]
    assert "the cohort's Y" in y and sum("| holds |" in line for line in y.splitlines()) == len(SWEEPS)
    fleets = text.split("**More vehicles")[1].split("The same claim on the cohort")[1]
    assert sum("| 0.500 [" in line and "| holds |" in line for line in fleets.splitlines()) == 2 * len(FLEETS)
    assert sum("`rhc-paper`" in line for line in fleets.splitlines()) == len(FLEETS)
    # one family: the report before, 2 steps of 2 rising columns per sweep, a ratio per fleet and RHC, and
    # rhc-paper's cohort runs in the two fleet settings that are RHC-versus-GH ones (T2's, T7's) against both GH
    m_before = int(before.split("adjusted for the m = ")[1].split(" ")[0])
    assert f"adjusted for the m = {m_before + 2 * 2 * len(SWEEPS) + 2 * len(FLEETS) + 2 * 2} comparisons" in text
    head = "### The RHC-versus-GH settings on a cohort"
    assert text.split(head)[0] == before.split(head)[0]  # the paper's tables and T9: the first-K runs alone


def test_the_sweeps_on_a_cohort_show_without_the_versus_cohort() -> None:
    """Cohort runs of the ω sweeps and fleets alone still get their table (the RHC-versus-GH one says it has none)."""
    co = cohort_settings(settings(False))
    runs = _with_sweep_cohort(fake_runs(0.1, 0.2, True), occ_up=True, more_vehicles_ws=0.5)
    text = paper_report(runs[~runs["setting"].isin({_setting_key(co[n], 0.5) for n in VERSUS.values()})], quick=False)
    assert "No cohort runs in these runs" not in text
    assert "None of these settings was run on a cohort here." in text
    assert "### The ω sweeps and the fleets on a cohort" in text


def test_claims_verdicts() -> None:
    """RHC at half of GH holds the 1.8-2.5x claim; RHC at 0.9 of GH does not; monotone sweeps hold."""
    text = "\n".join(claims(fake_runs(0.1, 0.2, True), settings(False)))
    versus = text.split("**RHC's")[1].split("**Occupancy")[0]
    assert "`rhc` / `gh` | 0.500" in versus and "does not hold" not in versus and "inconclusive" not in versus
    text = "\n".join(claims(fake_runs(0.18, 0.2, False), settings(False)))
    assert "0.900" in text and "does not hold" in text.split("**RHC's")[1].split("**Occupancy")[0]
    occ = text.split("**Occupancy")[1].split("**Y rises")[0]
    assert "does not hold" in occ
    fleets = text.split("**More vehicles")[1]
    assert "| holds |" in fleets and "does not hold" not in fleets


def test_paper_report_has_both_columns() -> None:
    """The report lists the paper's numbers beside ours for every row we ran."""
    text = paper_report(fake_runs(0.1, 0.2, True), quick=False)
    row = "| T2 | Ann Arbor, Poisson 3/min, 7 vehicles, 30 measured | GH | 0.5 | 9.6 | 9.7 | – | 0.205 | `gh` |"
    assert row in text
    assert "## The paper's claims, checked" in text


def test_the_grid_in_sumo_is_the_same_grid_in_another_engine() -> None:
    """`--engine sumo` runs the same runs (methods, seeds, settings) with SUMO moving the vehicles, and its
    preface names the engine in sweep.json, so that `rsopt report` decides the claims on the SUMO settings."""
    builtin, sumo = plan(True).specs(), plan(True, engine="sumo", travel_times="online").specs()
    assert [(s.instance, s.variant.label, s.seed, s.omega) for s in builtin] == [
        (s.instance, s.variant.label, s.seed, s.omega) for s in sumo]
    assert {s.options.engine for s in sumo} == {"sumo"} and {s.options.travel_times for s in sumo} == {"online"}
    assert all("engine sumo" in s.setting and "travel-times online" in s.setting for s in sumo)
    preface = PaperPreface(True, engine="sumo", travel_times="online")
    assert preface_from_json(preface.to_json()) == preface
    assert PaperPreface(True).to_json() == {"kind": "reproduce", "quick": True, "metric": "weighted_sum"}


def test_the_sumo_quick_grid_time_the_docs_give_is_the_benchmark_row() -> None:
    """docs/results-sumo.md's time of `rsopt reproduce --engine sumo --quick` is the committed measurement."""
    root = ROOT
    row = dict(line.split(" ", 1) for line in (root / "benchmarks" / "results" / "reproduce_sumo_quick.txt")
               .read_text().splitlines())
    elapsed = float(row["elapsed_wall_s"])
    assert elapsed <= float(row["target_s"])
    assert f"ran in {elapsed:.0f} s on the machine's 2 cores" in (root / "docs" / "results-sumo.md").read_text()


def test_no_cohort_reaches_the_plan(monkeypatch: pytest.MonkeyPatch) -> None:
    """`rsopt reproduce --no-cohort` plans the first-K grid alone; without it the cohort runs are planned."""
    import rsopt.experiment.reproduce as reproduce
    from rsopt.cli import build_parser

    seen: list[bool] = []

    def fake_plan(*args: object, cohort: bool = True, **kw: object) -> object:
        seen.append(cohort)
        raise RuntimeError("planned")

    monkeypatch.setattr(reproduce, "plan", fake_plan)
    for argv in (["reproduce", "--no-cohort"], ["reproduce"]):
        args = build_parser().parse_args(argv)
        with pytest.raises(RuntimeError, match="planned"):
            args.func(args)
    assert seen == [False, True]
