"""The test suite: one folder per package layer, run from the repository's root with ``python -m pytest``.

``tests`` is a package (each folder has an ``__init__.py``), so a test module is imported by its full
name (``tests.core.test_network``) under pytest's default import mode, and two folders may hold modules
of the same basename. The folders follow the code they test: ``core``, ``engines`` (``engines/sumo``),
``experiment``, ``cli`` (the ``rsopt`` command and its error catalogues), ``solvers``, ``baselines``,
``instances``, and ``repo`` (the repository as a whole: import layering, the wheel, the committed records
and the numbers the docs quote). No test module imports another: what several modules share is in
``tests.support`` (``from tests.support.networks import line_graph``); the data files are in ``tests/data``
(``tests.support.paths.TEST_DATA``); ``tests/conftest.py`` sets the one hypothesis profile every run uses.
"""
