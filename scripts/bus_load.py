"""Worst-case CAN bus load of one axis of the ehfdi contract (``ehfdi/bus_budget.py``).

Usage: ``python scripts/bus_load.py [--dbc PATH] [--bitrate BIT_PER_S] [--profile
dbc|cia408] [--cycle-ms N] [--result NAME]``. Prints a table and, as the last line, one JSON
object ``{"total_worst_percent": ..., "total_nominal_percent": ..., "messages": {...}}``;
``--result NAME`` also writes the totals to ``results/NAME.json`` (ehfdi/results.py).
"""

import sys

from ehfdi.bus_budget import main

if __name__ == "__main__":
    sys.exit(main())
