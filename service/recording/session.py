"""Open a recorder for a service run: metadata and attachments that make a log replayable."""

import datetime
import platform
import subprocess
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from dbc.codec import Codec
from dbc.config_io import to_mapping
from service.config import ServiceConfig
from service.recording.recorder import McapRecorder

if TYPE_CHECKING:
    from service.cia408_device import ValveLink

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


def open_recorder(path: str | Path, cfg: ServiceConfig, codec: Codec,
                  extra: dict[str, Any] | None = None, *, link: "ValveLink | None" = None,
                  sync_produced_here: bool = False, heartbeat_produced_here: bool = True,
                  **kwargs: Any) -> McapRecorder:
    """A recorder whose file carries the effective service config and ``codec``'s DBC;
    with ``link`` (the CiA 408 profile) also the link, the valve's dictionary, and the
    CANopen frames decoded into topics of their own (service/recording/cia408_log.py)."""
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
    if link is not None:
        from dbc.cia408 import EDS_PATH
        from service.recording.cia408_log import (
            DCF_ATTACHMENT,
            EDS_ATTACHMENT,
            LINK_ATTACHMENT,
            dcf_text,
            decoding_dbc_text,
            link_json,
        )

        meta["device_profile"] = "cia408"
        attachments += [
            (LINK_ATTACHMENT, "application/json", link_json(link, sync_produced_here,
                                                                heartbeat_produced_here).encode()),
            (EDS_ATTACHMENT, "text/plain", Path(cfg.device.dictionary or EDS_PATH).read_bytes()),
            (DCF_ATTACHMENT, "text/plain",
             dcf_text(link, cfg.device.dictionary or EDS_PATH).encode()),
        ]
        decode_with = decoding_dbc_text(codec.dbc_text, link)
    return McapRecorder(path, dbc_text=decode_with, metadata=meta,
                        attachments=attachments, **kwargs)
