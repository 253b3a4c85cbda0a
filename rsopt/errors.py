"""The one exception type that reaches the user: bad input, stated in one line."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: a file, an option or a control that cannot be used as given.

    The message names the input and the problem in one line; the CLI prints it and exits with code 2.
    """


class PolicyError(RuntimeError):
    """A dispatch policy issued a control that the simulator cannot execute."""
