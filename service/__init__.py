"""ehfdi supervisory service: controller, detectors, isolation, accommodation, the device
port to the axis and the driver loop.

Imports only the contract layer ``dbc``, never ``sim_node`` nor the composition root
``ehfdi`` (tests/ehfdi/test_layering.py): a real valve ECU must be able to replace the
simulator (docs/architecture.md).
"""

from pathlib import Path as _Path

from dbc.jit_cache import invalidate_stale_kernels as _invalidate

_invalidate(_Path(__file__).parent)  # before any cached kernel loads (dbc/jit_cache.py)
