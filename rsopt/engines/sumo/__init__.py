"""The ``sumo`` engine: the same policies, driven through a SUMO microsimulation, and the SUMO adapter.

======================  ==========================================================================
module                  what it holds
======================  ==========================================================================
``engine``              :func:`sumo_engine`, the entry point
``settings``            :class:`SumoSettings` (``--engine-option name=value``)
``tools``               where SUMO is, the environment of its programs, the one netconvert runner
``netfile``             SUMO network files (and OpenStreetMap through netconvert) read for instances
``network``             the SUMO network of a run, the network the policy plans on, the point map
``session``             SUMO's inputs and command line, libsumo/TraCI started and closed
``steps``               the one step loop and its stop rule
``cosim``               the co-simulation: a policy of the model dispatches SUMO's taxis
``peers``               SUMO's own dispatchers
``tripinfo``            SUMO's tripinfo output, and the event log of a peer run made from it
``solo``                each request driven alone (``benchmarks/sumo_compare.py``)
======================  ==========================================================================

libsumo and sumolib objects never leave this package.
"""

from rsopt.engines.sumo.engine import sumo_engine
from rsopt.engines.sumo.network import SumoNetwork, sumo_network, write_network
from rsopt.engines.sumo.session import write_routes
from rsopt.engines.sumo.settings import SumoSettings
from rsopt.engines.sumo.solo import solo_ride_times
from rsopt.engines.sumo.tripinfo import parse_tripinfo, peer_events

__all__ = ["SumoNetwork", "SumoSettings", "parse_tripinfo", "peer_events", "solo_ride_times", "sumo_engine",
           "sumo_network", "write_network", "write_routes"]
