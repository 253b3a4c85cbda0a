"""``rsopt quote`` on malformed or hostile documents: one line of error, nothing written.

A marker left open, nested, without its ``-->`` or an end without its quote is an error naming the
document and line (never text swallowed up to some later end, nor a quote silently skipped); the scan
is linear whatever the text; ``--write`` renders every quote of every document before it writes any,
and writes through temporary files and renames. The records are those of ``docs/records/``.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import pytest

from rsopt.cli import main
from rsopt.core.errors import InputError
from rsopt.experiment import quote as quote_module
from rsopt.experiment.quote import Folder, Loader, check, quotes, write
from tests.support.paths import ROOT

OVERLOAD = ROOT / "docs" / "records" / "overload-cohort"
STALE = "<!-- rsopt quote ratio FOLDER rhc/gh -->3.170<!-- rsopt end -->"
GOOD = "0.705 [0.585, 0.850]"  # what the records give for STALE


def _doc(tmp_path: Path, body: str, name: str = "doc.md") -> Path:
    doc = tmp_path / name
    doc.write_text(body.replace("FOLDER", os.path.relpath(OVERLOAD, tmp_path)), newline="")
    return doc


def _refused(doc: Path, message: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Checking and rewriting ``doc`` are each one line of error naming it; the file is left as it was."""
    before = doc.read_bytes()
    for argv in (["quote", str(doc)], ["quote", "--write", str(doc)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"rsopt: error: {doc}") and message in err and err.count("\n") == 1, err
    assert doc.read_bytes() == before
    assert sorted(p.name for p in doc.parent.iterdir()) == [doc.name]  # no temporary file left behind


def test_an_open_quote_does_not_swallow_the_next_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _doc(tmp_path, "A <!-- rsopt quote ratio FOLDER rhc/gh -->3.170\n\n"
                         "B <!-- rsopt quote mean FOLDER fh-milp cohort_unserved digits=1 -->13.3<!-- rsopt end -->\n")
    _refused(doc, f"{doc}:3: a quote inside the quote of line 1", capsys)


@pytest.mark.parametrize(("body", "message"), [
    ("x\n" + STALE.replace("<!-- rsopt end -->", ""), ":2: the quote 'ratio "),  # no end before the file ends
    ("x\n<!-- rsopt quote ratio FOLDER rhc/gh 3.170\n", ":2: a quote marker without its closing '-->'"),
    ("<!-- rsopt quote ratio FOLDER rhc/gh 3.170 <!-- a note -->\n", ":1: a quote marker without its closing"),
    ("<!-- rsopt quote ratios FOLDER -->\n<!-- rsopt quote ratio FOLDER rhc/gh -->1<!-- rsopt end -->\n"
     "<!-- rsopt end -->\n", ":2: a quote inside the quote of line 1"),
    (STALE + "\n\n<!-- rsopt end -->\n", ":3: '<!-- rsopt end -->' without a quote marker"),
    ("<!-- rsopt qoute ratio FOLDER rhc/gh -->1<!-- rsopt end -->", ":1: '<!-- rsopt qoute ratio "),
], ids=["no-end-before-the-file-ends", "marker-without-closing", "marker-closed-by-a-comment", "quote-inside-a-quote",
        "end-without-a-marker", "misspelt-quote"])
def test_a_malformed_document_is_one_line_naming_its_line(tmp_path: Path, body: str, message: str,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    doc = _doc(tmp_path, body)
    _refused(doc, f"{doc}{message}", capsys)


def test_the_scan_is_linear(tmp_path: Path) -> None:
    """Open markers by the hundred once took seconds (a backtracking pattern); many quotes, a count per quote."""
    doc = tmp_path / "open.md"
    doc.write_text("<!-- rsopt quote x -->" * 500)
    start = time.perf_counter()
    with pytest.raises(InputError, match="a quote inside the quote of line 1"):
        quotes(doc)
    doc.write_text("<!-- rsopt quote mean F v c -->1<!-- rsopt end -->\n" * 20_000)
    assert len(quotes(doc)) == 20_000 and quotes(doc)[-1].line == 20_000
    assert time.perf_counter() - start < 1.5


@pytest.mark.parametrize(("data", "message"), [
    (b"\xff\xfe<!-- rsopt quote", "not UTF-8 text (byte 0xff at offset 0)"),
    (b"\x89PNG\r\n\x1a\n\x00\x00", "not a text file (it holds NUL bytes)"),
])
def test_a_file_that_is_not_text_is_one_line(tmp_path: Path, data: bytes, message: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    doc = tmp_path / "doc.md"
    doc.write_bytes(data)
    _refused(doc, f"{doc}: {message}", capsys)


@pytest.mark.parametrize(("args", "message"), [
    ('ratio "FOLDER rhc/gh', "cannot read the quote 'ratio \""),
    ("mean FOLDER rhc cohort_unserved digit=3", "a mean quote takes no option digit="),
    ("mean FOLDER rhc cohort_unserved digits=1 digits=2", "the option digits= is given twice"),
    ("mean FOLDER rhc cohort_unserved digits=x", "digits='x' is not a whole number from 0 to 12"),
    ("mean FOLDER rhc cohort_unserved digits=-1", "digits='-1' is not a whole number"),
    ("ratio FOLDER rhc/gh show=verdict threshold=x", "threshold='x' is not a number above 0"),
    ("ratio FOLDER rhc/gh show=verdict threshold=nan", "threshold='nan' is not a number above 0"),
    ("ratio FOLDER rhc/gh threshold=2", "threshold= is the claim of show=verdict"),
    ("ratio FOLDER rhc/ show=geomean", "'rhc/' is not VARIANT/REFERENCE"),
    ("ratio FOLDER rhc/gh metric=nope", "metric='nope': runs.csv has no such column"),
    ("ratios FOLDER variants=rhc,nope", "variants=: no comparison of 'nope' with 'gh'"),
    ("ratios FOLDER labels=", "labels='': give distinct names"),
    ("agreement FOLDER FOLDER", "two of its folders are named alike"),
    ("agreement FOLDER FOLDER labels=a,a", "labels='a,a': give distinct names"),
    ("agreement FOLDER FOLDER labels=a,b variants=nope", "variants=: 'nope' is not compared with 'gh'"),
])
def test_bad_arguments_are_one_line(tmp_path: Path, args: str, message: str,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    doc = _doc(tmp_path, f"x\n<!-- rsopt quote {args} -->x<!-- rsopt end -->\n")
    _refused(doc, f"{doc}:2: {message}", capsys)


def test_nothing_is_written_unless_every_document_renders(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    a = _doc(tmp_path, STALE + "\n", "a.md")
    b = _doc(tmp_path, STALE.replace("rhc/gh", "nope/gh") + "\n", "b.md")
    before = a.read_bytes()
    assert main(["quote", "--write", str(a), str(b)]) == 2
    assert "b.md:1: no comparison of 'nope'" in capsys.readouterr().err
    assert a.read_bytes() == before


def test_a_document_that_cannot_be_written_leaves_every_document_as_it_was(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    a = _doc(tmp_path, STALE + "\n", "a.md")
    (tmp_path / "full").mkdir()
    b = _doc(tmp_path / "full", STALE + "\n", "b.md")
    before = a.read_bytes(), b.read_bytes()
    real = tempfile.mkstemp

    def mkstemp(*args: object, dir: str, **kw: object) -> tuple[int, str]:  # noqa: A002 (mkstemp's own name)
        if Path(dir) == b.parent:
            raise OSError(28, "No space left on device")
        return real(*args, dir=dir, **kw)  # type: ignore[call-overload]

    monkeypatch.setattr(quote_module.tempfile, "mkstemp", mkstemp)
    monkeypatch.setattr(Path, "write_text", lambda *a, **k: pytest.fail("wrote a document in place"))
    with pytest.raises(InputError, match=r"b\.md: cannot rewrite it \(No space left on device\); nothing was"):
        write([a, b])
    assert (a.read_bytes(), b.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.md", "b.md", "full"]


def test_a_read_only_document_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    doc = _doc(tmp_path, STALE + "\n")
    doc.chmod(0o444)
    before = doc.read_bytes()
    real = os.access
    monkeypatch.setattr(quote_module.os, "access",  # as root every file is writable: say what a user's access is
                        lambda p, mode: not (Path(p) == doc and mode & os.W_OK) and real(p, mode))
    assert main(["quote", "--write", str(doc)]) == 2
    assert capsys.readouterr().err == f"rsopt: error: {doc}: cannot rewrite it (read-only); nothing was written\n"
    assert doc.read_bytes() == before


def test_a_document_changed_while_its_quotes_render_is_left_alone(tmp_path: Path) -> None:
    doc = _doc(tmp_path, STALE + "\n")
    load = Loader()

    def editing(path: Path) -> Folder:
        doc.write_text(doc.read_text() + "a line the author just typed\n")
        return load(path)

    with pytest.raises(InputError, match="changed while its quotes were rendered; nothing was written"):
        write([doc], editing)
    assert doc.read_text().endswith("a line the author just typed\n")


def test_a_rewrite_keeps_the_line_ends_the_mode_and_the_link(tmp_path: Path) -> None:
    doc = _doc(tmp_path, "x\r\n" + STALE + "\r\n<!-- rsopt quote methods FOLDER -->\r\n<!-- rsopt end -->\r\n")
    doc.chmod(0o640)
    link = tmp_path / "link.md"
    link.symlink_to(doc.name)
    assert write([link, doc]) == [link]  # the same file, rewritten once
    data = doc.read_bytes()
    assert f"-->{GOOD}<!--".encode() in data and b"\r\n| `fh-milp` | 3 | 50.69 | 2.56 | 0.5665 | 13.3 |\r\n" in data
    assert data.count(b"\n") == data.count(b"\r\n")
    assert check([doc]) == [] and link.is_symlink() and doc.stat().st_mode & 0o777 == 0o640
