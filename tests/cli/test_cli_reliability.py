"""`rsopt run` at first contact and under stress: what it says it dropped, signals, reruns, determinism."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rsopt.cli import main
from tests.support.paths import ROOT
from tests.support.processes import rsopt_process

MIDTOWN = ROOT / "instances" / "data" / "midtown.net.xml.gz"
HEADER = ("tpep_pickup_datetime,tpep_dropoff_datetime,pickup_longitude,pickup_latitude,"
          "dropoff_longitude,dropoff_latitude\n")
TRIP = "-73.99176,40.74925,-73.98931,40.74381"  # a pickup and a drop-off inside midtown


def _mixed_trips(path: Path, *, far_day: bool = False) -> Path:
    rows = [f"2016-01-29 09:{m}:00,2016-01-29 09:{m + 9}:00,{TRIP}" for m in (20, 18, 10, 14, 12, 16)]  # unsorted
    rows += [f"noon,later,{TRIP}", "2016-01-29 09:11:00,2016-01-29 09:30:00,-73.90,40.85,-73.89,40.86"]
    if far_day:
        rows.append(f"2016-02-20 09:11:00,2016-02-20 09:30:00,{TRIP}")
    path.write_text(HEADER + "".join(r + "\n" for r in rows))
    return path


def test_reading_trips_says_what_was_kept_and_dropped(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A trips file with unreadable and outside rows runs, and one stderr line counts kept and dropped rows."""
    trips = _mixed_trips(tmp_path / "t.csv")
    code = main(["run", "--network", str(MIDTOWN), "--trips", str(trips), "--method", "gh", "--quiet",
                 "--end-time", "900", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 0
    assert "rsopt: trips t.csv: kept 6 of 8 rows; dropped: time missing or unreadable 1, outside the network " \
           "area 1" in err.splitlines()
    assert "span" not in err  # 10 minutes of trips: nothing to say about the period


def test_a_replay_of_several_days_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Trips spanning 22 days are replayed with a line that says so and suggests a window or --rate."""
    trips = _mixed_trips(tmp_path / "t.csv", far_day=True)
    code = main(["run", "--network", str(MIDTOWN), "--trips", str(trips), "--method", "gh", "--quiet",
                 "--end-time", "900", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 0
    assert "the trips span 22.0 days" in err and "--rate" in err and "window" in err


def test_a_rate_far_from_the_trips_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--rate far above the trips' real rate is named with the ratio and the real rate."""
    trips = _mixed_trips(tmp_path / "t.csv")
    code = main(["run", "--network", str(MIDTOWN), "--trips", str(trips), "--method", "nearest", "--quiet",
                 "--rate", "30", "--warmup", "0", "--end-time", "60", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 0
    assert "--rate 30/min is" in err and "times the trips' real rate" in err


def test_run_echoes_the_settings_it_was_not_given(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The first line names fleet, rate, warm-up, stop rule, seed and omega, given or not."""
    code = main(["run", "--instance", "grid-11", "--method", "nearest", "--quiet", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 0
    assert err.splitlines()[0] == ("rsopt: nearest on grid-11: 7 vehicles x 4 seats, 3 requests/min, warm-up 1200 s, "
                                   "stop after 30 measured deliveries, seed 1, omega 0.5, engine builtin")


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rsopt.cli", *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, **(env or {})}, check=False)


def test_a_run_folder_is_replaced_only_with_force(tmp_path: Path) -> None:
    """A second run into a folder holding a run is refused (files untouched) unless --force is given."""
    out = tmp_path / "r"
    base = ["run", "--instance", "grid-11", "--method", "nearest", "--deliveries", "5", "--quiet", "--out", str(out)]
    assert _cli(*base).returncode == 0
    before = _digest(out)
    again = _cli(*base, "--seed", "2")
    assert again.returncode == 2 and again.stderr.strip().splitlines() == [
        f"rsopt: error: --out {str(out)!r} holds a run already (summary.json): add --force to replace it, "
        "or give another folder"]
    assert _digest(out) == before
    forced = _cli(*base, "--seed", "2", "--force")
    assert forced.returncode == 0
    assert json.loads((out / "summary.json").read_text())["parameters"]["seed"] == 2


@pytest.mark.parametrize(("sig", "code", "reason"), [(signal.SIGTERM, 143, "stopped: SIGTERM"),
                                                     (signal.SIGINT, 130, "interrupted")])
def test_a_signal_writes_a_valid_partial_run(sig: signal.Signals, code: int, reason: str, tmp_path: Path) -> None:
    """SIGTERM and SIGINT mid-run both write a valid partial run (exit 143 / 130) whose end reason says so."""
    out = tmp_path / "r"
    proc = rsopt_process("run", "--instance", "grid-11", "--method", "nearest", "--end-time", "500000", "--quiet",
                         "--out", str(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not out.is_dir() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)  # the folder is created right before the simulation starts
        time.sleep(1.0)
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["end_reason"] == reason
    assert 0 < summary["end_time_s"] < 500000
    assert (out / "passengers.csv").read_text().startswith("passenger")
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary file left
    assert "partial run" in stdout


def test_same_seed_same_passengers_across_hash_seeds(tmp_path: Path) -> None:
    """gh and rhc give byte-identical passengers.csv under two PYTHONHASHSEED values."""
    script = ("import sys; from rsopt.cli import main\n"
              "for m in ('gh', 'rhc'):\n"
              "    assert main(['run', '--instance', 'grid-11', '--method', m, '--deliveries', '5', '--warmup', '0',"
              " '--seed', '3', '--quiet', '--out', sys.argv[1] + '/' + m]) == 0\n")
    for hash_seed in ("0", "4242"):
        proc = subprocess.run([sys.executable, "-c", script, str(tmp_path / hash_seed)], capture_output=True,
                              text=True, timeout=120, env={**os.environ, "PYTHONHASHSEED": hash_seed}, check=False)
        assert proc.returncode == 0, proc.stderr
    for method in ("gh", "rhc"):
        a, b = ((tmp_path / h / method / "passengers.csv").read_bytes() for h in ("0", "4242"))
        assert a == b, method


def test_compare_passengers_do_not_depend_on_workers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`rsopt compare` writes the same passengers.csv with one worker and with two."""
    tables = []
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}"
        code = main(["compare", "--instance", "grid-11", "--methods", "gh,nearest", "--seeds", "1-2",
                     "--deliveries", "5", "--workers", workers, "--quiet", "--out", str(out)])
        assert code == 0
        tables.append((out / "passengers.csv").read_bytes())
    capsys.readouterr()
    assert tables[0] == tables[1]


def test_atomic_path_keeps_the_old_file_when_the_writer_fails(tmp_path: Path) -> None:
    """A writer that dies half-way through leaves the old file and no temporary file."""
    from rsopt.experiment.files import atomic_path

    target = tmp_path / "fig.png"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("killed")
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["fig.png"]
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"new")
    assert target.read_bytes() == b"new" and [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_sigkill_mid_run_leaves_no_partial_file(tmp_path: Path) -> None:
    """SIGKILL during a run leaves no run file and no temporary file (files are written whole, at the end)."""
    out = tmp_path / "r"
    proc = rsopt_process("run", "--instance", "grid-11", "--method", "nearest", "--end-time", "500000", "--quiet",
                         "--out", str(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not out.is_dir() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(0.5)
        proc.kill()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert list(out.iterdir()) == []


@pytest.mark.sumo
def test_the_sumo_engine_repeats_byte_for_byte(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two `rsopt run --engine sumo` runs with the same seed write the same passengers.csv."""
    pytest.importorskip("libsumo")
    tables = []
    for k in range(2):
        out = tmp_path / f"s{k}"
        code = main(["run", "--engine", "sumo", "--instance", "grid-11", "--method", "gh", "--vehicles", "3",
                     "--end-time", "600", "--warmup", "0", "--quiet", "--out", str(out)])
        assert code == 0
        tables.append((out / "passengers.csv").read_bytes())
    capsys.readouterr()
    assert tables[0] == tables[1] and tables[0].count(b"\n") > 10
