"""Experiments: one run and its files (``runner``, ``files``); sweeps of many runs kept on disk: what
they run (``spec``, ``toml``), their records (``store``), where the runs execute (``executors``) and the
sweep with its tables (``sweep``); their reports (``report``), the paper's grid (``reproduce``) and
progress lines (``progress``)."""
