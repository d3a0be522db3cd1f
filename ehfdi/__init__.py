"""The composition root: what knows both nodes.

``sim_node`` (the stand-in valve ECU) and ``service`` (the supervisory service) are peers
that import only the contract layer ``dbc``; this package composes them: the ``ehfdi``
command line (``ehfdi.cli``), scenarios, the in-process and frame-by-frame harnesses, the
demo and the Monte Carlo evaluation.
"""
