"""Fault detection, isolation and identification (seed sections 3.1-3.3), pure.

- ``regressors``: filtered linear-in-parameter forms of the pressure and force equations;
- ``bls``: batch least squares over sliding windows with persistence-of-excitation monitoring;
- ``identification``: the physical estimates from the accepted windows;
- ``arsr``: adaptive robust state reconstruction, residuals and their thresholds;
- ``sensors``: sensor-fault checks (stuck readings, position drift by analytical redundancy);
- ``kernels``: the per-sample numerics as two compiled calls;
- ``isolation``: the rules of the fault-signature table;
- ``decision``: the single-fault decision of one threshold variant;
- ``monitor``: the per-sample composition the pipeline steps.

Derivations: docs/fdi.md.
"""
