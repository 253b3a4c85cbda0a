"""Service guarantees in the engines and the experiment layer: the deadline rule, the one passenger
ledger, rejections, conservation, the run files and the comparison of service rates."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rsopt.cli import main
from rsopt.core.errors import InputError
from rsopt.core.metrics import PASSENGER_COLUMNS, SERVICE_PASSENGER_COLUMNS, passenger_table
from rsopt.core.model import Decision, Event, Requests, ServiceLimits, StateView
from rsopt.core.records import InvariantError, StopRule
from rsopt.engines.base import RunOptions
from rsopt.engines.conformance import FaultyPolicy, grid_scenario, one_vehicle, run_scenario
from rsopt.engines.ledger import AT_DEADLINE, BY_METHOD, DELIVERED, REJECTED, WAITING, Ledger
from rsopt.experiment.stats import Comparison, summarize
from tests.support.paths import ROOT

LIMITS = ServiceLimits(max_wait_s=60.0, max_delay_s=120.0)


def _serve_all() -> FaultyPolicy:
    """The conformance cases' correct server (one passenger at a time), with no fault."""
    return FaultyPolicy("serve", lambda state, events: None)


# ------------------------------------------------------------------------------------ the ledger
def _requests(times: list[float]) -> Requests:
    net = one_vehicle().network
    o = tuple(net.edge_point(0, 10.0) for _ in times)
    d = tuple(net.edge_point(1, 10.0) for _ in times)
    return Requests(np.array(times), o, d)


def test_the_ledger_keeps_every_passenger_once() -> None:
    """Request, pickup, drop-off and rejection move a passenger between states; conservation holds."""
    req = _requests([0.0, 5.0, 7.0])
    led = Ledger(req, 1, StopRule(end_time=100.0), limits=LIMITS)
    led.request(0, 30.0)
    led.request(1, 30.0)
    led.request(2, 30.0)
    assert (led.pickup_deadline[0], led.dropoff_deadline[0]) == (60.0, 150.0)
    led.pickup(0, 0, 20.0)
    led.reject(1, 21.0, BY_METHOD)
    led.check(21.0, np.array([4]))
    led.dropoff(0, 0, 50.0)
    led.reject(2, 67.0, AT_DEADLINE)
    led.check(67.0, np.array([4]))
    assert [int(s) for s in led.state] == [DELIVERED, REJECTED, REJECTED]
    assert led.figures() == {"requested": 3, "delivered": 1, "rejected": 2, "rejected_by_method": 1,
                             "rejected_at_deadline": 1, "onboard_at_end": 0, "waiting_at_end": 0,
                             "late_pickups": 0, "late_dropoffs": 0}
    table = led.service_table()
    assert table is not None and list(table["reason"]) == ["", "method", "deadline"]
    with pytest.raises(InvariantError, match="not waiting"):
        led.pickup(1, 0, 70.0)  # rejected for good
    with pytest.raises(InvariantError, match="not waiting"):
        led.reject(0, 70.0, BY_METHOD)


def test_the_ledger_check_catches_a_passenger_waiting_past_the_deadline() -> None:
    led = Ledger(_requests([0.0]), 1, StopRule(end_time=100.0), limits=LIMITS)
    led.request(0, 30.0)
    led.check(60.0, np.array([4]))  # at the deadline itself: still in time
    with pytest.raises(InvariantError, match="past its pickup deadline"):
        led.check(61.0, np.array([4]))
    assert led.state[0] == WAITING


# ------------------------------------------------------------------------------------ the engines
@pytest.mark.parametrize("engine", ["builtin", "sumo"])
def test_a_passenger_is_rejected_at_its_pickup_deadline(engine: str) -> None:
    """One vehicle serving one passenger at a time: the second waits past 60 s and the engine rejects it
    (builtin at the deadline, sumo at the last step before it); nobody is picked up late; conservation."""
    if engine == "sumo":
        pytest.importorskip("libsumo")
    res = run_scenario(one_vehicle(), _serve_all(), engine, limits=LIMITS)
    p = passenger_table(res)
    assert list(p["status"]) == ["delivered", "rejected"]
    assert list(p["reason"]) == ["", "deadline"]
    row = p.iloc[1]
    assert row["rejected_s"] <= row["pickup_deadline_s"] == row["request_s"] + 60.0
    assert (row["pickup_deadline_s"] - row["rejected_s"] < 1.0 + 1e-9) if engine == "sumo" else (
        row["rejected_s"] == row["pickup_deadline_s"])
    assert "expire" in set(res.events["event"])
    assert res.service_counts["late_pickups"] == 0


@pytest.mark.parametrize("engine", ["builtin", "sumo"])
def test_without_limits_nothing_changes(engine: str) -> None:
    """No limits and ``inf`` limits are the paper's model: the same passengers, the paper's columns."""
    if engine == "sumo":
        pytest.importorskip("libsumo")
    scenario = one_vehicle()
    a = passenger_table(run_scenario(scenario, _serve_all(), engine))
    b = passenger_table(run_scenario(scenario, _serve_all(), engine, limits=ServiceLimits()))
    assert list(a.columns) == PASSENGER_COLUMNS
    pd.testing.assert_frame_equal(a, b)
    assert RunOptions(max_wait_s=math.inf) == RunOptions()  # inf: no limit, the same key


@pytest.mark.parametrize("engine", ["builtin", "sumo"])
def test_conservation_and_deadlines_hold_on_a_loaded_grid(engine: str) -> None:
    """A grid with more demand than its fleet serves, under --check: every passenger ends delivered,
    rejected, on board or waiting; nobody is picked up after the deadline."""
    if engine == "sumo":
        pytest.importorskip("libsumo")
    scenario = grid_scenario(3, end_s=600.0, vehicles=2, capacity=2)
    res = run_scenario(scenario, _serve_all(), engine, limits=ServiceLimits(90.0, 300.0))
    p = passenger_table(res)
    assert set(SERVICE_PASSENGER_COLUMNS) <= set(p.columns)
    c = res.service_counts
    assert c["requested"] == len(p) == c["delivered"] + c["rejected"] + c["onboard_at_end"] + c["waiting_at_end"]
    assert c["rejected_at_deadline"] > 0
    picked = p[p["pickup_s"].notna()]
    assert (picked["pickup_s"] <= picked["pickup_deadline_s"] + 1e-6).all()
    assert p.loc[p["status"] == "rejected", "pickup_s"].isna().all()


def test_the_drop_off_deadline_uses_the_direct_time_at_the_request() -> None:
    scenario = one_vehicle()
    res = run_scenario(scenario, _serve_all(), "builtin", limits=LIMITS)
    p = passenger_table(res)
    direct = [scenario.network.distance(o, d) / 10.0 for o, d in
              zip(scenario.requests.origin, scenario.requests.destination, strict=True)]
    np.testing.assert_allclose(p["dropoff_deadline_s"], p["request_s"] + np.array(direct) + 120.0, atol=1e-6)


# ------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("flag,value", [("--max-wait", "-5"), ("--max-wait", "0"), ("--max-delay", "nan"),
                                        ("--max-delay", "soon")])
def test_a_bad_limit_is_one_line_and_exit_2_before_anything_is_written(
        flag: str, value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    code = main(["run", "--instance", "grid-11", "--method", "gh", flag, value, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and flag in err, err
    assert not out.exists()


def test_service_limits_refuse_what_is_not_a_positive_number() -> None:
    for bad in (-1.0, 0, math.nan, True, "300"):
        with pytest.raises(InputError):
            ServiceLimits(max_wait_s=bad)  # type: ignore[arg-type]
    assert not ServiceLimits().active and ServiceLimits(max_delay_s=600).active


# ------------------------------------------------------------------------------------ the files
def test_run_files_record_the_limits_and_the_service(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    code = main(["run", "--instance", "grid-11", "--method", "nearest", "--rate", "12", "--max-wait", "240",
                 "--max-delay", "480", "--measure", "cohort", "--window", "600", "--check", "--quiet",
                 "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["parameters"]["limits"] == {"max_wait_s": 240.0, "max_delay_s": 480.0}
    service = summary["service"]
    assert service["size"] == summary["cohort"]["size"] == service["served"] + service["rejected"] + \
        summary["cohort"]["unserved"]
    p = pd.read_csv(out / "passengers.csv", keep_default_na=False, na_values=[""])
    rejected = p[p["status"] == "rejected"]
    assert set(rejected["reason"]) <= {"method", "deadline"} and rejected["rejected_s"].notna().all()
    assert (p["wait_s"].dropna() <= 240.0 + 1e-6).all()


def test_without_limits_a_run_has_no_service_block(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    assert main(["run", "--instance", "grid-11", "--method", "nearest", "--end-time", "1500", "--quiet",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "service" not in summary and "limits" not in summary["parameters"]
    assert list(pd.read_csv(out / "passengers.csv").columns) == PASSENGER_COLUMNS


# ------------------------------------------------------------------------------------ comparison
def test_service_rates_are_compared_by_paired_differences() -> None:
    """Differences, not ratios: the mean of the per-seed differences with its t interval, in the same
    family (m) as the ratios."""
    runs = pd.DataFrame({
        "setting": ["s"] * 6, "variant": ["a", "a", "a", "b", "b", "b"], "seed": [1, 2, 3] * 2,
        "status": ["ok"] * 6, "service_rate": [0.9, 0.8, 0.7, 0.6, 0.6, 0.5],
        "weighted_sum": [1.0, 1.0, 1.0, 0.5, 0.6, 0.4],
    })
    st = summarize(runs, [Comparison("s", "b", "s", "a", "service_rate"), Comparison("s", "b", "s", "a")])
    d = st.iloc[0]
    diffs = np.array([-0.3, -0.2, -0.2])
    assert d["scale"] == "difference" and d["m"] == 2
    assert d["geomean"] == pytest.approx(diffs.mean())
    half = 4.302652729749464 * diffs.std(ddof=1) / math.sqrt(3)  # t(0.975, 2)
    assert (d["ci_low"], d["ci_high"]) == (pytest.approx(diffs.mean() - half), pytest.approx(diffs.mean() + half))
    assert d["adj_high"] < 0  # b serves fewer, at the adjusted level too
    assert st.iloc[1]["scale"] == "ratio"


class _Rejecter(FaultyPolicy):
    """Serves one passenger at a time, and rejects passenger 1 at its request."""

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        if 1 in state.waiting:
            return Decision(reject=(1,))
        return super().decide(state, events)


@pytest.mark.parametrize("engine", ["builtin", "sumo"])
def test_a_method_that_rejects_reports_it(engine: str) -> None:
    """A rejection by the method is recorded with its reason and time, and logged."""
    if engine == "sumo":
        pytest.importorskip("libsumo")
    scenario = one_vehicle()
    res = run_scenario(scenario, _Rejecter("rejecter", lambda state, events: None), engine,
                       limits=ServiceLimits(max_wait_s=600.0))
    p = passenger_table(res)
    assert list(p["status"]) == ["delivered", "rejected"] and p["reason"].iloc[1] == "method"
    assert p["rejected_s"].iloc[1] - scenario.requests.time[1] < 1.0 + 1e-9
    assert "reject" in set(res.events["event"])
    assert res.service_counts["rejected_by_method"] == 1


def test_a_run_that_rejects_everyone_is_a_valid_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A maximum wait no vehicle can meet: every cohort passenger rejected, exit 0, the figures empty."""
    out = tmp_path / "r"
    assert main(["run", "--instance", "grid-11", "--method", "gh", "--max-wait", "1", "--measure", "cohort",
                 "--window", "300", "--quiet", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["service"]["served"] == 0 and summary["service"]["service_rate"] == 0.0
    assert summary["cohort"]["wait_min"] is None
    assert f"service: 0 of {summary['service']['size']} served (0.0%, cohort)" in printed


def test_an_experiment_file_sets_the_limits_in_options_and_per_instance(tmp_path: Path) -> None:
    """``max_wait_s``/``max_delay_s`` in ``[options]`` and in an ``[[instances]]`` table: the runs carry them
    (runs.csv, the setting name, the run key) and keep them."""
    net = ROOT / "instances" / "data" / "midtown.net.xml.gz"
    (tmp_path / "e.toml").write_text(f"""
seeds = [1]
[options]
end_time_s = 900
warmup_s = 0
max_delay_s = 600
[[instances]]
network = "{net}"
name = "tight"
max_wait_s = 120
[[instances]]
network = "{net}"
name = "loose"
max_wait_s = 420
[[methods]]
method = "gh"
""")
    out = tmp_path / "cmp"
    assert main(["compare", "--config", str(tmp_path / "e.toml"), "--workers", "1", "--quiet", "--out",
                 str(out)]) == 0
    runs = pd.read_csv(out / "runs.csv").set_index("instance")
    assert runs.loc["tight", "max_wait_s"] == 120 and runs.loc["loose", "max_wait_s"] == 420
    assert (runs["max_delay_s"] == 600).all() and runs["service_rate"].notna().all()
    assert "max-wait 120" in runs.loc["tight", "setting"] and runs.loc["tight", "key"] != runs.loc["loose", "key"]
    p = pd.read_csv(out / "passengers.csv", keep_default_na=False, na_values=[""])
    tight = p[(p["instance"] == "tight") & p["pickup_s"].notna()]
    assert (tight["pickup_s"] - tight["request_s"] <= 120 + 1e-6).all()


def test_an_experiment_file_grids_over_limits_and_fleet(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``[options]`` lists (vehicles, capacity, rate, the limits): one setting per combination, each compared
    within itself; a list of another option, an empty one or a repeated value is one line."""
    text = """
instances = ["grid-11"]
seeds = [1]
[options]
end_time_s = 900
warmup_s = 0
vehicles = [3, 6]
max_wait_s = [120, 300]
[[methods]]
method = "gh"
[[methods]]
method = "nearest"
"""
    (tmp_path / "e.toml").write_text(text)
    out = tmp_path / "cmp"
    assert main(["compare", "--config", str(tmp_path / "e.toml"), "--workers", "1", "--quiet", "--out",
                 str(out)]) == 0
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 8 and runs["setting"].nunique() == 4
    assert sorted(set(zip(runs["vehicles"], runs["max_wait_s"], strict=True))) == [
        (3, 120), (3, 300), (6, 120), (6, 300)]
    capsys.readouterr()
    for bad, says in (("warmup_s = [0, 60]", "warmup_s is not a setting that may be a list"),
                      ("capacity = []", "capacity is an empty list"),
                      ("capacity = [2, 2]", "capacity 2 is given twice")):
        (tmp_path / "bad.toml").write_text(text.replace("warmup_s = 0", bad if "warmup" in bad
                                                        else f"warmup_s = 0\n{bad}"))
        code = main(["compare", "--config", str(tmp_path / "bad.toml"), "--quiet", "--out", str(tmp_path / "b")])
        err = capsys.readouterr().err.strip()
        assert code == 2 and says in err and len(err.splitlines()) == 1, (bad, err)
        assert not (tmp_path / "b").exists()
