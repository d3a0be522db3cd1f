"""ehfdi supervisory service: controller, detectors, isolation, accommodation, the device
port to the axis and the driver loop.

Imports only the contract layer ``dbc``, never ``sim_node`` nor the composition root
``ehfdi`` (tests/ehfdi/test_layering.py): a real valve ECU must be able to replace the
simulator (docs/architecture.md).
"""
