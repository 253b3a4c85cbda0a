"""What every test of the suite shares: one hypothesis profile, so that a run is the same run everywhere.

Property tests draw their examples from a seed derived from each test's own name (``derandomize``), not
from the clock, and keep no example database between runs: a serial run, ``pytest -n 2`` (each worker
collects the same tests and draws the same examples for each), a CI machine and a contributor's checkout
all try the same examples, and a failure found once is found again by the same command.
``HYPOTHESIS_PROFILE=explore`` draws fresh random examples instead, to search further.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("repeatable", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, database=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))
