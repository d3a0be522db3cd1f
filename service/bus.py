"""Bus profiles from config, overridden by python-can style CLI options.

The code names no interface: ``interface``/``channel``/``bitrate``/``kwargs`` come from a
YAML profile (``config/bus/*.yaml`` or a ``bus:`` section) and the command line options
that :func:`can.cli.add_bus_arguments` defines (``-i``, ``-c``, ``-b``, ``--bus-kwargs``).
"""

import argparse
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import can
import can.cli

log = logging.getLogger(__name__)


class BusOpenError(RuntimeError):
    """The bus could not be opened (bad interface, missing channel, no permission)."""


@dataclass(frozen=True, slots=True)
class BusConfig:
    interface: str = "virtual"
    channel: str = "ehfdi"
    bitrate: int = 1_000_000
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.interface not in can.VALID_INTERFACES:
            raise ValueError(
                f"interface {self.interface!r} is not a python-can interface "
                f"(one of: {', '.join(sorted(can.VALID_INTERFACES))})"
            )


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's own bus options (-i/-c/-b/--bus-kwargs ...)."""
    can.cli.add_bus_arguments(parser)


def bus_kwargs(cfg: BusConfig, args: argparse.Namespace | None = None) -> dict[str, Any]:
    """Keyword arguments for ``can.Bus``: the profile, then CLI options on top."""
    kw: dict[str, Any] = {"interface": cfg.interface, "channel": cfg.channel}
    if cfg.bitrate:
        kw["bitrate"] = cfg.bitrate
    kw.update(cfg.kwargs)
    if args is not None:
        for key in ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing",
                    "can_filters"):
            if key in args:
                kw[key] = getattr(args, key)
        if "bus_kwargs" in args:
            kw.update(args.bus_kwargs)
    return kw


def open_bus(cfg: BusConfig, args: argparse.Namespace | None = None) -> can.BusABC:
    """Open the configured bus. Raises BusOpenError with the reason on failure."""
    kw = bus_kwargs(cfg, args)
    try:
        return can.Bus(**kw)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
        raise BusOpenError(
            f"cannot open bus interface={kw.get('interface')!r} "
            f"channel={kw.get('channel')!r}: {exc}"
        ) from exc


def send_frame(bus: can.BusABC, arbitration_id: int, data: bytes,
               timeout_s: float = 0.01) -> can.Message | None:
    """Send one 11-bit data frame. A python-can error (buffer full, bus off) is logged and
    reported as None, never raised: callers count it and carry on."""
    msg = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
    try:
        bus.send(msg, timeout=timeout_s)
    except can.CanError as exc:
        log.warning("send of 0x%X failed: %s", arbitration_id, exc)
        return None
    return msg
