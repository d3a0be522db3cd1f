"""Fault accommodation (docs/accommodation.md is its specification): once a fault is
isolated, the compensation its catalogue entry names (dbc/catalogue.py, ``strategy``), on top
of the nominal ARC.

- ``core``: the per-sample logic every strategy shares: the adaptation held between
  detection and isolation, a second fault, the accommodation check, the withdrawal of a
  cleared or unexplained hypothesis, the safe stop;
- ``strategies``: the map from a catalogue strategy to its module, one module each:
  ``leakage`` (seed Theorem 2), ``contamination`` (Theorem 3, both directions),
  ``pressure_bias`` and ``position_drift`` (sensor faults by analytical redundancy, the
  latter with ``reference_mark``), ``safe_stop``.
"""

from service.accommodation.core import Accommodation

__all__ = ["Accommodation"]
