"""The names the parsers offer as choices, without importing what they name.

The device profiles (``ehfdi/profiles``) import the service, the simulator and their numba
kernels; the parsers need only their names, descriptions and device faults, so that
``ehfdi --help`` answers without loading any of it. ``tests/ehfdi/test_cli_help.py`` checks
these against the profiles themselves.
"""

PROFILE_DESCRIPTIONS: dict[str, str] = {
    "dbc": "dbc, our DBC node (SENSOR_DATA answered by VALVE_CMD)",
    "cia408": "cia408, a CANopen CiA 408 valve booted and cycled by the service "
              "(device.node_id, device.cycle_s, device.dictionary)",
}
"""Every device profile's ``description``, by name, in ``PROFILES``' order."""

PROFILE_NAMES: tuple[str, ...] = tuple(sorted(PROFILE_DESCRIPTIONS))
"""The ``--profile`` choices."""

DEVICE_FAULTS: tuple[str, ...] = ("emcy", "heartbeat-stop", "tpdo-drop", "tpdo-stale",
                                  "spool-jam")
"""Every profile's ``device_faults`` (the CiA 408 valve's own faults), in order."""
