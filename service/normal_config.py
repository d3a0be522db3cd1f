"""The learnt normal-behaviour layer's config section (``fdi.normal``) and the format of
its learnt table (``fdi.normal_behaviour``): docs/normal_behaviour.md.

Plain data only (stdlib and dbc.config_io): service/config.py references the section, and
loading a config validates the table with :func:`validate_table`.
"""

import math
from dataclasses import dataclass
from typing import Any

from dbc.config_io import bounded

#: the version of the learnt table written by ``ehfdi learn``; another one is refused
TABLE_VERSION = 2
#: the residuals the layer monitors, in the order of their CUSUMs
RESIDUALS = ("p1", "p2", "velocity")
#: a block's operating point: mean command, load pressure / supply, speed
FEATURES = 3


@dataclass(frozen=True, slots=True)
class NormalBehaviourConfig:
    """How the normal behaviour is learnt and judged (docs/normal_behaviour.md)."""

    #: a block is this many time constants (1 / gain) of the slowest reconstruction long:
    #: the residual forgets its start by exp(-10) within a block, so block means of
    #: white model noise are near independent (their lag-1 correlation ~ 1 / (2 x 10))
    block_time_constants: float = bounded(10.0, ge=1.0)
    #: a region with fewer learnt blocks than this abstains: its mean and spread are too
    #: uncertain (the spread of 30 blocks is within ~ +-26 % at 2 sigma)
    min_blocks: int = bounded(30, ge=2)
    #: the CUSUM's design shift of the whitened block mean [sigmas] (k = half of it)
    shift_sigmas: float = bounded(2.0, gt=0.0)
    #: load-pressure band edges, (A1 P1 - A2 P2) / (A1 Ps): the leakage and compressibility
    #: errors scale with the pressures, so one band per quarter-ish of the supply
    load_edges: tuple[float, ...] = (-0.3, 0.0, 0.3)
    #: speed band edges [m/s]: at rest (the monitor's 5 mm/s), slow, fast: the flow-gain,
    #: friction and underlap errors scale with the speed and the spool opening
    speed_edges_m_per_s: tuple[float, ...] = (0.005, 0.05)
    #: the coverage figure is the share of learnt regions among this many latest blocks
    coverage_blocks: int = bounded(50, ge=1)

    def __post_init__(self) -> None:
        for name, edges in (("load_edges", self.load_edges),
                            ("speed_edges_m_per_s", self.speed_edges_m_per_s)):
            if list(edges) != sorted(set(edges)):
                raise ValueError(f"{name} must be strictly increasing, got {list(edges)}")


def _number(value: Any, where: str, low: float = -math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where} must be a finite number, got {value!r}")
    if value < low:
        raise ValueError(f"{where} must be >= {low}, got {value!r}")
    return float(value)


def _edges(value: Any, where: str) -> list[float]:
    if not isinstance(value, list | tuple):
        raise ValueError(f"{where} must be a list of numbers")
    out = [_number(v, where) for v in value]
    if out != sorted(set(out)):
        raise ValueError(f"{where} must be strictly increasing, got {out}")
    return out


def region_count(load_edges: list[float] | tuple[float, ...],
                 speed_edges: list[float] | tuple[float, ...]) -> int:
    """Regions: spool side (u >= 0, u < 0, crossing the null) x load band x speed band."""
    return 3 * (len(load_edges) + 1) * (len(speed_edges) + 1)


def _check_residual(name: str, entry: Any, regions: int) -> None:
    where = f"normal_behaviour.residuals.{name}"
    if not isinstance(entry, dict):
        raise ValueError(f"{where} must be a mapping")
    _number(entry.get("inflation"), f"{where}.inflation", 1.0)
    table = entry.get("regions")
    if not isinstance(table, dict):
        raise ValueError(f"{where}.regions must be a mapping region -> blocks, mean, sd")
    for key, row in table.items():
        if not isinstance(key, int) or not 0 <= key < regions:
            raise ValueError(f"{where}.regions: region {key!r} is not in 0..{regions - 1}")
        if not isinstance(row, dict) or set(row) != {"blocks", "mean", "sd", "centre", "slope"}:
            raise ValueError(f"{where}.regions.{key} must have blocks, mean, sd, centre, slope")
        for vec in ("centre", "slope"):
            if not isinstance(row[vec], list) or len(row[vec]) != FEATURES:
                raise ValueError(f"{where}.regions.{key}.{vec} must be {FEATURES} numbers")
            for v in row[vec]:
                _number(v, f"{where}.regions.{key}.{vec}")
        if isinstance(row["blocks"], bool) or not isinstance(row["blocks"], int) or row["blocks"] < 0:
            raise ValueError(f"{where}.regions.{key}.blocks must be a count")
        _number(row["mean"], f"{where}.regions.{key}.mean")
        if _number(row["sd"], f"{where}.regions.{key}.sd", 0.0) <= 0.0:
            raise ValueError(f"{where}.regions.{key}.sd must be > 0")


def validate_table(table: Any) -> None:
    """Raise ValueError (naming the entry) unless ``table`` is a learnt table of this
    version: {version, block_samples, load_edges, speed_edges_m_per_s, residuals: {name:
    {inflation, regions: {index: {blocks, mean, sd, centre, slope}}}}}."""
    if not isinstance(table, dict):
        raise ValueError("normal_behaviour must be a mapping (written by ehfdi learn)")
    if table.get("version") != TABLE_VERSION:
        raise ValueError(f"normal_behaviour version {table.get('version')!r}: this service "
                         f"reads version {TABLE_VERSION}")
    unknown = set(table) - {"version", "block_samples", "load_edges", "speed_edges_m_per_s",
                            "residuals"}
    if unknown:
        raise ValueError(f"normal_behaviour: unknown entry {sorted(unknown)[0]}")
    block = table.get("block_samples")
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise ValueError(f"normal_behaviour.block_samples must be a positive integer, got {block!r}")
    regions = region_count(_edges(table.get("load_edges"), "normal_behaviour.load_edges"),
                           _edges(table.get("speed_edges_m_per_s"),
                                  "normal_behaviour.speed_edges_m_per_s"))
    residuals = table.get("residuals")
    if not isinstance(residuals, dict) or set(residuals) != set(RESIDUALS):
        raise ValueError(f"normal_behaviour.residuals must have exactly {list(RESIDUALS)}")
    for name in RESIDUALS:
        _check_residual(name, residuals[name], regions)
