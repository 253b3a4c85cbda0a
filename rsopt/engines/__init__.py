"""What moves the vehicles: the engine protocol and registry (``base``), the decision contract every
engine enforces (``contract``), the built-in discrete-event kernel (``builtin``) and the SUMO
co-simulation (``sumo``)."""
