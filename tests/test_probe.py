"""The hostile probe of issue 19: each defect it found, pinned as it behaves now.

Error cases are in the catalogue's form (the exact command, a piece of the one ``rsopt: error:`` line,
exit code 2, the disk unchanged: :data:`PROBE`); the others state what happens instead.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rsopt.cli import main
from rsopt.engines.sumo.netfile import read_sumo_network
from tests.test_cli_catalogue import GRID, HEADER, NET, RUN, _argv, _check_one_line, make_inputs

# Two trips of the shipped TLC head file that match the midtown network.
ROW1 = ("2016-01-01 00:00:03,2016-01-01 00:06:19,"
        "-74.00614929199219,40.74491882324219,-73.9937973022461,40.74143981933594")
ROW2 = ("2016-01-01 00:00:10,2016-01-01 00:06:15,"
        "-73.99939727783203,40.743900299072266,-73.98887634277344,40.74531936645508")


def probe_inputs(tmp: Path) -> dict[str, str]:
    """The catalogue's files and the probe's own, written into ``tmp``."""
    files = make_inputs(tmp)
    own = {
        "one_row": ("one.csv", HEADER + ROW1 + "\n"),
        "infinite": ("inf.csv", HEADER + ROW1.replace("-74.00614929199219", "inf") + "\n"
                     + ROW2.replace("40.743900299072266", "-inf") + "\n"),
        "semicolon": ("semi.csv", (HEADER + ROW1 + "\n" + ROW2 + "\n").replace(",", ";")),
        "iso": ("iso.csv", HEADER + ROW1.replace(" 00:", "T00:") + "\n" + ROW2.replace(" 00:", "T00:") + "\n"),
        "plain": ("plain.csv", HEADER + ROW1 + "\n" + ROW2 + "\n"),
    }
    for key, (name, body) in own.items():
        (tmp / name).write_text(body)
        files[key] = str(tmp / name)
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp / "pipe.csv")
    files["fifo"] = str(tmp / "pipe.csv")
    return files


def snapshot(root: Path) -> dict[str, str]:
    """Every file and folder under ``root`` with a hash of its bytes (folders 'dir', pipes 'fifo': never read)."""
    out = {}
    for p in sorted(root.rglob("*")):
        mode = p.lstat().st_mode
        kind = "dir" if stat.S_ISDIR(mode) else "fifo" if stat.S_ISFIFO(mode) else None
        out[str(p.relative_to(root))] = kind or hashlib.sha256(p.read_bytes()).hexdigest()
    return out


#: (case id, argv, a piece of the one error line), as in ``tests/test_cli_catalogue.py``.
PROBE: list[tuple[str, list[str], str]] = [
    ("trips-fifo", [*NET, "--trips", "{fifo}"], "not a regular file (a pipe or a device)"),
    ("net-fifo", [*RUN, "--network", "{fifo}"], "not a regular file (a pipe or a device)"),
    ("trips-infinite-coordinates", [*NET, "--trips", "{infinite}"],
     "most dropped: coordinates missing or unreadable, 2; expected finite decimal degrees"),
    ("trips-one-row", [*NET, "--trips", "{one_row}"], "pass --rate to resample"),
    ("trips-timestamps-format", [*NET, "--trips", "{bad_time}"], "expected YYYY-MM-DD HH:MM:SS"),
    ("variant-empty-value", [*GRID, "--method", "rhc:mu="], "parameter 'mu' has no value (write mu=VALUE)"),
]


@pytest.mark.parametrize(("args", "message"), [c[1:] for c in PROBE], ids=[c[0] for c in PROBE])
def test_probe_case(args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The case ends with one `rsopt: error:` line naming the problem, exit 2, and nothing created or changed."""
    if "{fifo}" in args and not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this system")
    files = probe_inputs(tmp_path)
    before = snapshot(tmp_path)
    code = main(_argv(args, files))
    _, err = capsys.readouterr()
    _check_one_line(code, err, message)
    assert snapshot(tmp_path) == before


def _passengers(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "passengers.csv")


def test_a_run_with_no_passenger_is_a_valid_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Probe 1: a run in which nobody requests writes its files, empty metrics, exit 0 (it crashed)."""
    for k, extra in enumerate((["--end-time", "1"], ["--end-time", "0.5"], ["--rate", "1e-9", "--end-time", "60"])):
        out = tmp_path / f"r{k}"
        assert main([*_argv(RUN, {"tmp": str(tmp_path)}), "--instance", "grid-11", "--warmup", "0", "--quiet",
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
        assert main([*_argv(NET, files), "--trips", files[name], "--quiet", "--out", str(outs[name])]) == 0
    assert _passengers(outs["plain"]).equals(_passengers(outs[variant]))


@pytest.mark.parametrize("omega", ["0", "-0", "5e-324", "1"])
@pytest.mark.parametrize("method", ["rhc", "rhc-paper", "fh-milp"])
def test_the_ends_of_omega_serve_everyone(method: str, omega: str, tmp_path: Path) -> None:
    """Probe 8: at omega 0 (waiting weighs nothing) and 1 methods still serve; they served no one at 0."""
    out = tmp_path / "run"
    assert main([*_argv(RUN, {"tmp": str(tmp_path)}), "--instance", "grid-11", "--method", method,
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
