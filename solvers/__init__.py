"""The event-driven RHC controller (Chen & Cassandras) and the solvers of its per-event subproblem."""
