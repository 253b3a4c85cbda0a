"""Experiment files: ``design = "one-at-a-time"`` makes a star of settings around the base point."""

from __future__ import annotations

from pathlib import Path

import pytest

from rsopt.core.errors import InputError
from rsopt.experiment.spec import option_points
from rsopt.experiment.toml import load_experiment

GRID = (("vehicles", (1000, 500, 2000)), ("capacity", (4, 1, 2)), ("max_wait_s", (300, 120, 420)))


def test_the_star_is_the_base_then_each_list_varied_alone() -> None:
    """Base first, then each other value of each list with every other option at its base value."""
    points = option_points(GRID, "one-at-a-time")
    assert points == [
        {"vehicles": 1000, "capacity": 4, "max_wait_s": 300},
        {"vehicles": 500, "capacity": 4, "max_wait_s": 300},
        {"vehicles": 2000, "capacity": 4, "max_wait_s": 300},
        {"vehicles": 1000, "capacity": 1, "max_wait_s": 300},
        {"vehicles": 1000, "capacity": 2, "max_wait_s": 300},
        {"vehicles": 1000, "capacity": 4, "max_wait_s": 120},
        {"vehicles": 1000, "capacity": 4, "max_wait_s": 420},
    ]


def test_the_grid_is_every_combination_in_order() -> None:
    points = option_points(GRID)
    assert len(points) == 27 and points[0] == {"vehicles": 1000, "capacity": 4, "max_wait_s": 300}
    assert points[1] == {"vehicles": 1000, "capacity": 4, "max_wait_s": 120}
    assert len({tuple(p.values()) for p in points}) == 27


def test_an_unknown_design_is_refused() -> None:
    with pytest.raises(InputError, match="design 'star' is not one of: grid, one-at-a-time"):
        option_points(GRID, "star")


def _write(tmp_path: Path, design: str | None) -> Path:
    head = f'design = "{design}"\n' if design else ""
    path = tmp_path / "e.toml"
    path.write_text(head + 'instances = ["grid-11"]\nseeds = "1-2"\n[options]\nvehicles = [7, 3, 12]\n'
                    'capacity = [4, 1]\nmax_wait_s = 300\nend_time_s = 900\nwarmup_s = 0\n'
                    '[[methods]]\nmethod = "gh"\n')
    return path


def test_the_file_takes_the_design_and_records_it(tmp_path: Path) -> None:
    """4 settings (base, 2 fleets, 1 capacity) x 2 seeds; the design is in the sweep's settings."""
    exp = load_experiment(_write(tmp_path, "one-at-a-time"))
    specs = exp.specs()
    assert len(specs) == 8
    assert [(s.options.vehicles, s.options.capacity) for s in specs[::2]] == [(7, 4), (3, 4), (12, 4), (7, 1)]
    assert exp.settings()["option_design"] == "one-at-a-time"


def test_without_a_design_the_file_is_a_grid_and_its_settings_unchanged(tmp_path: Path) -> None:
    """The default adds nothing to sweep.json: folders written before the design existed resume."""
    exp = load_experiment(_write(tmp_path, None))
    assert len(exp.specs()) == 12
    assert "option_design" not in exp.settings()


def test_a_bad_design_in_a_file_is_one_line_naming_it(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"^e.toml: design 'star' is not one of: grid, one-at-a-time$"):
        load_experiment(_write(tmp_path, "star"))
