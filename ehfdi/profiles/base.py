"""What a device profile is to the composition root: the one interface every profile
implements (``ehfdi/profiles/dbc.py``, ``ehfdi/profiles/cia408.py``) and the registry
(``ehfdi/profiles/__init__.py``) hands out by name. The CLI, the demo, the bus budget and
the runtimes ask a profile; none of them compares a profile's name.

A profile names, for its kind of device:

- the configuration it accepts: how the service's sample period relates to the
  simulated node's, the codec of the service's own frames, the SYNC cycle option
  (``--cycle-ms``), what several axes on one bus must share, its frames on the bus budget;
- the live service's device ports and their life cycle: start (the CiA 408 boot by SDO;
  nothing for the DBC node), the cycle source (the SYNC task), the way out (HOLD,
  DISABLED, NMT stop), what a log of it carries and how replay rebuilds its port;
- the simulated side: ``ehfdi sim-node``'s node or valve runtimes, and the in-process
  demo's simulated nodes (:class:`DemoSide`) that one demo loop (``ehfdi/demo.py``) drives.
"""

import argparse
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Protocol

import can
from cantools.database.can import Database

from dbc.bus import BusConfig
from dbc.codec import Codec
from dbc.config_io import ConfigError
from ehfdi.frame_load import MessageLoad
from service.config import ServiceConfig
from service.device import DevicePort
from sim_node.config import SimNodeConfig, TimingConfig

if TYPE_CHECKING:  # (the service's and the simulator's heavy modules: only where run)
    from ehfdi.wiring import Axis
    from service.recording.reader import Log
    from service.recording.session import LogExtension
    from service.runtime import ServiceRuntime
    from sim_node.node import SimNode


def node_codec(node_id: int, source: str, key: str) -> Codec:
    """The DBC codec whose ids follow ``node_id``; ConfigError naming ``source`` and ``key``
    for a node id outside 1..15."""
    try:
        return Codec.for_node(node_id)
    except ValueError as exc:
        raise ConfigError(source, key, str(exc)) from None


class DeviceStartError(RuntimeError):
    """A device did not come up (one-line reason): the service stops (exit 1)."""


@dataclass(frozen=True, slots=True)
class NodeFigures:
    """What the simulated node of one demo axis counted."""

    lockstep_timeouts: int
    overruns: int
    watchdog_trips: int
    rejected_frames: int


class DemoSide(Protocol):
    """The simulated nodes of an in-process demo run and their part of each cycle."""

    mode: str
    """"lockstep" or "realtime"."""

    def open(self, stack: ExitStack, bus_cfg: BusConfig) -> None:
        """Open the nodes' bus handles (entered into ``stack``)."""

    def start(self, svc_bus: can.BusABC, codecs: Sequence[Codec]) -> list[DevicePort]:
        """Power the nodes on (boot what needs booting over ``svc_bus``); the service's
        device port of each axis."""

    def cycle(self, k: int, srt: "ServiceRuntime", take: Callable[[int], None],
              t0: float) -> int:
        """One cycle from plant period ``k`` on (the run started at wall time ``t0``):
        the nodes' frames, the service's answers (``srt``), the plant integrated;
        ``take(j)`` before period j is integrated. Returns the periods done."""

    def wind_down(self, srt: "ServiceRuntime") -> None:
        """After the service's shutdown frames: what the devices get on the way out."""

    def figures(self, index: int) -> NodeFigures:
        """Axis ``index``'s node counts."""


class DeviceProfile(ABC):
    """One kind of device behind the service (module doc)."""

    name: ClassVar[str]
    description: ClassVar[str]
    """One line for the ``--profile`` help."""
    cycle_option: ClassVar[bool] = False
    """The profile has a cycle of its own the command line may set (``--cycle-ms``)."""
    demo_realtime: ClassVar[bool] = True
    """The in-process demo can run it in real time."""
    cycle_thread: ClassVar[bool] = False
    """The live service runs the cycle source in a thread sharing the GIL."""
    once_per_bus: ClassVar[tuple[str, ...]] = ()
    """Frames of :meth:`bus_loads` a bus carries once, whatever the number of axes."""
    longer_period: ClassVar[str] = "lengthen their period (runtime.period_s)"
    """How a bus that does not fit gets lighter (the budget's refusal says it)."""
    device_faults: ClassVar[tuple[str, ...]] = ()
    """The simulated device's own faults (``ehfdi sim-node --device-fault KIND@T``)."""

    # --- configuration ---------------------------------------------------------------
    @abstractmethod
    def check_periods(self, cfg: ServiceConfig, node_period_s: float) -> None:
        """ConfigError when the service's sample period does not fit the node's."""

    @abstractmethod
    def codec(self, cfg: ServiceConfig, *, one_of_several: bool = False) -> Codec:
        """The DBC codec of the axis's service (ConfigError for a node id without ids)."""

    def at_cycle(self, cfg: ServiceConfig, cycle_s: float) -> ServiceConfig:
        """``cfg`` at the cycle ``cycle_s`` (``--cycle-ms``); ConfigError without one."""
        raise ConfigError("command line", "--cycle-ms",
                          f"the {self.name} profile has no cycle of its own to set")

    def check_bus(self, channel: str, cfgs: Sequence[ServiceConfig], source: str) -> None:
        """ConfigError when the axes ``cfgs`` cannot share the bus ``channel``."""
        return None

    @abstractmethod
    def bus_loads(self, cfg: ServiceConfig, bitrate: float) -> dict[str, MessageLoad]:
        """One axis's frames at its configured periods."""

    @abstractmethod
    def contract_loads(self, db: Database, bitrate: float,
                       cycle_ms: float) -> dict[str, MessageLoad]:
        """One axis's frames as the contract ``db`` (and a cycle of ``cycle_ms``) set them."""

    # --- the live service ------------------------------------------------------------
    @abstractmethod
    def start_devices(self, bus: can.BusABC, cfgs: Sequence[ServiceConfig],
                      codecs: Sequence[Codec], started: list[DevicePort]) -> None:
        """Bring up the devices of the axes ``cfgs`` (their service codecs ``codecs``) of
        one bus in turn, appending each port to ``started`` as it comes up;
        DeviceStartError when one does not."""

    def abandon(self, bus: can.BusABC, devices: Sequence[DevicePort]) -> None:
        """Another device did not start: what the started ones of ``bus`` get."""
        return None

    def start_cycle(self, open_handle: Callable[[], can.BusABC],
                    cfgs: Sequence[ServiceConfig]) -> Callable[[], None]:
        """Start the cycle source of one bus (``open_handle``: a bus handle of its own);
        returns what stops it."""
        return _nothing

    def wind_down(self, runtimes: "Sequence[ServiceRuntime]",
                  cfgs: Sequence[ServiceConfig]) -> None:
        """After the runtimes' shutdown frames, with the cycle still running."""
        return None

    def release(self, runtimes: "Sequence[ServiceRuntime]") -> None:
        """The last frames, after the cycle stopped."""
        return None

    @abstractmethod
    def run_message(self, groups: Sequence[Sequence[ServiceConfig]], channels: Sequence[str],
                    several: bool) -> str:
        """The line the service prints when its loop starts (``groups``: the axes of each
        bus, ``channels`` its description; ``several``: an axes file's run)."""

    def device_state(self, device: DevicePort) -> str | None:
        """The device's state at the end, for the service's last lines (None: nothing)."""
        return None

    def log_extension(self, cfg: ServiceConfig, device: DevicePort,
                      codec: Codec) -> "LogExtension | None":
        """What a log of this axis adds (None: nothing beyond config and DBC)."""
        return None

    @abstractmethod
    def replay_device(self, cfg: ServiceConfig, codec: Codec,
                      log: "Log") -> "tuple[DevicePort, LogExtension | None]":
        """The port a log of this profile was recorded with, and its extension."""

    # --- the simulated side ----------------------------------------------------------
    @abstractmethod
    def sim_codec(self, node_id: int, axes: int) -> Codec:
        """The simulated node's codec (its FAULT_INJECT ids) among ``axes`` axes."""

    @abstractmethod
    def run_sim_node(self, args: argparse.Namespace, cfg: SimNodeConfig,
                     nodes: "list[SimNode]", timing: TimingConfig,
                     max_periods: int | None) -> int:
        """``ehfdi sim-node``: the simulated devices around ``nodes`` until stopped."""

    def demo_configs(self, cfgs: Sequence[ServiceConfig], channel: str) -> list[ServiceConfig]:
        """The demo's service configs on the virtual bus ``channel``."""
        return list(cfgs)

    @abstractmethod
    def demo_side(self, axes: "Sequence[Axis]", *, realtime: bool) -> DemoSide:
        """The simulated nodes of the in-process demo of ``axes``."""


def _nothing() -> None:
    pass
