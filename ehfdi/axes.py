"""The axes of one machine: their service configs, checked against each other and against
the bus budget (docs/multi_axis.md).

An axes file (``ehfdi service --axes FILE``)::

    base: service.yaml          # the service config every axis starts from (relative to
                                # this file; default config/service.yaml)
    axes:
      - node_id: 1              # required: the axis's node id (its CAN ids follow it)
      - node_id: 2
        bus: {channel: can1}    # any section of a service config, applied onto the base
        trajectory: {kind: sine, amplitude_m: 0.03, frequency_hz: 0.3}

Each axis is the base with its own sections merged on top and ``device.node_id`` set.
Refused (ConfigError, exit 2): no axes, a node id twice on one bus, an axis whose CAN ids
do not exist for its node id, a bus whose worst-case load passes the limit.
"""

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dbc.config_io import ConfigError, from_mapping, load_yaml, move_section_keys
from ehfdi.bus_budget import BusBudget, axes_budget
from ehfdi.profiles import PROFILES, get_profile
from ehfdi.wiring import axis_codec
from service.config import ServiceConfig, default_service_path
from service.recording.replay import deep_merge


def check_axes(cfgs: Sequence[ServiceConfig], source: str) -> list[BusBudget]:
    """The budget of every bus; ConfigError for a repeated node id on a bus, ids that do not
    exist, or a bus that does not fit."""
    if not cfgs:
        raise ConfigError(source, "axes", "no axis")
    seen: set[tuple[str, int]] = set()
    for cfg in cfgs:
        key = (cfg.bus.channel, cfg.device.node_id)
        if key in seen:
            raise ConfigError(source, "axes", f"node id {key[1]} twice on bus {key[0]}")
        seen.add(key)
        # ConfigError for a node id without ids (DBC profile; several CiA 408 valves, whose
        # status frames follow the node id)
        axis_codec(cfg, one_of_several=len(cfgs) > 1)
    for channel in {c.bus.channel for c in cfgs}:
        on_bus = [c for c in cfgs if c.bus.channel == channel]
        names = {c.device.profile for c in on_bus}
        if len(names) > 1:
            mixed = " and ".join(n for n in PROFILES if n in names)
            raise ConfigError(source, "axes", f"bus {channel} mixes the {mixed} profiles: "
                              "give each profile a bus of its own")
        get_profile(on_bus[0].device.profile).check_bus(channel, on_bus, source)
    budgets = axes_budget(cfgs)
    for b in budgets:
        if not b.fits:
            profile = get_profile(next(c for c in cfgs
                                       if c.bus.channel == b.channel).device.profile)
            raise ConfigError(source, "axes", f"{b.describe()}: does not fit; put axes on "
                              f"another bus (bus: {{channel: ...}}) or {profile.longer_period}")
    return budgets


def load_axes(path: str | Path, cycle_s: float | None = None
              ) -> tuple[list[ServiceConfig], list[BusBudget]]:
    """The axes of ``path`` (module doc) and their buses' budgets; ``cycle_s``: the CiA 408
    axes at this SYNC cycle (``service.config.at_cycle``: ``ehfdi service --cycle-ms``)."""
    p = Path(path)
    doc = load_yaml(p)
    if not isinstance(doc, dict) or not isinstance(doc.get("axes"), list):
        raise ConfigError(str(p), "axes", "expected a mapping with a list `axes`")
    unknown = set(doc) - {"base", "axes"}
    if unknown:
        raise ConfigError(str(p), ", ".join(sorted(unknown)), "unknown key (base, axes)")
    base_path = p.parent / doc["base"] if doc.get("base") else default_service_path()
    # flat section keys into their sections before the merge (dbc/config_io.py)
    base = move_section_keys(ServiceConfig, load_yaml(base_path), source=str(base_path))
    cfgs = []
    for i, entry in enumerate(doc["axes"]):
        if not isinstance(entry, dict) or not isinstance(entry.get("node_id"), int):
            raise ConfigError(str(p), f"axes[{i}]", "needs an integer node_id")
        override: dict[str, Any] = move_section_keys(
            ServiceConfig,
            {k: v for k, v in entry.items() if k != "node_id"}, source=f"{p} axes[{i}]")
        data = deep_merge(base, override)
        data = deep_merge(data, {"device": {"node_id": entry["node_id"]}})
        cfg = from_mapping(ServiceConfig, data, source=f"{p} axes[{i}]")
        if cycle_s is not None:
            cfg = get_profile(cfg.device.profile).at_cycle(cfg, cycle_s)
        cfgs.append(cfg)
    return cfgs, check_axes(cfgs, str(p))


def numbered_axes(cfg: ServiceConfig, n: int) -> list[ServiceConfig]:
    """``n`` axes like ``cfg`` with node ids 1..n (``ehfdi demo --axes N``)."""
    if n < 1:
        raise ConfigError("command line", "--axes", "need at least one axis")
    return [dataclasses.replace(cfg, device=dataclasses.replace(cfg.device, node_id=k))
            for k in range(1, n + 1)]
