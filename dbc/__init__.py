"""The contract layer: everything both nodes share, and nothing else.

- ``ehfdi.dbc``: the CAN contract (messages, signals, value tables);
- ``messages``: its messages and enumerations as typed records;
- ``signals``: each signal's range and scaling, the fast paths' layouts;
- ``database``: the DBC file loaded with cantools, its node-addressed copies;
- ``codec``: :class:`~dbc.codec.Codec`, typed encode/decode of frames;
- ``receiver``: :class:`~dbc.receiver.Receiver`, decode plus the E2E counter check and
  reject counters;
- ``e2e``: AUTOSAR E2E profile 2 (CRC, alive counter); ``secoc``: authenticated fault
  injection;
- the small base both nodes build on: ``config_io`` (YAML into frozen dataclasses with
  checked units and ranges) and ``bus`` (python-can bus options and helpers).

``sim_node`` and ``service`` import only this package, never each other.
"""

from dbc.compiled import install as _install_compiled_path

_install_compiled_path()  # before any compiled module can load (dbc/compiled.py)
