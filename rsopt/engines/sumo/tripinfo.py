"""SUMO's tripinfo output: persons' rides read into a table, and the event log of a run made from them.

The event log is the one of a run of SUMO's own dispatchers (:mod:`rsopt.engines.sumo.peers`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from rsopt.core.errors import InputError
from rsopt.core.model import Fleet, Requests
from rsopt.core.records import EVENT_COLUMNS

TRIPINFO_COLUMNS = ["person", "depart_s", "vehicle", "pickup_s", "dropoff_s", "wait_s", "ride_length_m"]


def parse_tripinfo(path: str | Path) -> tuple[pd.DataFrame, dict[str, float]]:
    """Persons' rides and taxis' driven distance from a SUMO tripinfo file.

    Returns one row per person (the last ride that had a vehicle; ``NaN`` times where the ride did
    not start or end, as ``-1`` in the file), and each vehicle's ``routeLength`` in meters.
    """
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise InputError(f"tripinfo file {str(path)!r}: unreadable ({exc})") from None

    def num(el: ET.Element, key: str) -> float:
        v = float(el.get(key, "-1"))
        return math.nan if v < 0 else v

    rows = []
    for p in root.iter("personinfo"):
        rides = [r for r in p.iter("ride") if r.get("vehicle", "NULL") != "NULL"]
        ride = rides[-1] if rides else None
        rows.append((p.get("id", ""), num(p, "depart"), ride.get("vehicle", "") if ride is not None else "",
                     num(ride, "depart") if ride is not None else math.nan,
                     num(ride, "arrival") if ride is not None else math.nan,
                     float(p.get("waitingTime", "nan")),
                     num(ride, "routeLength") if ride is not None else math.nan))
    lengths = {t.get("id", ""): float(t.get("routeLength", "nan")) for t in root.iter("tripinfo")}
    return pd.DataFrame(rows, columns=TRIPINFO_COLUMNS), lengths



def peer_events(
    table: pd.DataFrame, requests: Requests, fleet: Fleet, joined: list[float],
    odo_at: Mapping[tuple[str, int], float], odo_end: list[float], end_t: float,
) -> pd.DataFrame:
    """An event log in the built-in engine's format from parsed tripinfo rows (loads recomputed)."""
    rows: list[tuple[Any, ...]] = []
    for j in range(len(fleet)):
        if not math.isnan(joined[j]):
            p = fleet.start[j]
            rows.append((joined[j], "join", j, -1, p.node, p.edge, p.offset, 0, 0.0))
    stops: list[tuple[float, int, int, int]] = []  # time, 0 drop / 1 pick, passenger, vehicle
    for r in table.itertuples(index=False):
        i = int(str(r.person)[1:])
        o = requests.origin[i]
        rows.append((float(requests.time[i]), "request", -1, i, o.node, o.edge, o.offset, -1, math.nan))
        if math.isfinite(r.pickup_s) and str(r.vehicle).startswith("t"):
            j = int(str(r.vehicle)[1:])
            stops.append((float(r.pickup_s), 1, i, j))
            if math.isfinite(r.dropoff_s):
                stops.append((float(r.dropoff_s), 0, i, j))
    stops.sort()
    load = [0] * len(fleet)
    for t, kind, i, j in stops:
        load[j] += 1 if kind == 1 else -1
        name = "pickup" if kind == 1 else "dropoff"
        p = requests.origin[i] if kind == 1 else requests.destination[i]
        rows.append((t, name, j, i, p.node, p.edge, p.offset, load[j], odo_at.get((name, i), math.nan)))
    for j in range(len(fleet)):
        if not math.isnan(joined[j]):
            rows.append((end_t, "end", j, -1, -1, -1, math.nan, load[j], odo_end[j]))
    events = pd.DataFrame(rows, columns=EVENT_COLUMNS)
    order = {"dropoff": 0, "pickup": 1, "join": 3, "request": 4, "end": 9}
    events["_k"] = events["event"].map(order)
    return events.sort_values(["time", "_k"], kind="mergesort").drop(columns="_k").reset_index(drop=True)
