"""The compiled per-sample path (docs/performance.md, "The compiled path"): the modules of
:data:`MODULES` compiled with mypyc into C extensions beside their sources
(``scripts/build_compiled.py``), and the one switch back to the interpreter.

Python imports an extension module in preference to the source beside it, so once built,
every caller (the live runtimes, the demo, replay, the campaign) runs the compiled code
of the same source; nothing else changes. The interpreted path is taken instead, for all
of :data:`MODULES` at once (compiled modules call each other's classes natively: a mix
would not work), when

- ``EHFDI_INTERPRETED=1`` is set (the switch: debugging, profiling, the equivalence test),
- the build's digest of the sources (``compiled.sha256`` here) differs from the sources'
  digest now: a source changed since the build, so its compiled copy is stale (a warning
  says how to rebuild; the interpreted code is the one that matches the source),
- or nothing was built.

:func:`install` decides it once, when the package ``dbc`` is imported (before any of
:data:`MODULES` can be); :func:`mode` says what was decided.
"""

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
SWITCH = "EHFDI_INTERPRETED"
GROUP = "dbc.compiled_path"
"""The shared library's module name (``dbc/compiled_path__mypyc*.so``): inside the package,
so it imports wherever the packages do."""
DIGEST_FILE = Path(__file__).with_name("compiled.sha256")

MODULES: tuple[str, ...] = (
    # the contract: frames in and out
    "dbc.codec", "dbc.e2e", "dbc.fast_path", "dbc.frame", "dbc.receiver", "dbc.signals",
    # the service's per-sample path: device ports, node, driver, pipeline
    "service.cia408_device", "service.dbc_device", "service.device", "service.driver",
    "service.events", "service.machine_permit", "service.node", "service.oscillation",
    "service.pid", "service.pipeline", "service.supply", "service.velocity",
    # detection, isolation, decision
    "service.fdi.cusum", "service.fdi.decision", "service.fdi.isolation",
    "service.fdi.monitor", "service.fdi.normal_behaviour", "service.fdi.null_shift",
    "service.fdi.spool",
    # accommodation
    "service.accommodation.check", "service.accommodation.contamination",
    "service.accommodation.core", "service.accommodation.leakage",
    "service.accommodation.null_offset", "service.accommodation.position_drift",
    "service.accommodation.pressure_bias", "service.accommodation.reference_mark",
    "service.accommodation.safe_stop", "service.accommodation.strategies",
    "service.accommodation.strategy",
    # the active standstill tests
    "service.active_tests.continuity", "service.active_tests.flow_step",
    "service.active_tests.flows", "service.active_tests.null_hold",
    "service.active_tests.pressure_consistency", "service.active_tests.pressure_step",
    "service.active_tests.programs", "service.active_tests.report",
    "service.active_tests.runner", "service.active_tests.standstill_velocity",
    # the simulated node's period (its plant integration is a numba kernel already)
    "sim_node.machine", "sim_node.node", "sim_node.simulator",
)
"""What is compiled. Not in it, and why: modules with numba kernels (numba needs the
Python function, which a compiled module no longer has: the kernels are compiled by numba
already), and the configuration dataclasses read by ``dbc.config_io`` (it reads their
fields' types, which compiled classes do not expose the same way); neither is
per-sample Python code. Nor the message records of ``dbc.messages``: a compiled class
checks its fields' types at construction, and the codec's tests build wrong records on
purpose to see the encoder refuse them."""


def source_path(module: str) -> Path:
    return ROOT.joinpath(*module.split(".")).with_suffix(".py")


def sources_digest(modules: Sequence[str] = MODULES) -> str:
    """SHA-256 over the modules' names and sources, in order."""
    h = hashlib.sha256()
    for m in modules:
        h.update(m.encode() + b"\0" + source_path(m).read_bytes() + b"\0")
    return h.hexdigest()


def built_digest() -> str | None:
    """The digest the last build recorded (None: never built, or its build failed)."""
    try:
        return DIGEST_FILE.read_text().strip() or None
    except OSError:
        return None


def extension_of(module: str) -> Path | None:
    """The module's compiled extension beside its source (None: none)."""
    src = source_path(module)
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        p = src.with_name(src.stem + suffix)
        if p.exists():
            return p
    return None


class _SourceFirst(importlib.abc.MetaPathFinder):
    """Finds :data:`MODULES` as their sources, never their extensions."""

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in _MODULE_SET:
            return None
        return importlib.util.spec_from_file_location(fullname, source_path(fullname))


_MODULE_SET = frozenset(MODULES)
_mode: str | None = None


def decide() -> str:
    """``compiled``, or why the interpreter runs the modules: ``interpreted (switch)``,
    ``interpreted (stale build)``, ``interpreted (not built)``."""
    if os.environ.get(SWITCH, "") not in ("", "0"):
        return "interpreted (switch)"
    if any(extension_of(m) is None for m in MODULES):
        return "interpreted (not built)"
    if built_digest() != sources_digest():
        return "interpreted (stale build)"
    return "compiled"


def install() -> str:
    """Decide once (see the module doc) and, unless compiled, put the source finder first."""
    global _mode
    if _mode is not None:
        return _mode
    _mode = decide()
    if _mode != "compiled":
        sys.meta_path.insert(0, _SourceFirst())
        if _mode == "interpreted (stale build)":
            print("ehfdi: the compiled per-sample path is older than its sources: running "
                  "them interpreted (python scripts/build_compiled.py rebuilds it)",
                  file=sys.stderr)
    return _mode


def mode() -> str:
    """What :func:`install` decided (deciding now if it has not run)."""
    return install()
