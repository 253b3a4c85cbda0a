"""Child processes of the ``rsopt`` command that Ctrl-C reaches."""

from __future__ import annotations

import signal
import subprocess
import sys
from typing import Any


def _interruptible() -> None:
    # A suite started as a background job inherits SIGINT ignored, and so would every child: give the
    # child the default disposition, so that a test's Ctrl-C reaches it as it would from a terminal.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def rsopt_process(*args: str, **kw: Any) -> subprocess.Popen[Any]:
    """``python -m rsopt.cli ARGS`` as a child process that Ctrl-C (SIGINT) interrupts, whatever ours does."""
    return subprocess.Popen([sys.executable, "-m", "rsopt.cli", *args], preexec_fn=_interruptible, **kw)
