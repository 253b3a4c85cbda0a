"""Where the repository and the tests' own data files are, whatever folder a test module is in."""

from __future__ import annotations

from pathlib import Path

#: The repository's root folder (the one holding ``pyproject.toml``).
ROOT = Path(__file__).resolve().parents[2]
#: The tests' data files (``tests/data``).
TEST_DATA = ROOT / "tests" / "data"
