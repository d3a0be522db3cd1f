"""Result files: what a benchmark or evaluation script measured, in ``results/NAME.json``.

Every figure the documentation quotes comes from one of these files; ``scripts/results.py``
renders them into ``docs/results.md`` (and the README's headline table). A file records
where and when it was measured: the commit, the UTC date, the script and the source paths
whose code the figures depend on, and a machine-speed probe, so that a figure measured on a
slow machine can be told from a regression.

The file layout::

    {"result": {"name", "script", "sources", "commit", "dirty", "date", "machine"},
     "figures": [{"key", "label", "value", "unit", "goal", "met", "headline"}, ...],
     "data": {...whatever else the script reports...}}
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

REPOSITORY_ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = REPOSITORY_ROOT / "results"
PROBE_ADDITIONS = 10_000_000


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


def _git(*arguments: str) -> str:
    try:
        completed = subprocess.run(
            ["git", *arguments], cwd=REPOSITORY_ROOT, capture_output=True, text=True, check=True
        )
    except (OSError, subprocess.CalledProcessError):
        return ""
    return completed.stdout.strip()


def current_commit() -> tuple[str, bool]:
    """(HEAD's commit, whether tracked files differ from it); ("", False) outside git."""
    commit = _git("rev-parse", "HEAD")
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no")) if commit else False
    return commit, dirty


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
        "data": dict(data or {}),
    }
    results_dir.mkdir(parents=True, exist_ok=True)
    path = results_dir / f"{name}.json"
    path.write_text(json.dumps(document, indent=1, default=float) + "\n")
    return path


def read_result(path: Path) -> dict[str, Any]:
    """One result file, checked for the envelope every file must have."""
    document = json.loads(path.read_text())
    if not isinstance(document, dict) or not {"result", "figures"} <= document.keys():
        raise ValueError(f"{path}: not a result file (needs 'result' and 'figures')")
    return document
