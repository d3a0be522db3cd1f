"""The axis profile: what commissioning learnt about one axis, as a versioned YAML file that
``ehfdi service --axis-profile P`` and ``ehfdi demo --axis-profile P`` apply over the
service config (docs/commissioning.md, "The axis profile").

Its sections:
- ``axis_profile``: the format version (:data:`VERSION`);
- ``created_utc`` and ``logs``: when it was written and the logs it came from, in order
  (commissioning runs, then the healthy runs it learnt from);
- ``service``: a partial service config merged over the one in use: the identified model
  and its sets, the sensors' noise, the valve's dynamics, the learnt normal behaviour;
- ``commissioning``: what the tests measured, for the reader and for later tests (the
  standstill tests' maps, what could not be pinned and why).
"""

import dataclasses
import datetime
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from dbc.config_io import ConfigError, from_mapping, load_yaml, move_section_keys, to_mapping
from service.config import ServiceConfig, default_service_path
from service.recording.replay import deep_merge

#: the format written; a profile of another version is refused with its number
VERSION = 1


@dataclass(frozen=True, slots=True)
class AxisProfile:
    logs: tuple[str, ...] = ()
    service: dict[str, Any] = field(default_factory=dict)
    commissioning: dict[str, Any] = field(default_factory=dict)
    created_utc: str = ""

    def with_service(self, partial: dict[str, Any], logs: tuple[str, ...] = ()) -> "AxisProfile":
        """This profile with ``partial`` merged into its service section and ``logs`` added."""
        return dataclasses.replace(self, service=deep_merge(self.service, partial),
                                   logs=self.logs + tuple(x for x in logs if x not in self.logs))

    def with_commissioning(self, results: dict[str, Any]) -> "AxisProfile":
        return dataclasses.replace(self, commissioning=deep_merge(self.commissioning, results))


def load_axis_profile(path: str | Path) -> AxisProfile:
    """Read a profile. Raises ConfigError (file, key, reason) for a missing file, another
    format version or a section of the wrong type."""
    src = str(path)
    data = load_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(src, "", "an axis profile is a mapping")
    version = data.get("axis_profile")
    if version != VERSION:
        raise ConfigError(src, "axis_profile",
                          f"format version {version!r}: this ehfdi reads version {VERSION}")
    unknown = set(data) - {"axis_profile", "created_utc", "logs", "service", "commissioning"}
    if unknown:
        raise ConfigError(src, sorted(unknown)[0], "unknown section of an axis profile")
    for key, kind in (("service", dict), ("commissioning", dict), ("logs", list)):
        if not isinstance(data.get(key, kind()), kind):
            raise ConfigError(src, key, f"must be a {kind.__name__}")
    service = move_section_keys(ServiceConfig, data.get("service", {}), source=src,
                                path="service")
    return AxisProfile(tuple(str(x) for x in data.get("logs", [])), service,
                       data.get("commissioning", {}), str(data.get("created_utc", "")))


def save_axis_profile(path: str | Path, profile: AxisProfile) -> None:
    """Write ``profile`` (stamped with the time of writing)."""
    created = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    data = {"axis_profile": VERSION, "created_utc": created, "logs": list(profile.logs),
            "service": profile.service, "commissioning": profile.commissioning}
    Path(path).write_text("# written by ehfdi: the axis profile (docs/commissioning.md)\n"
                          + yaml.safe_dump(data, sort_keys=False))


def service_config_with(profile: AxisProfile | None, config_path: str | Path | None = None
                        ) -> ServiceConfig:
    """The service config at ``config_path`` (default: config/service.yaml) with the
    profile's service section merged over it. Raises ConfigError."""
    path = Path(config_path) if config_path is not None else default_service_path()
    data = move_section_keys(ServiceConfig, load_yaml(path), source=str(path))
    if profile is not None:
        data = deep_merge(data, profile.service)
    return from_mapping(ServiceConfig, data, source=str(path))


def merged_config(base: ServiceConfig, profile: AxisProfile) -> ServiceConfig:
    """``base`` with the profile's service section merged over it. Raises ConfigError."""
    data = deep_merge(to_mapping(base), profile.service)
    return from_mapping(ServiceConfig, data, source="axis profile")
