"""The device profiles the composition root knows, by the name a config gives
(``device.profile``) and the command line takes (``--profile``): one table, as python-can's
``BACKENDS`` is for its interfaces. Each profile is a :class:`DeviceProfile`
(``ehfdi/profiles/base.py``), one module each: ``dbc.py``, ``cia408.py``.

    profile = get_profile(cfg.device.profile)
    codec = profile.codec(cfg)

Adding a profile: docs/architecture.md, "How to add a device profile".
"""

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from dbc.config_io import ConfigError
from ehfdi.profiles.base import DemoSide, DeviceProfile, DeviceStartError, NodeFigures
from ehfdi.profiles.cia408 import CiA408Profile
from ehfdi.profiles.dbc import DbcProfile

if TYPE_CHECKING:
    from service.recording.replay import ReplayDevice, ReplayResult

__all__ = ["PROFILES", "DemoSide", "DeviceProfile", "DeviceStartError", "NodeFigures",
           "get_profile", "replay"]

PROFILES: dict[str, DeviceProfile] = {p.name: p for p in (DbcProfile(), CiA408Profile())}
"""Every device profile by name."""


def get_profile(name: str) -> DeviceProfile:
    """The profile ``name``; ConfigError naming the known ones otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ConfigError("device profile", name, "unknown; known profiles: "
                          + ", ".join(sorted(PROFILES))) from None


def _replay_device(name: str) -> "ReplayDevice":
    return get_profile(name).replay_device


def replay(path: str | Path, config: str | Path | None = None, out: str | Path | None = None,
           progress: Callable[[float, float], None] | None = None) -> "ReplayResult":
    """Replay a log of any profile (``service.recording.replay.replay`` with the port of
    the log's profile)."""
    from service.recording.replay import replay as replay_log

    return replay_log(path, config, out, progress, device_for=_replay_device)
