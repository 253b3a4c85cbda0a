"""The ``sumo`` engine: the same policies, driven through a SUMO microsimulation (``engine``), and the
SUMO adapter it and the instances use (``netfile``: SUMO's network files and tools).

libsumo and sumolib objects never leave this package.
"""

from rsopt.engines.sumo.engine import (
    SumoNetwork,
    SumoSettings,
    parse_tripinfo,
    peer_events,
    solo_ride_times,
    sumo_engine,
    sumo_network,
    write_network,
    write_routes,
)

__all__ = ["SumoNetwork", "SumoSettings", "parse_tripinfo", "peer_events", "solo_ride_times", "sumo_engine",
           "sumo_network", "write_network", "write_routes"]
