"""The comparisons the docs quote are committed with their records, and their reports come back from them.

Every folder under ``docs/records/`` is a sweep folder (``sweep.json``, ``runs/``, the tables and the
report) as ``rsopt compare`` wrote it; nothing is run here.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest

from rsopt.experiment.sweep import report_folder
from tests.support.paths import ROOT

RECORDS = ROOT / "docs" / "records"
FOLDERS = sorted(p.parent for p in RECORDS.glob("*/sweep.json"))


@pytest.mark.parametrize("folder", FOLDERS, ids=[f.name for f in FOLDERS])
def test_the_report_comes_back_from_the_records(folder: Path, tmp_path: Path) -> None:
    """`rsopt report` on a copy of the committed folder writes its committed report.md byte for byte."""
    copy = tmp_path / folder.name
    shutil.copytree(folder, copy)
    (copy / "report.md").unlink()
    report_folder(copy)
    assert (copy / "report.md").read_bytes() == (folder / "report.md").read_bytes()


@pytest.mark.parametrize("folder", FOLDERS, ids=[f.name for f in FOLDERS])
def test_every_method_of_a_seed_has_the_same_cohort(folder: Path) -> None:
    """Under the cohort rule the measured passengers of every method of a setting and seed are the same ids
    (the finished runs of the settings measured on a cohort; a reproduction has settings of both rules),
    and so are those of the settings that differ only in ω or fleet size (a reproduction's sweeps: the
    same demand and window), so that a setting with a single method is checked against its siblings."""
    runs = pd.read_csv(folder / "runs.csv")
    runs = runs[runs["setting"].str.contains("measure cohort") & (runs["status"] == "ok")]
    if not len(runs):
        pytest.skip("no finished run measured on a cohort")
    table = folder / "passengers.csv"
    passengers = pd.read_csv(table if table.exists() else folder / "passengers.csv.gz")  # packed: rsopt report --pack
    finished = pd.MultiIndex.from_frame(runs[["setting", "variant", "seed"]])
    measured = passengers[passengers["measured"]
                          & pd.MultiIndex.from_frame(passengers[["setting", "variant", "seed"]]).isin(finished)]
    def demand(setting: pd.Series) -> pd.Series:  # the setting without what leaves demand and window alone
        return setting.str.replace(r"(omega|vehicles) [0-9.]+, ", "", regex=True)

    measured = measured.assign(demand=demand(measured["setting"]))
    runs = runs.assign(demand=demand(runs["setting"]))
    for (base, seed), group in measured.groupby(["demand", "seed"]):
        ids = {run: tuple(sorted(g["passenger"])) for run, g in group.groupby(["setting", "variant"])}
        assert len(set(ids.values())) == 1, (base, seed, sorted(ids))
        here = runs[(runs["demand"] == base) & (runs["seed"] == seed)]
        assert len(ids) == len(here) > 1
