"""Builders shared by the test modules, imported at collection time (no test module imports another).

One module per topic: networks and points, random runs, child processes, the hand-checked RHC oracles and
random RHC states, the insertion baselines' states, rtv's random batches, the bad-input catalogue and the
probe, sweep tables, SUMO scenarios, and the repository's paths.
"""
