"""The bad-input catalogue: every case ends with one `rsopt: error:` line, exit code 2, and the disk unchanged."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rsopt.cli import main
from tests.support.catalogue import CATALOGUE, case_argv, check_one_line, make_inputs


def snapshot(root: Path) -> dict[str, str]:
    """Every file and folder under ``root`` with a hash of its bytes (folders as 'dir')."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.mark.parametrize(("args", "message"), [c[1:] for c in CATALOGUE], ids=[c[0] for c in CATALOGUE])
def test_catalogue_case(args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The case ends with one `rsopt: error:` line naming the problem, exit 2, and nothing created or changed."""
    files = make_inputs(tmp_path)
    before = snapshot(tmp_path)
    code = main(case_argv(args, files))
    out, err = capsys.readouterr()
    check_one_line(code, err, message)
    assert snapshot(tmp_path) == before


def test_catalogue_is_at_least_forty_cases() -> None:
    """The catalogue holds at least 40 distinct cases."""
    assert len({c[0] for c in CATALOGUE}) == len(CATALOGUE) >= 40


SUBPROCESS_CASES = ["abbreviated-flag", "rate-absurd", "net-truncated-gz", "toml-unknown-key", "out-holds-a-run"]


@pytest.mark.parametrize("case", SUBPROCESS_CASES)
def test_catalogue_case_as_a_process(case: str, tmp_path: Path) -> None:
    """Through a real `python -m rsopt.cli` process: one line on stderr, exit code 2, the disk unchanged."""
    args, message = next((c[1], c[2]) for c in CATALOGUE if c[0] == case)
    files = make_inputs(tmp_path)
    before = snapshot(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "rsopt.cli", *case_argv(args, files)], capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONWARNINGS": "ignore"}, check=False)
    check_one_line(proc.returncode, proc.stderr, message)
    assert proc.stdout == ""
    assert snapshot(tmp_path) == before


def test_help_is_shown_with_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    """`rsopt run --help` shows the defaults of seed, omega, warm-up and the stop rule, and explains the summary."""
    assert main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for piece in ("(default 1)", "(default 0.5)", "1200 for the shipped instances", "--force",
                  "'measured' counts", "'waiting'"):
        assert piece in text, piece
    assert main(["--help"]) == 0
    assert "thin argparse" not in capsys.readouterr().out
