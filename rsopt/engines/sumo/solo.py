"""Each request driven alone in SUMO: the reference ride times of ``benchmarks/sumo_compare.py``."""

from __future__ import annotations

import subprocess
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from rsopt.core.errors import InputError
from rsopt.core.model import Requests
from rsopt.core.network import RoadNetwork
from rsopt.engines.sumo.network import PointMap, sumo_network
from rsopt.engines.sumo.tools import sumo_env, sumo_home


def solo_ride_times(
    network: RoadNetwork, source: Path | None, requests: Requests, speed_mps: float, *, turns: bool = True,
    seed: int = 0, step_s: float = 1.0,
) -> np.ndarray:
    """Each request driven alone in SUMO: the ride time of a car from origin to destination (s).

    One SUMO run with one car per request, departing at the request time from rest at the origin and
    arriving at the destination, on the network the ``sumo`` engine uses, at the fleet's speed. The cars
    share the roads (and the traffic lights) but, at taxi demand rates, barely meet. ``NaN`` where a car
    did not arrive.
    """
    with tempfile.TemporaryDirectory(prefix="rsopt-solo-") as tmp:
        folder = Path(tmp)
        sn = sumo_network(network, source, folder, turns=turns)
        remap = PointMap(network, sn)
        root = ET.Element("routes")
        ET.SubElement(root, "vType", id="solo", vClass="passenger", maxSpeed=f"{speed_mps:.6g}", speedFactor="1",
                      speedDev="0")
        for i in range(len(requests)):
            o_edge, o_pos = sn.sumo_place(remap(requests.origin[i]))
            d_edge, d_pos = sn.sumo_place(remap(requests.destination[i]))
            el = ET.SubElement(root, "trip", id=f"s{i}", type="solo", depart=f"{float(requests.time[i]):.6f}",
                               departPos=f"{o_pos:.3f}", arrivalPos=f"{d_pos:.3f}", departSpeed="0", to=d_edge)
            el.set("from", o_edge)
        ET.ElementTree(root).write(folder / "solo.rou.xml", encoding="unicode")
        cmd = [str(sumo_home() / "bin" / "sumo"), "-n", str(sn.net_file), "-r", str(folder / "solo.rou.xml"),
               "--step-length", f"{step_s:g}", "--seed", str(int(seed)), "--no-step-log", "true",
               "--no-warnings", "true", "--ignore-route-errors", "true",
               "--tripinfo-output", str(folder / "solo.xml")]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=sumo_env(), check=False)
        if proc.returncode != 0:
            raise InputError(f"sumo engine: solo rides failed ({(proc.stderr.strip().splitlines() or ['?'])[0][:200]})")
        out = np.full(len(requests), np.nan)
        for t in ET.parse(folder / "solo.xml").getroot().iter("tripinfo"):
            out[int(t.get("id", "s-1")[1:])] = float(t.get("duration", "nan"))
        return out
