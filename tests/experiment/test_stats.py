"""The statistics of a report: log-scale paired intervals, Bonferroni, the claim rule, `rsopt report`."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rsopt.cli import main
from rsopt.core.methods import parse_variant
from rsopt.engines.base import RunOptions
from rsopt.experiment.report import report_stats, setting_comparisons, versus_table
from rsopt.experiment.reproduce import BASELINE, PaperPreface, claim_comparisons, paper_report, settings
from rsopt.experiment.spec import RunSpec
from rsopt.experiment.stats import (
    FAILS,
    HOLDS,
    INCONCLUSIVE,
    Comparison,
    adjusted_level,
    all_hold,
    bonferroni,
    claim_verdict,
    log_t_interval,
    seeds_to_resolve,
    summarize,
    t_pvalue,
)
from rsopt.experiment.sweep import console_table, preface_from_json, spec_from_json, write_report
from tests.support.paths import ROOT
from tests.support.sweeps import fake_runs

EXAMPLE = ROOT / "docs" / "compare-example" / "runs.csv"
DOC = ROOT / "docs" / "compare.md"

#: Student-t quantiles with 3 degrees of freedom, from a printed table: 0.975 and 0.9875 (= 1 - 0.05 / (2 · 2)).
T975_3 = 3.182446305
T9875_3 = 4.176534846


def _full(runs: pd.DataFrame) -> pd.DataFrame:
    """``runs`` with every column a report's method table reads (1.0 where missing)."""
    for col in ("mean_wait_min", "mean_travel_min", "mean_detour", "occupancy", "served", "waiting_at_end",
                "empty_km", "decisions", "decision_ms_median", "decision_ms_p95", "decision_ms_max", "wall_s"):
        if col not in runs:
            runs[col] = 1.0
    return runs


def _runs(ws: dict[str, list[float]], setting: str = "s") -> pd.DataFrame:
    rows = [{"setting": setting, "variant": v, "seed": k + 1, "status": "ok", "weighted_sum": x}
            for v, xs in ws.items() for k, x in enumerate(xs)]
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------------------ the formulas
def test_log_interval_by_hand() -> None:
    """The geometric mean and interval are exp(mean ± t·sd/√n) of the log ratios (example `a` of docs/compare.md)."""
    r = [0.8, 0.8, 0.9, 0.7]
    logs = [math.log(x) for x in r]
    mean = sum(logs) / 4
    sd = math.sqrt(sum((x - mean) ** 2 for x in logs) / 3)
    g, lo, hi = log_t_interval(r)
    assert g == pytest.approx(math.exp(mean), rel=1e-12)
    assert lo == pytest.approx(math.exp(mean - T975_3 * sd / 2), rel=1e-9)
    assert hi == pytest.approx(math.exp(mean + T975_3 * sd / 2), rel=1e-9)
    _, alo, ahi = log_t_interval(r, adjusted_level(2))
    assert (alo, ahi) == pytest.approx((math.exp(mean - T9875_3 * sd / 2), math.exp(mean + T9875_3 * sd / 2)),
                                       rel=1e-9)
    assert math.isnan(log_t_interval([0.9])[1]) and math.isnan(log_t_interval([0.9, -1.0])[0])


def test_swapping_the_reference_inverts_everything() -> None:
    """Swapping the reference turns the geometric mean and both intervals into their reciprocals; p is the same."""
    runs = _runs({"gh": [0.2, 0.25, 0.16, 0.4], "a": [0.16, 0.2, 0.144, 0.28]})
    one = summarize(runs, [Comparison("s", "a", "s", "gh")]).iloc[0]
    other = summarize(runs, [Comparison("s", "gh", "s", "a")]).iloc[0]
    assert other["geomean"] == pytest.approx(1 / one["geomean"], rel=1e-12)
    assert other["ci_low"] == pytest.approx(1 / one["ci_high"], rel=1e-12)
    assert other["adj_high"] == pytest.approx(1 / one["adj_low"], rel=1e-12)
    assert other["p"] == pytest.approx(one["p"], rel=1e-12)
    assert (other["below"], other["above"]) == (one["above"], one["below"])


def test_pvalue_by_hand() -> None:
    """The p-value is the two-sided t-test of mean log ratio = 0; a constant ratio is certain unless it is 1."""
    from scipy import stats

    r = np.array([1.1, 0.9, 1.1, 1.2])
    logs = np.log(r)
    t = logs.mean() / (logs.std(ddof=1) / 2)
    assert t_pvalue(r) == pytest.approx(2 * stats.t.sf(abs(t), 3), rel=1e-12)
    assert t_pvalue([0.5, 0.5, 0.5]) == 0.0 and t_pvalue([1.0, 1.0]) == 1.0 and math.isnan(t_pvalue([0.5]))


def test_bonferroni_by_hand_agrees_with_the_adjusted_interval() -> None:
    """m · p capped at 1, nan out of the family; below 0.05 exactly where the adjusted interval excludes 1."""
    got = bonferroni([0.01, 0.04, 0.03, math.nan, 0.5])
    assert got[:3] == pytest.approx([0.04, 0.16, 0.12]) and math.isnan(got[3]) and got[4] == 1.0
    rng = np.random.default_rng(7)
    for _ in range(200):
        ratios = np.exp(rng.normal(rng.normal(0, 0.2), 0.2, size=int(rng.integers(2, 9))))
        m = int(rng.integers(1, 30))
        _, lo, hi = log_t_interval(ratios, adjusted_level(m))
        assert (min(1.0, m * t_pvalue(ratios)) < 0.05) == (hi < 1 or lo > 1)

def test_summarize_counts_m_over_the_intervals() -> None:
    """m counts the comparisons with two or more paired seeds; the adjusted level is 1 - 0.05 / m for all of them."""
    runs = pd.concat([_runs({"gh": [0.2, 0.25, 0.16], "a": [0.16, 0.2, 0.15], "b": [0.3, 0.2, 0.1]}),
                      _runs({"gh": [0.2], "a": [0.1]}, setting="t")])
    s = report_stats(runs, "gh")
    assert list(zip(s["setting"], s["variant"], strict=True)) == [("s", "a"), ("s", "b"), ("t", "a")]
    assert (s["m"] == 2).all() and s["adj_level"].iloc[0] == pytest.approx(0.975)
    single = s.iloc[2]
    assert single["pairs"] == 1 and math.isnan(single["p"]) and math.isnan(single["adj_low"])
    assert single["geomean"] == pytest.approx(0.5)
    # The same comparison given twice counts once.
    twice = summarize(runs, [Comparison("s", "a", "s", "gh")] * 2)
    assert len(twice) == 1 and twice["m"].iloc[0] == 1


def test_unfinished_runs_do_not_pair() -> None:
    """A seed on which either side did not finish is left out of the comparison."""
    runs = _runs({"gh": [0.2, 0.25, 0.16], "a": [0.16, 0.2, 0.15]})
    runs.loc[(runs["variant"] == "a") & (runs["seed"] == 2), "status"] = "error: boom"
    row = summarize(runs, [Comparison("s", "a", "s", "gh")]).iloc[0]
    assert row["pairs"] == 2 and row["ratio_mean"] == pytest.approx((0.8 + 0.15 / 0.16) / 2)


# ------------------------------------------------------------------------------------------ the claim rule
@pytest.mark.parametrize("low, high, threshold, direction, verdict", [
    (0.40, 0.50, 1 / 1.8, "below", HOLDS),
    (0.60, 0.90, 1 / 1.8, "below", FAILS),
    (0.50, 0.60, 1 / 1.8, "below", INCONCLUSIVE),
    (1.10, 1.30, 1.0, "above", HOLDS),
    (0.70, 0.95, 1.0, "above", FAILS),
    (0.90, 1.10, 1.0, "above", INCONCLUSIVE),
    (1.0, 1.0, 1.0, "below", INCONCLUSIVE),  # on the threshold: neither side
    (math.nan, math.nan, 1.0, "below", INCONCLUSIVE),  # no interval (one seed)
])
def test_claim_verdict(low: float, high: float, threshold: float, direction: str, verdict: str) -> None:
    """A claim holds when the interval clears its threshold on its side, fails on the other, else is inconclusive."""
    assert claim_verdict(low, high, threshold, direction) == verdict  # type: ignore[arg-type]


def test_claims_of_several_comparisons() -> None:
    """A claim made of several comparisons holds when all hold and fails when any fails."""
    assert all_hold([HOLDS, HOLDS]) == HOLDS
    assert all_hold([HOLDS, INCONCLUSIVE]) == INCONCLUSIVE
    assert all_hold([INCONCLUSIVE, FAILS]) == FAILS
    assert all_hold([]) == INCONCLUSIVE
    with pytest.raises(ValueError):
        claim_verdict(0.1, 0.2, 1.0, "under")  # type: ignore[arg-type]


def test_seeds_to_resolve_by_hand() -> None:
    """The seeds to resolve are the fewest n whose half-width t·sd/√n falls below |mean log - log threshold|."""
    from scipy import stats

    mean, sd = 0.066895350186, 0.121942742813  # example `b` of docs/compare.md
    n = seeds_to_resolve(mean, sd, 4, 1.0, 0.975)
    assert n == 20
    assert stats.t.ppf(0.9875, 19) * sd / math.sqrt(20) < mean < stats.t.ppf(0.9875, 18) * sd / math.sqrt(19)
    assert seeds_to_resolve(0.0, sd, 4, 1.0, 0.975) is None  # the mean on the threshold: never
    assert seeds_to_resolve(mean, 0.0, 4, 1.0, 0.975) is None
    assert seeds_to_resolve(mean, sd, 1, 1.0, 0.975) is None
    assert seeds_to_resolve(1e-9, sd, 4, 1.0, 0.975) is None  # beyond MAX_SEEDS
    # Against another threshold: the distance is to log(threshold).
    assert seeds_to_resolve(math.log(0.5), 0.1, 3, 1 / 1.8, 0.95) == seeds_to_resolve(
        math.log(0.5) - math.log(1 / 1.8), 0.1, 3, 1.0, 0.95)


# ------------------------------------------------------------------------------------------ the doc's example
def test_doc_example_matches_its_table() -> None:
    """docs/compare.md's worked example: its numbers are those of docs/compare-example/runs.csv, by hand and by code."""
    doc = DOC.read_text()
    runs = pd.read_csv(EXAMPLE)
    stats = report_stats(runs, "gh")
    assert versus_table(stats, "gh").split("\n\n", 1)[1] in doc  # the table, as a report prints it
    a = stats.iloc[0]
    ws = runs.pivot(index="seed", columns="variant", values="weighted_sum")
    logs = np.log(ws["a"] / ws["gh"]).to_numpy()
    mean, sd = logs.mean(), logs.std(ddof=1)
    assert a["mean_log"] == pytest.approx(mean) and a["sd_log"] == pytest.approx(sd)
    half, adj = T975_3 * sd / 2, T9875_3 * sd / 2
    # The prose quotes these, rounded as written there.
    for text in (f"{mean:.4f}", f"{sd:.4f}", f"{sd / 2:.4f}", f"{half:.4f}", f"{adj:.4f}",
                 f"{math.exp(mean):.3f}", f"{math.exp(mean - half):.3f}", f"{math.exp(mean + half):.3f}",
                 f"{math.exp(mean - adj):.3f}", f"{math.exp(mean + adj):.3f}", f"{1 / math.exp(mean):.3f}",
                 f"{1 / math.exp(mean + half):.3f}", f"{1 / math.exp(mean - half):.3f}",
                 f"{abs(mean) / (sd / 2):.3f}", f"{a['p']:.4f}", f"{2 * a['p']:.4f}",
                 f"{stats.iloc[1]['p']:.4f}", "3.1824", "4.1765"):
        assert text.replace("-", "−") in doc or text in doc, text
    assert a["p_adj"] == pytest.approx(2 * a["p"])  # Bonferroni: m = 2
    assert stats.iloc[1]["p_adj"] == pytest.approx(min(1.0, 2 * stats.iloc[1]["p"]))


# ------------------------------------------------------------------------------------------ reports
def test_reproduce_claims_share_the_report_family(tmp_path: Path) -> None:
    """The reproduction's claims and its per-setting tables are adjusted as one family, with one m named in both."""
    runs = _full(fake_runs(0.1, 0.2, True))
    st = settings(False)
    extra = claim_comparisons(runs, st)
    stats = report_stats(runs, BASELINE, extra)
    m = int(stats["m"].iloc[0])
    assert m == len(stats) == len(set(extra) | set(setting_comparisons(runs, BASELINE)))  # shared ones count once
    doc = {"settings": {"baseline": BASELINE, "title": "t"}, "runs": [], "versions": {"rsopt": "x"},
           "report": {"command": "rsopt reproduce", "figures": False, "stopped": False,
                      "metric": "weighted_sum", "preface": PaperPreface(False).to_json()}}
    for p in (PaperPreface(False), PaperPreface(True, metric="cohort_weighted_sum")):  # what `rsopt report` builds
        assert preface_from_json(p.to_json()) == p
    text = write_report(tmp_path, runs, pd.DataFrame(), doc)
    assert paper_report(runs, False, stats) in text
    assert f"number m = {m}." in text and f"adjusted (m = {m})" in text
    assert (tmp_path / "report.md").read_text() == text


def test_console_table_gives_the_geometric_mean() -> None:
    """`rsopt compare` prints the geometric mean with its log-scale 95% interval and the seeds better/worse/equal."""
    runs = _full(_runs({"gh": [0.2, 0.25, 0.16, 0.4], "a": [0.16, 0.2, 0.144, 0.28]}))
    text = console_table(runs, "gh")
    assert "0.797 [0.677, 0.938]" in text and "4/0/0" in text and "1 (reference)" in text


def test_spec_round_trips_through_sweep_json() -> None:
    """A run spec written to sweep.json is built again with the same key (labels, overrides, options)."""
    specs = [
        RunSpec("grid-11", parse_variant("gh"), 1, 0.5),
        RunSpec("grid-11", parse_variant("rhc:discount_scale=120+sticky_target=true"), 3, 0.95,
                RunOptions(deliveries=6, warmup_s=300.0, rate_per_min=2.5)),
        RunSpec("aa-downtown", parse_variant("gh:retry_on=dropoff;pickup"), 2, 0.05,
                RunOptions(engine="sumo", engine_options=(("step_s", "0.5"),))),
    ]
    for s in specs:
        back = spec_from_json(json.loads(json.dumps(s.to_json(), default=str)))
        assert back.key == s.key and back.variant.label == s.variant.label and back.options == s.options


SWEEP = ["compare", "--instance", "grid-11", "--methods", "gh,nearest", "--seeds", "1-2", "--end-time", "900",
         "--warmup", "300", "--workers", "1", "--quiet"]


def test_report_again_is_byte_for_byte(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`rsopt report DIR` writes from the records alone the report.md the sweep wrote, byte for byte."""
    out = tmp_path / "c"
    assert main([*SWEEP, "--out", str(out)]) == 0
    first = (out / "report.md").read_bytes()
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["report"]["command"] == "rsopt " + " ".join([*SWEEP, "--out", str(out)])
    (out / "report.md").unlink()
    for f in (out / "figures").iterdir():
        f.unlink()
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    printed = capsys.readouterr().out
    assert (out / "report.md").read_bytes() == first
    assert sorted(f.name for f in (out / "figures").iterdir()) == [
        "grid-11-omega-0.5-end-time-900-warmup-300-measure-cohort-ratios.png",
        "grid-11-omega-0.5-end-time-900-warmup-300-measure-cohort-times.png"]
    assert "1 (reference)" in printed and "wrote" in printed
    text = first.decode()
    assert re.search(r"\| nearest \| 2 \| [\d.]+ \| \[[\d.]+, [\d.]+\] \| \[[\d.]+, [\d.]+\] \|", text)
    assert "with an interval (two or more paired seeds) number m = 1." in text


@pytest.mark.parametrize("make, message", [
    (lambda d: None, "holds no comparison (no sweep.json)"),
    (lambda d: (d / "runs").mkdir(), "holds no comparison (no sweep.json)"),
    (lambda d: ((d / "sweep.json").write_text('{"runs": []}'), (d / "runs").mkdir()), "holds no run records"),
    (lambda d: (d / "summary.json").write_text("{}"), "holds a run (summary.json), not a comparison"),
    (lambda d: (d / "sweep.json").write_text("{"), "sweep.json is not valid JSON"),
], ids=["empty-folder", "runs-without-sweep-json", "no-run-records", "a-run-folder", "sweep-json-not-json"])
def test_report_without_records_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            make: object, message: str) -> None:
    """`rsopt report` on a folder without a comparison's records is one line of error and exit code 2."""
    d = tmp_path / "c"
    d.mkdir()
    make(d)  # type: ignore[operator]
    assert main(["report", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rsopt: error: ") and message in err and "\n" not in err
    assert not (d / "report.md").exists()


def test_report_again_of_a_stopped_sweep_with_a_preface(tmp_path: Path) -> None:
    """A stopped sweep's partial report, and a preface given as a function, are written again byte for byte."""
    import dataclasses

    from rsopt.core.methods import parse_variants
    from rsopt.experiment.spec import Experiment
    from rsopt.experiment.sweep import report_folder, run_experiment, write_results

    exp = Experiment(instances=("grid-11",), variants=tuple(parse_variants("gh,nearest")), seeds=(1, 2),
                     omegas=(0.5,), options=RunOptions(end_time_s=900.0, warmup_s=300.0), baseline="gh")
    out = tmp_path / "c"
    done = run_experiment(exp, out, workers=1, progress=False)
    first = done.specs[0].key
    for key in list(done.records)[1:]:  # as if the sweep had been stopped after its first run
        (out / "runs" / f"{key}.json").unlink()
    partial = dataclasses.replace(done, records={first: done.records[first]}, stopped=True)
    write_results(partial, command="rsopt compare (test)", figures=False, preface=lambda runs: f"{len(runs)} runs.")
    text = (out / "report.md").read_text()
    assert "**Partial:** the sweep was stopped after 1 of 4 runs" in text and "\n1 runs.\n" in text
    assert json.loads((out / "sweep.json").read_text())["report"]["preface"] == {"text": "1 runs."}
    (out / "report.md").unlink()
    again = report_folder(out)
    assert (out / "report.md").read_text() == text == again.text
    assert not (out / "figures").exists()


def test_one_seed_is_inconclusive_and_says_so() -> None:
    """With one seed per comparison no interval exists: m = 0, every verdict inconclusive, and the report says why."""
    from rsopt.experiment.report import report_markdown

    runs = _full(_runs({"gh": [0.2], "a": [0.1]}))
    stats = report_stats(runs, "gh")
    assert stats["m"].iloc[0] == 0 and math.isnan(stats["adj_low"].iloc[0])
    text = report_markdown(runs, "gh", title="t", command="c", versions={}, figures=False)
    assert "none has an interval" in text and "| a | 1 | 0.500 | – | – |" in text and "inconclusive" in text
