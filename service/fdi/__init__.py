"""Fault detection, isolation and identification (seed sections 3.1-3.3), pure.

- ``regressors``: filtered linear-in-parameter forms of the pressure and force equations;
- ``bls``: batch least squares over sliding windows with persistence-of-excitation monitoring;
- ``arsr``: adaptive robust state reconstruction, residuals and their thresholds;
- ``sensors``: sensor-fault checks (stuck readings, position drift by analytical redundancy);
- ``isolation``: the fault-signature table and the single-fault decision;
- ``monitor``: the per-sample composition the pipeline steps.

Derivations: docs/fdi.md.
"""
