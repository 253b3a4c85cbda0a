"""``rsopt replay``: the trace a run writes, the trajectories made of it, the page, and the page in a browser.

The browser test opens the page in a real headless chromium (playwright) and is skipped, saying why,
where either is missing; it is marked slow (over 10 s at times), so it runs with ``pytest -m slow``.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rsopt.cli_replay import register
from rsopt.core.errors import InputError
from rsopt.core.instances import get_instance
from rsopt.core.model import Objective
from rsopt.engines.base import RunOptions
from rsopt.experiment.replay import (
    builtin_keyframes,
    fcd_keyframes,
    position_at,
    read_run,
    write_replay,
)
from rsopt.experiment.runner import run, write_run

OBJ = Objective(omega=0.5)
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def _needs_pydeck() -> None:
    pytest.importorskip("pydeck", reason="pydeck is not installed (its deck.gl bundle draws the page)")


def _run(out: Path, *, trace: bool, opts: RunOptions) -> dict:
    inst = get_instance("nyc-10x10")
    result = run(inst, "gh", seed=1, objective=OBJ, opts=opts)
    return write_run(out, result, instance=inst, method="gh", objective=OBJ, opts=opts, write_trace=trace)


@pytest.fixture(scope="module")
def traced(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A built-in run with a pickup limit tight enough to reject some passengers, written with its trace."""
    out = tmp_path_factory.mktemp("run") / "gh"
    _run(out, trace=True, opts=RunOptions(max_wait_s=150.0, rate_per_min=6.0))
    return out


@pytest.fixture(scope="module")
def page(traced: Path) -> Path:
    _needs_pydeck()
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers())
    args = ap.parse_args(["replay", str(traced)])
    assert args.func(args) == 0
    return traced / "replay.html"


def test_trace_only_when_asked(traced: Path, tmp_path: Path) -> None:
    """Without the option a run writes its three files alone, the same passengers byte for byte."""
    plain = tmp_path / "plain"
    _run(plain, trace=False, opts=RunOptions(max_wait_s=150.0, rate_per_min=6.0))
    assert sorted(p.name for p in plain.iterdir()) == ["decisions.csv", "passengers.csv", "summary.json"]
    assert (plain / "passengers.csv").read_bytes() == (traced / "passengers.csv").read_bytes()
    assert {"events.csv", "trace.json"} <= {p.name for p in traced.iterdir()}
    pas = pd.read_csv(traced / "passengers.csv")
    assert (pas["status"] == "rejected").sum() > 0  # the page has rejections to show


def test_trajectories_meet_the_events(traced: Path) -> None:
    """Every vehicle is where the event log puts it at its pickups and drop-offs, never faster than its speed."""
    tr = read_run(traced)
    kf = builtin_keyframes(tr.network, tr.traversals, tr.events, tr.speeds)
    net = tr.network
    ev = tr.events[tr.events["event"].isin(["pickup", "dropoff"])]
    assert len(ev) > 20
    for row in ev.itertuples(index=False):
        e, x = position_at(kf, int(row.vehicle), float(row.time))
        got = net.point_xy(net.edge_point(e, x))
        want = (net.node_xy[int(row.node)] if int(row.edge) < 0
                else net.point_xy(net.edge_point(int(row.edge), float(row.offset))))
        assert np.hypot(*(got - want)) < 1.0, (row, e, x)
    for j in range(len(tr.speeds)):
        t, edge, off = np.asarray(kf.t[j]), np.asarray(kf.edge[j]), np.asarray(kf.offset[j])
        same = (edge[1:] == edge[:-1]) & (np.diff(t) > 0)
        speed = np.abs(np.diff(off))[same] / np.diff(t)[same]
        assert (speed <= tr.speeds[j] * 1.001).all()
        assert (np.diff(t) >= -1e-9).all()


def test_page_is_self_contained(page: Path) -> None:
    """One file: no script, style, image or frame it loads from anywhere (deck.gl is inline; what the code
    could fetch at run time is checked in the browser, below)."""
    html = page.read_text()
    assert "deck.gl" in html and "DecompressionStream" in html
    markup = re.sub(r"(?s)<script>.*?</script>", "<script></script>", html)
    assert len(markup) < 20_000  # all of the rest is inline code
    assert re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", markup) is None
    assert re.search(r"""url\(\s*["']?(https?:)?//""", markup) is None
    assert "<script src" not in markup and "<link" not in markup
    assert page.stat().st_size < 8_000_000


def test_bad_input(tmp_path: Path, traced: Path) -> None:
    with pytest.raises(InputError, match="no trace.json"):
        (tmp_path / "r").mkdir()
        for name in ("summary.json", "passengers.csv", "events.csv"):
            shutil.copy(traced / name, tmp_path / "r" / name)
        read_run(tmp_path / "r")
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers())
    for argv, what in ((["replay", str(tmp_path / "none")], "no such folder"),
                       (["replay", str(traced), "--out", str(tmp_path / "x.png")], "not an .html"),
                       (["replay", str(traced), "--seed", "3"], "for a compare folder")):
        args = ap.parse_args(argv)
        with pytest.raises(InputError, match=what) as exc:
            args.func(args)
        assert "\n" not in str(exc.value)


def test_compare_folder(tmp_path: Path) -> None:
    """A run of a compare folder is simulated again from its record and replayed."""
    _needs_pydeck()
    out = tmp_path / "cmp"
    subprocess.run([str(Path(sys.executable).parent / "rsopt"), "compare", "--instance", "nyc-10x10", "--methods", "gh",
                    "--seeds", "5", "--window", "600", "--out", str(out)], check=True, capture_output=True)
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers())
    args = ap.parse_args(["replay", str(out)])
    with pytest.raises(InputError, match="give --method and --seed"):
        args.func(args)
    args = ap.parse_args(["replay", str(out), "--method", "gh", "--seed", "5"])
    assert args.func(args) == 0
    assert (out / "replay-gh-s5.html").stat().st_size > 1_000_000


@pytest.mark.sumo
def test_sumo_run_with_fcd(tmp_path: Path) -> None:
    """Under SUMO the vehicles move as SUMO's own FCD output says, on the run's own (turn-expanded) network."""
    pytest.importorskip("libsumo")
    _needs_pydeck()
    out = tmp_path / "sumo"
    opts = RunOptions(engine="sumo", engine_options=(("fcd", str(out / "fcd.xml")),), end_time_s=900.0,
                      warmup_s=0.0)
    out.mkdir()
    summary = _run(out, trace=True, opts=opts)
    tr = read_run(out)
    kf = fcd_keyframes(out / "fcd.xml", tr.network, len(tr.speeds))
    assert all(len(t) > 10 for t in kf.t)
    facts = write_replay(tr, out / "replay.html", fcd=out / "fcd.xml")
    assert facts["source"].startswith("SUMO FCD") and summary["delivered"] > 0


@pytest.fixture(scope="module")
def sumo_page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A SUMO run under a maximum wait, moved by SUMO's FCD output, and its page."""
    pytest.importorskip("libsumo")
    _needs_pydeck()
    out = tmp_path_factory.mktemp("sumo") / "gh"
    out.mkdir()
    opts = RunOptions(engine="sumo", engine_options=(("fcd", str(out / "fcd.xml")),), end_time_s=1800.0,
                      warmup_s=0.0, max_wait_s=300.0)
    _run(out, trace=True, opts=opts)
    write_replay(read_run(out), out / "replay.html", fcd=out / "fcd.xml")
    return out / "replay.html"


@pytest.mark.slow  # 6-12 s here (chromium's start and deck.gl's 5 MB): `pytest -m slow tests/experiment/test_replay.py`
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on this machine (apt-get install chromium)")
@pytest.mark.parametrize(("engine", "moments"), [("builtin", (1500, 1560)), ("sumo", (600, 660))],
                         ids=["builtin", "sumo"])
def test_page_in_a_browser(engine: str, moments: tuple[int, int], request: pytest.FixtureRequest) -> None:
    """A built-in and a SUMO run's pages: opened at two moments the vehicles moved (the screenshots differ),
    and at the end the counters are summary.json's; the page asks the network for nothing."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
    page: Path = request.getfixturevalue("page" if engine == "builtin" else "sumo_page")
    summary = json.loads((page.parent / "summary.json").read_text())
    service = summary["service"]
    want = {"delivered": summary["delivered"], "waiting": summary["waiting_at_end"],
            "onboard": summary["onboard_at_end"],
            "rejected": service["rejected_by_method"] + service["rejected_at_deadline"]}
    remote: list[str] = []
    errors: list[str] = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"])
        try:
            tab = browser.new_page(viewport={"width": 1200, "height": 700})
            tab.on("request", lambda r: None if r.url.startswith(("file:", "data:", "blob:")) else remote.append(r.url))
            tab.on("pageerror", lambda e: errors.append(str(e)))
            shots, counts = [], []
            for t in (*moments, summary["end_time_s"] + 1):
                tab.goto(f"{page.as_uri()}#t={t}")
                tab.wait_for_selector("body[data-ready='1']", timeout=60_000)
                tab.wait_for_timeout(200)
                shots.append(tab.locator("#map").screenshot())
                counts.append({k: int(tab.inner_text(f"#c-{k}")) for k in want})
        finally:
            browser.close()
    assert not errors and not remote
    assert shots[0] != shots[1]
    assert counts[-1] == want
    assert counts[0]["delivered"] <= counts[1]["delivered"] <= counts[2]["delivered"]
