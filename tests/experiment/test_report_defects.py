"""The readers and packers of a sweep's folder: what ``rsopt report`` and ``rsopt quote`` read is checked.

A document (``report.md``, a quoted number) is made only of the records ``sweep.json`` says the sweep
finished; a folder whose records are missing, damaged or edited, or whose ``sweep.json`` is not one,
is one line of error with nothing written. The tables of a folder are one passengers table however
it was packed and resumed, and a pack holds the folder's lock and can be interrupted and finished.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from rsopt.cli import main
from rsopt.core.errors import InputError
from rsopt.core.methods import parse_variants
from rsopt.engines.base import RunOptions
from rsopt.experiment import store as store_module
from rsopt.experiment import sweep as sweep_module
from rsopt.experiment.files import FolderLock
from rsopt.experiment.quote import Folder
from rsopt.experiment.spec import Experiment
from rsopt.experiment.store import SweepStore, pack
from rsopt.experiment.sweep import read_sweep_doc, report_folder, run_experiment, spec_from_json, sweep, write_results

EXPERIMENT = Experiment(instances=("grid-11",), variants=tuple(parse_variants("gh,nearest")), seeds=(1, 2),
                        omegas=(0.5,), options=RunOptions(end_time_s=900.0, warmup_s=300.0), baseline="gh")


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One finished sweep of four runs, copied by each test that changes it."""
    out = tmp_path_factory.mktemp("made") / "c"
    sweep(EXPERIMENT, out, workers=1, progress=False, figures=False)
    return out


@pytest.fixture()
def folder(made: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "c"
    shutil.copytree(made, copy)
    return copy


def _keys(out: Path) -> list[str]:
    return [r["key"] for r in json.loads((out / "sweep.json").read_text())["runs"]]


def _files(out: Path) -> dict[str, bytes]:
    """Every file of the folder but its lock, by path: what "nothing written" compares."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and p.name != FolderLock.NAME}


def _edit_json(path: Path, change: Callable[[Any], object]) -> None:
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def _packed_gz(run: Path) -> Path:
    """Pack the folder of ``run`` (a ``runs/KEY.passengers.csv``) and return the run's ``.gz``."""
    pack(run.parents[1])
    return run.with_name(run.name + ".gz")


# What a hostile probe did to the record of the second run (gh, seed 2), and what the error then says.
DAMAGE: dict[str, tuple[Callable[[Path, Path], object], str]] = {
    "record-removed": (lambda rec, pas: rec.unlink(), "is missing"),
    "record-truncated": (lambda rec, pas: rec.write_text(rec.read_text()[:200]), "is not readable JSON"),
    "record-not-an-object": (lambda rec, pas: rec.write_text("[1, 2]\n"), "not a JSON object"),
    "record-edited": (lambda rec, pas: _edit_json(rec, lambda d: d["row"].update(served=1)),
                      "changed after the run"),
    "record-of-another-format": (lambda rec, pas: _edit_json(rec, lambda d: d.update(format=2)), "of format 2"),
    "passengers-removed": (lambda rec, pas: pas.unlink(), "(or .gz) is missing"),
    "passengers-truncated": (lambda rec, pas: pas.write_text(pas.read_text()[:300]), "not the run's"),
    "passengers-edited": (lambda rec, pas: pas.write_text(pas.read_text().replace(",1,", ",2,", 1)), "not the run's"),
    "passengers-gz-truncated": (lambda rec, pas: (lambda gz: gz.write_bytes(gz.read_bytes()[:200]))(_packed_gz(pas)),
                                "passengers.csv.gz is not readable"),
    "passengers-gz-corrupt": (lambda rec, pas: (lambda gz: gz.write_bytes(gz.read_bytes()[:40] + b"xxxx"
                                                                         + gz.read_bytes()[44:]))(_packed_gz(pas)),
                              "passengers.csv.gz is not readable"),
    "passengers-gz-of-another-run": (
        lambda rec, pas: (lambda gz: gz.write_bytes(gzip.compress(b"passenger\n1\n", mtime=0)))(_packed_gz(pas)),
        "passengers.csv.gz is not the run's"),
}


@pytest.mark.parametrize("damage", list(DAMAGE), ids=list(DAMAGE))
def test_a_damaged_record_is_refused_in_one_line_with_nothing_written(
        folder: Path, damage: str, capsys: pytest.CaptureFixture[str]) -> None:
    """`rsopt report` and `rsopt quote` refuse a folder one of whose finished runs is not intact (defect 2).

    Before: report exited 0 and wrote a report of the three runs left, without intervals or a partial note.
    """
    key = _keys(folder)[1]
    do, says = DAMAGE[damage]
    do(folder / "runs" / f"{key}.json", folder / "runs" / f"{key}.passengers.csv")
    before = _files(folder)
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"rsopt: error: {str(folder)!r}: run {key} of sweep.json: ")
    assert says in err and "Traceback" not in err
    assert _files(folder) == before
    for read in (lambda: report_folder(folder), lambda: Folder.load(folder)):  # quote reads through finished_records
        with pytest.raises(InputError, match=f"run {key} of sweep.json"):
            read()
    assert _files(folder) == before


def test_the_first_bad_record_is_named_and_the_others_counted(folder: Path) -> None:
    keys = _keys(folder)
    for key in keys[1:3]:
        (folder / "runs" / f"{key}.json").unlink()
    with pytest.raises(InputError, match=f"run {keys[1]} of sweep.json: .* is missing \\(1 more runs too\\)"):
        report_folder(folder)


def test_a_stopped_sweep_is_reported_from_the_runs_it_finished(tmp_path: Path) -> None:
    """A sweep stopped early names its finished runs in sweep.json: the others may be missing, those may not."""
    out = tmp_path / "c"
    done = run_experiment(EXPERIMENT, out, workers=1, progress=False)
    keys = [s.key for s in done.specs]
    for key in keys[2:]:  # as if the sweep had been stopped after two runs
        (out / "runs" / f"{key}.json").unlink()
    write_results(dataclasses.replace(done, records={k: done.records[k] for k in keys[:2]}, stopped=True),
                  figures=False)
    assert json.loads((out / "sweep.json").read_text())["report"]["finished"] == keys[:2]
    text = (out / "report.md").read_text()
    again = report_folder(out)
    assert again.text == text and "stopped after 2 of 4 runs" in text and (again.listed, len(again.runs)) == (4, 2)
    (out / "runs" / f"{keys[0]}.json").unlink()
    with pytest.raises(InputError, match=f"run {keys[0]} of sweep.json: its record .* is missing"):
        report_folder(out)


def test_a_killed_sweep_is_reported_partial_but_never_from_a_damaged_record(folder: Path) -> None:
    """A sweep killed before its report names no finished runs: a missing record is a run it did not reach."""
    _edit_json(folder / "sweep.json", lambda d: d.pop("report"))
    keys = _keys(folder)
    (folder / "runs" / f"{keys[3]}.json").unlink()
    done = report_folder(folder)
    assert len(done.runs) == 3 and "**Partial:** the sweep was stopped after 3 of 4 runs" in done.text
    passengers = folder / "runs" / f"{keys[0]}.passengers.csv"
    passengers.write_text(passengers.read_text()[:100])
    with pytest.raises(InputError, match=f"run {keys[0]} of sweep.json: its passengers file"):
        report_folder(folder)


def test_a_report_of_an_older_rsopt_that_finished_needs_every_run(folder: Path) -> None:
    """A sweep.json without `finished` whose report says not stopped (the committed records): every run is needed."""
    _edit_json(folder / "sweep.json", lambda d: d["report"].pop("finished", None))
    report_folder(folder)
    (folder / "runs" / f"{_keys(folder)[2]}.json").unlink()
    with pytest.raises(InputError, match="is missing"):
        report_folder(folder)


def _set(path: list[Any], value: Any) -> Callable[[Any], None]:
    def change(doc: Any) -> None:
        for p in path[:-1]:
            doc = doc[p]
        doc[path[-1]] = value
    return change


# A sweep.json that is valid JSON but not a sweep's, and what the one line says (defect 5).
BAD_DOCS: dict[str, tuple[Callable[[Any], object], str]] = {
    "run-without-options": (lambda d: d["runs"][0].pop("options"), "is not a run entry \\(no 'options'\\)"),
    "seed-not-a-number": (_set(["runs", 0, "seed"], "x"), "is not a run entry \\(invalid literal"),
    "run-not-an-object": (_set(["runs", 0], [1, 2]), "is not a run entry"),
    "options-unknown": (_set(["runs", 0, "options", "colour"], 1), "is not a run entry"),
    "overrides-not-pairs": (_set(["runs", 0, "overrides"], 5), "is not a run entry"),
    "run-listed-twice": (lambda d: d["runs"].append(d["runs"][0]), "is listed twice"),
    "settings-a-list": (_set(["settings"], []), "settings is not a JSON object"),
    "baseline-a-number": (_set(["settings", "baseline"], 3), "settings.baseline is not a string"),
    "versions-a-string": (_set(["versions"], "x"), "versions is not a JSON object"),
    "report-a-list": (_set(["report"], []), "report is not a JSON object"),
    "report-figures-a-string": (_set(["report", "figures"], "yes"), "report.figures is not a JSON bool"),
    "report-metric-unknown": (_set(["report", "metric"], "nonsense"), "report.metric 'nonsense' is not a column"),
    "report-finished-numbers": (_set(["report", "finished"], [1, 2]), "report.finished is not a list of run keys"),
    "reproduce-preface-without-quick": (_set(["report", "preface"], {"kind": "reproduce"}), "says not whether"),
}


@pytest.mark.parametrize("bad", list(BAD_DOCS), ids=list(BAD_DOCS))
def test_a_bad_sweep_json_is_one_line(folder: Path, bad: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Before: `rsopt report` and `quote` printed a KeyError, ValueError or AttributeError traceback."""
    change, says = BAD_DOCS[bad]
    _edit_json(folder / "sweep.json", change)
    before = _files(folder)
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"rsopt: error: {str(folder)!r}: sweep.json")
    for read in (lambda: report_folder(folder), lambda: Folder.load(folder), lambda: read_sweep_doc(folder)):
        with pytest.raises(InputError, match=says):
            read()
    assert _files(folder) == before


def test_a_bad_run_entry_is_an_input_error_on_its_own() -> None:
    with pytest.raises(InputError, match="sweep.json: run 'k' is not a run entry \\(no 'options'\\)"):
        spec_from_json({"key": "k", "method": "gh"})


def test_a_resume_after_a_pack_leaves_one_passengers_table(folder: Path) -> None:
    """Before: the resume wrote plain passengers files (the table, the redone run's) beside stale packed ones (#10)."""
    clean = _files(folder)
    assert report_folder(folder, pack=True).packed == 5
    key = _keys(folder)[1]
    (folder / "runs" / f"{key}.json").unlink()
    sweep(EXPERIMENT, folder, workers=1, progress=False, figures=False, resume=True)
    assert not (folder / "passengers.csv.gz").exists()
    assert (folder / "passengers.csv").read_bytes() == clean["passengers.csv"]
    for k in _keys(folder):
        assert len(list((folder / "runs").glob(f"{k}.passengers.csv*"))) == 1
    assert (folder / "runs" / f"{key}.passengers.csv").read_bytes() == clean[f"runs/{key}.passengers.csv"]
    assert len(report_folder(folder).runs) == 4


def test_a_pack_holds_the_folder_lock(folder: Path) -> None:
    """Before: the pack ran outside the lock, beside a sweep in the folder (defect 16)."""
    lock = FolderLock(folder)
    lock.acquire()
    try:
        with pytest.raises(InputError, match="is in use by another rsopt command"):
            pack(folder)
        with pytest.raises(InputError, match="is in use by another rsopt command"):
            report_folder(folder, pack=True)
    finally:
        lock.release()
    assert not list(folder.rglob("*.gz"))


def test_an_interrupted_pack_leaves_every_file_whole_and_a_rerun_finishes_it(
        folder: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An interrupted pack leaves each passengers file readable and the lock free; a rerun packs the rest (#16)."""
    before = report_folder(folder).runs
    real = store_module.atomic_write
    calls = []

    def interrupted(path: Path, text: str | bytes) -> None:
        calls.append(path)
        if len(calls) == 3:
            raise KeyboardInterrupt
        real(path, text)

    monkeypatch.setattr(store_module, "atomic_write", interrupted)
    with pytest.raises(KeyboardInterrupt):
        report_folder(folder, pack=True)
    monkeypatch.undo()
    assert len(list(folder.glob("runs/*.gz"))) == 2 and len(list(folder.glob("runs/*.passengers.csv"))) == 2
    assert not list(folder.rglob("*.tmp"))
    pd.testing.assert_frame_equal(report_folder(folder).runs, before)  # read as before, lock given back
    assert report_folder(folder, pack=True).packed == 3
    assert not list(folder.rglob("*.passengers.csv")) and not (folder / "passengers.csv").exists()
    pd.testing.assert_frame_equal(report_folder(folder).runs, before)


def test_a_pack_interrupted_between_its_two_steps_reads_the_plain_file(folder: Path) -> None:
    """Between a .gz written and its plain file removed both are there, the same text; a rerun ends the pack."""
    run = next(folder.glob("runs/*.passengers.csv"))
    run.with_name(run.name + ".gz").write_bytes(gzip.compress(run.read_bytes(), mtime=0))
    before = report_folder(folder).text
    assert report_folder(folder, pack=True).packed == 5 and report_folder(folder).text == before


def test_the_tables_sweep_json_and_report_are_written_as_one(folder: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A failure while the report is made leaves the old tables, sweep.json and report (before: new tables)."""
    done = run_experiment(EXPERIMENT, folder, workers=1, progress=False, resume=True)
    before = _files(folder)

    def broken(*args: object, **kw: object) -> str:
        raise InputError("out: cannot write report.md (No space left on device)", param="out")

    monkeypatch.setattr(sweep_module, "report_markdown", broken)
    with pytest.raises(InputError, match="No space left"):
        write_results(dataclasses.replace(done, records=dict(list(done.records.items())[:2])), figures=False)
    assert _files(folder) == before


def test_force_removes_the_old_sweeps_documents(folder: Path) -> None:
    """A sweep started again with force leaves no table or report of the old one's records (they are deleted)."""
    store = SweepStore(folder)
    store.prepare(EXPERIMENT.specs(), EXPERIMENT.settings(), resume=False, force=True)
    store.release()
    assert not any((folder / n).exists() for n in ("runs.csv", "passengers.csv", "report.md"))
    assert not list((folder / "runs").iterdir())


def test_a_sweep_json_that_is_not_an_object_does_not_stop_a_resume_check(folder: Path) -> None:
    (folder / "sweep.json").write_text("[1, 2]\n")
    SweepStore(folder)._check_sumo_release({"eclipse-sumo": "1"})  # before: AttributeError
    assert SweepStore(folder).finished_keys() is None
