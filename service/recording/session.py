"""Open a recorder for a service run: metadata and attachments that make a log replayable."""

import datetime
import platform
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import yaml

from dbc.codec import Codec
from dbc.config_io import to_mapping
from service.config import ServiceConfig
from service.recording.recorder import McapRecorder

CONFIG_ATTACHMENT = "service_config.yaml"
DBC_ATTACHMENT = "ehfdi.dbc"


def software_version() -> str:
    """Package version, plus the git commit when running from a checkout."""
    try:
        version = importlib_metadata.version("ehfdi")
    except importlib_metadata.PackageNotFoundError:
        version = "unknown"
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, timeout=5, check=False)
        if commit.returncode == 0 and commit.stdout.strip():
            version += f"+g{commit.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return version


def config_yaml(cfg: ServiceConfig) -> str:
    return yaml.safe_dump(to_mapping(cfg), sort_keys=False)


@dataclass(frozen=True, slots=True)
class LogExtension:
    """What a device profile adds to a log so that it replays and decodes: metadata,
    attachments (name, media type, bytes) and the DBC text the writer decodes the frames
    with (the service's DBC plus the profile's own frames). The DBC profile adds none;
    the CiA 408 profile's is ``service/recording/cia408_log.py``'s ``log_extension``."""

    metadata: Mapping[str, str]
    attachments: Sequence[tuple[str, str, bytes]]
    decoding_dbc_text: str


def open_recorder(path: str | Path | None, cfg: ServiceConfig, codec: Codec,
                  extra: dict[str, Any] | None = None, *,
                  extension: LogExtension | None = None, **kwargs: Any) -> McapRecorder:
    """A recorder whose file carries the effective service config and ``codec``'s DBC,
    and what the device profile's ``extension`` adds (None: nothing); ``path`` None: no
    file (a recorder for the live view only, ``live=`` in ``kwargs``)."""
    meta = {
        "software_version": software_version(),
        "python": platform.python_version(),
        "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "controller": cfg.controller,
        "period_s": repr(cfg.runtime.period_s),
        "fdi_variant": cfg.fdi.variant,
    }
    meta.update({k: str(v) for k, v in (extra or {}).items()})
    attachments = [
        (CONFIG_ATTACHMENT, "application/yaml", config_yaml(cfg).encode()),
        (DBC_ATTACHMENT, "text/plain", codec.dbc_text.encode()),
    ]
    decode_with = codec.dbc_text
    if extension is not None:
        meta.update(extension.metadata)
        attachments += extension.attachments
        decode_with = extension.decoding_dbc_text
    return McapRecorder(path, dbc_text=decode_with, metadata=meta,
                        attachments=attachments, **kwargs)
