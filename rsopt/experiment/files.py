"""Files that are never half written, and the output folders of runs and sweeps.

Every run file, record, table, report and figure is written through :func:`atomic_write` or
:func:`atomic_path`: a temporary name in the same folder, then a rename, so that a crash, a signal or a
full disk leaves the old file or the new one, never half of one. Errors name the output folder as the
parameter ``out`` (``InputError.param``); the CLI calls it ``--out``.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rsopt.core.errors import InputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: Path, text: str) -> None:
    """Write via a temporary file and a rename, so a crash never leaves half a file behind."""
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise InputError(f"out {str(path.parent)!r}: cannot write {path.name} ({exc.strerror})", param="out") from None
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; results are ordinary files
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise InputError(f"out {str(path.parent)!r}: cannot write {path.name} ({exc.strerror})", param="out") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_out(out: Path, *, force: bool = False) -> None:
    """Check, without creating anything, that ``out`` can take a run's files.

    A folder that holds a finished run (``summary.json``) is refused unless ``force`` is given.
    """
    if out.exists() and not out.is_dir():
        raise InputError(f"out {str(out)!r}: cannot write there (a file, not a folder)", param="out")
    if (out / "summary.json").exists() and not force:
        raise InputError(f"out {str(out)!r} holds a run already (summary.json): add force to replace it, "
                         "or give another folder", param="out", mentions=("force",))
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"out {str(out)!r}: cannot write there ({str(parent)!r} is a file)", param="out")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"out {str(out)!r}: cannot write there ({str(parent)!r} is not writable)", param="out")


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary name next to ``path`` for a writer that needs a file name (figures, ``.npz``).

    The file becomes ``path`` by a rename when the block ends without an error, so that a crash or a
    SIGKILL leaves either the old file or the new one, never half of one.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def prepare_out(out: Path) -> Path | None:
    """Create the output folder and check it is writable, before any simulation time is spent.

    Returns the outermost folder this call created (to remove if the command then fails), or ``None``.
    """
    created = None
    top = out
    while not top.exists():
        created, top = top, top.parent
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out, prefix=".rsopt-probe-")
        probe.close()
    except OSError as exc:
        raise InputError(f"out {str(out)!r}: cannot write there ({exc.strerror})", param="out") from None
    return created


def json_default(o: Any) -> Any:
    if hasattr(o, "item"):
        return o.item()
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    return str(o)


__all__ = ["atomic_path", "atomic_write", "check_out", "json_default", "prepare_out"]
