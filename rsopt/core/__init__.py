"""The model every engine, method and instance shares: network, problem data, state views, decisions,
the objective and its metrics, run records, parameters, and the registries of methods and instances.

Nothing in ``rsopt.core`` imports an engine, the experiment layer, or a package outside ``rsopt``.
"""
