"""The hostile probe (docs/reliability.md): each defect it found, pinned as it behaves now.

Error cases are in the catalogue's form (the exact command, a piece of the one ``rsopt: error:`` line,
exit code 2, the disk unchanged: :data:`PROBE`); the others state what happens instead.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import rsopt.experiment.sweep as sweep_module
from rsopt.cli import _Sigterm, main
from rsopt.engines.sumo.netfile import read_sumo_network
from tests.support.catalogue import NET, RUN, case_argv, check_one_line
from tests.support.probe import PROBE, probe_inputs, snapshot
from tests.support.processes import rsopt_process


@pytest.mark.parametrize(("args", "message"), [c[1:] for c in PROBE], ids=[c[0] for c in PROBE])
def test_probe_case(args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The case ends with one `rsopt: error:` line naming the problem, exit 2, and nothing created or changed."""
    if "{fifo}" in args and not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this system")
    files = probe_inputs(tmp_path)
    before = snapshot(tmp_path)
    code = main(case_argv(args, files))
    _, err = capsys.readouterr()
    check_one_line(code, err, message)
    assert snapshot(tmp_path) == before


def _passengers(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "passengers.csv")


def test_a_run_with_no_passenger_is_a_valid_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Probe 1: a run in which nobody requests writes its files, empty metrics, exit 0 (it crashed)."""
    for k, extra in enumerate((["--end-time", "1"], ["--end-time", "0.5"], ["--rate", "1e-9", "--end-time", "60"])):
        out = tmp_path / f"r{k}"
        assert main([*case_argv(RUN, {"tmp": str(tmp_path)}), "--instance", "grid-11", "--warmup", "0", "--quiet",
                     "--out", str(out), *extra]) == 0
        assert len(_passengers(out)) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["measured"] == 0 and summary["WS"] is None and summary["W_min"]["mean"] is None
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("variant", ["semicolon", "iso"])
def test_trips_with_semicolons_or_iso_times_read_like_the_plain_file(variant: str, tmp_path: Path) -> None:
    """Smaller ones: a `;`-separated file and ISO 8601 times (`2016-01-01T00:00:03`) read as the plain CSV."""
    files = probe_inputs(tmp_path)
    outs = {}
    for name in ("plain", variant):
        outs[name] = tmp_path / f"out-{name}"
        assert main([*case_argv(NET, files), "--trips", files[name], "--quiet", "--out", str(outs[name])]) == 0
    assert _passengers(outs["plain"]).equals(_passengers(outs[variant]))


@pytest.mark.parametrize("omega", ["0", "-0", "5e-324", "1"])
@pytest.mark.parametrize("method", ["rhc", "rhc-paper", "fh-milp"])
def test_the_ends_of_omega_serve_everyone(method: str, omega: str, tmp_path: Path) -> None:
    """Probe 8: at omega 0 (waiting weighs nothing) and 1 methods still serve; they served no one at 0."""
    out = tmp_path / "run"
    assert main([*case_argv(RUN, {"tmp": str(tmp_path)}), "--instance", "grid-11", "--method", method,
                 "--omega", omega, "--deliveries", "10", "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["measured"] == 10 and summary["end_reason"] == "10 measured deliveries"
    assert summary["omega"] == float(omega)  # the metrics keep the omega given


def _ring_net(speeds: dict[str, str]) -> str:
    """A SUMO network of four junctions on a square, both ways round, with the given lane speeds."""
    xy = {"a": (0, 0), "b": (100, 0), "c": (100, 100), "d": (0, 100)}
    ring = ["a", "b", "c", "d"]
    edges = []
    for k, u in enumerate(ring):
        v = ring[(k + 1) % 4]
        for f, t in ((u, v), (v, u)):
            eid = f"{f}{t}"
            (x0, y0), (x1, y1) = xy[f], xy[t]
            edges.append(f'<edge id="{eid}" from="{f}" to="{t}" priority="1"><lane id="{eid}_0" index="0" '
                         f'speed="{speeds.get(eid, "13.9")}" length="100" shape="{x0},{y0} {x1},{y1}"/></edge>')
    junctions = [f'<junction id="{n}" type="priority" x="{x}" y="{y}" incLanes="" intLanes="" shape=""/>'
                 for n, (x, y) in xy.items()]
    return ('<net version="1.9"><location netOffset="0,0" convBoundary="0,0,100,100" origBoundary="0,0,100,100" '
            'projParameter="!"/>' + "".join(edges) + "".join(junctions) + "</net>\n")


def test_an_edge_of_speed_zero_is_closed_not_unlimited(tmp_path: Path) -> None:
    """Smaller one: a lane with speed="0" is dropped as closed to traffic (it was read as no speed limit)."""
    path = tmp_path / "ring.net.xml"
    path.write_text(_ring_net({"ab": "0"}))
    net = read_sumo_network(path, min_scc_nodes=2)
    assert "ab" not in net.edge_ids and len(net.edge_ids) == 7
    assert bool(np.all(np.isfinite(net.edge_speed)))
    assert net.report is not None and ("speed 0 (closed to traffic)", 1) in net.report.reasons


SWEEP = ["compare", "--instance", "grid-11", "--methods", "gh", "--seeds", "1", "--end-time", "300", "--warmup", "0",
         "--quiet", "--workers", "1"]


@pytest.mark.parametrize("extra", [["--run-timeout", "inf"], ["--run-timeout", "1e300", "--workers", "2"]],
                         ids=["inf", "1e300-workers-2"])
def test_an_endless_run_timeout_is_no_limit(extra: list[str], tmp_path: Path) -> None:
    """Probe 6: --run-timeout inf or 1e300 means no limit (setitimer overflowed, the workers died)."""
    out = tmp_path / "cmp"
    assert main([*SWEEP, "--out", str(out), *extra]) == 0
    runs = pd.read_csv(out / "runs.csv")
    assert list(runs["status"]) == ["ok"]


def test_an_endless_run_timeout_in_toml_is_no_limit(tmp_path: Path) -> None:
    """Probe 6, TOML: run_timeout = inf runs the sweep."""
    files = probe_inputs(tmp_path)
    out = tmp_path / "cmp"
    assert main(["compare", "--config", files["toml_inf_timeout"], "--out", str(out), "--quiet", "--workers", "1"]) == 0
    assert list(pd.read_csv(out / "runs.csv")["status"]) == ["ok"]


@pytest.mark.cluster
def test_a_bad_scheduler_leaves_the_disk_as_it_was(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Probe 10: an unusable --scheduler is refused before the folder is touched, even with --force."""
    pytest.importorskip("distributed")
    fresh = tmp_path / "fresh"
    assert main([*SWEEP, "--out", str(fresh), "--scheduler", "nosuch://x"]) == 2
    assert not fresh.exists()
    done = tmp_path / "done"
    assert main([*SWEEP, "--out", str(done)]) == 0
    before = snapshot(done)
    capsys.readouterr()
    assert main([*SWEEP, "--out", str(done), "--force", "--scheduler", "nosuch://x"]) == 2
    check_one_line(2, capsys.readouterr().err, "--scheduler 'nosuch://x': cannot reach the Dask scheduler")
    assert snapshot(done) == before


def test_a_toml_file_with_a_byte_order_mark_is_read(tmp_path: Path) -> None:
    """Smaller one: a TOML file that begins with a UTF-8 byte-order mark reads as without it."""
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + b'instances = ["grid-11"]\nseeds = [1]\n[options]\nend_time_s = 300.0\n'
                     b'warmup_s = 0.0\n[[methods]]\nmethod = "gh"\n')
    assert main(["compare", "--config", str(path), "--out", str(tmp_path / "cmp"), "--quiet", "--workers", "1"]) == 0


def test_resume_redoes_a_record_edited_by_hand(tmp_path: Path) -> None:
    """Smaller one: --resume checks a record's own values, not only its passengers (an edit is redone)."""
    out = tmp_path / "cmp"
    assert main([*SWEEP, "--out", str(out)]) == 0
    rec_path = next((out / "runs").glob("*.json"))
    rec = json.loads(rec_path.read_text())
    true_ws = rec["row"]["weighted_sum"]
    rec["row"]["weighted_sum"] = 0.000001
    rec_path.write_text(json.dumps(rec))
    assert main([*SWEEP, "--out", str(out), "--resume"]) == 0
    assert pd.read_csv(out / "runs.csv")["weighted_sum"].iloc[0] == pytest.approx(true_ws, rel=1e-5)


def test_a_full_disk_writes_no_run_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """Probe 16: when the disk fills while the run files are written, the folder keeps the old run whole."""
    out = tmp_path / "run"
    args = [*case_argv(RUN, {"tmp": str(tmp_path)}), "--instance", "grid-11", "--end-time", "300", "--warmup", "0",
            "--quiet", "--out", str(out)]
    assert main(args) == 0
    before = snapshot(out)
    real = os.fdopen
    calls = {"n": 0}

    def fill_up(fd: int, *a: object, **k: object) -> object:
        calls["n"] += 1
        if calls["n"] == 3:  # the third file of the run finds the disk full
            os.close(fd)
            raise OSError(28, "No space left on device")
        return real(fd, *a, **k)

    monkeypatch.setattr("rsopt.experiment.files.os.fdopen", fill_up)
    capsys.readouterr()
    assert main([*args, "--force", "--seed", "2"]) == 2
    check_one_line(2, capsys.readouterr().err.split("\n", 1)[-1], "No space left on device); nothing was written")
    assert snapshot(out) == before


def test_ctrl_c_while_the_run_files_are_written_waits_for_them(monkeypatch: pytest.MonkeyPatch) -> None:
    """Probe 2: SIGINT, like SIGTERM, waits while files are written (it mixed two runs' files)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)  # as from a terminal, whatever ours is
    try:
        term = _Sigterm(KeyboardInterrupt)
        with term.deferred():
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGTERM)
            written = True  # reached: neither signal broke into the block
        assert written and term.interrupted and term.received
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, old)


def _descendants(pid: int) -> set[int]:
    """The processes below ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for path in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = path.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(path.parent.name))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


LONG_SWEEP = ["compare", "--instance", "grid-11", "--methods", "gh,nearest", "--seeds", "1-4", "--end-time",
              "400000", "--warmup", "0", "--quiet", "--run-timeout", "600"]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_pool_workers_die_with_a_killed_sweep(tmp_path: Path) -> None:
    """Probe 7: after SIGKILL of `compare --workers 2`, its workers, fork server and tracker end (they lived on)."""
    out = tmp_path / "cmp"
    proc = rsopt_process(*LONG_SWEEP, "--workers", "2", "--out", str(out), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        below: set[int] = set()
        while time.monotonic() < deadline and len(below) < 3:  # the fork server and two workers, at least
            time.sleep(0.2)
            below = _descendants(proc.pid)
        assert len(below) >= 3, below
    finally:
        proc.kill()
        proc.wait(timeout=30)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(p) for p in below):
        time.sleep(0.2)
    assert not [p for p in below if _alive(p)]


def test_a_second_sweep_in_the_same_folder_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Probe 17: one sweep per folder at a time: a second one (even with --resume) is refused in one line."""
    out = tmp_path / "cmp"
    proc = rsopt_process(*LONG_SWEEP, "--workers", "1", "--out", str(out), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (out / "sweep.json").exists():
            time.sleep(0.1)
        for extra in ([], ["--resume"]):
            capsys.readouterr()
            assert main([*LONG_SWEEP, "--workers", "1", "--out", str(out), *extra]) == 2
            check_one_line(2, capsys.readouterr().err, "is in use by another rsopt command (pid")
    finally:
        proc.kill()
        proc.wait(timeout=30)


def test_ctrl_c_while_rsopt_loads_is_one_line(tmp_path: Path) -> None:
    """Probe 11: Ctrl-C in the first second (imports, the parser) ends with one line and 130, no traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "rsopt.launch", "instances"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=lambda: signal.signal(signal.SIGINT,
                                                                                               signal.SIG_DFL))
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the command finished before the signal came")
    # 130, or killed by the SIGINT Python sends itself on the way out: a shell shows 130 for both.
    assert proc.returncode in (130, -signal.SIGINT) and err.strip() == "rsopt: interrupted", err


def test_a_signal_while_the_tables_are_written_waits_for_them(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    """Probe 18: SIGTERM while compare writes its tables and report waits for them, then exits 143 with a hint."""
    real = sweep_module.write_figures

    def figures_then_signal(*a: object, **k: object) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        real(*a, **k)

    monkeypatch.setattr(sweep_module, "write_figures", figures_then_signal)
    out = tmp_path / "cmp"
    assert main([*SWEEP, "--out", str(out)]) == 143
    for name in ("runs.csv", "passengers.csv", "report.md"):
        assert (out / name).is_file(), name
    assert "add --resume to finish" in capsys.readouterr().err
