"""``--live [HOST:]PORT`` of ``ehfdi service`` and ``ehfdi demo``: the log's topics served
to Foxglove while the run goes on (service/recording/live.py, docs/live_view.md)."""

import argparse

from dbc.config_io import ConfigError
from service.recording.live import DEFAULT_HOST, LiveAddress, parse_address


def add_live_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--live", metavar="[HOST:]PORT",
                   help="serve the log's topics and schemas live over the Foxglove WebSocket "
                   f"protocol at HOST:PORT (default host {DEFAULT_HOST}; port 0: a free one, "
                   "printed); with or without a log; one axis only (docs/live_view.md; "
                   "layout config/foxglove/ehfdi.json)")


def live_from(args: argparse.Namespace, several: bool) -> LiveAddress | None:
    """The live view's address if ``--live`` was given; ConfigError (one line, exit 2) for
    an address that is not ``[HOST:]PORT`` or a run of several axes."""
    text = getattr(args, "live", None)
    if text is None:
        return None
    if several:
        raise ConfigError("command line", "--live", "serves one axis: not with --axes")
    try:
        return parse_address(text)
    except ValueError as exc:
        raise ConfigError("command line", "--live", str(exc)) from None


def live_url(host: str, port: int | None) -> str:
    """The address to open in Foxglove (Open connection, Foxglove WebSocket)."""
    shown = f"[{host}]" if ":" in host else host
    return f"ws://{shown}:{port}"
