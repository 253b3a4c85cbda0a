"""The registry of dispatch methods, by name.

Methods live outside the core (``solvers/``, ``baselines/``, or a user's own package) and declare
themselves as entry points in the group ``rsopt.methods``; the core never imports them by module
path. A method's entry point is a factory that returns a :class:`~rsopt.model.Policy` when called
with no arguments.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import entry_points

from rsopt.errors import InputError
from rsopt.model import Policy

GROUP = "rsopt.methods"


def method_names() -> list[str]:
    """Names of the installed methods, sorted."""
    return sorted({ep.name for ep in entry_points(group=GROUP)})


def method_factory(name: str) -> Callable[[], Policy]:
    """The factory of method ``name``; an unknown name is an :class:`InputError` listing the known ones."""
    found = [ep for ep in entry_points(group=GROUP) if ep.name == name]
    if not found:
        raise InputError(f"unknown method {name!r}; known: {', '.join(method_names()) or 'none installed'}")
    try:
        factory = found[0].load()
    except ImportError as exc:  # an optional dependency of that method is missing
        raise InputError(f"method {name!r} cannot be loaded: {exc}") from None
    return factory


def make_policy(name: str) -> Policy:
    """A fresh policy of method ``name`` with its default parameters."""
    policy = method_factory(name)()
    if not isinstance(policy, Policy):
        raise InputError(f"method {name!r} does not build a policy (missing name, start or decide)")
    return policy
