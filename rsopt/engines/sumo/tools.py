"""SUMO's programs: where the eclipse-sumo package is, the environment they need, and the one netconvert runner."""

from __future__ import annotations

import importlib.util
import os
import subprocess
from collections.abc import Sequence
from pathlib import Path

from rsopt.core.errors import InputError


def sumo_home() -> Path:
    """The ``sumo`` package's directory (what ``sumo.SUMO_HOME`` holds).

    Found without importing ``sumo``, whose import rewrites ``os.environ`` (SUMO_HOME, PROJ_LIB) for
    the whole process.
    """
    spec = importlib.util.find_spec("sumo")
    if spec is None or spec.origin is None:
        raise InputError("netconvert: the eclipse-sumo package is not installed (pip install eclipse-sumo)")
    return Path(spec.origin).parent


def sumo_env() -> dict[str, str]:
    """Environment for SUMO tools: SUMO_HOME, and PROJ_LIB on the package's own proj data."""
    home = sumo_home()
    env = dict(os.environ)
    env["SUMO_HOME"] = str(home)
    env["PROJ_LIB"] = env["PROJ_DATA"] = str(home / "data" / "proj")
    return env


def first_line(text: str) -> str:
    """The first non-blank line of ``text``, stripped and cut to 200 characters (``""`` if none)."""
    for line in text.splitlines():
        if line.strip():
            return line.strip()[:200]
    return ""


def netconvert(args: Sequence[str], out: Path, *, what: str, timeout_s: float = 600.0) -> Path:
    """Run netconvert with ``args``, which write the network ``out``; returns ``out``.

    Parameters
    ----------
    args
        netconvert's arguments, the output option included.
    out
        The file the arguments write: missing after a zero exit code is a failure too.
    what
        The input in words, the start of every error message (``"OSM file 'x.osm'"``).
    timeout_s
        A conversion still running after this long is a failure.

    Raises
    ------
    InputError
        ``"{what}: netconvert could not run (...)"`` or ``"{what}: netconvert failed (...)"``, with
        netconvert's first error line.
    """
    cmd = [str(sumo_home() / "bin" / "netconvert"), *args]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=sumo_env(), timeout=timeout_s, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise InputError(f"{what}: netconvert could not run ({exc})") from None
    if proc.returncode != 0 or not out.is_file():
        errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("Error")]
        detail = first_line(errors[0] if errors else proc.stderr) or f"exit code {proc.returncode}"
        raise InputError(f"{what}: netconvert failed ({detail})")
    return out
