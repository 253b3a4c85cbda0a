"""Defects of the commands themselves: every input error before the progress or settings line."""

from __future__ import annotations

from pathlib import Path

import pytest

from rsopt.cli import main


def _one_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rsopt: error: "), err
    return err[0]


@pytest.mark.parametrize(("flags", "says"), [
    (["--omega", "2"], "--omega 2 is not in [0, 1]"),
    (["--bin", "0"], "--bin 0 is not a number of seconds in [1, 604800]"),
    (["--bin", "0.001"], "--bin 0.001 is not a number of seconds in [1, 604800]"),
    (["--method", "nosuch"], "unknown method 'nosuch'"),
    (["--method", "gh:nope=1"], "unknown parameter 'nope'"),
    (["--end-time", "300"], "ends within grid-11's 1200 s warm-up"),
], ids=["omega", "bin", "tiny-bin", "method", "parameter", "end-time-in-warmup"])
def test_calibrate_checks_its_flags_before_it_runs(flags: list[str], says: str, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "times.csv"
    args = ["calibrate", "--instance", "grid-11", "--engine", "builtin", "--end-time", "1500", *flags,
            "--out", str(out)]
    assert main(args) == 2
    assert says in _one_error(capsys)
    assert not out.exists()


def test_calibrate_refuses_an_out_it_cannot_write_before_any_run(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "no-such-folder" / "times.csv"
    assert main(["calibrate", "--instance", "grid-11", "--engine", "builtin", "--out", str(out)]) == 2
    assert "cannot write there" in _one_error(capsys)


@pytest.mark.parametrize("engine", ["builtin", "sumo"])
def test_a_bad_travel_times_file_is_refused_before_the_settings_line(engine: str, tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    times = tmp_path / "times.csv"
    times.write_text("edge,from_s,to_s,time_s\nnope,0,900,5\n")
    out = tmp_path / "run"
    assert main(["run", "--instance", "grid-11", "--method", "gh", "--engine", engine, "--end-time", "1500",
                 "--travel-times", f"file:{times}", "--out", str(out)]) == 2
    assert "none of its 1 edges is an edge of network 'grid-11'" in _one_error(capsys)
    assert not out.exists()
