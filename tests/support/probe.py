"""The hostile probe's inputs and error cases (docs/reliability.md), in the catalogue's form."""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path

from tests.support.catalogue import COMPARE, GRID, HEADER, NET, RUN, TOML, make_inputs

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
        "toml_neg_seeds": ("negseeds.toml", 'instances = ["grid-11"]\nseeds = [-3, 1]\n[[methods]]\nmethod = "gh"\n'),
        "toml_end_in_warmup": ("warm.toml", 'instances = ["grid-11"]\nseeds = [1]\n[options]\nend_time_s = 120\n'
                               '[[methods]]\nmethod = "gh"\n'),
        "toml_no_instances": ("noinst.toml", 'instances = []\nseeds = [1]\n[[methods]]\nmethod = "gh"\n'),
        "toml_baseline": ("base.toml", 'instances = ["grid-11"]\nseeds = [1]\nbaseline = "gh-paper"\n'
                          '[[methods]]\nmethod = "gh"\n'),
        "toml_huge_grid": ("huge.toml", 'instances = ["grid-11"]\nseeds = [1]\n[[methods]]\nmethod = "rhc"\n'
                           f"[methods.grid]\nmu = {list(range(100))}\ngamma = {list(range(100))}\n"
                           f"theta = {list(range(100))}\n"),
        "toml_repeated": ("rep.toml", 'instances = ["grid-11", "grid-11"]\nseeds = [1]\n[[methods]]\n'
                          'method = "gh"\n'),
        "toml_inf_timeout": ("inf.toml", 'instances = ["grid-11"]\nseeds = [1]\nrun_timeout = inf\n[options]\n'
                             'end_time_s = 300\nwarmup_s = 0\n[[methods]]\nmethod = "gh"\n'),
    }
    for key, (name, body) in own.items():
        (tmp / name).write_text(body)
        files[key] = str(tmp / name)
    sweep = tmp / "old-sweep"
    (sweep / "runs").mkdir(parents=True)
    (sweep / "sweep.json").write_text('{"format": 2}\n')
    files["old_sweep"] = str(sweep)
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


#: (case id, argv, a piece of the one error line), as in :data:`tests.support.catalogue.CATALOGUE`.
PROBE: list[tuple[str, list[str], str]] = [
    ("trips-fifo", [*NET, "--trips", "{fifo}"], "not a regular file (a pipe or a device)"),
    ("net-fifo", [*RUN, "--network", "{fifo}"], "not a regular file (a pipe or a device)"),
    ("trips-infinite-coordinates", [*NET, "--trips", "{infinite}"],
     "most dropped: coordinates missing or unreadable, 2; expected finite decimal degrees"),
    ("trips-one-row", [*NET, "--trips", "{one_row}"], "pass --rate to resample"),
    ("trips-timestamps-format", [*NET, "--trips", "{bad_time}"], "expected YYYY-MM-DD HH:MM:SS"),
    ("variant-empty-value", [*GRID, "--method", "rhc:mu="], "parameter 'mu' has no value (write mu=VALUE)"),
    # probe 3: neither command overwrites the other's folder
    ("run-into-a-comparison", [*GRID, "--out", "{old_sweep}", "--force"], "holds a comparison (sweep.json), not a run"),
    ("compare-into-a-run", [*COMPARE, "--out", "{old_run}", "--resume"],
     "holds a run (summary.json), not a comparison"),
    ("compare-out-is-a-file", [*COMPARE, "--out", "{plain}"], "cannot write there (a file, not a folder)"),
    # probe 4: a setting given twice
    ("compare-repeated-instance", [*COMPARE, "--instance", "grid-11,grid-11"], "instance grid-11 is given twice"),
    ("compare-repeated-seed", [*COMPARE, "--seeds", "1-3,2"], "seed 2 is given twice"),
    ("compare-repeated-omega", [*COMPARE, "--omega", "0.5,0.5"], "0.5 is given twice"),
    ("toml-repeated-instance", [*TOML, "{toml_repeated}"], "instance grid-11 is given twice"),
    # probe 5: what every run would refuse is refused once, before anything is written
    ("compare-seed-negative", [*COMPARE, "--seeds=-1"], "seed -1 is not an integer >= 0"),
    ("compare-end-time-in-warmup", [*COMPARE, "--end-time", "120"], "ends within grid-11's 1200 s warm-up"),
    ("toml-seed-negative", [*TOML, "{toml_neg_seeds}"], "seed -3 is not an integer >= 0"),
    ("toml-end-time-in-warmup", [*TOML, "{toml_end_in_warmup}"], "[options] end_time_s 120 s ends within"),
    # probe 9, 13, 14: grids counted before they are built, no instance, an unknown reference
    ("toml-huge-grid", [*TOML, "{toml_huge_grid}"], "hold 1,000,000 variants"),
    ("toml-no-instances", [*TOML, "{toml_no_instances}"], "'instances' is empty"),
    ("compare-unknown-baseline", [*COMPARE, "--baseline", "gh-paper"], "--baseline 'gh-paper' is not a variant"),
    ("toml-unknown-baseline", [*TOML, "{toml_baseline}"], "base.toml: baseline 'gh-paper' is not a variant"),
    # probe 15: engine options the engine does not have
    ("builtin-engine-option", [*GRID, "--engine-option", "step_s=abc"], "builtin engine's only setting is move_times"),
    ("compare-builtin-engine-option", [*COMPARE, "--engine-option", "step_s=1"],
     "builtin engine's only setting is move_times"),
    # service guarantees: a limit is a positive number of seconds (inf: none)
    ("max-wait-negative", [*GRID, "--max-wait", "-5"], "--max-wait -5.0 is not a positive number of seconds"),
    ("max-delay-zero", [*GRID, "--max-delay", "0"], "--max-delay 0.0 is not a positive number of seconds"),
    ("compare-max-wait-nan", [*COMPARE, "--max-wait", "nan"], "--max-wait nan is not a positive number of seconds"),
    # the third round: bounds the parameter check knows, settings given once, flags checked first
    ("rtv-batch-below-a-second", [*GRID, "--method", "rtv:batch_s=1e-9"],
     "rtv: batch_s 1e-09 is not a number in [1, 3600] s"),
    ("online-setting-twice", [*GRID, "--travel-times", "online:refresh_s=60+refresh_s=120"],
     "refresh_s is given twice"),
    ("check-method-negative-seed", ["check-method", "gh", "--engine", "builtin", "--seed", "-1"],
     "--seed -1 is not an integer >= 0"),
    ("calibrate-omega", ["calibrate", "--instance", "grid-11", "--engine", "builtin", "--omega", "2", "--out",
                         "{tmp}/times.csv"], "--omega 2 is not in [0, 1]"),
]
