"""The simulated servovalve/cylinder node: plant model, sensors, faults and CAN runtime."""

from pathlib import Path as _Path

from dbc.jit_cache import invalidate_stale_kernels as _invalidate

_invalidate(_Path(__file__).parent)  # before any cached kernel loads (dbc/jit_cache.py)
