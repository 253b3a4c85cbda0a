"""The real peak demand of the Midtown map: how many trips of the full-density slice it can hold, three ways.

Not a test. The January 2016 yellow-taxi head file holds every trip of Fri 2016-01-29 09:18-09:21 (a
complete city-wide slice of a weekday morning peak); this counts the slice's trips whose both ends lie

1. in the longitude/latitude box of the map file ``midtown.net.xml.gz`` (the whole file's extent,
   footways and all, 14th to about 50th Street),
2. in the area of its drivable part, the network every instance of it runs on (convex hull of the edges
   open to cars in the largest strongly connected component, plus 30 m: W 13th to W 38th Street),
3. and matched to a street of that network (each end within 30 m of an edge; the trips the instances
   ``nyc-midtown`` and ``nyc-midtown-1000`` are made of),

and each count's rate per minute over the slice, as ``nyc-midtown`` measures it:
``count (N - 1) / (N span)``, ``N`` the slice's rows with a readable time and ``span`` their time span.

Usage::

    python benchmarks/midtown_rate.py > benchmarks/results/midtown_rate.txt
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import sumolib

from rsopt.instances.matching import EdgeMatcher
from rsopt.instances.registry import MIDTOWN_NET, SCALE_RATE_PER_MIN, TLC_HEAD, TLC_SLICE, _data, get
from rsopt.instances.tlc import match_trips, project

MARGIN_M = 30.0


def main() -> None:
    inst = get("nyc-midtown")
    net = inst.network
    df = pd.read_csv(_data(TLC_HEAD), usecols=["tpep_pickup_datetime", "pickup_longitude", "pickup_latitude",
                                               "dropoff_longitude", "dropoff_latitude"])
    t = pd.to_datetime(df["tpep_pickup_datetime"])
    lo, hi = (pd.Timestamp(x) for x in TLC_SLICE)
    d = df[(t >= lo) & (t < hi)]
    ts = pd.to_datetime(d["tpep_pickup_datetime"])
    n, span_s = len(d), (ts.max() - ts.min()).total_seconds()

    def rate(count: int) -> float:
        return count * (n - 1) / n / (span_s / 60.0)

    sumo = sumolib.net.readNet(str(_data(MIDTOWN_NET)))
    (x0, y0, x1, y1) = sumo.getBoundary()
    corners = [sumo.convertXY2LonLat(x, y) for x in (x0, x1) for y in (y0, y1)]
    lon = (min(c[0] for c in corners), max(c[0] for c in corners))
    lat = (min(c[1] for c in corners), max(c[1] for c in corners))

    def in_box(lo_: pd.Series, la_: pd.Series) -> np.ndarray:
        return ((lo_ >= lon[0]) & (lo_ <= lon[1]) & (la_ >= lat[0]) & (la_ <= lat[1])).to_numpy()

    box = in_box(d["pickup_longitude"], d["pickup_latitude"]) & in_box(d["dropoff_longitude"], d["dropoff_latitude"])
    matcher = EdgeMatcher(net)
    ends = [project(net, d[f"{e}_longitude"].to_numpy(float), d[f"{e}_latitude"].to_numpy(float))
            for e in ("pickup", "dropoff")]
    area = matcher.inside(ends[0], MARGIN_M) & matcher.inside(ends[1], MARGIN_M)
    kept = match_trips(net, _data(TLC_HEAD), time_window=TLC_SLICE, matcher=matcher).report.kept
    print(f"slice: {TLC_HEAD}, {n} trips from {ts.min()} to {ts.max()} ({span_s:.0f} s), every trip of the city")
    print(f"map file box: lon {lon[0]:.4f}..{lon[1]:.4f}, lat {lat[0]:.4f}..{lat[1]:.4f}")
    print("| both ends | trips | per minute |")
    print("|---|---|---|")
    print(f"| in the map file's longitude/latitude box | {int(box.sum())} | {rate(int(box.sum())):.1f} |")
    print(f"| in the drivable network's area (+{MARGIN_M:.0f} m) | {int(area.sum())} | {rate(int(area.sum())):.1f} |")
    print(f"| matched to its streets (the instances' trips) | {kept} | {rate(kept):.2f} |")
    print(f"nyc-midtown's own rate: {inst.rate_per_min:.2f}/min; nyc-midtown-1000's: {SCALE_RATE_PER_MIN:.2f}/min, "
          f"{SCALE_RATE_PER_MIN / inst.rate_per_min:.1f} times the matched trips' rate and "
          f"{SCALE_RATE_PER_MIN / rate(int(box.sum())):.2f} times the box's")


if __name__ == "__main__":
    main()
