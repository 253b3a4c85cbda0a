"""Named instances (road network, fleet, demand) built from the data files shipped in ``data/``."""

from rsopt.instances.registry import Instance, custom, get, names

__all__ = ["Instance", "custom", "get", "names"]
