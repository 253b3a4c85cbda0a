"""A wheel built from the tree holds every package, subpackage and data file, and runs ``rsopt compare``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests.support.paths import ROOT

PACKAGES = ("rsopt", "solvers", "baselines", "instances")


def _tracked(*patterns: str) -> list[str]:
    out = subprocess.run(["git", "ls-files", *patterns], cwd=ROOT, capture_output=True, text=True, check=False)
    return out.stdout.split() if out.returncode == 0 else []


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # Built from a copy, so that setuptools' build/ folder never lands in the checkout.
    src = out / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv", "build", "runs", "*.egg-info",
                                                             "__pycache__", ".*_cache", ".hypothesis"))
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                           "-w", str(out), str(src)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    return next(out.glob("rsopt-*.whl"))


def test_the_wheel_holds_every_module_and_data_file(wheel: Path) -> None:
    """Every tracked module of the four packages, and the instances' data, is in the wheel."""
    names = set(zipfile.ZipFile(wheel).namelist())
    wanted = [f for f in _tracked(*(f"{p}/**.py" for p in PACKAGES), "instances/data/*")]
    if not wanted:
        pytest.skip("not a git checkout")
    assert not sorted(set(wanted) - names)
    entry = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry).decode()
    for group in ("[rsopt.methods]", "[rsopt.engines]", "[rsopt.instances]", "[rsopt.instance_files]"):
        assert group in text


def test_the_wheel_runs_compare(wheel: Path, tmp_path: Path) -> None:
    """``rsopt compare`` runs from the unpacked wheel alone, not from the source tree."""
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    env = {**os.environ, "PYTHONPATH": str(site)}
    code = ("import sys, rsopt, rsopt.cli; assert rsopt.__file__.startswith(sys.argv[1]), rsopt.__file__; "
            "sys.exit(rsopt.cli.main(sys.argv[2:]))")
    proc = subprocess.run([sys.executable, "-c", code, str(site), "compare", "--instance", "grid-11", "--methods",
                           "gh,nearest", "--seeds", "1", "--end-time", "300", "--warmup", "0", "--workers", "1",
                           "--quiet", "--out", str(tmp_path / "cmp")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, check=False, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "grid-11" in proc.stdout and (tmp_path / "cmp" / "runs.csv").is_file()
