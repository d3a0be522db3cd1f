"""Result files: what a benchmark or evaluation script measured, in ``results/NAME.json``.

Every figure the documentation quotes comes from one of these files; ``scripts/results.py``
renders them into ``docs/results.md`` (and the README's headline table). A file records
where and when it was measured: the commit, the UTC date, the script and the source paths
whose code the figures depend on, and a machine-speed probe, so that a figure measured on a
slow machine can be told from a regression.

The file layout::

    {"result": {"name", "script", "sources", "commit", "dirty", "date", "machine"},
     "figures": [{"key", "label", "value", "unit", "goal", "met", "headline"}, ...],
     "data": {"mode": ..., ...whatever else the script reports...}}

``machine`` is null for a file measured before the probe existed; its ``machine_note``
then says so. ``data["mode"]`` is what :func:`dbc.compiled.mode` decided for the process
that measured (``compiled`` or ``interpreted``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

REPOSITORY_ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = REPOSITORY_ROOT / "results"
PROBE_ADDITIONS = 10_000_000
ENVELOPE_FIELDS = frozenset({"name", "script", "sources", "commit", "dirty", "date", "machine"})
FIGURE_FIELDS = frozenset({"key", "label", "value", "unit", "goal", "met", "headline"})


@dataclass(frozen=True)
class Figure:
    """One measured figure: ``key`` is stable across runs, ``label`` is what a reader sees."""

    key: str
    label: str
    value: float | int | str | bool | None
    unit: str = ""
    goal: str | None = None
    met: bool | None = None
    headline: bool = False


def machine_probe() -> dict[str, Any]:
    """Time of a 10-million-addition interpreted loop, CPU count and Python version.

    The loop time scales with the single-core speed the per-sample path sees, so two
    figures measured on machines with different probes are compared through it.
    """
    started_s = time.perf_counter()
    total = 0
    for index in range(PROBE_ADDITIONS):
        total += index
    loop_s = time.perf_counter() - started_s
    return {
        "probe_10M_additions_s": round(loop_s, 4),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def compiled_mode() -> str:
    """Whether this process runs the compiled per-sample path (``dbc.compiled.mode()``)."""
    try:
        from dbc import compiled
    except ImportError:
        return "unknown"
    return str(compiled.mode())


def _git(*arguments: str) -> str:
    try:
        completed = subprocess.run(
            ["git", *arguments], cwd=REPOSITORY_ROOT, capture_output=True, text=True, check=True
        )
    except (OSError, subprocess.CalledProcessError):
        return ""
    return completed.stdout.strip()


def current_commit() -> tuple[str, bool]:
    """(HEAD's commit, whether tracked files differ from it); ("", False) outside git.

    The result files and the page rendered from them do not count: a benchmark run after
    another one has rewritten its file still measures the committed code."""
    commit = _git("rev-parse", "HEAD")
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no", "--", ".",
                      ":(exclude)results", ":(exclude)docs/results.md")) if commit else False
    return commit, dirty


def add_result_options(parser: argparse.ArgumentParser, name: str) -> None:
    """``--result NAME`` (default ``name``: the file ``results/NAME.json``) and
    ``--no-result`` (print only, e.g. when another script runs this one for its figures)."""
    parser.add_argument("--result", default=name, metavar="NAME",
                        help=f"write the figures to results/NAME.json (default {name})")
    parser.add_argument("--no-result", action="store_true",
                        help="do not write a result file")


def result_name(args: argparse.Namespace) -> str | None:
    """The result file's name the options of :func:`add_result_options` chose (None: none)."""
    if args.no_result:
        return None
    return str(args.result)


def write_result(
    name: str,
    figures: Sequence[Figure],
    *,
    script: str,
    sources: Sequence[str],
    data: Mapping[str, Any] | None = None,
    results_dir: Path = RESULTS_DIR,
) -> Path:
    """Write ``results_dir/NAME.json`` and return its path.

    ``script`` and ``sources`` are paths relative to the repository root (files or
    directories); the staleness check counts the commits that touched them since
    ``commit``.
    """
    commit, dirty = current_commit()
    payload = dict(data or {})
    payload.setdefault("mode", compiled_mode())
    document = {
        "result": {
            "name": name,
            "script": script,
            "sources": list(sources),
            "commit": commit,
            "dirty": dirty,
            "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "machine": machine_probe(),
        },
        "figures": [asdict(figure) for figure in figures],
        "data": payload,
    }
    results_dir.mkdir(parents=True, exist_ok=True)
    path = results_dir / f"{name}.json"
    path.write_text(json.dumps(document, indent=1, default=_json_default) + "\n")
    print(f"result written to {path}", file=sys.stderr)
    return path


def adopt_result(
    name: str,
    figures: Sequence[Figure],
    *,
    script: str,
    sources: Sequence[str],
    data: Mapping[str, Any],
    commit: str,
    date: str,
    results_dir: Path = RESULTS_DIR,
) -> Path:
    """Write a figure file measured before the result files existed: ``commit`` and
    ``date`` are those it was produced at (the commit that added it), no machine probe."""
    document = {
        "result": {
            "name": name, "script": script, "sources": list(sources), "commit": commit,
            "dirty": False, "date": date, "machine": None,
            "machine_note": "not taken: measured before the result files had a probe",
        },
        "figures": [asdict(figure) for figure in figures],
        "data": dict(data),
    }
    path = results_dir / f"{name}.json"
    path.write_text(json.dumps(document, indent=1, default=_json_default) + "\n")
    return path


def _json_default(value: object) -> object:
    """numpy scalars and the like as plain numbers, anything else as its text."""
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return str(value)


def read_result(path: Path) -> dict[str, Any]:
    """One result file, checked for the envelope every file must have."""
    document = json.loads(path.read_text())
    if not isinstance(document, dict) or not {"result", "figures"} <= document.keys():
        raise ValueError(f"{path}: not a result file (needs 'result' and 'figures')")
    missing = ENVELOPE_FIELDS - document["result"].keys()
    if missing:
        raise ValueError(f"{path}: the envelope lacks {', '.join(sorted(missing))}")
    for index, figure in enumerate(document["figures"]):
        absent = FIGURE_FIELDS - figure.keys()
        if absent:
            raise ValueError(f"{path}: figure {index} lacks {', '.join(sorted(absent))}")
    return document


def result_files(results_dir: Path = RESULTS_DIR) -> list[Path]:
    """Every result file, by name."""
    return sorted(results_dir.glob("*.json"))
