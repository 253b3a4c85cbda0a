"""Instances by name, found through entry points: the framework never imports an instance package.

An instance is the road network, the fleet and the demand of a run (:class:`InstanceLike`). Packages
declare their named instances in the entry-point group ``rsopt.instances`` (``name = module:factory``,
a factory taking no arguments) and at most one builder of instances from a user's own files in the
group ``rsopt.instance_files`` (``custom(network_path, trips_path, *, vehicles, capacity,
rate_per_min)``); ``instances/`` provides both.
"""

from __future__ import annotations

from functools import cache
from importlib.metadata import entry_points
from typing import Any, Protocol

from rsopt.core.errors import InputError
from rsopt.core.model import Fleet, Requests
from rsopt.core.network import RoadNetwork

GROUP = "rsopt.instances"
FILES_GROUP = "rsopt.instance_files"


class InstanceLike(Protocol):
    """What a run needs of an instance (``instances.Instance`` provides it)."""

    name: str
    network: RoadNetwork
    rate_per_min: float
    warmup_s: float
    deliveries: int | None
    end_time_s: float | None

    def make_fleet(self, seed: int, vehicles: int | None = None, capacity: int | None = None) -> Fleet: ...

    def make_requests(
        self, seed: int, rate_per_min: float | None = None, until_s: float | None = None
    ) -> Requests: ...

    def summary(self) -> dict[str, Any]: ...


def instance_names() -> list[str]:
    """The names of the installed instances, sorted."""
    return sorted({ep.name for ep in entry_points(group=GROUP)})


def get_instance(name: str) -> InstanceLike:
    """The instance called ``name``, built on first use and kept for the process."""
    if name not in instance_names():
        raise InputError(f"unknown instance {name!r} (known: {', '.join(instance_names()) or 'none installed'})")
    return _build(name)


@cache
def _build(name: str) -> InstanceLike:
    ep = next(ep for ep in entry_points(group=GROUP) if ep.name == name)
    return ep.load()()


def custom_instance(network_path: str, trips_path: str | None = None, **settings: Any) -> InstanceLike:
    """An instance on a user's own network file and, optionally, trip file."""
    found = sorted(entry_points(group=FILES_GROUP), key=lambda e: e.name)
    if not found:
        raise InputError("no instance builder for your own files is installed (entry points rsopt.instance_files)")
    return found[0].load()(network_path, trips_path, **settings)


__all__ = ["FILES_GROUP", "GROUP", "InstanceLike", "custom_instance", "get_instance", "instance_names"]
