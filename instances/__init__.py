"""Named instances (road network, fleet, demand) built from the data files shipped in ``data/``."""
