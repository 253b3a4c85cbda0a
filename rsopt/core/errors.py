"""The one exception type that reaches the user: bad input, stated in one line."""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad input: a file, an option or a control that cannot be used as given.

    The message names the input and the problem in one line; the CLI prints it and exits with code 2.
    A message about a parameter of the library begins with the parameter's name
    (``vehicles 0: an impossible fleet ...``) and ``param`` says which, so that a front end can call it
    by its own name there (``--vehicles``, ``[options] vehicles``); ``mentions`` lists the other
    parameters the message names, as whole words (``... is not before end_time_s 100 s``).
    """

    def __init__(self, message: str, *, param: str | None = None, mentions: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.param = param
        self.mentions = mentions


class PolicyError(RuntimeError):
    """A dispatch policy issued a control that the simulator cannot execute."""


class RunStopped(BaseException):
    """Raised into a run to stop it early (a wall-time limit, SIGTERM); the run keeps what it simulated.

    A ``BaseException`` like ``KeyboardInterrupt``, so that no ``except Exception`` in a policy
    swallows it. ``reason`` says why, for the run's ``end_reason``.
    """

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def file_trouble(path: Path) -> str | None:
    """What keeps ``path`` from being read as an input file, in a few words, or ``None`` if nothing does."""
    if path.is_file():
        return None
    if path.is_dir():
        return "a folder, not a file"
    if path.exists():  # inputs are read more than once (a header, then the rows): a pipe or a device cannot be
        return "not a regular file (a pipe or a device): save it to a file first"
    return "no such file"
