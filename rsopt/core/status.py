"""The project's own status of a solve, shared by the RHC solvers and the baselines that call HiGHS.

A solver maps its native status (HiGHS's model status, cvxpy's status string) to :class:`SolveStatus` at
the one point where it enters, so that fallbacks and logs speak one language.
"""

from __future__ import annotations

from enum import Enum


class SolveStatus(str, Enum):
    """The project's own solver status; a solver maps its native status here where it enters."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    TOO_LARGE = "too_large"
    ERROR = "error"


__all__ = ["SolveStatus"]
