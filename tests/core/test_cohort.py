"""The cohort measure: who is in the cohort, when a run ends, the censored figures, both engines, the CLI."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rsopt.cli import main
from rsopt.core.errors import InputError
from rsopt.core.instances import get_instance
from rsopt.core.metrics import cohort_figures, passenger_table, summarize
from rsopt.core.model import Decision, Event, Fleet, Objective, Requests, RunSetup, StateView, Stop
from rsopt.core.network import node_point
from rsopt.core.records import EndKind, EndReason, StopRule
from rsopt.engines.base import RunOptions, demand_until, stop_rule
from rsopt.engines.builtin import simulate
from rsopt.experiment.runner import run
from rsopt.experiment.store import RUN_COLUMNS
from tests.support.networks import line_graph


class OneByOne:
    """One vehicle serves the waiting passenger of lowest id, one at a time: a run to follow by hand."""

    name = "one-by-one"
    node_arrival_epochs = False

    def start(self, setup: RunSetup) -> None:
        pass

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        v = state.vehicles[0]
        if v.plan:
            return None
        if v.onboard:
            return Decision({0: (Stop.drop(v.onboard[0]),)})
        if state.waiting:
            return Decision({0: (Stop.pick(min(state.waiting)),)})
        return None


def line_run(stop: StopRule):  # noqa: ANN201 - a RunResult
    """Five junctions 100 m apart, one vehicle at 10 m/s at junction 0, four requests.

    By hand: p0 (t=0, 0->1) is dropped at 10; p1 (t=10, 1->3) picked at 10, dropped at 30; p2 (t=20, 4->0)
    picked at 40, dropped at 80; p3 (t=50, 2->3) is never served before p2 is dropped.
    """
    net = line_graph(5, length=100.0)
    req = Requests(np.array([0.0, 10.0, 20.0, 50.0]), (node_point(0), node_point(1), node_point(4), node_point(2)),
                   (node_point(1), node_point(3), node_point(0), node_point(3)))
    fleet = Fleet([4], [10.0], (node_point(0),))
    return simulate(net, fleet, req, OneByOne(), Objective(omega=0.5), stop=stop, check=True)


# ------------------------------------------------------------------------------------------ the rule
def test_stop_rule_validates_the_cohort_window() -> None:
    """A window must be a positive number of seconds, the drain >= 0, and neither comes with an end time or K."""
    for kw, word in ((dict(window=0.0), "window"), (dict(window=float("nan")), "window"),
                     (dict(window=60.0, drain=-1.0), "drain"), (dict(window=60.0, deliveries=5), "window"),
                     (dict(window=60.0, end_time=900.0), "window")):
        with pytest.raises(InputError, match=f"^stop rule: .*{word}") as err:
            StopRule(**kw)  # type: ignore[arg-type]
        assert err.value.param == word and "\n" not in str(err.value)
    rule = StopRule(window=60.0, warmup=100.0, drain=30.0)
    assert rule.cohort_rule and rule.window_end == 160.0 and rule.limit == 190.0
    assert rule.cohort(np.array([99.0, 100.0, 159.9, 160.0, 170.0])) == (1, 2)


def test_run_options_validate_measure_window_drain() -> None:
    """An unknown measure, a bad window or drain, a window under first-k or beside --deliveries name their option."""
    for kw, param in ((dict(measure="all"), "measure"), (dict(measure="cohort", window_s=-5.0), "window_s"),
                      (dict(measure="cohort", drain_s=float("inf")), "drain_s"),
                      (dict(measure="first-k", window_s=600.0), "window_s"),
                      (dict(measure="cohort", window_s=600.0, deliveries=30), "window_s")):
        with pytest.raises(InputError) as err:
            RunOptions(**kw)  # type: ignore[arg-type]
        assert err.value.param == param and str(err.value).startswith(param)
    assert RunOptions(window_s=300.0).cohort and not RunOptions().cohort


def test_default_window_holds_about_k_requests() -> None:
    """The default window is 60 K / rate seconds, --deliveries sizes it, and demand reaches the drain limit."""
    inst = get_instance("grid-11")  # K 30 at 3/min: a 600 s window
    stop = stop_rule(inst, RunOptions(measure="cohort"))
    assert (stop.warmup, stop.window, stop.drain) == (1200.0, 600.0, 7200.0)
    assert stop_rule(inst, RunOptions(measure="cohort", deliveries=6, rate_per_min=6.0)).window == 60.0
    assert stop_rule(inst, RunOptions(measure="cohort", end_time_s=2000.0)).window == 800.0
    assert demand_until(inst, RunOptions(measure="cohort", drain_s=100.0)) == 1200.0 + 600.0 + 100.0
    assert stop_rule(inst, RunOptions()).deliveries == 30  # run's default: today's rule
    assert stop_rule(inst, RunOptions(measure="first-k")) == stop_rule(inst, RunOptions())


def test_default_options_keep_the_run_keys() -> None:
    """A spec without a measure lists no cohort option in its identity: the keys of earlier sweeps stay."""
    from rsopt.core.methods import variant
    from rsopt.experiment.spec import RunSpec

    spec = RunSpec("grid-11", variant("gh"), 1, 0.5, RunOptions(deliveries=6, warmup_s=300.0))
    assert spec.identity()["options"] == {"deliveries": 6, "warmup_s": 300.0}
    cohort = RunSpec("grid-11", variant("gh"), 1, 0.5, RunOptions(measure="cohort", window_s=60.0))
    assert cohort.identity()["options"] == {"measure": "cohort", "window_s": 60.0} and cohort.key != spec.key
    assert cohort.rerun_command().endswith("--measure cohort --window 60 --out DIR")


# ------------------------------------------------------------------------------------------ by hand
def test_cohort_served_ends_the_run_by_hand() -> None:
    """The cohort {p1, p2} of the window [5, 45) s is served at t=80: the run ends then, measuring both."""
    res = line_run(StopRule(warmup=5.0, window=40.0))
    assert res.end_reason == EndReason(EndKind.COHORT_SERVED, count=2)
    assert str(res.end_reason) == "all 2 cohort passengers delivered"
    assert res.end_time == pytest.approx(80.0) and res.measured == (1, 2)
    c = summarize(res)["cohort"]
    assert (c["size"], c["unserved"]) == (2, 0)
    assert c["wait_min"] == pytest.approx((0 + 20) / 2 / 60)
    assert c["travel_min"] == pytest.approx((20 + 40) / 2 / 60)
    obj = Objective(omega=0.5)
    assert c["weighted_sum"] == pytest.approx(obj.mu_w * 10 + obj.mu_y * 30)
    assert summarize(res)["WS"] == pytest.approx(c["weighted_sum"])  # nobody censored: the same figures


def test_drain_limit_censors_riders_and_waiters_by_hand() -> None:
    """At the drain limit a rider counts travel up to the end, a waiter the wait up to the end and travel 0."""
    res = line_run(StopRule(warmup=5.0, window=40.0, drain=20.0))  # ends at 65 s: p2 on board since 40
    assert res.end_reason.kind is EndKind.DRAIN_LIMIT and str(res.end_reason) == "drain limit reached"
    assert res.end_time == pytest.approx(65.0)
    s = summarize(res)
    c = s["cohort"]
    assert (c["size"], c["unserved"], c["onboard_at_end"], c["waiting_at_end"]) == (2, 1, 1, 0)
    assert c["wait_min"] == pytest.approx((0 + 20) / 2 / 60)
    assert c["travel_min"] == pytest.approx((20 + 25) / 2 / 60)
    assert s["measured"] == 1 and s["W_min"]["mean"] == pytest.approx(0.0)  # W, Y: the delivered p1 only
    assert any("censored" in n for n in res.notes)

    res = line_run(StopRule(warmup=5.0, window=30.0, drain=0.0))  # ends at 35 s: p2 waiting since 20
    c = cohort_figures(res, passenger_table(res))
    assert (c["unserved"], c["waiting_at_end"]) == (1, 1)
    assert c["wait_min"] == pytest.approx((0 + 15) / 2 / 60)
    assert c["travel_min"] == pytest.approx((20 + 0) / 2 / 60)


# ------------------------------------------------------------------------------------------ equal cohorts
def _cohort(method: str, opts: RunOptions, instance: object = None) -> tuple[tuple[int, ...], object]:
    inst = instance if instance is not None else get_instance("grid-11")
    res = run(inst, method, seed=2, objective=Objective(), opts=opts)  # type: ignore[arg-type]
    return res.measured, res


def test_every_method_of_a_seed_has_the_same_cohort() -> None:
    """gh, rhc, nearest and fh-milp on grid-11 measure the same passenger ids, all delivered."""
    opts = RunOptions(measure="cohort", window_s=180.0)
    expected = None
    for method in ("gh", "rhc", "nearest", "fh-milp"):
        ids, res = _cohort(method, opts)
        assert len(ids) > 0
        assert ids == tuple(sorted(ids))
        if expected is None:
            req = res.requests  # type: ignore[attr-defined]
            expected = tuple(int(i) for i in np.flatnonzero((req.time >= 1200.0) & (req.time < 1380.0)))
        assert ids == expected, method
        assert res.end_reason.kind is EndKind.COHORT_SERVED, method  # type: ignore[attr-defined]


@pytest.mark.sumo
def test_sumo_engine_methods_share_the_cohort() -> None:
    """Under the sumo engine gh and nearest measure the same cohort, and SUMO's own dispatcher does too."""
    pytest.importorskip("libsumo")
    from tests.support.sumo import SmallScenario

    opts = RunOptions(engine="sumo", measure="cohort", window_s=80.0, warmup_s=0.0)  # requests at 5, 20.5, 60
    for method in ("gh", "nearest", "sumo-greedyClosest"):
        ids, res = _cohort(method, opts, SmallScenario())
        assert ids == (0, 1, 2), method
        assert res.end_reason.kind is EndKind.COHORT_SERVED, method  # type: ignore[attr-defined]
        assert summarize(res)["cohort"]["unserved"] == 0  # type: ignore[arg-type]


def test_overload_ends_at_the_drain_limit_with_unserved() -> None:
    """nyc-10x10 at 16/min with a short drain ends at the drain limit with cohort passengers not delivered."""
    opts = RunOptions(measure="cohort", rate_per_min=16.0, window_s=240.0, drain_s=300.0)
    ids, res = _cohort("gh", opts, get_instance("nyc-10x10"))
    assert res.end_reason.kind is EndKind.DRAIN_LIMIT  # type: ignore[attr-defined]
    assert res.end_time == pytest.approx(1200.0 + 240.0 + 300.0)  # type: ignore[attr-defined]
    c = summarize(res)["cohort"]  # type: ignore[arg-type]
    assert c["size"] == len(ids) > 0 and c["unserved"] > 0


# ------------------------------------------------------------------------------------------ the CLI
def test_compare_defaults_to_the_cohort_and_first_k_keeps_todays_rows(tmp_path: Path) -> None:
    """runs.csv has the cohort columns; compare measures the cohort by default, --measure first-k today's rule."""
    common = ["compare", "--instance", "grid-11", "--methods", "gh,nearest", "--seeds", "1", "--workers", "1",
              "--quiet", "--warmup", "300", "--deliveries", "6"]
    assert main([*common, "--out", str(tmp_path / "cohort")]) == 0
    runs = pd.read_csv(tmp_path / "cohort" / "runs.csv")
    assert [c for c in RUN_COLUMNS if c.startswith("cohort_")] == [
        "cohort_size", "cohort_unserved", "cohort_wait_min", "cohort_travel_min", "cohort_weighted_sum"]
    assert list(runs.columns) == RUN_COLUMNS
    assert runs["cohort_size"].nunique() == 1 and (runs["cohort_size"] > 0).all()
    assert runs["end_reason"].str.endswith("cohort passengers delivered").all()
    assert runs["setting"].str.contains("measure cohort").all()
    assert (runs["status"] == "ok").all()
    passengers = pd.read_csv(tmp_path / "cohort" / "passengers.csv")
    cohorts = {v: tuple(g.loc[g["measured"], "passenger"]) for v, g in passengers.groupby("variant")}
    assert len(set(cohorts.values())) == 1

    assert main([*common, "--measure", "first-k", "--out", str(tmp_path / "first-k")]) == 0
    old = pd.read_csv(tmp_path / "first-k" / "runs.csv")
    assert (old["measured"] == 6).all() and old["cohort_size"].isna().all()
    assert (old["end_reason"] == "6 measured deliveries").all()
    direct = run(get_instance("grid-11"), "gh", seed=1, objective=Objective(),
                 opts=RunOptions(deliveries=6, warmup_s=300.0))
    assert old.loc[old["method"] == "gh", "weighted_sum"].iloc[0] == pytest.approx(summarize(direct)["WS"])
    assert "measure first-k" in old["setting"].iloc[0]


def test_run_measure_cohort_flag_prints_the_cohort(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`rsopt run --measure cohort --window --drain` ends on the cohort and prints its figures."""
    code = main(["run", "--instance", "grid-11", "--method", "nearest", "--measure", "cohort", "--window", "120",
                 "--drain", "3600", "--quiet", "--out", str(tmp_path / "r")])
    assert code == 0
    out = capsys.readouterr()
    assert "cohort passengers delivered" in out.out and "cohort " in out.out
    assert "measure the cohort requesting in [1200, 1320) s" in out.err
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["parameters"]["stop"] == {"end_time_s": None, "deliveries": None, "warmup_s": 1200.0,
                                             "window_s": 120.0, "drain_s": 3600.0}
    assert summary["cohort"]["size"] == summary["measured"] and summary["end_reason"].startswith("all ")
    assert main(["run", "--instance", "grid-11", "--method", "nearest", "--measure", "first-k", "--window", "60",
                 "--out", str(tmp_path / "x")]) == 2
    assert "--window 60 belongs to --measure cohort, not to --measure first-k" in capsys.readouterr().err


def test_toml_options_take_the_cohort_keys(tmp_path: Path) -> None:
    """An experiment file's [options] take measure, window_s and drain_s; without a measure compare uses the cohort."""
    cfg = tmp_path / "e.toml"
    cfg.write_text('instances = ["grid-11"]\nseeds = [1]\n[options]\nwarmup_s = 300.0\nwindow_s = 120.0\n'
                   'drain_s = 3600.0\n[[methods]]\nmethod = "nearest"\n')
    assert main(["compare", "--config", str(cfg), "--workers", "1", "--quiet", "--out", str(tmp_path / "c")]) == 0
    runs = pd.read_csv(tmp_path / "c" / "runs.csv")
    assert runs["setting"].iloc[0] == "grid-11, omega 0.5, warmup 300, measure cohort, window 120, drain 3600"
    assert runs["cohort_size"].iloc[0] > 0 and runs["cohort_unserved"].iloc[0] == 0
    record = next((tmp_path / "c" / "runs").glob("*.json")).read_text()
    assert "--measure cohort --window 120 --drain 3600" in record  # the rerun command carries them
