"""The travel-time model (docs/traveltimes.md): its spec, files, the planning network, and what engines do with it."""

from __future__ import annotations

import importlib.util
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rsopt import instances  # noqa: F401  (registers the shipped instances)
from rsopt.cli import main
from rsopt.core.errors import InputError
from rsopt.core.instances import get_instance
from rsopt.core.methods import parse_variant
from rsopt.core.metrics import summarize
from rsopt.core.model import Objective
from rsopt.core.network import Point, RoadNetwork, build_network
from rsopt.core.traveltimes import (
    TravelModel,
    TravelTimeSpec,
    calibrated_times,
    parse_travel_times,
    read_times,
    times_csv,
)
from rsopt.engines.base import RunOptions
from rsopt.experiment.calibrate import calibrate
from rsopt.experiment.runner import run
from rsopt.experiment.spec import RunSpec
from tests.support.networks import random_point
from tests.support.paths import ROOT

NYC = get_instance("nyc-10x10")
OPTS = dict(end_time_s=2400.0)


def slow_file(tmp_path: Path, net: RoadNetwork, speed: float, *, lo: float = 1.5, hi: float = 3.0,
              seed: int = 0, name: str = "slow.csv") -> tuple[Path, np.ndarray]:
    rng = np.random.default_rng(seed)
    times = net.edge_length / speed * rng.uniform(lo, hi, net.n_edges)
    path = tmp_path / name
    pd.DataFrame({"edge": net.edge_ids, "from_s": 0.0, "to_s": 1e6, "time_s": times}).to_csv(path, index=False)
    return path, times


# ------------------------------------------------------------------------------------------ the spec
@pytest.mark.parametrize("text, spec", [
    ("free", TravelTimeSpec()),
    ("file:a/b.csv", TravelTimeSpec("file", "a/b.csv")),
    ("online", TravelTimeSpec("online")),
    ("online:refresh_s=60+prior=x.csv", TravelTimeSpec("online", "x.csv", refresh_s=60.0)),
    ("online:turn_waits=0", TravelTimeSpec("online", turn_waits=False)),
], ids=["free", "file:a/b.csv", "online", "online:refresh_s=60+prior=x.csv", "online:turn_waits=0"])
def test_specs_parse_and_print_back(text: str, spec: TravelTimeSpec) -> None:
    assert parse_travel_times(text) == spec
    assert parse_travel_times(str(spec)) == spec


@pytest.mark.parametrize("text, words", [
    ("slow", "one of free"), ("file:", "needs a path"), ("online:speed=3", "no setting 'speed'"),
    ("online:refresh_s=-1", "not > 0"), ("online:refresh_s", "not name=value"), ("free:x", "takes no settings"),
    ("online:prior=", "prior= needs a path"), ("online:turn_waits=2", "turn_waits '2' is not 0 or 1"),
])
def test_bad_specs_get_one_line(text: str, words: str) -> None:
    with pytest.raises(InputError, match=words) as err:
        parse_travel_times(text)
    assert "\n" not in str(err.value) and err.value.param == "travel_times"
    with pytest.raises(InputError):
        RunOptions(travel_times=text)


# ------------------------------------------------------------------------------------------ the files
def test_a_times_file_fills_bins_and_edges(tmp_path: Path) -> None:
    net = NYC.network
    free = net.edge_length / 10.0
    e0, e1 = net.edge_ids[0], net.edge_ids[1]
    path = tmp_path / "t.csv"
    path.write_text(f"edge,from_s,to_s,time_s\n{e0},0,900,50\n{e0},900,1800,70\n{e1},900,1800,9\nnot-an-edge,0,9,1\n")
    t = read_times(path, net, free)
    assert list(t.starts) == [0.0, 900.0]
    assert t.at(100)[0] == 50 and t.at(1000)[0] == 70 and t.at(1e9)[0] == 70 and t.at(-5)[0] == 50
    assert t.at(100)[1] == 9  # a bin without a time takes its neighbour's
    assert t.at(100)[2] == free[2]  # an edge the file lacks is free flow
    assert t.unknown_edges == 1 and t.coverage == pytest.approx(2 / net.n_edges)


@pytest.mark.parametrize("text, words", [
    ("edge,time\nx,1\n", "columns time_s missing"),
    ("edge,from_s,to_s,time_s\n{e},0,10,0\n", "not > 0"),
    ("edge,from_s,to_s,time_s\n{e},10,5,3\n", "is not after"),
    ("edge,from_s,to_s,time_s\nnope,0,10,3\n", "none of its 1 edges"),
    ("edge,from_s,to_s,time_s\n{e},a,10,3\n", "not a number"),
    ("edge,from_s,to_s,time_s\n", "no rows"),
])
def test_bad_times_files_get_one_line(tmp_path: Path, text: str, words: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text.format(e=NYC.network.edge_ids[0]))
    with pytest.raises(InputError, match=words) as err:
        read_times(path, NYC.network, NYC.network.edge_length / 10)
    assert "\n" not in str(err.value) and "bad.csv" in str(err.value)


def test_sumo_edge_data_is_read(tmp_path: Path) -> None:
    e0 = NYC.network.edge_ids[0]
    path = tmp_path / "edgedata.xml"
    path.write_text(f'<meandata><interval begin="0.00" end="600.00" id="x"><edge id="{e0}" traveltime="42.5"/>'
                    '<edge id=":J1_0" traveltime="1"/></interval></meandata>')
    t = read_times(path, NYC.network, NYC.network.edge_length / 10)
    assert t.at(0)[0] == 42.5 and t.unknown_edges == 0


# ------------------------------------------------------------------------------------------ the planning network
def test_free_is_the_road_network_itself() -> None:
    m = TravelModel(TravelTimeSpec(), NYC.network, [10.0])
    assert m.network_at(500.0) is NYC.network
    p = Point(-1, 3, 1.0)
    assert m.to_planning(p) is p


def test_routes_on_the_model_are_fastest_paths_in_road_meters(tmp_path: Path) -> None:
    net = NYC.network
    path, times = slow_file(tmp_path, net, 10.0)
    m = TravelModel(parse_travel_times(f"file:{path}"), net, [10.0])
    pnet = m.network_at(0.0)
    np.testing.assert_allclose(pnet.edge_length, times * 10.0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        x, y = random_point(net, rng), random_point(net, rng)
        segs = m.route(0.0, x, y)
        planned = m.distance(0.0, x, y) / 10.0  # seconds on the model
        driven = sum((b - a) / float(net.edge_length[e]) * times[e] for e, a, b in segs)
        assert driven == pytest.approx(planned, rel=1e-9, abs=1e-9)
        if segs:
            assert segs[0][1] == (x.offset if x.edge >= 0 else 0.0)
            assert segs[-1][2] == (y.offset if y.edge >= 0 else float(net.edge_length[segs[-1][0]]))
            for (e, _, b), (f, a, _) in zip(segs, segs[1:], strict=False):
                assert b == float(net.edge_length[e]) and a == 0.0 and int(net.edge_to[e]) == int(net.edge_from[f])


def _turn_network() -> RoadNetwork:
    """Three roads a, b, c and the turns a->b, b->a, a->c, c->a, as SUMO's connection-aware network is
    built: every road has a head and a tail of its own, every turn joins a head to a tail."""
    nodes = ["a/0", "a/1", "b/0", "b/1", "c/0", "c/1"]
    xy = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 10.0], [0.0, 10.0], [100.0, -10.0], [0.0, -10.0]])
    rows = [("a", 0, 1, 100.0, 10.0), ("b", 2, 3, 100.0, 10.0), ("c", 4, 5, 100.0, 10.0),
            ("a->b", 1, 2, 10.0, 10.0), ("b->a", 3, 0, 10.0, 10.0), ("a->c", 1, 4, 10.0, 10.0),
            ("c->a", 5, 0, 10.0, 10.0)]
    return build_network("turns", nodes, xy, rows)


def test_online_learns_a_turns_wait_apart_from_its_road() -> None:
    """With turn_waits the wait before a junction goes to the turn, shrunk toward its road's mean wait
    and that toward the network's; the road keeps its driving time. Without, the road takes both and
    the turns keep their prior."""
    net = _turn_network()
    a, b, c, ab, ba, ac, ca = (net.edge_ids.index(e) for e in ("a", "b", "c", "a->b", "b->a", "a->c", "c->a"))
    turn_edges = np.array(["->" in e for e in net.edge_ids])
    for waits in (True, False):
        m = TravelModel(TravelTimeSpec("online", turn_waits=waits, refresh_s=100.0), net, [10.0], turn_edges)
        assert m.turn_between == {(a, b): ab, (b, a): ba, (a, c): ac, (c, a): ca}
        m.traversed(0, a, 0.0, 40.0, ab, 25.0)   # a in 15 s, then 25 s at the junction (prior a->b 1 s)
        m.traversed(0, b, 40.0, 60.0, ba, 5.0)   # b in 15 s, then 5 s
        times = m.times_at(150.0)
        k = 2.0
        if waits:
            rho = 30.0 / 20.0  # the roads' level: 15 + 15 observed s over 10 + 10 prior s
            assert times[a] == pytest.approx((k * rho * 10.0 + 15.0) / (k + 1))
            assert times[c] == pytest.approx(rho * 10.0)  # nobody drove c: the roads' level
            delta = (24.0 + 4.0) / 2  # the mean excess per crossing over the turns' 1 s prior
            w_a = (k * delta + 24.0) / (k + 1)  # a's mean wait, then a->b's own
            assert times[ab] == pytest.approx(1.0 + (k * w_a + 24.0) / (k + 1))
            assert times[ac] == pytest.approx(1.0 + w_a)  # never taken: its road's wait
            w_b = (k * delta + 4.0) / (k + 1)
            assert times[ba] == pytest.approx(1.0 + (k * w_b + 4.0) / (k + 1))
            assert times[ca] == pytest.approx(1.0 + delta)  # a road no turn was taken from: the network's
            # SUMO's router weighs roads only: a road with the mean of its turns.
            assert m.road_times_at(150.0)[a] == pytest.approx(times[a] + (times[ab] + times[ac]) / 2)
            # A taxi on the junction's internal lane has the wait behind it: the lane's prior time is left.
            assert m.distance(150.0, Point(-1, ab, 0.0), Point(-1, b, 0.0)) / 10.0 == pytest.approx(1.0)
            assert m.distance(150.0, Point(-1, ab, 5.0), Point(-1, b, 0.0)) / 10.0 == pytest.approx(0.5)
            assert m.distance(150.0, Point(-1, a, 50.0), Point(-1, b, 0.0)) / 10.0 == \
                pytest.approx(times[a] / 2 + times[ab])
            assert m.to_road(ab, m.to_planning(Point(-1, ab, 5.0)).offset) == pytest.approx(5.0)
        else:
            rho = 60.0 / 20.0
            assert times[a] == pytest.approx((k * rho * 10.0 + 40.0) / (k + 1))
            assert all(times[t] == pytest.approx(1.0) for t in (ab, ba, ac, ca))
            np.testing.assert_array_equal(m.road_times_at(150.0), times)
        # A traversal the engine could not give its one turn (it drove past a road too short to see
        # within a step) is kept in the table but not learned when turns are.
        window = len(m.online.window)  # type: ignore[union-attr]
        m.traversed(0, a, 60.0, 90.0)
        assert len(m.online.window) == window + (0 if waits else 1)  # type: ignore[union-attr]
        # The traversal table keeps the whole, road and junction (what rsopt calibrate measures).
        assert m.traversal_table()["leave_s"].tolist() == [40.0, 60.0, 90.0]


# ------------------------------------------------------------------------------------------ engines
def _run(method: str, **opts: object) -> dict:
    r = run(NYC, method, seed=3, objective=Objective(), opts=RunOptions(**{**OPTS, **opts}))  # type: ignore[arg-type]
    return {**r.travel, "notes": r.notes, "summary": summarize(r), "result": r}


def test_planning_on_the_times_that_move_the_vehicles_predicts_them(tmp_path: Path) -> None:
    """Moved by a file and planning on it, the built-in engine's stops happen when predicted; on free, late."""
    path, _ = slow_file(tmp_path, NYC.network, NYC.speed_mps)
    knows = _run("gh", travel_times=f"file:{path}", engine_options=(("move_times", str(path)),))
    blind = _run("gh", engine_options=(("move_times", str(path)),))
    assert knows["pickup_predicted"] > 20 and knows["pickup_abs_error_mean_s"] < 1e-3
    assert knows["dropoff_abs_error_mean_s"] < 1e-3
    assert blind["pickup_error_mean_s"] > 20 and blind["dropoff_error_mean_s"] > 20


def test_free_flow_predictions_are_exact_in_the_builtin_engine() -> None:
    r = _run("rtv")
    assert r["pickup_predicted"] > 20 and r["pickup_abs_error_mean_s"] < 1e-3
    assert r["model"] == "free" and r["refreshes"] == 0


def test_online_learns_how_slow_the_network_is(tmp_path: Path) -> None:
    path, _ = slow_file(tmp_path, NYC.network, NYC.speed_mps, lo=2.0, hi=2.0)
    online = _run("gh", travel_times="online:refresh_s=120", engine_options=(("move_times", str(path)),))
    blind = _run("gh", engine_options=(("move_times", str(path)),))
    assert online["level"] == pytest.approx(2.0, rel=1e-6)
    assert online["refreshes"] >= 15 and online["traversals"] > 500
    assert online["pickup_abs_error_mean_s"] < blind["pickup_abs_error_mean_s"] / 2


def test_calibrate_measures_the_times_that_moved_the_vehicles(tmp_path: Path) -> None:
    path, times = slow_file(tmp_path, NYC.network, NYC.speed_mps)
    opts = RunOptions(end_time_s=3600.0, engine_options=(("move_times", str(path)),))
    cal = calibrate(NYC, "gh", seeds=[1, 2], omega=0.5, opts=opts, bin_s=900.0)
    seen = cal.table[cal.table["n"] > 0]
    index = {e: k for k, e in enumerate(NYC.network.edge_ids)}
    expected = times[[index[e] for e in seen["edge"]]]
    np.testing.assert_allclose(seen["time_s"], expected, rtol=1e-6, atol=1e-6)
    assert cal.facts["coverage"] > 0.1 and len(cal.table) == 4 * NYC.network.n_edges
    out = tmp_path / "cal.csv"
    out.write_text(times_csv(cal.table))
    back = read_times(out, NYC.network, NYC.network.edge_length / NYC.speed_mps)
    assert back.coverage == 1.0 and len(back.starts) == 4


def test_calibrated_times_fill_unobserved_edges_at_the_network_level() -> None:
    net = NYC.network
    free = net.edge_length / 10.0
    e0, e1 = net.edge_ids[0], net.edge_ids[1]
    trav = pd.DataFrame({"vehicle": [0, 0, 1], "edge": [e0, e1, e0],
                         "enter_s": [0.0, 10.0, 20.0], "leave_s": [2 * free[0], 10 + 4 * free[1], 20 + 4 * free[0]]})
    table, facts = calibrated_times(trav, net, 10.0, 900.0)
    level = (6 * free[0] + 4 * free[1]) / (2 * free[0] + free[1])
    row = table.set_index("edge")
    assert row.loc[e0, "time_s"] == pytest.approx(3 * free[0]) and row.loc[e0, "n"] == 2
    assert row.loc[net.edge_ids[5], "time_s"] == pytest.approx(level * free[5]) and row.loc[net.edge_ids[5], "n"] == 0
    assert facts["edges_observed"] == 2 and facts["traversals"] == 3


def test_the_model_is_part_of_a_runs_key(tmp_path: Path) -> None:
    base = RunSpec("nyc-10x10", parse_variant("gh"), 1, 0.5, RunOptions())
    assert replace(base, options=RunOptions(travel_times="free")).key == base.key
    online = replace(base, options=RunOptions(travel_times="online"))
    assert online.key != base.key and "travel-times online" in online.setting
    path = tmp_path / "t.csv"
    path.write_text(f"edge,time_s\n{NYC.network.edge_ids[0]},3\n")
    a = replace(base, options=RunOptions(travel_times=f"file:{path}")).key
    path.write_text(f"edge,time_s\n{NYC.network.edge_ids[0]},4\n")
    assert replace(base, options=RunOptions(travel_times=f"file:{path}")).key != a


def test_the_builtin_engine_refuses_other_settings() -> None:
    with pytest.raises(InputError, match="only setting is move_times"):
        run(NYC, "gh", seed=1, objective=Objective(), opts=RunOptions(engine_options=(("step_s", "1"),)))


@pytest.mark.sumo
def test_sumo_reports_traversals_and_learns_online() -> None:
    pytest.importorskip("libsumo")
    r = run(NYC, "gh", seed=3, objective=Objective(),
            opts=RunOptions(engine="sumo", end_time_s=1800.0, travel_times="online:refresh_s=120"))
    t = r.traversals
    assert t is not None and len(t) > 100 and (t["leave_s"] > t["enter_s"]).all()
    assert set(t["edge"]) <= set(NYC.network.edge_ids)
    assert r.travel["level"] > 1.1  # SUMO's taxis are slower than free flow, even without the junction waits
    assert r.travel["turn_crossings"] > 50  # the waits learned on their turns (turn_waits, the default)
    assert r.travel["route_checks"] > 0 and r.travel["pickup_predicted"] > 10
    assert any("dispatched routes differ" in n for n in r.notes)


def test_the_calibration_the_docs_describe_is_the_committed_file() -> None:
    """docs/traveltimes.md's line of `rsopt calibrate` agrees with the file it wrote (traversals, edges, rows)."""
    root = ROOT
    text = " ".join((root / "docs" / "traveltimes.md").read_text().split())
    table = pd.read_csv(root / "docs" / "records" / "times" / "nyc-10x10-sumo.csv")
    seen = table[table["n"] > 0]
    line = (f"nyc-10x10: {int(table['n'].sum())} traversals of {seen['edge'].nunique()} of "
            f"{NYC.network.n_edges} edges (coverage {seen['edge'].nunique() / NYC.network.n_edges:.0%})")
    assert line in text
    assert f"{len(seen)} observed rows of {len(table)} in {table['from_s'].nunique()} bins of 900 s" in text


def _route_counts(folder: str) -> tuple[int, int]:
    """Dispatched routes that differ from the planned ones, and the dispatches checked, over a sweep's records."""
    checks = differs = 0
    for path in sorted((ROOT / "docs" / "records" / folder / "runs").glob("*.json")):
        travel = (json.loads(path.read_text())["summary"] or {}).get("travel") or {}
        checks += travel.get("route_checks", 0)
        differs += travel.get("route_differs", 0)
    assert checks > 0
    return differs, checks


def test_the_route_counts_the_docs_give_are_the_records() -> None:
    """The docs' dispatched routes that differ from the planned ones, recounted from the records."""
    root = ROOT
    text = " ".join((root / "docs" / "traveltimes.md").read_text().split())
    for folder, model in (("tt-sumo-free", "`free`"), ("tt-sumo-online", "`online`"),
                          ("tt-sumo-file", "the calibrated file")):
        differs, checks = _route_counts(folder)
        assert f"{differs} of {checks} dispatched routes ({differs / checks:.0%}) differed under {model}" in text \
            or f"{differs} of {checks} ({differs / checks:.0%}) under {model}" in text
    sumo = " ".join((root / "docs" / "sumo.md").read_text().split())
    (d1, c1), (d0, c0) = _route_counts("tt-sumo-online"), _route_counts("tt-sumo-online-flat")
    assert f"({d1} of {c1} dispatches against {d0} of {c0} without" in sumo


@pytest.mark.parametrize("flags", [["--travel-times", "file:{bad}"], ["--engine-option", "move_times={bad}"],
                                   ["--travel-times", "file:{missing}"]],
                         ids=["travel-times-bad-file", "engine-option-bad-file", "travel-times-missing-file"])
def test_compare_refuses_a_bad_times_file_before_it_runs(tmp_path: Path, flags: list[str],
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    bad, missing = tmp_path / "bad.csv", tmp_path / "missing.csv"
    bad.write_text("edge,time\nx,1\n")
    out = tmp_path / "out"
    args = [f.format(bad=bad, missing=missing) for f in flags]
    assert main(["compare", "--instance", "nyc-10x10", "--methods", "gh", "--seeds", "1", "--out", str(out),
                 *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rsopt: error: travel times file '") and not out.exists()


def test_the_models_text_is_canonical_in_the_options() -> None:
    """`" free"` is `free` (the same key and setting), and an online model's settings print one way."""
    assert RunOptions(travel_times=" free").travel_times == "free"
    assert RunOptions(travel_times="online:window_s=3600+refresh_s=60").travel_times == "online:refresh_s=60"
    base = RunSpec("nyc-10x10", parse_variant("gh"), 1, 0.5, RunOptions())
    assert replace(base, options=RunOptions(travel_times=" free")).key == base.key


def test_an_online_runs_key_holds_every_setting_of_the_model() -> None:
    """A run's identity holds online's settings as resolved, defaults too, so a record made before a
    default changed (window_s was 1800 s) is not reused for `online` as it is now."""
    spec = RunSpec("nyc-10x10", parse_variant("gh"), 1, 0.5, RunOptions(travel_times="online"))
    assert spec.identity()["online"] == {"refresh_s": 300.0, "prior_weight": 2.0, "window_s": 3600.0,
                                         "turn_waits": True}
    old = replace(spec, options=RunOptions(travel_times="online:window_s=1800"))
    assert old.identity()["online"]["window_s"] == 1800.0 and old.key != spec.key
    # Without turn waits (the estimator of every online run before the setting) the resolved settings
    # are those such a record holds; the key differs all the same, since it holds the model's text too.
    flat = replace(spec, options=RunOptions(travel_times="online:turn_waits=0"))
    assert flat.identity()["online"] == {"refresh_s": 300.0, "prior_weight": 2.0, "window_s": 3600.0}
    assert flat.key != spec.key
    assert "online" not in replace(spec, options=RunOptions()).identity()  # free: keys as before


def test_compare_refuses_run_flags_beside_a_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """With --config the file's [options] are the sweep's: a run flag beside it would be ignored, so it is refused."""
    config = ROOT / "benchmarks" / "ablation" / "factorial.toml"
    out = tmp_path / "out"
    assert main(["compare", "--config", str(config), "--measure", "first-k", "--travel-times", "online",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["rsopt: error: --config gives the run options too: drop --measure, --travel-times and set them "
                   "in the file's [options] (or drop --config)"] and not out.exists()


def test_onlines_defaults_are_what_the_tuning_rule_picks_from_the_committed_records() -> None:
    """benchmarks/tune_online.py's rule, on its committed tuning records, picks the setting that is today's default."""
    root = ROOT
    spec = importlib.util.spec_from_file_location("tune_online", root / "benchmarks" / "tune_online.py")
    assert spec is not None and spec.loader is not None
    tune = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tune)
    table = tune.table(root / "docs" / "records" / "tune-online")
    chosen = tune.choose(table)
    assert chosen == "window-3600"
    final = tune.choose_turns(table)
    assert str(parse_travel_times({**tune.SETTINGS, **tune.TURNS}[final])) == "online"  # prints as the bare default
    assert table.loc["free", "rhc"] > table.loc[final, "rhc"]
