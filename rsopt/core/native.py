"""Helpers for native libraries that write to the process's own file descriptors."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_native_stdout() -> Iterator[None]:
    """Send whatever native code prints to file descriptor 1 to ``/dev/null`` while the block runs.

    Python-level redirection does not reach C++ ``std::cout``; machine-readable output (a JSON line,
    a CSV on stdout) must not be interleaved with a library's banner.
    """
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no usable stdout (a closed descriptor): nothing to protect
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


_highs_started = False


def start_highs_quietly() -> None:
    """Create the process's first ``highspy.Highs`` with stdout silenced.

    HiGHS prints its banner on the first ``Highs()`` of a process and cvxpy has no option to stop
    it; after that first object, solvers honour ``output_flag``. Call before any HiGHS solve.
    """
    global _highs_started
    if _highs_started:
        return
    import highspy

    with quiet_native_stdout():
        highspy.Highs()
    _highs_started = True
