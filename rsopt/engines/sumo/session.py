"""A SUMO session: its inputs (routes, command line), libsumo or TraCI started and closed, what SUMO printed.

``sim`` below is the module that speaks to SUMO: ``libsumo`` (in process) or, for ``sumo-gui``,
``traci`` (over a socket). Both have the same functions and both expose ``TraCIException`` (a
refused command) and ``FatalTraCIError`` (the connection is gone); errors are caught by those names on
the session's own module object.
"""

from __future__ import annotations

import contextlib
import os
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import numpy as np

from rsopt.core.errors import InputError
from rsopt.core.model import Fleet, Requests
from rsopt.engines.sumo.network import SumoNetwork
from rsopt.engines.sumo.settings import SumoSettings
from rsopt.engines.sumo.tools import sumo_home


def write_routes(path: Path, sn: SumoNetwork, fleet: Fleet, requests: Requests, settings: SumoSettings) -> None:
    """Taxis (``t{j}``) and persons with one taxi ride each (``p{i}``), sorted by departure."""
    root = ET.Element("routes")
    types: dict[tuple[int, float], str] = {}
    for j in range(len(fleet)):
        key = (int(fleet.capacity[j]), float(fleet.speed[j]))
        if key in types:
            continue
        tid = types[key] = f"taxi{len(types)}"
        # vClass passenger: the networks keep the edges open to passenger cars. No speed deviation:
        # every taxi drives at the nominal speed the controllers predict with, where the limit allows.
        vt = ET.SubElement(root, "vType", id=tid, vClass="passenger", personCapacity=str(key[0]),
                           maxSpeed=f"{key[1]:.6g}", speedFactor="1", speedDev="0")
        for k, v in (("has.taxi.device", "true"), ("device.taxi.pickUpDuration", f"{settings.pickup_dwell_s:g}"),
                     ("device.taxi.dropOffDuration", f"{settings.dropoff_dwell_s:g}"),
                     ("device.taxi.parking", "true")):
            ET.SubElement(vt, "param", key=k, value=v)
    join = fleet.join_time if fleet.join_time is not None else np.zeros(len(fleet))
    items: list[tuple[float, int, ET.Element]] = []
    for j in range(len(fleet)):
        edge, pos = sn.sumo_place(fleet.start[j])
        el = ET.Element("trip", id=f"t{j}", type=types[(int(fleet.capacity[j]), float(fleet.speed[j]))],
                        depart=f"{float(join[j]):.6f}", departPos=f"{pos:.3f}", departSpeed="0",
                        line="taxi", to=edge)
        el.set("from", edge)
        items.append((float(join[j]), 0, el))
    for i in range(len(requests)):
        o_edge, o_pos = sn.sumo_place(requests.origin[i])
        d_edge, d_pos = sn.sumo_place(requests.destination[i])
        el = ET.Element("person", id=f"p{i}", depart=f"{float(requests.time[i]):.6f}", departPos=f"{o_pos:.3f}")
        ride = ET.SubElement(el, "ride", to=d_edge, arrivalPos=f"{d_pos:.3f}", lines="taxi")
        ride.set("from", o_edge)
        items.append((float(requests.time[i]), 1, el))
    items.sort(key=lambda x: (x[0], x[1]))
    for _, _, el in items:
        root.append(el)
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="unicode")


def sumo_command(
    sn: SumoNetwork, routes: Path, folder: Path, settings: SumoSettings, *, seed: int, end_s: float,
    algorithm: str = "traci", dispatch_period_s: float = 1.0, params: str = "",
) -> list[str]:
    """SUMO's command line for a run (the binary first)."""
    cmd = ["sumo-gui" if settings.gui else "sumo", "-n", str(sn.net_file), "-r", str(routes),
           "--begin", "0", "--end", f"{end_s:.3f}", "--step-length", f"{settings.step_s:g}",
           "--seed", str(int(seed)), "--no-step-log", "true", "--duration-log.disable", "true",
           "--error-log", str(folder / "sumo-errors.log"),
           "--device.taxi.dispatch-algorithm", algorithm,
           "--device.taxi.dispatch-period", f"{dispatch_period_s:g}",
           "--device.taxi.idle-algorithm", "stop",
           "--tripinfo-output", str(folder / "tripinfo.xml"), "--tripinfo-output.write-unfinished", "true",
           "--ignore-route-errors", "true", "--no-warnings", "true"]
    if params:
        cmd += ["--device.taxi.dispatch-algorithm.params", params]
    if settings.fcd:
        cmd += ["--fcd-output", str(Path(settings.fcd).resolve())]
    if settings.gui:
        cmd += ["--start", "--quit-on-end"]
    return cmd


def sumo_module(gui: bool) -> ModuleType:
    """The module that speaks to SUMO: ``traci`` for ``sumo-gui``, else ``libsumo``."""
    if gui:
        import traci  # sumo-gui runs out of process; TraCI speaks to it over a socket

        return traci
    import libsumo

    return libsumo


def start_sumo(sim: ModuleType, cmd: list[str], folder: Path, gui: bool) -> None:
    """Start SUMO with ``cmd``; a start SUMO refuses is an InputError with SUMO's first error line."""
    cmd = [str(sumo_home() / "bin" / cmd[0]), *cmd[1:]] if gui else cmd
    try:
        sim.start(cmd)
    except (sim.TraCIException, sim.FatalTraCIError, OSError) as exc:  # OSError: sumo-gui could not be run
        log = folder / "sumo-errors.log"
        lines = [ln for ln in log.read_text().splitlines() if ln.strip()] if log.is_file() else []
        detail = lines[0] if lines else (str(exc).splitlines() or [type(exc).__name__])[0]
        raise InputError(f"sumo engine: SUMO did not start ({detail[:200]})") from None


@contextlib.contextmanager
def captured_stderr(path: Path) -> Iterator[None]:
    """Send what SUMO's C++ side writes to stderr (warnings, per-vehicle errors) to ``path``.

    libsumo prints into the process's file descriptor 2; the run counts those lines instead, so a run
    ends with its own one-line notes rather than pages of SUMO messages.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(path, "ab") as fh:
            os.dup2(fh.fileno(), 2)
            try:
                yield
            finally:
                os.dup2(saved, 2)
    finally:
        os.close(saved)


def sumo_messages(path: Path) -> tuple[int, str]:
    """The number of ``Error:`` lines SUMO wrote to ``path``, and the first of them."""
    if not path.is_file():
        return 0, ""
    errors = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.startswith("Error:")]
    return len(errors), errors[0][:200] if errors else ""


def in_simulation(sim: ModuleType, present: set[str]) -> set[str]:
    """Vehicles departed and not arrived, after this step.

    Not ``vehicle.getIDList()``: a taxi at a parking stop (SUMO's taxi stops park off the lane by
    default) is missing from that list while it waits to re-enter traffic.
    """
    return (present | set(sim.simulation.getDepartedIDList())) - set(sim.simulation.getArrivedIDList())


def close_sumo(sim: ModuleType) -> None:
    """Close the session, if one is open (SUMO writes its outputs now); also after a failed start."""
    try:
        sim.close()
    except (sim.TraCIException, sim.FatalTraCIError):
        pass  # traci raises FatalTraCIError("Not connected.") when nothing is open: nothing left to close

