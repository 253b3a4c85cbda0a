"""`rsopt compare`: sweeps, variants, experiment files, paired statistics, resume, workers and Dask."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rsopt.cli import main
from rsopt.core.errors import InputError
from rsopt.core.methods import parse_variant, parse_variants, variant
from rsopt.engines.base import RunOptions
from rsopt.experiment import executors
from rsopt.experiment.executors import execute
from rsopt.experiment.report import paired_ratios, report_stats, t_interval
from rsopt.experiment.runner import package_versions
from rsopt.experiment.spec import Experiment, RunSpec, parse_floats, parse_seeds
from rsopt.experiment.store import SUMO_PACKAGES, SweepStore
from rsopt.experiment.sweep import sweep
from rsopt.experiment.toml import load_experiment
from tests.support.processes import rsopt_process
from tests.support.sweeps import outcome

SMALL = RunOptions(deliveries=6, warmup_s=300.0)


def small_experiment(methods: str = "gh,rhc,nearest", seeds: str = "1-2", **kw: object) -> Experiment:
    base = dict(instances=("grid-11",), variants=tuple(parse_variants(methods)), seeds=tuple(parse_seeds(seeds)),
                omegas=(0.5,), options=SMALL, baseline="gh", run_timeout=300.0)
    base.update(kw)
    return Experiment(**base)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------ parsing
def test_seeds_lists_and_ranges() -> None:
    """Seeds are read as lists, ranges and mixtures, sorted; a seed given twice is refused."""
    assert parse_seeds("1-3") == [1, 2, 3]
    assert parse_seeds("5, 1-2") == [1, 2, 5]
    assert parse_seeds([3, 1]) == [1, 3]
    for bad in ("", "1-", "3-1", "a", "1,,2", "5, 1-2,2", "-1", [3, 3]):
        with pytest.raises(InputError):
            parse_seeds(bad)


def test_omega_list_bounds() -> None:
    """Omega values outside [0, 1] or not numbers are refused."""
    assert parse_floats("0.05,0.5", name="omega", lo=0, hi=1) == [0.05, 0.5]
    for bad in ("1.5", "x", "nan"):
        with pytest.raises(InputError, match="^omega ") as err:
            parse_floats(bad, name="omega", lo=0, hi=1)
        assert err.value.param == "omega"


def test_variant_labels_are_canonical() -> None:
    """Overrides are typed by the field and sorted, so equal settings give the same label."""
    a = parse_variant("rhc:sticky_target=yes+discount_scale=120.0")
    b = parse_variant("rhc:discount_scale=120+sticky_target=true")
    assert a == b
    assert a.label == "rhc:discount_scale=120+sticky_target=true"
    assert dict(a.overrides) == {"discount_scale": 120.0, "sticky_target": True}
    assert a.make().parameters["discount_scale"] == 120.0


@pytest.mark.parametrize("text, message", [
    ("rhc:discount_scal=120", "did you mean 'discount_scale'"),
    ("rhc:mu=high", "is not a number"),
    ("rhc:mu", "is not name=value"),
    ("rhc:", "nothing after"),
    ("rhc:mu=0.5+mu=0.6", "given twice"),
    ("rhc:sticky_target=maybe", "is not true or false"),
    ("rhc:mu=2", "not in"),
    ("nearest:x=1", "takes no parameters"),
    ("bogus", "unknown method"),
    ("gh,,rhc", "empty method name"),
    ("gh,gh", "given twice"),
])
def test_bad_variants_are_one_line(text: str, message: str) -> None:
    """A variant string that does not parse, or names a parameter badly, is one line naming it."""
    with pytest.raises(InputError, match=message) as err:
        parse_variants(text)
    assert "\n" not in str(err.value)


def test_experiment_file_grid(tmp_path: Path) -> None:
    """A TOML file expands its grids into labelled variants and reads seeds, omegas and options."""
    f = tmp_path / "e.toml"
    f.write_text('''
title = "ablation"
instances = ["grid-11"]
seeds = "1-3"
omega = [0.5, 0.95]
baseline = "gh"
[options]
deliveries = 6
warmup_s = 300
[[methods]]
method = "gh"
[[methods]]
method = "rhc"
label = "rhc-L{discount_scale}-mu{mu}"
params = { sticky_target = true }
grid = { discount_scale = [60, 120], mu = [0.5, 0.75] }
''')
    exp = load_experiment(f)
    labels = [v.label for v in exp.variants]
    assert labels == ["gh", "rhc-L60-mu0.5", "rhc-L60-mu0.75", "rhc-L120-mu0.5", "rhc-L120-mu0.75"]
    assert exp.seeds == (1, 2, 3) and exp.omegas == (0.5, 0.95)
    assert exp.options.deliveries == 6
    assert dict(exp.variants[4].overrides) == {"discount_scale": 120.0, "mu": 0.75, "sticky_target": True}
    assert len(exp.specs()) == 1 * 2 * 5 * 3


@pytest.mark.parametrize("body, message", [
    ('instances=["grid-11"]\nseeds="1"\n[[methods]]\nmethod="gh"\nparms={}', "unknown key 'parms'"),
    ('instances=["grid-11"]\nseeds="1"\nmethods=[]', "not a list of"),
    ('seeds="1"\n[[methods]]\nmethod="gh"', "'instances' is missing"),
    ('instances=["grid-11"]\nseeds="1"\n[options]\nvehicels=3\n[[methods]]\nmethod="gh"', "did you mean"),
    ('instances=["grid-11"]\nseeds="1"\n[[methods]]\nmethod="rhc"\nlabel="r"\ngrid={mu=[0.5,0.6]}',
     "must name the grid"),
    ('instances=["grid-11"]\nseeds="1"\n[[methods]]\nmethod="rhc"\nparams={mu="x"}', "is not a number"),
    ('instances=["grid-11"]\nseeds=1.5\n[[methods]]\nmethod="gh"', "seeds"),
    ('instances = [', "not valid TOML"),
])
def test_bad_experiment_files(tmp_path: Path, body: str, message: str) -> None:
    """Mistakes in an experiment file are one line naming the file and the key."""
    f = tmp_path / "bad.toml"
    f.write_text(body)
    with pytest.raises(InputError, match=message) as err:
        load_experiment(f)
    assert "\n" not in str(err.value)


# ------------------------------------------------------------------------------------------ statistics
def test_t_interval_by_hand() -> None:
    """The 95% interval of (1, 2, 3) is 2 ± 4.303 · 1 / sqrt(3)."""
    m, lo, hi = t_interval([1.0, 2.0, 3.0])
    assert m == 2.0
    assert hi - m == pytest.approx(4.302652729911275 / math.sqrt(3))
    assert math.isnan(t_interval([1.0])[1])


def test_paired_ratios_pair_by_seed() -> None:
    """Ratios pair each seed with the baseline's same seed and skip runs that did not finish."""
    runs = pd.DataFrame({
        "setting": ["s"] * 6, "variant": ["gh", "gh", "gh", "x", "x", "x"], "seed": [1, 2, 3, 1, 2, 3],
        "weighted_sum": [0.1, 0.2, 0.4, 0.05, 0.3, 0.1], "status": ["ok", "ok", "ok", "ok", "ok", "timeout"],
    })
    r = paired_ratios(runs, "gh")
    assert r["seed"].tolist() == [1, 2]
    assert r["ratio"].tolist() == pytest.approx([0.5, 1.5])
    s = report_stats(runs, "gh").iloc[0]
    assert s["pairs"] == 2 and s["ratio_mean"] == pytest.approx(1.0) and (s["below"], s["above"]) == (1, 1)
    assert s["geomean"] == pytest.approx(math.sqrt(0.75))


def test_a_report_that_mixes_the_rules_compares_a_cohort_setting_on_its_cohort() -> None:
    """In a report on the paper's WS (rsopt reproduce's), a setting measured on a cohort is compared on the
    cohort's WS, the same passengers for every method; a first-K setting on each method's own WS."""
    rows = []
    for setting, cohort in (("first", False), ("co", True)):
        for v, ws, cws in (("gh", 0.2, 0.4), ("x", 0.1, 0.6)):
            rows += [{"setting": setting, "variant": v, "seed": seed, "status": "ok", "weighted_sum": ws * seed,
                      "cohort_weighted_sum": cws * seed if cohort else math.nan,
                      "cohort_size": 30.0 if cohort else math.nan} for seed in (1, 2)]
    stats = report_stats(pd.DataFrame(rows), "gh").set_index("setting")
    assert stats.loc["first", "metric"] == "weighted_sum" and stats.loc["first", "geomean"] == pytest.approx(0.5)
    assert stats.loc["co", "metric"] == "cohort_weighted_sum" and stats.loc["co", "geomean"] == pytest.approx(1.5)
    assert int(stats["m"].iloc[0]) == 2


# ------------------------------------------------------------------------------------------ sweeps
def test_sweep_writes_every_file(tmp_path: Path) -> None:
    """A sweep writes runs.csv, passengers.csv with run keys, report.md with paired ratios, and figures."""
    runs, stopped = sweep(small_experiment(), tmp_path / "c", workers=1, progress=False)
    assert not stopped
    out = tmp_path / "c"
    table = pd.read_csv(out / "runs.csv")
    for col in ("instance", "engine", "method", "variant", "seed", "omega", "vehicles", "rate_per_min", "requests",
                "served", "mean_wait_min", "mean_travel_min", "mean_detour", "occupancy", "weighted_sum",
                "waiting_at_end", "decisions", "decision_ms_median", "decision_ms_p95", "decision_ms_max",
                "wall_s", "status"):
        assert col in table.columns, col
    assert len(table) == 6 and (table["status"] == "ok").all()
    assert (table["measured"] == 6).all()
    p = pd.read_csv(out / "passengers.csv")
    assert {"instance", "variant", "seed", "omega", "passenger", "wait_s"} <= set(p.columns)
    # The table's WS is the passengers' mean weighted wait and travel (omega 0.5, W_max = Y_max = 47 min).
    for r in table.itertuples():
        m = p[(p["variant"] == r.variant) & (p["seed"] == r.seed) & p["measured"]]
        ws = 0.5 * m["wait_s"].mean() / 2820 + 0.5 * m["travel_s"].mean() / 2820
        assert r.weighted_sum == pytest.approx(ws, rel=1e-5)
    report = (out / "report.md").read_text()
    assert "Paired ratio of WS to `gh`" in report and "| rhc | 2 |" in report
    figs = sorted(x.name for x in (out / "figures").iterdir())
    assert figs == ["grid-11-omega-0.5-deliveries-6-warmup-300-ratios.png",
                    "grid-11-omega-0.5-deliveries-6-warmup-300-times.png"]
    assert all((out / "figures" / f).stat().st_size > 1000 for f in figs)
    # Each row repeats alone with the recorded `rsopt run` command.
    rec = json.loads(next((out / "runs").glob("grid-11-rhc-s2-*.json")).read_text())
    assert rec["spec"]["rerun"].startswith("rsopt run --instance grid-11 --method rhc --seed 2 --omega 0.5 "
                                           "--deliveries 6 --warmup 300")
    assert rec["summary"]["parameters"]["method_parameters"]["mu"] is not None


def test_rerun_command_reproduces_a_row(tmp_path: Path) -> None:
    """The recorded rerun command, run alone, gives the row's passengers byte for byte."""
    exp = small_experiment("rhc:discount_scale=120", "3")
    sweep(exp, tmp_path / "c", workers=1, progress=False)
    rec = json.loads(next((tmp_path / "c" / "runs").glob("*.json")).read_text())
    words = rec["spec"]["rerun"].split()[1:-1] + [str(tmp_path / "one")]
    assert main(words + ["--quiet"]) == 0
    alone = pd.read_csv(tmp_path / "one" / "passengers.csv")
    swept = pd.read_csv(tmp_path / "c" / "passengers.csv")
    assert swept[alone.columns].equals(alone)


@pytest.mark.cluster
def test_workers_and_dask_give_the_same_rows(tmp_path: Path) -> None:
    """One worker, two workers and a Dask LocalCluster give the same run rows, wall columns aside."""
    distributed = pytest.importorskip("distributed")
    exp = small_experiment("gh,rhc,fh-milp", "1-2")
    one, _ = sweep(exp, tmp_path / "w1", workers=1, progress=False)
    two, _ = sweep(exp, tmp_path / "w2", workers=2, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        dask, _ = sweep(exp, tmp_path / "dask", scheduler=lc.scheduler_address, progress=False)
    pd.testing.assert_frame_equal(outcome(one), outcome(two))
    pd.testing.assert_frame_equal(outcome(one), outcome(dask))
    for d in ("w2", "dask"):
        assert (tmp_path / d / "passengers.csv").read_bytes() == (tmp_path / "w1" / "passengers.csv").read_bytes()


def test_existing_folder_needs_resume_or_force(tmp_path: Path) -> None:
    """A folder holding a comparison is not overwritten without --resume or --force."""
    exp = small_experiment("gh", "1")
    sweep(exp, tmp_path / "c", workers=1, progress=False)
    before = (tmp_path / "c" / "runs.csv").read_bytes()
    with pytest.raises(InputError, match="holds a comparison already: add resume to finish it"):
        sweep(exp, tmp_path / "c", workers=1, progress=False)
    assert (tmp_path / "c" / "runs.csv").read_bytes() == before
    runs, _ = sweep(exp, tmp_path / "c", workers=1, progress=False, force=True)
    assert len(runs) == 1


def test_resume_skips_finished_and_redoes_corrupt(tmp_path: Path) -> None:
    """--resume keeps intact records, redoes a truncated one, and gives the tables of a clean sweep."""
    exp = small_experiment("gh,nearest", "1-2")
    clean, _ = sweep(exp, tmp_path / "clean", workers=1, progress=False)
    out = tmp_path / "c"
    sweep(exp, out, workers=1, progress=False)
    store = SweepStore(out)
    specs = exp.specs()
    victim = store._paths(specs[1].key)[1]
    victim.write_text(victim.read_text()[:50])  # a half-written passengers file
    gone = store._paths(specs[2].key)[0]
    gone.unlink()  # a run that never finished
    kept = store._paths(specs[0].key)[0]
    stamp = kept.stat().st_mtime_ns
    assert store.load(specs[1]) is None and store.load(specs[2]) is None
    again, _ = sweep(exp, out, workers=1, progress=False, resume=True)
    assert kept.stat().st_mtime_ns == stamp
    pd.testing.assert_frame_equal(outcome(again), outcome(clean))
    assert (out / "passengers.csv").read_bytes() == (tmp_path / "clean" / "passengers.csv").read_bytes()


def test_run_timeout_marks_the_row_and_keeps_the_sweep_going(tmp_path: Path) -> None:
    """A run over its wall-time limit is stopped with its partial results and marked; the others run."""
    exp = small_experiment("rhc,gh", "1", options=RunOptions(deliveries=400, warmup_s=0.0), run_timeout=1.0)
    runs, stopped = sweep(exp, tmp_path / "c", workers=1, progress=False)
    assert not stopped
    rhc = runs[runs["variant"] == "rhc"].iloc[0]
    assert rhc["status"].startswith("stopped: wall-time limit of 1 s (partial:")
    assert rhc["wall_s"] < 30 and rhc["served"] > 0
    assert len(runs) == 2


def test_failed_run_is_a_row(tmp_path: Path) -> None:
    """A run that raises becomes a row with status 'error: ...'; it does not stop the sweep."""
    spec = RunSpec("grid-11", variant("gh"), 1, 0.5, RunOptions(vehicles=1, capacity=1, deliveries=3,
                                                                warmup_s=0.0, engine="no-such-engine"))
    rec = execute(spec)
    assert rec["row"]["status"].startswith("error: InputError: engine 'no-such-engine' is unknown")
    assert rec["passengers_csv"] == ""


def test_alarm_stops_a_run_stuck_in_one_decision(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the alarm armed, a run that never returns from a decision is stopped past its limit and marked."""
    def stuck(*args: object, **kw: object) -> None:
        time.sleep(30)  # one decision that never ends: the run's monitor never gets to look at the clock

    monkeypatch.setattr(executors, "run_policy", stuck)
    monkeypatch.setattr(executors, "ALARM_MARGIN_S", 0.5)
    spec = RunSpec("grid-11", variant("gh"), 1, 0.5, SMALL)
    before = signal.getsignal(signal.SIGALRM)
    t0 = time.monotonic()
    rec = execute(spec, run_timeout=0.5, alarm=True)
    assert time.monotonic() - t0 < 10
    assert rec["row"]["status"] == "stopped: wall-time limit of 0.5 s (stuck in one decision)"
    assert signal.getsignal(signal.SIGALRM) is before  # the process's own handler again


def _cli(*args: str, **kw: object) -> subprocess.Popen[str]:
    return rsopt_process(*args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


# The paper's first-k rule: these runs are about signals, and its runs are the short ones.
SLOW_ARGS = ["compare", "--instance", "grid-11", "--methods", "gh,rhc", "--seeds", "1-4", "--deliveries", "25",
             "--warmup", "300", "--workers", "1", "--measure", "first-k"]


def _wait_for_records(runs: Path, n: int, proc: subprocess.Popen[str], limit: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit:
        if runs.exists() and len(list(runs.glob("*.json"))) >= n:
            return
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended early: {proc.communicate()}")
        time.sleep(0.05)
    pytest.fail("no run finished in time")


@pytest.mark.parametrize("sig, code", [(signal.SIGKILL, -9), (signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_mid_sweep_then_resume(tmp_path: Path, sig: signal.Signals, code: int) -> None:
    """Killed mid-sweep (SIGKILL, SIGTERM, SIGINT), no finished run is lost and --resume completes it."""
    out = tmp_path / "c"
    proc = _cli(*SLOW_ARGS, "--out", str(out), "--quiet")
    _wait_for_records(out / "runs", 2, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    finished = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    assert 2 <= len(finished) < 8
    if sig is not signal.SIGKILL:
        assert "--resume" in err
        assert len(pd.read_csv(out / "runs.csv")) == len(finished)
    for p in (out / "runs").iterdir():  # nothing half-written: every record and passengers file is whole
        if p.suffix == ".json":
            json.loads(p.read_text())
    assert not list((out / "runs").glob(".*.tmp"))
    done = _cli(*SLOW_ARGS, "--out", str(out), "--quiet", "--resume")
    _, err = done.communicate(timeout=300)
    assert done.returncode == 0, err
    for name, stamp in finished.items():  # finished runs were not redone
        assert (out / "runs" / name).stat().st_mtime_ns == stamp
    table = pd.read_csv(out / "runs.csv")
    assert len(table) == 8 and (table["status"] == "ok").all()


def test_cli_compare_prints_the_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`rsopt compare` prints one table per setting with the paired ratio to the baseline."""
    code = main(["compare", "--instance", "grid-11", "--methods", "gh,nearest", "--seeds", "1-2", "--deliveries",
                 "5", "--warmup", "300", "--out", str(tmp_path / "c"), "--workers", "1", "--quiet"])
    out = capsys.readouterr().out
    assert code == 0
    assert "grid-11, omega 0.5, deliveries 5, warmup 300" in out
    assert "1 (reference)" in out and "nearest" in out


@pytest.mark.parametrize("args, message", [
    (["--methods", "gh", "--seeds", "1"], "give --instance"),
    (["--instance", "nowhere", "--methods", "gh", "--seeds", "1"], "unknown instance"),
    (["--instance", "grid-11", "--methods", "gh:x=1", "--seeds", "1"], "unknown parameter"),
    (["--instance", "grid-11", "--methods", "gh", "--seeds", "3-1"], "empty"),
    (["--instance", "grid-11", "--methods", "gh", "--seeds", "1", "--omega", "2"], "--omega"),
    (["--instance", "grid-11", "--methods", "gh", "--seeds", "1", "--workers", "0"], "--workers"),
    (["--instance", "grid-11", "--methods", "gh", "--seeds", "1", "--run-timeout", "-1"], "--run-timeout"),
    (["--instance", "grid-11", "--methods", "gh", "--seeds", "1", "--engine", "warp"], "--engine"),
    (["--instance", "grid-11", "--methods", "gh", "--seeds", "1", "--vehicles", "0"], "impossible fleet"),
], ids=["no-instance", "unknown-instance", "unknown-parameter", "seeds-empty-range", "omega", "workers-0",
        "run-timeout-negative", "unknown-engine", "vehicles-0"])
def test_cli_compare_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str],
                               message: str) -> None:
    """Bad compare input is one line and exit code 2, before any run."""
    code = main(["compare", *args, "--out", str(tmp_path / "c"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("rsopt: error:") and message in err and "\n" not in err


def test_progress_lines_when_not_a_terminal(tmp_path: Path) -> None:
    """Without a terminal, progress is plain lines on stderr: one per finished run."""
    proc = _cli("compare", "--instance", "grid-11", "--methods", "gh,nearest", "--seeds", "1", "--deliveries",
                "4", "--warmup", "300", "--out", str(tmp_path / "c"), "--workers", "1",
                env={**os.environ, "PYTHONHASHSEED": "7"})
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    lines = [x for x in err.splitlines() if x.startswith("compare:")]
    assert lines[0] == "compare: 2 runs, 0 already finished"
    assert lines[1].startswith("compare: 1/2 gh on grid-11 seed 1: ok, WS ")
    assert lines[2].startswith("compare: 2/2 nearest on grid-11 seed 1: ok")


def test_same_seed_same_passengers_across_sweeps(tmp_path: Path) -> None:
    """Two sweeps of the same experiment give byte-identical passenger tables."""
    exp = small_experiment("rhc", "1")
    sweep(exp, tmp_path / "a", workers=1, progress=False)
    sweep(exp, tmp_path / "b", workers=2, progress=False)
    a = (tmp_path / "a" / "passengers.csv").read_bytes()
    assert a == (tmp_path / "b" / "passengers.csv").read_bytes()
    assert np.isfinite(pd.read_csv(tmp_path / "a" / "passengers.csv")["wait_s"]).any()


def test_key_follows_the_resolved_parameters_not_the_label() -> None:
    """A run's key changes with the method's resolved defaults, and not with a renamed label."""
    import dataclasses

    v = variant("rhc")
    spec = RunSpec("grid-11", v, 1, 0.5, SMALL)
    renamed = RunSpec("grid-11", dataclasses.replace(v, name="my-rhc"), 1, 0.5, SMALL)
    assert renamed.key == spec.key and renamed.variant.label == "my-rhc"
    other_preset = dataclasses.replace(v, parameters={**v.parameters, "mu": 0.1})
    assert RunSpec("grid-11", other_preset, 1, 0.5, SMALL).key != spec.key


def test_a_resume_under_another_sumo_release_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """SUMO runs made with one release are not resumed under another (it moves their outcomes): one line,
    exit 2, the folder untouched; under the same release the check lets the resume go on."""
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    doc = json.dumps({"format": 3, "settings": {}, "versions": {"eclipse-sumo": "0.0.1", "sumolib": "0.0.1"},
                      "runs": []})
    (out / "sweep.json").write_text(doc)
    (out / "runs" / "x.json").write_text("{}")
    args = ["compare", "--instance", "nyc-10x10", "--methods", "gh", "--seeds", "1", "--resume", "--out", str(out)]
    assert main([*args, "--engine", "sumo"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "made with eclipse-sumo 0.0.1" in err[0] and "--resume" in err[0]
    assert (out / "sweep.json").read_text() == doc
    SweepStore(out)._check_sumo_release({**package_versions(), **{p: "0.0.1" for p in SUMO_PACKAGES}})
