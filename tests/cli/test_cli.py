"""The ``rsopt`` command: instances listing, run files, determinism, and the bad-input catalogue."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from rsopt.cli import _for_command_line, main
from rsopt.core.errors import InputError
from rsopt.core.model import Decision, Event, Fleet, Objective, Requests, RunSetup, StateView
from rsopt.core.network import node_point
from rsopt.core.records import StopRule
from rsopt.engines.builtin import simulate
from tests.support.networks import line_graph
from tests.support.paths import ROOT

TLC_HEADER = ("tpep_pickup_datetime,tpep_dropoff_datetime,pickup_longitude,pickup_latitude,"
              "dropoff_longitude,dropoff_latitude\n")
MIDTOWN = ROOT / "instances" / "data" / "midtown.net.xml.gz"


def run_cli(args: Sequence[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_instances_lists_the_four_instances(capsys: pytest.CaptureFixture[str]) -> None:
    """`rsopt instances --json` lists the shipped instances with their sizes."""
    code, out, _ = run_cli(["instances", "--json"], capsys)
    assert code == 0
    rows = {r["name"]: r for r in json.loads(out)}
    assert {"aa-downtown", "nyc-10x10", "nyc-midtown", "grid-11"} <= set(rows)
    for r in rows.values():
        assert r["junctions"] > 0 and r["edges"] > 0 and r["diameter_m"] > 0
    assert rows["grid-11"]["diameter_m"] == pytest.approx(3000.0)


def test_run_writes_files_and_repeats_byte_for_byte(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two runs with the same seed give the same passengers.csv and the same summary apart from "wall"."""
    outs = []
    for k in range(2):
        out = tmp_path / f"r{k}"
        code, stdout, _ = run_cli(["run", "--instance", "nyc-10x10", "--method", "nearest", "--seed", "1",
                                   "--omega", "0.5", "--out", str(out), "--deliveries", "20"], capsys)
        assert code == 0 and "20 measured deliveries" in stdout
        outs.append(out)
    a, b = outs
    assert (a / "passengers.csv").read_bytes() == (b / "passengers.csv").read_bytes()
    sa, sb = (json.loads((o / "summary.json").read_text()) for o in outs)
    assert sa.pop("wall") and sb.pop("wall")
    assert sa == sb
    assert sa["parameters"]["seed"] == 1 and "numpy" in sa["versions"]
    assert (a / "decisions.csv").read_text().splitlines()[0].startswith("epoch,time,kind,n_events,wall_s")


def _bad_files(tmp: Path) -> dict[str, Path]:
    files = {
        "empty_net": tmp / "empty.net.xml",
        "not_xml": tmp / "junk.net.xml",
        "truncated_gz": tmp / "cut.net.xml.gz",
        "missing_cols": tmp / "cols.csv",
        "header_only": tmp / "header.csv",
        "outside": tmp / "outside.csv",
    }
    files["empty_net"].write_text("")
    files["not_xml"].write_text("this is not xml {")
    files["truncated_gz"].write_bytes(MIDTOWN.read_bytes()[:3000])
    files["missing_cols"].write_text("tpep_pickup_datetime,pickup_longitude\n2016-01-29 09:18:19,-73.99\n")
    files["header_only"].write_text(TLC_HEADER)
    files["outside"].write_text(TLC_HEADER + "2016-01-29 09:18:19,2016-01-29 09:30:00,-73.90,40.85,-73.89,40.86\n")
    return files


BAD = [
    (["--network", "{tmp}/nope.net.xml"], "nope.net.xml': no such file"),
    (["--network", "{empty_net}"], "not a readable SUMO network"),
    (["--network", "{not_xml}"], "not a readable SUMO network"),
    (["--network", "{truncated_gz}"], "not a readable SUMO network"),
    (["--network", "{tmp}/roads.shp"], "unknown type"),
    (["--network", str(MIDTOWN), "--trips", "{missing_cols}"], "missing column"),
    (["--network", str(MIDTOWN), "--trips", "{header_only}"], "no data rows"),
    (["--network", str(MIDTOWN), "--trips", "{outside}"], "no trip could be matched"),
    (["--network", str(MIDTOWN), "--trips", "{tmp}"], "a folder, not a file"),
    (["--trips", "{outside}"], "--trips needs --network"),
    (["--instance", "grid-11", "--network", str(MIDTOWN)], "either --instance or --network"),
    (["--instance", "atlantis"], "unknown instance 'atlantis'"),
    (["--instance", "grid-11", "--method", "teleport"], "unknown method 'teleport'"),
    (["--instance", "grid-11", "--vehicles", "0"], "impossible fleet"),
    (["--instance", "grid-11", "--capacity", "0"], "--capacity 0"),
    (["--instance", "grid-11", "--rate", "-3"], "--rate -3.0"),
    (["--instance", "grid-11", "--omega", "2"], "--omega 2.0"),
    (["--instance", "grid-11", "--end-time", "-5"], "--end-time -5.0"),
    (["--instance", "grid-11", "--deliveries", "0"], "--deliveries 0"),
    (["--instance", "grid-11", "--end-time", "100", "--warmup", "500"], "is not before --end-time"),
    (["--instance", "grid-11", "--out", ""], "--out is empty"),
    (["--instance", "grid-11", "--out", "{missing_cols}"], "cannot write there"),
]
BAD_IDS = ["net-missing", "net-empty", "net-not-xml", "net-truncated-gz", "net-unknown-type", "trips-missing-column",
           "trips-header-only", "trips-outside", "trips-folder", "trips-without-network", "instance-and-network",
           "unknown-instance", "unknown-method", "vehicles-0", "capacity-0", "rate-negative", "omega-above-1",
           "end-time-negative", "deliveries-0", "warmup-after-end", "out-empty", "out-not-writable"]


@pytest.mark.parametrize(("args", "message"), BAD, ids=BAD_IDS)
def test_bad_input_is_one_line_and_exit_2(args: list[str], message: str, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Each bad input ends with one `rsopt: error:` line naming the input and the problem, exit code 2."""
    files = _bad_files(tmp_path)
    subst = {k: str(v) for k, v in files.items()} | {"tmp": str(tmp_path)}
    argv = ["run", "--method", "nearest", "--out", str(tmp_path / "out")]
    argv += [a.format(**subst) for a in args]  # a later option wins: --method and --out are overridable
    code, out, err = run_cli(argv, capsys)
    assert code == 2, (argv, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rsopt: error: "), err
    assert message in lines[0], lines[0]
    assert "Traceback" not in err


class _Interrupting:
    """Raises KeyboardInterrupt at its third decision, as a user's Ctrl-C would mid-run."""

    name = "interrupting"
    node_arrival_epochs = False

    def __init__(self) -> None:
        self.calls = 0

    def start(self, setup: RunSetup) -> None:
        pass

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        self.calls += 1
        if self.calls == 3:
            raise KeyboardInterrupt
        return None


def test_interrupted_run_keeps_what_was_simulated() -> None:
    """Ctrl-C ends a run with a partial result (its events so far), not with nothing."""
    net = line_graph(3, length=100.0)
    req = Requests(np.array([1.0, 2.0, 3.0, 4.0]), (node_point(0),) * 4, (node_point(2),) * 4)
    res = simulate(net, Fleet([4], [10.0], (node_point(1),)), req, _Interrupting(), Objective(),
                   stop=StopRule(end_time=100.0))
    assert str(res.end_reason) == "interrupted" and "interrupted" in res.notes[0]
    assert (res.events["event"] == "request").sum() == 2


@pytest.mark.parametrize(("error", "line"), [
    (InputError("vehicles 0: an impossible fleet", param="vehicles"), "--vehicles 0: an impossible fleet"),
    (InputError("rate_per_min 1e+06 is more than 600", param="rate_per_min"), "--rate 1e+06 is more than 600"),
    (InputError("warmup_s 500 s is not before end_time_s 100 s", param="warmup_s", mentions=("end_time_s",)),
     "--warmup 500 s is not before --end-time 100 s"),
    (InputError("out '/runs/force x' holds a run already: add force to replace it", param="out",
                mentions=("force",)), "--out '/runs/force x' holds a run already: add --force to replace it"),
    (InputError("scheduler 'tcp://h:1': cannot reach the Dask scheduler", param="scheduler"),
     "--scheduler 'tcp://h:1': cannot reach the Dask scheduler"),
    (InputError("unknown instance 'vehicles'"), "unknown instance 'vehicles'"),
], ids=["vehicles", "rate", "warmup-mentions-end-time", "out-mentions-force", "scheduler", "no-parameter"])
def test_library_parameters_become_flags(error: InputError, line: str) -> None:
    """The CLI calls a library error's parameters by their flags, and leaves quoted values and prose alone."""
    assert _for_command_line(error) == line
