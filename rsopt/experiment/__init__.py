"""Experiments: one run and its files (``runner``, ``files``), sweeps of many runs kept on disk
(``compare``), their reports (``report``), the paper's grid (``reproduce``) and progress lines."""
