"""`rsopt compare` on a user's own network and trips: the command line, TOML and the workers.

A compare on files given by path works like one on a shipped instance: the same report lines as
`rsopt run`, rows that `rsopt run` repeats passenger for passenger, keys that follow the files'
content. Error cases are in the catalogue's form (:data:`CITY_ERRORS`: the exact command, a piece of
the one ``rsopt: error:`` line, exit code 2, the disk unchanged).
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pandas as pd
import pytest

from rsopt.cli import main
from rsopt.core.methods import variant
from rsopt.engines.base import RunOptions
from rsopt.experiment import spec as spec_module
from rsopt.experiment.executors import execute
from rsopt.experiment.spec import Experiment, RunSpec, user_instance
from rsopt.experiment.sweep import sweep
from tests.support.catalogue import MIDTOWN, case_argv, check_one_line, make_inputs
from tests.support.paths import ROOT
from tests.support.probe import snapshot
from tests.support.sweeps import outcome

DATA = ROOT / "instances" / "data"
TLC_HEAD = DATA / "yellow_tripdata_2016-01_head1999.csv.gz"
#: A box of lower Midtown (lon, lat) that most trips of the head file inside it are matched in.
BOX = (-74.008, -73.985, 40.738, 40.752)
#: The setting every run of these tests uses: resampled pairs, a short run, no warm-up.
SETTING = ["--rate", "4", "--end-time", "600", "--warmup", "0"]
CITY = ["compare", "--out", "{tmp}/cmp", "--methods", "gh", "--seeds", "1", "--quiet"]
CITY_NET = [*CITY, "--network", "{midtown}"]


def write_trips(path: Path, rows: int = 30, skip: int = 0) -> Path:
    """``rows`` trips of the shipped TLC head file with both ends in :data:`BOX`, from the ``skip``-th, as CSV."""
    df = pd.read_csv(TLC_HEAD)
    lo0, lo1, la0, la1 = BOX
    inside = (df.pickup_longitude.between(lo0, lo1) & df.pickup_latitude.between(la0, la1)
              & df.dropoff_longitude.between(lo0, lo1) & df.dropoff_latitude.between(la0, la1))
    df[inside].iloc[skip:skip + rows].to_csv(path, index=False)
    return path


def _report_lines(err: str) -> list[str]:
    """The lines on what reading the files kept and dropped (network and trips), as `rsopt run` prints them."""
    return [x for x in err.splitlines() if x.startswith(("rsopt: network ", "rsopt: trips "))]


def _records(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]


def _rerun(rec: dict, out: Path) -> pd.DataFrame:
    """The passengers of a record's own `rsopt run` command, run into ``out``."""
    words = shlex.split(rec["spec"]["rerun"].replace("--out DIR", f"--out {shlex.quote(str(out))}"))
    assert words[:2] == ["rsopt", "run"]
    assert main([*words[1:], "--quiet"]) == 0
    return pd.read_csv(out / "passengers.csv")


def _passengers_of(out: Path, variant_label: str, seed: int) -> pd.DataFrame:
    p = pd.read_csv(out / "passengers.csv")
    return p[(p["variant"] == variant_label) & (p["seed"] == seed)].reset_index(drop=True)


@pytest.mark.parametrize("workers", [1, 2])
def test_compare_on_own_files_matches_rsopt_run(workers: int, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """Every row of a compare on a network and trips given by path is the `rsopt run` of its recorded command."""
    trips = write_trips(tmp_path / "trips.csv")
    out = tmp_path / "cmp"
    assert main(["compare", "--network", str(MIDTOWN), "--trips", str(trips), *SETTING, "--methods", "gh,nearest",
                 "--seeds", "1-2", "--workers", str(workers), "--quiet", "--out", str(out)]) == 0
    compare_lines = _report_lines(capsys.readouterr().err)
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 4 and set(runs["status"]) == {"ok"}
    assert set(runs["instance"]) == {"custom:midtown"}
    assert set(runs["setting"]) == {"custom:midtown, omega 0.5, rate 4, end-time 600, warmup 0, measure cohort"}
    for k, rec in enumerate(_records(out)):
        row = rec["row"]
        assert rec["spec"]["rerun"].startswith(f"rsopt run --network {MIDTOWN} --trips {trips} ")
        alone = _rerun(rec, tmp_path / f"run{k}")
        ours = _passengers_of(out, row["variant"], row["seed"])[alone.columns]
        assert len(alone) == row["requests"] > 0
        pd.testing.assert_frame_equal(ours, alone)
    run_lines = _report_lines(capsys.readouterr().err)
    # The same lines as `rsopt run` prints: what the network and the trip file kept and dropped.
    assert compare_lines == run_lines[:2] and len(compare_lines) == 2
    assert compare_lines[1].startswith("rsopt: trips trips.csv: kept ") or compare_lines[1].startswith(
        f"rsopt: trips {trips}: kept ")


@pytest.mark.slow
@pytest.mark.cluster
def test_dask_workers_build_the_user_instance_from_its_files(tmp_path: Path) -> None:
    """On a Dask LocalCluster the workers rebuild the user's instance and give the rows of `--workers 1`."""
    distributed = pytest.importorskip("distributed")
    trips = write_trips(tmp_path / "trips.csv")
    opts = RunOptions(rate_per_min=4.0, end_time_s=600.0, warmup_s=0.0)
    ref, _ = user_instance(MIDTOWN, trips, options=opts)
    exp = Experiment(instances=(ref,), variants=(variant("gh", {}), variant("nearest", {})), seeds=(1, 2),
                     omegas=(0.5,), options=opts)
    one, _ = sweep(exp, tmp_path / "w1", workers=1, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        dask, _ = sweep(exp, tmp_path / "dask", scheduler=lc.scheduler_address, progress=False)
    assert set(one["status"]) == {"ok"} and len(one) == 4
    pd.testing.assert_frame_equal(outcome(one), outcome(dask))
    assert (tmp_path / "dask" / "passengers.csv").read_bytes() == (tmp_path / "w1" / "passengers.csv").read_bytes()


def test_network_without_trips_compares_like_rsopt_run(tmp_path: Path) -> None:
    """A network alone (Poisson demand at --rate) compares too, and its row is its `rsopt run`."""
    out = tmp_path / "cmp"
    assert main(["compare", "--network", str(MIDTOWN), *SETTING, "--vehicles", "5", "--methods", "gh",
                 "--seeds", "3", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    (rec,) = _records(out)
    assert rec["spec"]["rerun"].startswith(f"rsopt run --network {MIDTOWN} --method gh --seed 3 ")
    assert rec["row"]["vehicles"] == 5
    pd.testing.assert_frame_equal(_passengers_of(out, "gh", 3)[_rerun(rec, tmp_path / "run").columns],
                                  pd.read_csv(tmp_path / "run" / "passengers.csv"))


def test_a_changed_trip_file_is_another_instance_on_resume(tmp_path: Path) -> None:
    """`--resume` keeps the runs of unchanged files and redoes those of a changed file (keys follow the content)."""
    trips = write_trips(tmp_path / "trips.csv")
    out = tmp_path / "cmp"
    argv = ["compare", "--network", str(MIDTOWN), "--trips", str(trips), *SETTING, "--methods", "gh", "--seeds", "1",
            "--workers", "1", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    first = pd.read_csv(out / "runs.csv")
    record = next((out / "runs").glob("*.json"))
    stamp = record.stat().st_mtime_ns
    assert main([*argv, "--resume"]) == 0  # the same files: nothing is redone
    assert record.stat().st_mtime_ns == stamp
    assert pd.read_csv(out / "runs.csv")["key"].tolist() == first["key"].tolist()
    write_trips(trips, skip=25)  # other trips under the same path
    assert main([*argv, "--resume"]) == 0
    second = pd.read_csv(out / "runs.csv")
    assert second["key"].tolist() != first["key"].tolist()
    assert len(list((out / "runs").glob("*.json"))) == 2  # the old record stays; the table holds the new one
    assert second["status"].tolist() == ["ok"]


def test_a_worker_refuses_a_file_changed_since_the_sweep_was_planned(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A worker rebuilds a user's instance from its files only if their content is the one the spec names."""
    trips = write_trips(tmp_path / "trips.csv")
    opts = RunOptions(rate_per_min=4.0, end_time_s=300.0, warmup_s=0.0)
    ref, _ = user_instance(MIDTOWN, trips, options=opts)
    spec = RunSpec(ref.name, variant("gh", {}), 1, 0.5, opts, ref)
    monkeypatch.setattr(spec_module, "_BUILT", {})  # a fresh worker process: nothing built yet
    assert execute(spec)["row"]["status"] == "ok"
    write_trips(trips, skip=25)
    monkeypatch.setattr(spec_module, "_BUILT", {})
    status = execute(spec)["row"]["status"]
    assert status.startswith("error: InputError: instance custom:midtown: its files changed"), status


def test_the_key_follows_the_files_content_not_their_path(tmp_path: Path) -> None:
    """Copies of the same files under other paths give the same key; a shipped instance's identity is as before."""
    opts = RunOptions(rate_per_min=4.0, end_time_s=300.0, warmup_s=0.0)
    a = write_trips(tmp_path / "a.csv")
    (tmp_path / "b").mkdir()
    b = write_trips(tmp_path / "b" / "a.csv")
    specs = [RunSpec(r.name, variant("gh", {}), 1, 0.5, opts, r)
             for r, _ in (user_instance(MIDTOWN, p, options=opts) for p in (a, b))]
    assert specs[0].key == specs[1].key and specs[0].files != specs[1].files
    assert "files_sha256" in specs[0].identity()
    assert "files_sha256" not in RunSpec("grid-11", variant("gh", {}), 1, 0.5, opts).identity()


def test_toml_instances_tables(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`[[instances]]` tables: paths from the file's folder, a name as the label, their own fleet and rate."""
    folder = tmp_path / "study"
    (folder / "data").mkdir(parents=True)
    write_trips(folder / "data" / "trips.csv")
    (folder / "e.toml").write_text(f"""
title = "my city"
seeds = [1]
[options]
end_time_s = 600
warmup_s = 0
[[instances]]
network = "{MIDTOWN}"
trips = "data/trips.csv"
name = "lower-midtown"
rate_per_min = 4
vehicles = 5
[[instances]]
network = "{MIDTOWN}"
rate_per_min = 2
[[methods]]
method = "gh"
""")
    monkeypatch.chdir(tmp_path)  # not the file's folder: its relative paths are still found
    out = tmp_path / "cmp"
    assert main(["compare", "--config", "study/e.toml", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    runs = pd.read_csv(out / "runs.csv").set_index("instance")
    setting = "lower-midtown, omega 0.5, vehicles 5, rate 4, end-time 600, warmup 0, measure cohort"
    assert runs.loc["lower-midtown", "setting"] == setting
    assert runs.loc["lower-midtown", "vehicles"] == 5 and runs.loc["custom:midtown", "vehicles"] == 8
    assert runs.loc["custom:midtown", "rate_per_min"] == 2
    for k, rec in enumerate(_records(out)):
        alone = _rerun(rec, tmp_path / f"run{k}")
        ours = pd.read_csv(out / "passengers.csv")
        ours = ours[ours["instance"] == rec["row"]["instance"]].reset_index(drop=True)[alone.columns]
        pd.testing.assert_frame_equal(ours, alone)
    sweep = json.loads((out / "sweep.json").read_text())
    assert sweep["settings"]["instances"][0]["name"] == "lower-midtown"
    assert sweep["settings"]["instances"][0]["trips"] == str(folder / "data" / "trips.csv")


def _toml(body: str) -> str:
    return f'seeds = [1]\n{body}\n[[methods]]\nmethod = "gh"\n'


def city_inputs(tmp: Path) -> dict[str, str]:
    """The catalogue's files, trips inside the map, and the bad experiment files of :data:`CITY_ERRORS`."""
    files = make_inputs(tmp)
    files["trips"] = str(write_trips(tmp / "trips.csv"))
    net = f'network = "{MIDTOWN}"'
    own = {
        "toml_mixed": _toml(f'instances = ["grid-11", {{ {net} }}]'),
        "toml_table_key": _toml(f'[[instances]]\n{net}\nnetwrok = "x"'),
        "toml_table_rate": _toml(f'[[instances]]\n{net}\nrate = 4'),
        "toml_no_network": _toml('[[instances]]\ntrips = "trips.csv"'),
        "toml_both": _toml(f'[options]\nvehicles = 3\n[[instances]]\n{net}\nvehicles = 4'),
        "toml_missing_net": _toml('[[instances]]\nnetwork = "nope.net.xml"'),
        "toml_outside": _toml(f'[[instances]]\n{net}\ntrips = "outside.csv"'),
        "toml_fleet": _toml(f'[[instances]]\n{net}\nvehicles = 0'),
        "toml_name": _toml(f'[[instances]]\n{net}\nname = 3'),
        "toml_trips_relative": _toml(f'[[instances]]\n{net}\ntrips = "../trips.csv"'),
        "toml_end_in_warmup": _toml(f'[[instances]]\n{net}\nrate_per_min = 2\nend_time_s = 120'),
        "toml_twice": _toml(f'[[instances]]\n{net}\n[[instances]]\n{net}'),
    }
    for key, body in own.items():
        (tmp / f"{key}.toml").write_text(body)
        files[key] = str(tmp / f"{key}.toml")
    return files


#: (case id, argv, a piece of the one error line), as in :data:`tests.support.catalogue.CATALOGUE`.
CITY_ERRORS: list[tuple[str, list[str], str]] = [
    ("network-missing", [*CITY, "--network", "{tmp}/nope.net.xml"], "nope.net.xml': no such file"),
    ("network-malformed", [*CITY, "--network", "{not_xml}"], "not a readable SUMO network"),
    ("network-no-junctions", [*CITY, "--network", "{fake_gz}"], "no junctions or no edges"),
    ("trips-outside-the-map", [*CITY_NET, "--trips", "{outside}"], "no trip could be matched"),
    ("trips-missing", [*CITY_NET, "--trips", "{tmp}/nope.csv"], "nope.csv"),
    ("trips-bad-times", [*CITY_NET, "--trips", "{bad_time}"], "expected YYYY-MM-DD HH:MM:SS"),
    ("network-and-instance", [*CITY_NET, "--instance", "grid-11"], "give either --instance or --network, not both"),
    ("trips-without-network", [*CITY, "--instance", "grid-11", "--trips", "{trips}"], "--trips needs --network"),
    ("config-and-network", [*CITY[:3], "--config", "{toml_fleet}", "--network", "{midtown}"], "drop --network"),
    ("network-no-methods", ["compare", "--out", "{tmp}/cmp", "--network", "{midtown}", "--seeds", "1"],
     "give --methods"),
    ("network-end-in-warmup", [*CITY_NET, "--end-time", "120"], "ends within custom:midtown's 1200 s warm-up"),
    ("network-bad-fleet", [*CITY_NET, "--vehicles", "0"], "--vehicles 0"),
    ("network-into-a-run", [*CITY_NET, "--out", "{old_run}", "--resume"], "holds a run (summary.json)"),
    ("network-workers-0", [*CITY_NET, "--workers", "0"], "--workers 0 is not >= 1"),
    ("toml-mixed-forms", [*CITY[:3], "--config", "{toml_mixed}"], "mixes names and [[instances]] tables"),
    ("toml-table-unknown-key", [*CITY[:3], "--config", "{toml_table_key}"], "did you mean 'network'?"),
    ("toml-table-short-key", [*CITY[:3], "--config", "{toml_table_rate}"],
     "unknown key 'rate' (did you mean 'rate_per_min'?)"),
    ("toml-table-no-network", [*CITY[:3], "--config", "{toml_no_network}"], "[[instances]] #1: 'network' is missing"),
    ("toml-table-and-options", [*CITY[:3], "--config", "{toml_both}"],
     "'vehicles' is given both here and in [options]"),
    ("toml-network-missing", [*CITY[:3], "--config", "{toml_missing_net}"], "nope.net.xml': no such file"),
    ("toml-trips-outside", [*CITY[:3], "--config", "{toml_outside}"], "no trip could be matched"),
    ("toml-table-fleet", [*CITY[:3], "--config", "{toml_fleet}"], "[[instances]] #1 vehicles 0"),
    ("toml-table-name", [*CITY[:3], "--config", "{toml_name}"], "'name' 3 is not a label"),
    ("toml-trips-from-the-file-folder", [*CITY[:3], "--config", "{toml_trips_relative}"], "/../trips.csv"),
    ("toml-table-end-in-warmup", [*CITY[:3], "--config", "{toml_end_in_warmup}"], "[[instances]] #1 end_time_s 120"),
    ("toml-table-twice", [*CITY[:3], "--config", "{toml_twice}"],
     "#2: instance custom:midtown is given twice (give each table its own 'name')"),
]


@pytest.mark.parametrize(("args", "message"), [c[1:] for c in CITY_ERRORS], ids=[c[0] for c in CITY_ERRORS])
def test_city_error_case(args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The case ends with one `rsopt: error:` line naming the problem, exit 2, and nothing created or changed."""
    files = city_inputs(tmp_path)
    before = snapshot(tmp_path)
    code = main(case_argv(args, files))
    _, err = capsys.readouterr()
    check_one_line(code, err, message)
    assert snapshot(tmp_path) == before
