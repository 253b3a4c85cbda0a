"""The wheel: every package, module and data file under rsopt's name, installable beside other projects.

The folders ``solvers/``, ``baselines/`` and ``instances/`` install as ``rsopt.solvers``, ``rsopt.baselines``
and ``rsopt.instances`` (pyproject.toml, ``[tool.setuptools.package-dir]``), never as top-level names that
other projects also use. The wheel is installed into a fresh virtual environment, which takes rsopt's
dependencies from this one's site-packages (a ``.pth`` line, so nothing is downloaded) and nothing else of it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tests.support.paths import ROOT

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
#: Import name -> folder of each top package.
FOLDERS = {"rsopt": "rsopt", **SETUPTOOLS["package-dir"]}


def _tracked(*patterns: str) -> list[str]:
    out = subprocess.run(["git", "ls-files", *patterns], cwd=ROOT, capture_output=True, text=True, check=False)
    return out.stdout.split() if out.returncode == 0 else []


def _installed_name(path: str) -> str:
    """Where a file of the tree lands in the wheel (``solvers/rhc/fast.py`` -> ``rsopt/solvers/rhc/fast.py``)."""
    for name, folder in sorted(FOLDERS.items(), key=lambda kv: -len(kv[1])):
        if path == folder or path.startswith(folder + "/"):
            return name.replace(".", "/") + path[len(folder):]
    raise AssertionError(f"{path} is in no package folder")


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


@pytest.fixture(scope="module")
def venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh virtual environment with the wheel installed; its python."""
    env = tmp_path_factory.mktemp("venv") / "env"
    subprocess.run([sys.executable, "-m", "venv", str(env)], check=True, capture_output=True)
    python = env / ("Scripts" if os.name == "nt" else "bin") / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    # This environment's site directories (and those it extends by .pth lines): its dependencies, not its rsopt.
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"],
            *(p for p in sys.path if p.endswith(("site-packages", "dist-packages")))}
    Path(site, "rsopt_test_deps.pth").write_text("".join(f"{d}\n" for d in sorted(deps)))
    proc = subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    return python


def test_the_package_list_is_every_package_of_the_tree() -> None:
    """pyproject.toml lists every folder with an ``__init__.py`` of the four, under its installed name."""
    listed = set(SETUPTOOLS["packages"])
    found = {_installed_name(str(p.parent.relative_to(ROOT))).replace("/", ".")
             for folder in FOLDERS.values() for p in (ROOT / folder).rglob("__init__.py")}
    assert listed == found


def test_the_wheel_holds_every_module_and_data_file_under_rsopt(wheel: Path) -> None:
    """Every tracked module of the four folders, and the instances' data, is in the wheel, all under rsopt/."""
    names = set(zipfile.ZipFile(wheel).namelist())
    tracked = _tracked(*(f"{folder}/**.py" for folder in FOLDERS.values()), "instances/data/*")
    if not tracked:
        pytest.skip("not a git checkout")
    assert not sorted({_installed_name(f) for f in tracked} - names)
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"rsopt"}
    entry = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry).decode()
    for group in ("[rsopt.methods]", "[rsopt.engines]", "[rsopt.instances]", "[rsopt.instance_files]"):
        assert group in text


def test_the_installed_wheel_lives_beside_a_package_named_baselines(venv: Path, tmp_path: Path) -> None:
    """Another project's ``baselines``, ``solvers`` and ``instances`` stay theirs; every entry point loads."""
    for name in ("baselines", "solvers", "instances"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(f"OWNER = 'another project: {name}'\n")
    code = (
        "import sys, importlib.metadata as md\n"
        "import baselines, solvers, instances\n"
        "assert baselines.OWNER.endswith('baselines') and solvers.OWNER.endswith('solvers'), baselines.OWNER\n"
        "import rsopt, rsopt.baselines.gh, rsopt.solvers.rhc, rsopt.instances\n"
        "assert rsopt.__file__.startswith(sys.prefix), rsopt.__file__\n"
        "assert instances.OWNER.endswith('instances') and rsopt.instances.__file__.startswith(sys.prefix)\n"
        "groups = ('rsopt.methods', 'rsopt.engines', 'rsopt.instances', 'rsopt.instance_files', 'rsopt.commands')\n"
        "eps = [ep for g in groups for ep in md.entry_points(group=g) if ep.dist.name == 'rsopt']\n"
        "assert len(eps) > 20, eps\n"
        "for ep in eps:\n"
        "    assert ep.value.startswith('rsopt.'), ep\n"
        "    ep.load()\n"
        "print(len(eps))\n"
    )
    proc = subprocess.run([str(venv), "-c", code], cwd=tmp_path, capture_output=True, text=True, check=False,
                          env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) > 20


def test_the_installed_wheel_runs_compare(venv: Path, tmp_path: Path) -> None:
    """``rsopt compare`` runs from the installed wheel alone, not from the source tree."""
    (tmp_path / "baselines").mkdir()
    (tmp_path / "baselines" / "__init__.py").write_text("raise ImportError('not rsopt')\n")
    rsopt = venv.parent / ("rsopt.exe" if os.name == "nt" else "rsopt")
    proc = subprocess.run([str(rsopt), "compare", "--instance", "grid-11", "--methods", "gh,nearest", "--seeds", "1",
                           "--end-time", "300", "--warmup", "0", "--workers", "1", "--quiet",
                           "--out", str(tmp_path / "cmp")],
                          cwd=tmp_path, capture_output=True, text=True, check=False, timeout=300,
                          env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert proc.returncode == 0, proc.stderr
    assert "grid-11" in proc.stdout and (tmp_path / "cmp" / "runs.csv").is_file()
