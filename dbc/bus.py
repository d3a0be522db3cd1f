"""Bus profiles from config, overridden by python-can style CLI options.

The code names no interface: ``interface``/``channel``/``bitrate``/``kwargs`` come from a
YAML profile (``config/bus/*.yaml`` or a ``bus:`` section) and the command line options
that :func:`can.cli.add_bus_arguments` defines (``-i``, ``-c``, ``-b``, ``--bus-kwargs``),
declared by ``dbc/bus_options.py`` without importing python-can (for a fast ``--help``).
"""

import argparse
import logging
import math
import time
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import can

from dbc import bus_options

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
    """python-can's own bus options (-i/-c/-b/--bus-kwargs ...): ``dbc/bus_options.py``."""
    bus_options.add_bus_arguments(parser)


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


class _SendFailureLog:
    """Rate-limited reporting of send failures: the first one at once, then one summary
    line per ``interval_s`` while they continue, and one line when sending works again."""

    def __init__(self, interval_s: float = 1.0) -> None:
        self.interval_s = interval_s
        self.failing = False
        self.since_report = 0
        self.total = 0
        self._last_report = -math.inf

    def failed(self, arbitration_id: int, exc: Exception) -> None:
        self.total += 1
        self.since_report += 1
        now = time.monotonic()
        if not self.failing or now - self._last_report >= self.interval_s:
            log.warning("send of 0x%X failed (%d failed sends since the last report): %s",
                        arbitration_id, self.since_report, exc)
            self._last_report, self.since_report = now, 0
        self.failing = True

    def sent(self) -> None:
        if self.failing:
            log.warning("sending works again (%d failed sends in all)", self.total)
            self.failing = False


_FAILURES: "weakref.WeakKeyDictionary[can.BusABC, _SendFailureLog]" = weakref.WeakKeyDictionary()


def send_frame(bus: can.BusABC, arbitration_id: int, data: bytes,
               timeout_s: float = 0.001) -> can.Message | None:
    """Send one 11-bit data frame, waiting at most ``timeout_s`` (one period) for room in
    the transmit queue.

    Retry policy: none. A python-can error (transmit queue full, bus off, interface down:
    CanError or OSError) is reported as None, never raised; callers count it and carry on
    with the next period, whose frames replace this one: a VALVE_CMD is only valid for the
    period it answers (the node's watchdog takes over if commands stay away), statuses are
    periodic anyway. Failures are logged rate-limited (docs/bus_faults.md)."""
    msg = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
    fails = _FAILURES.get(bus)
    try:
        bus.send(msg, timeout=timeout_s)
    except (can.CanError, OSError) as exc:
        if fails is None:
            fails = _FAILURES.setdefault(bus, _SendFailureLog())
        fails.failed(arbitration_id, exc)
        return None
    if fails is not None:
        fails.sent()
    return msg
