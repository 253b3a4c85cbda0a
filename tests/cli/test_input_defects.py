"""Defects of value ranges and parsers: every bad value is one line and exit 2 before anything runs.

Each case goes through ``rsopt.cli.main``: one ``rsopt: error:`` line on stderr, exit code 2, nothing written.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rsopt.cli import main
from rsopt.core.methods import parse_variant
from rsopt.core.params import format_value
from rsopt.core.traveltimes import parse_travel_times

RUN = ["run", "--instance", "grid-11", "--warmup", "0", "--end-time", "60", "--quiet"]


def _one_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rsopt: error: "), err
    return err[0]


def _refused(args: list[str], says: str, out: Path, capsys: pytest.CaptureFixture[str]) -> str:
    assert main([*args, "--out", str(out)]) == 2
    line = _one_error(capsys)
    assert says in line, line
    assert not out.exists()
    return line


# ------------------------------------------------------------------------------------- method durations
@pytest.mark.parametrize(("method", "says"), [
    ("rtv:batch_s=1e-9", "rtv: batch_s 1e-09 is not a number in [1, 3600] s"),
    ("rtv:batch_s=1e9", "rtv: batch_s 1000000000 is not a number in [1, 3600] s"),
    ("rtv:max_wait_s=1e300", "rtv: max_wait_s 1e300 is not a number in (0, 86400] s"),
    ("rtv:max_delay_s=1e300", "rtv: max_delay_s"),
    ("rtv:unassigned_s=1e300", "rtv: unassigned_s"),
    ("rtv:time_limit_s=1e300", "rtv: time_limit_s"),
    ("rtv:tie_s=1e300", "rtv: tie_s 1e300 is not a number in [0, 1] s"),
    ("rtv:age_weight=1e300", "rtv: age_weight 1e300 is not a number in [0, 100]"),
    ("fh-milp:period=1e-9", "fh-milp: period 1e-09 is not a number in [1, 3600] s"),
    ("fh-milp:horizon=1e300", "fh-milp: horizon 1e300 is not a number in [1, 86400] s"),
    ("fh-milp:horizon=1e-300", "fh-milp: horizon"),
    ("fh-milp:keep_bonus=1e300", "fh-milp: keep_bonus"),
    ("rhc:discount_scale=1e-300", "RHC discount_scale 1e-300 is not a number in [1, 604800] s"),
    ("rhc:D_m=1e-300", "RHC D_m 1e-300 is not a number in [1, 10000000] m"),
    ("rhc:ride_charge=1e300", "RHC ride_charge 1e300 is not a number in [0, 10]"),
], ids=lambda x: x if ":" in x and "is not" not in x else "")
def test_a_duration_out_of_its_bounds_is_refused_before_the_run(method: str, says: str, tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    """Once: ``rtv:batch_s=1e-9`` passed the check and the run died with a policy error (exit 1)."""
    _refused([*RUN, "--method", method], says, tmp_path / "run", capsys)


def test_compare_refuses_a_bad_duration_before_any_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Once: an error row in the report and exit 0."""
    _refused(["compare", "--instance", "grid-11", "--methods", "gh,rtv:batch_s=1e-9", "--seeds", "1", "--quiet"],
             "rtv: batch_s 1e-09 is not a number in [1, 3600] s", tmp_path / "cmp", capsys)


def test_the_bounds_keep_the_defaults_and_the_shipped_values(tmp_path: Path) -> None:
    """The values the docs and the records use are inside the bounds."""
    for text in ("rtv:batch_s=1+max_delay_s=1+time_limit_s=1e-9+tie_s=0", "rtv:batch_s=3600+age_weight=100",
                 "fh-milp:period=15+horizon=5", "rhc:discount_scale=18000+D_m=10+ride_charge=2", "rhc:D_m=none"):
        parse_variant(text)


# ------------------------------------------------------------------------------------- check-method
@pytest.mark.parametrize("seed", ["-1", "-100"])
def test_check_method_refuses_a_negative_seed(seed: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Once: a numpy traceback (``expected non-negative integer``)."""
    assert main(["check-method", "gh", "--engine", "builtin", "--seed", seed]) == 2
    assert f"--seed {seed} is not an integer >= 0" in _one_error(capsys)
    assert capsys.readouterr().out == ""


# ------------------------------------------------------------------------------------- times files
@pytest.mark.parametrize(("body", "says"), [
    ("edge,from_s,to_s,time_s\n0to1,0,900,1e300\n", "row 1, edge '0to1': time_s 1e+300 is more than a day"),
    ("edge,from_s,to_s,time_s\n0to1,0,900,20\n1to0,0,900,1e-300\n",
     "row 2, edge '1to0': time_s 1e-300 is less than the edge's 1.5 s at 100 m/s"),
    ("edge,from_s,to_s,time_s\n0to1,0,900,20\n0to1,0,900,40\n",
     "edge '0to1': row 1 [0, 900) s and row 2 [0, 900) s both give a time for the same bin"),
    ("edge,from_s,to_s,time_s\n0to1,600,1800,40\n1to0,0,900,20\n0to1,0,900,20\n",
     "edge '0to1': row 3 [0, 900) s and row 1 [600, 1800) s give times for overlapping bins"),
    ("edge,time_s\n0to1,20\n0to1,30\n", "row 1 [-inf, inf) s and row 2 [-inf, inf) s both give a time"),
    ('<meandata><interval begin="0" end="900"><edge id="0to1" traveltime="20"/></interval>'
     '<interval begin="600" end="1200"><edge id="0to1" traveltime="30"/></interval></meandata>\n',
     "interval 1 [0, 900) s and interval 2 [600, 1200) s give times for overlapping bins"),
    ('<meandata><interval end="900"><edge id="0to1" traveltime="20"/></interval></meandata>\n',
     "interval 1, edge '0to1': from_s nan or to_s 900.0 is not a number"),
], ids=["huge", "tiny", "duplicate", "overlap", "no-bins-twice", "xml-overlap", "xml-no-begin"])
def test_a_bad_times_file_is_refused_naming_the_row(body: str, says: str, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """Once: 1e300 s and 1e-300 s were taken (300-digit errors, nan), and of two rows for a bin the last won."""
    times = tmp_path / ("times.xml" if body.startswith("<") else "times.csv")
    times.write_text(body)
    line = _refused([*RUN, "--method", "gh", "--travel-times", f"file:{times}"], says, tmp_path / "run", capsys)
    assert str(times) in line


def test_a_good_times_file_still_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    times = tmp_path / "times.csv"
    times.write_text("edge,from_s,to_s,time_s\n0to1,0,900,20\n0to1,900,1800,40\n1to0,-5,1800,1.5\n")
    assert main([*RUN, "--method", "gh", "--travel-times", f"file:{times}", "--out", str(tmp_path / "run")]) == 0
    assert (tmp_path / "run" / "summary.json").exists()


# ------------------------------------------------------------------------------------- online settings
def test_a_huge_window_round_trips_and_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Once: the canonical ``window_s=1e+308`` was split on its ``+``: "window_s '1e' is not a number"."""
    assert main([*RUN, "--method", "gh", "--travel-times", "online:window_s=1e308", "--out",
                 str(tmp_path / "run")]) == 0
    assert "rsopt: error" not in capsys.readouterr().err


@pytest.mark.parametrize("value", [1e308, 1e6, 123.456789, 3600.1 + 0.2, 1.5e7, 60.0, 7.0e-1 * 3000, 1 / 3 * 1e5])
def test_every_online_number_round_trips(value: float) -> None:
    spec = parse_travel_times(f"online:window_s={value!r}+prior=a+b.csv")
    assert spec.window_s == value and spec.path == "a+b.csv"
    assert parse_travel_times(str(spec)) == spec and "e+" not in str(spec)
    assert parse_travel_times(f"online:window_s={value:e}").window_s == float(f"{value:e}")


@pytest.mark.parametrize(("model", "says"), [
    ("online:refresh_s=60+refresh_s=120", "refresh_s is given twice"),
    ("online:turn_waits=0+turn_waits=1", "turn_waits is given twice"),
    ("online:prior=a.csv+prior=b.csv", "prior is given twice"),
    ("online:refresh_s=1e-9", "refresh_s 1e-9 is not in [1, 604800] s"),
    ("online:prior_weight=1e300", "prior_weight 1e300 is not in [1e-06, 1000000] traversals"),
    ("online:window_s=0.5", "window_s 0.5 is not in [1, inf] s"),
    ("online:window_s=inf", "window_s inf is not a finite number"),
], ids=["refresh-twice", "turn-waits-twice", "prior-twice", "refresh-tiny", "prior-weight-huge", "window-short",
        "window-inf"])
def test_a_bad_online_setting_is_refused(model: str, says: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """Once: a repeated setting was taken silently (the last won)."""
    _refused([*RUN, "--method", "gh", "--travel-times", model], says, tmp_path / "run", capsys)


def test_a_calibration_bin_below_a_second_is_refused() -> None:
    """``floor(t / 1e-300)`` overflows the bin numbers: a bin is at least a second."""
    import pandas as pd

    from rsopt.core.errors import InputError
    from rsopt.core.instances import get_instance
    from rsopt.core.traveltimes import calibrated_times

    net = get_instance("grid-11").network
    rows = pd.DataFrame({"vehicle": [0], "edge": [net.edge_ids[0]], "enter_s": [10.0], "leave_s": [25.0]})
    with pytest.raises(InputError, match=r"bin_s 1e-300 is not a number of seconds >= 1"):
        calibrated_times(rows, net, 10.0, 1e-300)


# ------------------------------------------------------------------------------------- canonical text
@pytest.mark.parametrize("value", [1e20, 1e308, 2.5e16, -1e300, 1e-9, 0.1])
def test_a_canonical_value_reads_back_and_holds_no_plus(value: float) -> None:
    """A variant label joins its parameters with '+': a value's text must not hold one (``1e+20``)."""
    text = format_value(value)
    assert "+" not in text and float(text) == value
    label = parse_variant(f"rhc:theta={format_value(abs(value))}").canonical
    assert parse_variant(label).canonical == label and math.isfinite(float(label.split("=")[1]))


# ------------------------------------------------------------------------------------- experiment files
@pytest.mark.parametrize("name", ["grid-11", "Grid-11 ", "aa-downtown"])
def test_an_instance_table_may_not_take_a_shipped_name(name: str, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    """Once: ``name = "grid-11"`` on the Ann Arbor map, and every table and run key said grid-11."""
    config = tmp_path / "e.toml"
    config.write_text(f'seeds = [1]\n[[instances]]\nnetwork = "my.net.xml"\nname = "{name}"\n'
                      '[[methods]]\nmethod = "gh"\n')
    _refused(["compare", "--config", str(config), "--quiet"], "is the name of the shipped instance",
             tmp_path / "cmp", capsys)


def test_an_instance_name_with_a_comma_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "e.toml"
    config.write_text('seeds = [1]\n[[instances]]\nnetwork = "my.net.xml"\nname = "a,b"\n'
                      '[[methods]]\nmethod = "gh"\n')
    _refused(["compare", "--config", str(config), "--quiet"], "'name' 'a,b' is not a label", tmp_path / "cmp",
             capsys)
