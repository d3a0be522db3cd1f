"""Learning the normal behaviour of an axis' residuals from healthy logged samples
(docs/normal_behaviour.md): the monitor run open loop over each log's samples with the
commands that were sent, its adaptive reconstructions' block means collected
(service/fdi/normal_behaviour.py) and turned into the learnt table.

Only what the service measured goes in: positions, chamber pressures, its velocity
estimate, the commands, and the supply readings when the log has them.
"""

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from service.commissioning.identify import sample_periods
from service.config import ServiceConfig
from service.fdi.monitor import FaultMonitor
from service.fdi.normal_behaviour import BlockRecord, block_samples, learn_table, new_record
from service.supply import SupplyReadings, SupplySet

#: the samples a log must give (as read by ``ehfdi.cli.identify.read_identification_log``)
COLUMNS = ("t_s", "position_m", "p1_pa", "p2_pa", "velocity_m_per_s", "command")


def learning_config(cfg: ServiceConfig) -> ServiceConfig:
    """The config the blocks are learnt with: the adaptive variant alone, no table (the
    learnt variant runs the adaptive reconstructions; an earlier table plays no part)."""
    fdi = dataclasses.replace(cfg.fdi, variant="adaptive", compare_variants=False,
                              normal_behaviour=None)
    return dataclasses.replace(cfg, fdi=fdi)


def _supply_column(samples: Mapping[str, np.ndarray], n: int) -> np.ndarray:
    s = samples.get("supply_pa")
    return np.full(n, math.nan) if s is None else np.asarray(s, dtype=float)


def record_blocks(cfg: ServiceConfig, samples: Mapping[str, np.ndarray],
                  rec: BlockRecord | None = None) -> BlockRecord:
    """The monitor open loop over one log's samples; its blocks appended to ``rec``. The
    supply readings (``supply_pa``, NaN: none) reach the monitor as the pipeline passes
    them (service/supply.py), so the residuals are those the service computed."""
    cfg = learning_config(cfg)
    rec = rec if rec is not None else new_record()
    mon = FaultMonitor(cfg.fdi, cfg.model, cfg.runtime.period_s)
    mon.attach_blocks(rec, "adaptive", cfg.runtime.period_s)
    readings = SupplyReadings(SupplySet.of(cfg), cfg.runtime.supply_timeout_s)
    mon.set_supply(readings.in_force)
    t, x, p1, p2, v, u = (np.asarray(samples[c], dtype=float) for c in COLUMNS)
    supply = _supply_column(samples, t.size)
    last, u_prev = math.nan, 0.0
    assert mon.layer is not None
    if rec.segment:  # a new log is a new stretch
        mon.layer.blocks.segment = rec.segment[-1] + 1
        rec.current_log = rec.log[-1] + 1
    for k, periods in enumerate(sample_periods(t, cfg.runtime.period_s)):
        tk = float(t[k])
        mon.step(tk, float(x[k]), float(p1[k]), float(p2[k]), float(v[k]), u_prev, periods)
        u_prev = float(u[k])
        sp = float(supply[k])
        if math.isfinite(sp) and sp != last:
            last = sp
            now = readings.reading(tk, sp)
            if now is not None:
                mon.set_supply(now)
        elif readings.read_s is not None and tk - readings.read_s > readings.timeout_s + 1e-9:
            mon.set_supply(readings.timed_out())
    return rec


def unusable(samples: Mapping[str, np.ndarray]) -> str | None:
    """Why a log's samples cannot be learnt from (None: they can)."""
    missing = [c for c in COLUMNS if c not in samples]
    if missing:
        return f"no {missing[0]} samples"
    t = np.asarray(samples["t_s"], dtype=float)
    if t.size < 2 or not np.all(np.diff(t) > 0.0):
        return "fewer than two samples, or times that do not increase"
    if not all(np.all(np.isfinite(np.asarray(samples[c], dtype=float))) for c in COLUMNS):
        return "non-finite samples"
    return None


def learn_normal_behaviour(cfg: ServiceConfig,
                           logs: Sequence[Mapping[str, np.ndarray]]) -> dict[str, Any]:
    """The learnt table (``fdi.normal_behaviour``) from healthy logs' samples (columns
    :data:`COLUMNS`, optionally ``supply_pa``), each a mapping name -> array. Raises
    ValueError when a log cannot be used or no region has ``min_blocks`` blocks."""
    rec = new_record()
    for i, samples in enumerate(logs):
        why = unusable(samples)
        if why is not None:
            raise ValueError(f"log {i + 1}: {why}")
        record_blocks(cfg, samples, rec)
    table = learn_table(rec, cfg.fdi.normal, block_samples(cfg.fdi, cfg.runtime.period_s))
    counts = table["residuals"]["p1"]["regions"]
    if not any(r["blocks"] >= cfg.fdi.normal.min_blocks for r in counts.values()):
        raise ValueError(f"{len(rec.region)} healthy blocks, no region with the "
                         f"{cfg.fdi.normal.min_blocks} blocks it needs: longer logs")
    return table

