"""The bad-input catalogue: its files, its cases and the check of its one error line.

Each case is ``(case id, argv, a piece of the one error line)``; an argv holds ``{name}`` fields that
:func:`case_argv` fills from the files :func:`make_inputs` wrote. ``benchmarks/catalogue_table.py``
prints the catalogue as the table of ``docs/reliability.md``.
"""

from __future__ import annotations

import gzip
from collections.abc import Sequence
from pathlib import Path

from tests.support.paths import ROOT

MIDTOWN = ROOT / "instances" / "data" / "midtown.net.xml.gz"
HEADER = ("tpep_pickup_datetime,tpep_dropoff_datetime,pickup_longitude,pickup_latitude,"
          "dropoff_longitude,dropoff_latitude\n")
INSIDE = "-73.99,40.75,-73.98,40.76"  # two points in midtown

NO_SCC_NET = """<net version="1.9">
<location netOffset="0,0" convBoundary="0,0,200,0" origBoundary="0,0,200,0" projParameter="!"/>
<edge id="e1" from="a" to="b" priority="1"><lane id="e1_0" index="0" speed="13" length="100" shape="0,0 100,0"/></edge>
<edge id="e2" from="b" to="c" priority="1">
<lane id="e2_0" index="0" speed="13" length="100" shape="100,0 200,0"/></edge>
<junction id="a" type="dead_end" x="0" y="0" incLanes="" intLanes="" shape=""/>
<junction id="b" type="priority" x="100" y="0" incLanes="e1_0" intLanes="" shape=""/>
<junction id="c" type="dead_end" x="200" y="0" incLanes="e2_0" intLanes="" shape=""/>
</net>
"""
ONE_JUNCTION_NET = '<net><junction id="a" type="priority" x="0" y="0" incLanes="" intLanes="" shape=""/></net>\n'


def _trips(*rows: str) -> str:
    return HEADER + "".join(r + "\n" for r in rows)


def make_inputs(tmp: Path) -> dict[str, str]:
    """Every bad file of the catalogue, written into ``tmp``; returns name -> path."""
    text = {
        "empty_net": ("empty.net.xml", ""),
        "not_xml": ("junk.net.xml", "this is not xml {"),
        "foreign_xml": ("page.net.xml", "<html><body>a web page</body></html>\n"),
        "one_junction": ("one.net.xml", ONE_JUNCTION_NET),
        "no_scc": ("line.net.xml", NO_SCC_NET),
        "fake_gz": ("plain.net.xml.gz", "<net version='1.9'></net>"),
        "bad_osm": ("bad.osm", '<osm version="0.6"><node id="1" lat="abc" lon="x"/></osm>\n'),
        "junk_osm": ("junk.osm", "garbage, not xml\n"),
        "cols": ("cols.csv", "tpep_pickup_datetime,pickup_longitude\n2016-01-29 09:18:19,-73.99\n"),
        "header_only": ("header.csv", HEADER),
        "empty_csv": ("empty.csv", ""),
        "outside": ("outside.csv", _trips("2016-01-29 09:18:19,2016-01-29 09:30:00,-73.90,40.85,-73.89,40.86")),
        "types": ("types.csv", _trips("2016-01-29 09:18:19,2016-01-29 09:30:00,abc,40.75,-73.98,40.76",
                                      "2016-01-29 09:19:19,2016-01-29 09:30:00,west,north,-73.98,40.76")),
        "nan": ("nan.csv", _trips("2016-01-29 09:18:19,2016-01-29 09:30:00,nan,nan,-73.98,40.76",
                                  "2016-01-29 09:19:19,2016-01-29 09:30:00,,,,")),
        "zero": ("zero.csv", _trips("2016-01-29 09:18:19,2016-01-29 09:30:00,0,0,0,0",
                                    "2016-01-29 09:19:19,2016-01-29 09:30:00,0,0,0,0")),
        "bad_time": ("time.csv", _trips(f"yesterday,tomorrow,{INSIDE}", f"noon,later,{INSIDE}")),
        "backwards": ("backwards.csv", _trips(f"2016-01-29 09:30:00,2016-01-29 09:18:19,{INSIDE}",
                                              f"2016-01-29 09:35:00,2016-01-29 09:20:00,{INSIDE}")),
        "toml_key": ("key.toml", 'instances = ["grid-11"]\nseeds = [1]\nsede = 3\n[[methods]]\nmethod = "gh"\n'),
        "toml_opt_key": ("optkey.toml", 'instances = ["grid-11"]\nseeds = [1]\n[options]\nvehicels = 3\n'
                         '[[methods]]\nmethod = "gh"\n'),
        "toml_str": ("str.toml", 'instances = ["grid-11"]\nseeds = [1]\n[options]\nvehicles = "three"\n'
                     '[[methods]]\nmethod = "gh"\n'),
        "toml_float": ("float.toml", 'instances = ["grid-11"]\nseeds = [1]\n[options]\nvehicles = 2.5\n'
                       '[[methods]]\nmethod = "gh"\n'),
        "toml_seeds": ("seeds.toml", 'instances = ["grid-11"]\nseeds = "one"\n[[methods]]\nmethod = "gh"\n'),
        "toml_instances": ("inst.toml", 'instances = 3\nseeds = [1]\n[[methods]]\nmethod = "gh"\n'),
        "toml_method_key": ("mkey.toml", 'instances = ["grid-11"]\nseeds = [1]\n[[methods]]\nmethod = "gh"\n'
                            'parms = {}\n'),
        "toml_no_methods": ("nomethods.toml", 'instances = ["grid-11"]\nseeds = [1]\n'),
        "toml_junk": ("junk.toml", "this = is = not toml\n"),
        "toml_timeout": ("timeout.toml", 'instances = ["grid-11"]\nseeds = [1]\nrun_timeout = "soon"\n'
                         '[[methods]]\nmethod = "gh"\n'),
    }
    out = {}
    for key, (name, body) in text.items():
        (tmp / name).write_text(body)
        out[key] = str(tmp / name)
    binary = {
        "truncated_gz": ("cut.net.xml.gz", MIDTOWN.read_bytes()[:3000]),
        "empty_gz": ("nothing.net.xml.gz", gzip.compress(b"")),
        "junk_gz": ("junk.net.xml.gz", gzip.compress(b"not xml at all {")),
        "foreign_gz": ("page.net.xml.gz", gzip.compress(b"<html><body>a web page</body></html>\n")),
        "junk_osm_gz": ("junk.osm.gz", gzip.compress(b"garbage, not xml\n")),
        "binary_csv": ("binary.csv", bytes(range(128, 256)) * 3),
    }
    for key, (name, data) in binary.items():
        (tmp / name).write_bytes(data)
        out[key] = str(tmp / name)
    run = tmp / "old-run"
    run.mkdir()
    (run / "summary.json").write_text('{"a finished run": true}\n')
    (run / "passengers.csv").write_text("passenger\n1\n")
    out["old_run"] = str(run)
    out["tmp"] = str(tmp)
    out["midtown"] = str(MIDTOWN)
    return out


RUN = ["run", "--method", "gh", "--out", "{tmp}/out"]
GRID = [*RUN, "--instance", "grid-11"]
NET = [*RUN, "--network", "{midtown}"]
COMPARE = ["compare", "--out", "{tmp}/cmp", "--instance", "grid-11", "--methods", "gh", "--seeds", "1"]
TOML = ["compare", "--out", "{tmp}/cmp", "--config"]

#: (case id, argv, a piece of the one error line)
CATALOGUE: list[tuple[str, list[str], str]] = [
    # network files
    ("net-missing", [*RUN, "--network", "{tmp}/nope.net.xml"], "nope.net.xml': no such file"),
    ("net-folder", [*RUN, "--network", "{tmp}"], "a folder, not a file"),
    ("net-empty", [*RUN, "--network", "{empty_net}"], "not a readable SUMO network"),
    ("net-not-xml", [*RUN, "--network", "{not_xml}"], "not a readable SUMO network"),
    ("net-foreign-xml", [*RUN, "--network", "{foreign_xml}"], "no junctions or no edges"),
    ("net-one-junction-no-version", [*RUN, "--network", "{one_junction}"], "missing attribute 'version'"),
    ("net-no-scc", [*RUN, "--network", "{no_scc}"], "largest strongly connected component has 1 junctions"),
    ("net-truncated-gz", [*RUN, "--network", "{truncated_gz}"], "not a readable SUMO network"),
    ("net-empty-gz", [*RUN, "--network", "{empty_gz}"], "not a readable SUMO network"),
    ("net-junk-gz", [*RUN, "--network", "{junk_gz}"], "not a readable SUMO network"),
    ("net-foreign-gz", [*RUN, "--network", "{foreign_gz}"], "no junctions or no edges"),
    ("net-not-gzipped", [*RUN, "--network", "{fake_gz}"], "no junctions or no edges"),
    ("net-unknown-type", [*RUN, "--network", "{tmp}/roads.shp"], "unknown type"),
    ("osm-rejected", [*RUN, "--network", "{bad_osm}"], "netconvert failed"),
    ("osm-not-xml", [*RUN, "--network", "{junk_osm}"], "netconvert failed"),
    ("osm-gz-not-xml", [*RUN, "--network", "{junk_osm_gz}"], "netconvert failed"),
    # trip files
    ("trips-missing-columns", [*NET, "--trips", "{cols}"], "missing column"),
    ("trips-header-only", [*NET, "--trips", "{header_only}"], "no data rows"),
    ("trips-empty", [*NET, "--trips", "{empty_csv}"], "not a readable CSV"),
    ("trips-binary", [*NET, "--trips", "{binary_csv}"], "not a readable CSV"),
    ("trips-outside", [*NET, "--trips", "{outside}"], "no trip could be matched"),
    ("trips-wrong-types", [*NET, "--trips", "{types}"], "coordinates missing or unreadable"),
    ("trips-nan", [*NET, "--trips", "{nan}"], "coordinates missing or unreadable"),
    ("trips-zero", [*NET, "--trips", "{zero}"], "coordinates zero"),
    ("trips-bad-timestamps", [*NET, "--trips", "{bad_time}"], "time missing or unreadable"),
    ("trips-dropoff-before-pickup", [*NET, "--trips", "{backwards}"], "duration <= 0"),
    ("trips-folder", [*NET, "--trips", "{tmp}"], "a folder, not a file"),
    ("trips-missing", [*NET, "--trips", "{tmp}/nope.csv"], "no such file"),
    ("trips-without-network", [*RUN, "--trips", "{outside}"], "--trips needs --network"),
    ("instance-and-network", [*GRID, "--network", "{midtown}"], "either --instance or --network"),
    ("no-instance", RUN, "give --instance NAME"),
    # names
    ("unknown-instance", [*RUN, "--instance", "atlantis"], "unknown instance 'atlantis'"),
    ("unknown-method", [*GRID, "--method", "teleport"], "unknown method 'teleport'"),
    ("unknown-method-parameter", [*GRID, "--method", "gh:warp=1"], "warp"),
    ("bad-method-string", [*GRID, "--method", "gh:period"], "gh:period"),
    ("unknown-engine", [*GRID, "--engine", "warp"], "--engine 'warp' is unknown"),
    ("bad-engine-option", [*GRID, "--engine-option", "step_s"], "is not NAME=VALUE"),
    # numbers
    ("vehicles-0", [*GRID, "--vehicles", "0"], "impossible fleet"),
    ("vehicles-absurd", [*GRID, "--vehicles", "1000000"], "--vehicles 1000000 is more than"),
    ("capacity-0", [*GRID, "--capacity", "0"], "--capacity 0"),
    ("capacity-absurd", [*GRID, "--capacity", "5000"], "--capacity 5000 is more than"),
    ("rate-negative", [*GRID, "--rate", "-3"], "--rate -3.0"),
    ("rate-absurd", [*GRID, "--rate", "1e6"], "--rate 1e+06 is more than 600"),
    ("rate-nan", [*GRID, "--rate", "nan"], "--rate nan"),
    ("rate-inf", [*GRID, "--rate", "inf"], "--rate inf"),
    ("omega-above-1", [*GRID, "--omega", "2"], "--omega 2.0"),
    ("omega-negative", [*GRID, "--omega", "-0.1"], "--omega -0.1"),
    ("omega-nan", [*GRID, "--omega", "nan"], "--omega nan"),
    ("seed-negative", [*GRID, "--seed", "-1"], "--seed -1"),
    ("end-time-negative", [*GRID, "--end-time", "-5"], "--end-time -5.0"),
    ("end-time-absurd", [*GRID, "--end-time", "1e12"], "is more than 604800 s"),
    ("end-time-in-warmup", [*GRID, "--end-time", "120"], "also pass --warmup"),
    ("deliveries-0", [*GRID, "--deliveries", "0"], "--deliveries 0"),
    ("deliveries-absurd", [*GRID, "--deliveries", "100000000"], "--deliveries 100000000 is more than"),
    ("warmup-negative", [*GRID, "--warmup", "-1"], "--warmup -1.0"),
    ("warmup-after-end", [*GRID, "--end-time", "100", "--warmup", "500"], "is not before --end-time"),
    ("sigma-negative", [*GRID, "--speed-factor-sigma", "-1"], "--speed-factor-sigma -1.0"),
    # argparse
    ("abbreviated-flag", [*GRID, "--vehicle", "3"], "run: unrecognized arguments: --vehicle 3"),
    ("stray-argument", [*GRID, "stray"], "run: unrecognized arguments: stray"),
    ("not-an-int", [*GRID, "--vehicles", "three"], "run: argument --vehicles: invalid int value"),
    ("missing-method", ["run", "--instance", "grid-11", "--out", "{tmp}/out"], "run: the following arguments"),
    ("unknown-command", ["teleport"], "invalid choice: 'teleport'"),
    ("no-command", [], "the following arguments are required: command"),
    # the output folder
    ("out-empty", [*GRID, "--out", ""], "--out is empty"),
    ("out-is-a-file", [*GRID, "--out", "{cols}"], "cannot write there"),
    ("out-under-a-file", [*GRID, "--out", "{cols}/run"], "cannot write there"),
    ("out-holds-a-run", [*GRID, "--out", "{old_run}", "--deliveries", "5"], "holds a run already"),
    ("bad-input-into-a-run", [*GRID, "--out", "{old_run}", "--force", "--vehicles", "0"], "impossible fleet"),
    # rsopt compare
    ("compare-empty-variant", [*COMPARE, "--methods", "gh,"], "method"),
    ("compare-variant-no-value", [*COMPARE, "--methods", "rhc:theta"], "rhc:theta"),
    ("compare-variant-unknown-method", [*COMPARE, "--methods", "gh,teleport"], "unknown method 'teleport'"),
    ("compare-variant-twice", [*COMPARE, "--methods", "gh,gh"], "given twice"),
    ("compare-seeds-junk", [*COMPARE, "--seeds", "a-b"], "--seeds"),
    ("compare-seeds-empty-range", [*COMPARE, "--seeds", "5-1"], "is empty"),
    ("compare-omega", [*COMPARE, "--omega", "0.5,2"], "not in [0, 1]"),
    ("compare-workers-0", [*COMPARE, "--workers", "0"], "--workers 0"),
    ("compare-timeout", [*COMPARE, "--run-timeout", "-1"], "--run-timeout -1"),
    ("compare-unknown-instance", [*COMPARE, "--instance", "grid-11,atlantis"], "unknown instance 'atlantis'"),
    ("compare-rate-absurd", [*COMPARE, "--rate", "1e6"], "--rate 1e+06"),
    ("compare-missing", ["compare", "--out", "{tmp}/cmp"], "give --instance, --methods, --seeds"),
    ("toml-unknown-key", [*TOML, "{toml_key}"], "unknown key 'sede' (did you mean 'seeds'?)"),
    ("toml-unknown-option", [*TOML, "{toml_opt_key}"], "unknown key 'vehicels'"),
    # A TOML file's mistakes name its keys, not the flags (the library names parameters).
    ("toml-option-string", [*TOML, "{toml_str}"], "str.toml [options] vehicles 'three' is not a whole number"),
    ("toml-option-float", [*TOML, "{toml_float}"], "[options] vehicles 2.5 is not a whole number"),
    ("toml-seeds-string", [*TOML, "{toml_seeds}"], "seeds.toml: seeds 'one'"),
    ("toml-instances-number", [*TOML, "{toml_instances}"], "'instances' is not a list"),
    ("toml-method-key", [*TOML, "{toml_method_key}"], "unknown key 'parms'"),
    ("toml-no-methods", [*TOML, "{toml_no_methods}"], "'methods' is missing"),
    ("toml-not-toml", [*TOML, "{toml_junk}"], "not valid TOML"),
    ("toml-timeout-string", [*TOML, "{toml_timeout}"], "'run_timeout' 'soon'"),
    ("toml-missing", [*TOML, "{tmp}/nope.toml"], "cannot read it"),
    ("toml-and-flags", [*COMPARE, "--config", "{toml_key}"], "--config gives the experiment"),
    # rsopt crosscheck: refused before any simulation
    ("crosscheck-vehicles-0", ["crosscheck", "--vehicles", "0"], "--vehicles 0"),
    ("crosscheck-save-max-joint", ["crosscheck", "--save-max-joint", "-1"], "--save-max-joint -1"),
    ("crosscheck-cases-0", ["crosscheck", "--cases", "0"], "--cases 0"),
]


def case_argv(args: Sequence[str], files: dict[str, str]) -> list[str]:
    return [a.format(**files) for a in args]  # a later option wins: --method and --out are overridable


def check_one_line(code: int, err: str, message: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("rsopt: error: "), err
    assert message in lines[0], lines[0]
    assert "Traceback" not in err
