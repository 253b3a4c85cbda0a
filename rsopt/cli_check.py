"""``rsopt check-method NAME``: the conformance checks of a registered method, one line per check.

Registered by :func:`rsopt.cli.build_parser` through :func:`register`; the checks themselves are
:func:`rsopt.experiment.check.check_method`.
"""

from __future__ import annotations

import argparse
from typing import Any

from rsopt.core.methods import method_names
from rsopt.experiment.check import ENGINES, check_method, passed


def cmd_check_method(args: argparse.Namespace) -> int:
    """Print ``ok  <case>``, ``FAIL <case>: ...`` or ``skip <case>: ...`` per check; 0 when none failed, else 1."""
    engines = ENGINES if args.engine == "all" else (args.engine,)
    results = check_method(args.name, engines=engines, seed=args.seed)
    for r in results:
        print(r.line(), flush=True)
    return 0 if passed(results) else 1


def register(sub: Any) -> None:
    """Add ``check-method`` to the ``rsopt`` subcommands ``sub`` (an ``add_subparsers`` result)."""
    p = sub.add_parser(
        "check-method", help="check that a registered method keeps the plug point's rules (docs/extending.md)",
        description="Run a registered method (entry point in rsopt.methods) through the conformance checks: it "
        "builds from its factory with no arguments and with its parameters as name=value text, answers None or a "
        "Decision, leaves the state view alone, keeps the decision contract and the invariants on a grid-11-like "
        "setting (300 s) and on the conformance scenarios, and gives the same passengers for the same seed, under "
        "each engine. One line per check; exit code 0 when all pass, 1 otherwise.")
    p.add_argument("name", help=f"the method's name (installed: {', '.join(method_names()) or 'none'})")
    p.add_argument("--engine", choices=[*ENGINES, "all"], default="all",
                   help="the engines to run it in (default all; sumo is skipped where libsumo is missing)")
    p.add_argument("--seed", type=int, default=1, help="seed of the grid setting and of the runs (default 1)")
    p.set_defaults(func=cmd_check_method)


__all__ = ["cmd_check_method", "register"]
