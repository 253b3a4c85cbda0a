"""Every subproblem solver, by name, without knowing which module defines it."""

from __future__ import annotations

from collections.abc import Callable

from rsopt.solvers.subproblem import SOLVERS, SubproblemSolver


def load_solvers() -> dict[str, Callable[[], SubproblemSolver]]:
    """Import the solver modules (each registers itself) and return the registry :data:`SOLVERS`."""
    # Imported for their registration side effect; importing twice is a no-op.
    import rsopt.solvers.assignment  # noqa: F401
    import rsopt.solvers.enumeration  # noqa: F401

    try:
        import rsopt.solvers.milp  # noqa: F401
    except ImportError:  # cvxpy or highspy missing: the MILP is not registered (RHC falls back, rsopt.solvers.rhc)
        pass

    return SOLVERS
