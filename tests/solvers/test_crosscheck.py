"""``rsopt crosscheck`` with a preset and parameter overrides: the solvers agree on the chosen readings."""

from __future__ import annotations

import json

import pytest

from rsopt.cli import main
from rsopt.core.errors import InputError
from rsopt.solvers.crosscheck import crosscheck_params
from rsopt.solvers.rhc import CHOSEN, PAPER


def test_params_on_top_of_a_preset() -> None:
    """``--preset`` picks the base readings, ``--params`` overrides fields by their declared types."""
    assert crosscheck_params("rhc-paper", None) == PAPER
    assert crosscheck_params("rhc", "") == CHOSEN
    got = crosscheck_params("rhc", "loaded_never_idle=true+ride_charge=1+reward_mode=r1")
    assert got == CHOSEN.replace(loaded_never_idle=True, ride_charge=1.0, reward_mode="r1")
    with pytest.raises(InputError, match="name=value"):
        crosscheck_params("rhc", "ride_charge")
    with pytest.raises(InputError, match="unknown parameter"):
        crosscheck_params("rhc", "ride_cost=1")
    with pytest.raises(InputError, match="preset"):
        crosscheck_params("rhc-best", None)


def test_crosscheck_chosen_readings_with_the_new_options(capsys: pytest.CaptureFixture[str]) -> None:
    """Subproblems from runs of the chosen preset with both new readings on: 0 mismatches, every case
    with a vehicle that may not idle."""
    code = main(["crosscheck", "--cases", "15", "--seed", "1", "--instance", "grid-11", "--vehicles", "3",
                 "--preset", "rhc", "--params", "loaded_never_idle=true+ride_charge=1"])
    out = capsys.readouterr().out
    summary = json.loads(out.strip().splitlines()[-1])
    assert code == 0 and summary["mismatches"] == 0 and summary["cases"] == 15
    assert summary["preset"] == "rhc" and summary["params"]["ride_charge"] == 1.0
    assert summary["loaded_never_idle_cases"] > 0
