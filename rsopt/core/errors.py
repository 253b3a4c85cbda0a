"""The one exception type that reaches the user: bad input, stated in one line."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: a file, an option or a control that cannot be used as given.

    The message names the input and the problem in one line; the CLI prints it and exits with code 2.
    """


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
