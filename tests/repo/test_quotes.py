"""Every number the README and docs/ quote from a sweep comes back from the committed records.

The quotes are the ``<!-- rsopt quote ... -->TEXT<!-- rsopt end -->`` blocks (``rsopt/experiment/quote.py``);
nothing is run here: the records under ``docs/records/`` are read.
"""

from __future__ import annotations

import gzip
import os
import shutil
from pathlib import Path

import pytest

from rsopt.cli import main
from rsopt.core.errors import InputError
from rsopt.experiment.quote import Folder, check, quotes, write
from rsopt.experiment.store import pack
from rsopt.experiment.sweep import report_folder
from tests.support.paths import ROOT

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
OVERLOAD = ROOT / "docs" / "records" / "overload-cohort"


def test_every_quote_of_the_docs_agrees_with_its_records() -> None:
    assert sum(len(quotes(d)) for d in DOCS) > 0
    assert check(DOCS) == []


def test_every_committed_sweep_is_quoted_somewhere() -> None:
    """A folder of records nobody quotes is either stale or a number the docs give without its quote."""
    named = " ".join(q.args for d in DOCS for q in quotes(d))
    for folder in sorted(p.parent for p in (ROOT / "docs" / "records").glob("*/sweep.json")):
        assert f"records/{folder.name}" in named, f"docs/records/{folder.name} is quoted by no document"


def _doc(tmp_path: Path, body: str) -> Path:
    rel = os.path.relpath(OVERLOAD, tmp_path)
    doc = tmp_path / "doc.md"
    doc.write_text(body.replace("FOLDER", rel))
    return doc


def test_a_number_that_differs_from_its_record_is_named(tmp_path: Path) -> None:
    doc = _doc(tmp_path, "a\n`rhc` took <!-- rsopt quote ratio FOLDER rhc/gh -->0.70 [0.585, 0.850]"
                         "<!-- rsopt end -->.\n"
                         "<!-- rsopt quote mean FOLDER fh-milp cohort_unserved digits=1 -->13.3"
                         "<!-- rsopt end -->\n")
    stale = check([doc])
    assert len(stale) == 1 and stale[0].startswith(f"{doc}:2: ") and "0.705 [0.585, 0.850]" in stale[0]
    assert write([doc]) == [doc]
    assert check([doc]) == [] and "took <!-- rsopt quote ratio" in doc.read_text()
    assert main(["quote", str(doc)]) == 0


def test_tables_are_written_and_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _doc(tmp_path, "<!-- rsopt quote ratios FOLDER -->\n<!-- rsopt end -->\n"
                         "<!-- rsopt quote methods FOLDER -->\n<!-- rsopt end -->\n")
    assert main(["quote", str(doc)]) == 1
    assert "2 quotes in 1 files, 2 differ from their records" in capsys.readouterr().out
    assert main(["quote", "--write", str(doc)]) == 0
    text = doc.read_text()
    assert "| `rhc` | **0.705 [0.585, 0.850]** |" in text  # the report's adjusted interval, which clears 1
    assert "| `fh-milp` | 0.863 [0.582, 1.278] |" in text
    assert "| `fh-milp` | 3 | 50.69 | 2.56 | 0.5665 | 13.3 |" in text
    assert main(["quote", str(doc)]) == 0


def test_a_sweep_agrees_with_itself(tmp_path: Path) -> None:
    """The agreement of a folder with itself: every ratio of ratios is 1 and the order is the same (tau 1)."""
    doc = _doc(tmp_path, "<!-- rsopt quote agreement FOLDER FOLDER labels=a,b -->\n<!-- rsopt end -->\n")
    assert write([doc]) == [doc]
    text = doc.read_text()
    assert "| `rhc` | 0.705 | 0.705 | 1.000 " in text and "| `fh-milp` | 0.863 | 0.863 | 1.000 " in text
    assert "| b | `rhc` < `fh-milp` | 1.00 |" in text
    assert check([doc]) == []


@pytest.mark.parametrize(("body", "message"), [
    ("<!-- rsopt quote ratio FOLDER rhc -->x<!-- rsopt end -->", "'rhc' is not VARIANT/REFERENCE"),
    ("<!-- rsopt quote median FOLDER rhc -->x<!-- rsopt end -->", "cannot read the quote 'median"),
    ("<!-- rsopt quote ratio FOLDER nope/gh -->x<!-- rsopt end -->", "no comparison of 'nope' with 'gh'"),
    ("<!-- rsopt quote mean FOLDER rhc no_such_column -->x<!-- rsopt end -->", "runs.csv has no column"),
    ("<!-- rsopt quote ratio FOLDER rhc/gh setting=grid -->x<!-- rsopt end -->", "no setting matches 'grid'"),
    ("<!-- rsopt quote ratios nowhere -->x<!-- rsopt end -->", "holds no comparison"),
    ("<!-- rsopt quote preface FOLDER -->x<!-- rsopt end -->", "its report has no preface to quote"),
    ("<!-- rsopt quote ratios FOLDER labels=a,b -->x<!-- rsopt end -->", "labels= names 2 columns; the table has 1"),
    ("<!-- rsopt quote ratio FOLDER rhc/gh show=mean -->x<!-- rsopt end -->", "show='mean' is not one of all, "),
])
def test_a_quote_that_cannot_be_read_is_one_line(tmp_path: Path, body: str, message: str) -> None:
    doc = _doc(tmp_path, body)
    with pytest.raises(InputError, match=message) as err:
        check([doc])
    assert str(err.value).startswith(f"{doc}:1: ") and "\n" not in str(err.value)


def _plain_copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    for gz in dst.rglob("*.csv.gz"):
        gz.with_suffix("").write_bytes(gzip.decompress(gz.read_bytes()))
        gz.unlink()
    return dst


def test_packed_records_read_and_report_as_before(tmp_path: Path) -> None:
    copy = _plain_copy(OVERLOAD, tmp_path / "packed")
    before = Folder.load(copy).runs
    n = pack(copy)
    assert n == len(list(copy.glob("runs/*.passengers.csv.gz"))) + 1 and not list(copy.glob("runs/*.csv"))
    assert Folder.load(copy).runs.equals(before)
    (copy / "report.md").unlink()
    report_folder(copy)
    assert (copy / "report.md").read_bytes() == (OVERLOAD / "report.md").read_bytes()
    again = _plain_copy(OVERLOAD, tmp_path / "again")
    pack(again)
    assert all((copy / p.relative_to(again)).read_bytes() == p.read_bytes() for p in again.glob("runs/*.gz"))
