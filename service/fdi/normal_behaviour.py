"""The learnt normal behaviour of the residuals and detection at a designed false-alarm
rate (docs/normal_behaviour.md).

The ARSR residuals of a real axis carry repeatable behaviour the model lacks (null and
underlap flows, air, leakage paths), which the worst-case thresholds must cover. Here,
per residual (P1, P2, velocity) and per operating region (spool-command sign x load-pressure
band x speed band), the healthy mean and spread of the residual's block means are learnt
(:func:`learn_table`) and, on line, the block mean's departure from its region's mean is
whitened, z = (block mean - mean) / (sd x inflation), and fed to one two-sided CUSUM per
residual (service/fdi/cusum.py) whose threshold follows from the configured mean time
between false alarms and the number of residuals monitored together
(:class:`NormalBehaviourDetector`). A region with fewer than ``min_blocks`` learnt blocks
abstains; the share of recent blocks in learnt regions is the coverage.

The blocks (:class:`BlockMeans`) are the same on line and when learning: fed by the
monitor (service/fdi/monitor.py) with the adaptive reconstructions' residuals, dropped
while the decisions are quiet and for one block after the reconstructions restart.
"""

import bisect
import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from service.config import FdiConfig, ModelConfig
from service.fdi.cusum import Cusum
from service.normal_config import RESIDUALS, TABLE_VERSION, NormalBehaviourConfig, region_count

log = logging.getLogger(__name__)

#: a block's operating point: (mean command, mean load pressure / supply, mean |v| [m/s])
Features = tuple[float, float, float]
Means = tuple[float, float, float]


def block_samples(fdi: FdiConfig, period_s: float) -> int:
    """Block length [samples]: ``block_time_constants`` time constants 1 / (k T) of the
    slowest reconstruction (the residual r+ = (1 - k T) r + T e forgets its start by
    exp(-10) over ten of them)."""
    r = fdi.residuals
    slowest = min(r.arsr_gain_per_s, r.velocity_arsr_gain_per_s) * period_s
    return max(1, math.ceil(fdi.normal.block_time_constants / slowest))


class Regions:
    """The operating regions: spool side x load-pressure band x speed band, by the block's
    command range (u >= 0 throughout, u < 0 throughout, or crossing the null), mean load
    pressure (A1 P1 - A2 P2) / (A1 Ps) and mean |v|."""

    #: the spool sides: the supply edge of chamber 1 open throughout, that of chamber 2,
    #: or the null crossed within the block (both edge pairs and the null region mixed)
    SIDES = ("u+", "u-", "u0")

    def __init__(self, load_edges: Sequence[float], speed_edges: Sequence[float],
                 supply_pa: float, area_head_m2: float) -> None:
        self.load_edges = list(load_edges)
        self.speed_edges = list(speed_edges)
        self.count = region_count(self.load_edges, self.speed_edges)
        self._load_scale = 1.0 / (area_head_m2 * supply_pa)
        self._loads = len(self.load_edges) + 1
        self._speeds = len(self.speed_edges) + 1

    def features(self, command: float, force_n: float, speed_m_per_s: float) -> Features:
        """A block's operating point: (command, load pressure / supply, speed [m/s])."""
        return command, force_n * self._load_scale, speed_m_per_s

    @staticmethod
    def side(lowest_command: float, highest_command: float) -> int:
        """The spool side of a block from its command range (an index of :data:`SIDES`)."""
        if lowest_command >= 0.0:
            return 0
        return 1 if highest_command < 0.0 else 2

    def index(self, f: Features, side: int) -> int:
        """The region of a block's operating point (:meth:`features`) and spool side
        (:meth:`side`)."""
        load = bisect.bisect_right(self.load_edges, f[1])
        speed = bisect.bisect_right(self.speed_edges, f[2])
        return (side * self._loads + load) * self._speeds + speed

    def name(self, index: int) -> str:
        """``u+ load 2/4 speed 1/3``: the region's side and bands (0-based)."""
        side, rest = divmod(index, self._loads * self._speeds)
        load, speed = divmod(rest, self._speeds)
        return f"{self.SIDES[side]} load {load}/{self._loads} speed {speed}/{self._speeds}"


class BlockConsumer(Protocol):
    def on_block(self, t_s: float, region: int, means: Means, features: Features,
                 segment: int) -> None: ...

    def restart(self) -> None: ...


class BlockMeans:
    """Block means of the three residuals and the block's region. A restart (the
    reconstructions restarted, or the decisions are quiet) drops the block in progress,
    skips one block's samples while the residuals settle and opens a new segment."""

    def __init__(self, samples: int, regions: Regions, area_head_m2: float,
                 area_rod_m2: float, consumer: BlockConsumer) -> None:
        self.samples = samples
        self.regions = regions
        self.consumer = consumer
        self._a1, self._a2 = area_head_m2, area_rod_m2
        self.segment = 0
        self._skip = samples
        self._n = 0
        self._sums = [0.0] * 6  # u, force, |v|, r1, r2, rv
        self._u_range = [0.0, 0.0]

    def restart(self) -> None:
        if self._n or self._skip < self.samples:
            self.segment += 1
            self.consumer.restart()
        self._n = 0
        self._skip = self.samples

    def add(self, t_s: float, u: float, p1: float, p2: float, v: float, r1: float,
            r2: float, rv: float) -> None:
        if self._skip:
            self._skip -= 1
            return
        s = self._sums
        if self._n == 0:
            s[:] = (u, self._a1 * p1 - self._a2 * p2, abs(v), r1, r2, rv)
            self._u_range[:] = (u, u)
        else:
            if u < self._u_range[0]:
                self._u_range[0] = u
            elif u > self._u_range[1]:
                self._u_range[1] = u
            s[0] += u
            s[1] += self._a1 * p1 - self._a2 * p2
            s[2] += abs(v)
            s[3] += r1
            s[4] += r2
            s[5] += rv
        self._n += 1
        if self._n == self.samples:
            self._n = 0
            n = float(self.samples)
            f = self.regions.features(s[0] / n, s[1] / n, s[2] / n)
            side = Regions.side(self._u_range[0], self._u_range[1])
            self.consumer.on_block(t_s, self.regions.index(f, side), (s[3] / n, s[4] / n, s[5] / n),
                                   f, self.segment)


@dataclass(slots=True)
class BlockRecord:
    """What learning keeps of each block."""

    t_s: list[float]
    region: list[int]
    means: list[Means]
    features: list[Features]
    segment: list[int]
    log: list[int]
    """The log each block came from (cross-validation of the spread: :func:`learn_table`)."""
    current_log: int = 0

    def on_block(self, t_s: float, region: int, means: Means, features: Features,
                 segment: int) -> None:
        self.t_s.append(t_s)
        self.region.append(region)
        self.means.append(means)
        self.features.append(features)
        self.segment.append(segment)
        self.log.append(self.current_log)

    def restart(self) -> None:
        """Nothing to forget: the segments keep the blocks of one stretch apart."""


def new_record() -> BlockRecord:
    return BlockRecord([], [], [], [], [], [])


#: the lags [blocks] of the long-run variance: a CUSUM excursion to the default design's
#: threshold (h ~ 8 at k = 1) spans about h / k ~ 10 blocks
LONG_RUN_LAGS = 10


def _inflation(z: np.ndarray, segment: np.ndarray, ok: np.ndarray) -> tuple[float, float]:
    """(lag-1 correlation, spread factor) of the whitened departures ``z``: the factor is
    the square root of their long-run variance over :data:`LONG_RUN_LAGS` lags (their
    variance times 1 + 2 sum of Bartlett-weighted autocorrelations, pairs of blocks of one
    segment), what a CUSUM's sum over an excursion sees. ``z`` are the departures of
    blocks from a fit not made on their log (:func:`learn_table`), so the variance carries
    the error of the fit on runs it did not see. Clipped to [1, 3]: not below 1, since a
    negative correlation (a periodic pattern that cancels over a cycle) helps only
    excursions longer than the cycle, and a short one sees the blocks' own spread; not above
    3, an estimate from a few hundred blocks."""
    var = float(np.mean(z[ok] ** 2)) if ok.any() else 0.0
    if ok.sum() < 10 * LONG_RUN_LAGS or var <= 0.0:
        return 0.0, 1.0
    rho = []
    for lag in range(1, LONG_RUN_LAGS + 1):
        pair = ok[:-lag] & ok[lag:] & (segment[:-lag] == segment[lag:])
        rho.append(float(np.mean(z[:-lag][pair] * z[lag:][pair])) / var if pair.any() else 0.0)
    lrv = var * (1.0 + 2.0 * sum((1.0 - lag / (LONG_RUN_LAGS + 1)) * r
                                for lag, r in enumerate(rho, 1)))
    return rho[0], min(max(math.sqrt(max(lrv, 0.0)), 1.0), 3.0)


def _fit(x: np.ndarray, f: np.ndarray) -> dict[str, Any]:
    """One region's normal behaviour of one residual: its block means ``x`` as mean +
    slope . (operating point - centre) (least squares on the blocks' operating points
    ``f``), and the spread of what that leaves, widened by sqrt(1 + p / n) for the blocks it
    was not fitted on (the mean leverage of p fitted terms)."""
    n, p = x.size, f.shape[1] + 1
    centre = f.mean(axis=0)
    if n <= 2 * p:  # too few blocks for a slope: the mean alone (such a region abstains)
        slope, e, dof = np.zeros(f.shape[1]), x - x.mean(), max(n - 1, 1)
    else:
        a = np.column_stack([np.ones(n), f - centre])
        coef, *_ = np.linalg.lstsq(a, x, rcond=1e-9)
        slope, e, dof = coef[1:], x - a @ coef, n - p
    sd = math.sqrt(float(e @ e) / dof * (1.0 + p / n))
    sd = max(sd, 1e-12 * (abs(float(x.mean())) + 1e-12))
    return {"blocks": int(n), "mean": float(x.mean()), "sd": sd,
            "centre": [float(c) for c in centre], "slope": [float(c) for c in slope]}


def _expected(row: dict[str, Any], f: Sequence[float]) -> float:
    """A region's normal block mean at the operating point ``f``."""
    return float(row["mean"] + sum(k * (fi - c) for k, fi, c in zip(row["slope"], f,
                                                                    row["centre"], strict=True)))


def _departure(row: dict[str, Any], x: float, f: Sequence[float]) -> float:
    """A block mean's departure from the region's normal behaviour [sd]."""
    return float((x - _expected(row, f)) / row["sd"])


def _held_out(z: np.ndarray, ok: np.ndarray, sel: np.ndarray, logs: np.ndarray,
              x: np.ndarray, feats: np.ndarray, row: dict[str, Any]) -> None:
    """The departures of a region's blocks ``sel`` in units of the region's spread
    (``row``, fitted on all its blocks), each block's expected mean from a fit on the other
    logs' blocks of the region (leave one log out): the spread the detector meets on runs
    the table was not learnt from, not the smaller one the fit leaves on its own blocks.
    With one log, or a region the other logs hardly visit (fewer than 2 blocks), the
    departures from the fit on all blocks."""
    for log in np.unique(logs[sel]):
        mine, others = sel[logs[sel] == log], sel[logs[sel] != log]
        fit = _fit(x[others], feats[others]) if others.size >= 2 else row
        z[mine] = [(x[j] - _expected(fit, feats[j])) / row["sd"] for j in mine]
        ok[mine] = True


def learn_table(rec: BlockRecord, cfg: NormalBehaviourConfig, block: int) -> dict[str, Any]:
    """The learnt table from healthy blocks: per residual and region the count, the
    normal block mean (mean and slope on the operating point, :func:`_fit`) and the
    spread about it; per residual the inflation of the spread for the correlation left
    between consecutive blocks (learnt on the regions with at least ``min_blocks``)."""
    region = np.asarray(rec.region, dtype=int)
    means = np.asarray(rec.means, dtype=float).reshape(-1, len(RESIDUALS))
    feats = np.asarray(rec.features, dtype=float).reshape(-1, 3)
    segment = np.asarray(rec.segment, dtype=int)
    logs = np.asarray(rec.log, dtype=int)
    residuals: dict[str, Any] = {}
    for i, name in enumerate(RESIDUALS):
        rows: dict[int, dict[str, Any]] = {}
        z = np.zeros(region.size)
        ok = np.zeros(region.size, dtype=bool)
        for r in np.unique(region):
            sel = np.flatnonzero(region == r)
            if sel.size < 2:
                continue
            row = rows[int(r)] = _fit(means[sel, i], feats[sel])
            if sel.size >= cfg.min_blocks:
                _held_out(z, ok, sel, logs, means[:, i], feats, row)
        rho, infl = _inflation(z, segment, ok)
        residuals[name] = {"inflation": infl, "lag1_correlation": rho, "regions": rows}
    return {"version": TABLE_VERSION, "block_samples": block,
            "load_edges": list(cfg.load_edges),
            "speed_edges_m_per_s": list(cfg.speed_edges_m_per_s), "residuals": residuals}


def cusum_for(fdi: FdiConfig, block: int, period_s: float) -> Cusum:
    """One residual's CUSUM: the residuals monitored together raise false alarms at the
    sum of their rates, so each is designed for len(RESIDUALS) x the wanted mean time
    between false alarms, in blocks (both sides together: service/fdi/cusum.py)."""
    blocks = len(RESIDUALS) * fdi.mean_time_between_false_alarms_s / (block * period_s)
    return Cusum.designed(fdi.normal.shift_sigmas, blocks)


class NormalBehaviourDetector:
    """Per block: the whitened departures of the three residuals from their region's
    learnt mean into one CUSUM each; a region with fewer than ``min_blocks`` learnt blocks
    abstains (no update). :attr:`alarm` is set by a block whose CUSUM alarmed (the monitor
    reads and clears it); :attr:`coverage` is the share of the latest ``coverage_blocks``
    blocks in learnt regions."""

    def __init__(self, fdi: FdiConfig, model: ModelConfig, period_s: float) -> None:
        table = fdi.normal_behaviour
        if table is None:
            raise ValueError("the learnt variant needs fdi.normal_behaviour (ehfdi learn)")
        cfg = fdi.normal
        self.block = int(table["block_samples"])
        self.regions = Regions(table["load_edges"], table["speed_edges_m_per_s"],
                               model.supply_pressure_pa, model.area_head_m2)
        n = self.regions.count
        #: per region, per residual: the learnt row with its sd times the inflation
        self.rows: list[list[dict[str, Any]] | None] = [None] * n
        self.learnt = [False] * n
        for r in range(n):
            rows = [table["residuals"][name]["regions"].get(r) for name in RESIDUALS]
            if all(row is not None and row["blocks"] >= cfg.min_blocks for row in rows):
                self.learnt[r] = True
                self.rows[r] = [{**row, "sd": row["sd"] * table["residuals"][name]["inflation"]}
                                for name, row in zip(RESIDUALS, rows, strict=True) if row]
        self.cusums = [cusum_for(fdi, self.block, period_s) for _ in RESIDUALS]
        self._recent: deque[bool] = deque(maxlen=cfg.coverage_blocks)
        self._covered = 0
        self.alarm = False
        #: (time, residual, side +1/-1) of every CUSUM alarm
        self.alarms: list[tuple[float, str, int]] = []
        self.judged_blocks = 0
        self.abstained_blocks = 0
        self._low_coverage = False

    @property
    def coverage(self) -> float:
        """Share of the latest blocks in learnt regions (1 before the first block)."""
        return self._covered / len(self._recent) if self._recent else 1.0

    def _count(self, covered: bool) -> None:
        recent = self._recent
        if len(recent) == recent.maxlen and recent[0]:
            self._covered -= 1
        recent.append(covered)
        self._covered += covered
        low = len(recent) == recent.maxlen and self.coverage < 0.5
        if low != self._low_coverage:
            self._low_coverage = low
            log.info("learnt normal behaviour: coverage %.0f %% of the latest %d blocks%s",
                     100.0 * self.coverage, len(recent),
                     " (abstaining: the axis runs outside the regions learnt)" if low else "")

    def departures(self, region: int, means: Means, features: Features) -> list[float] | None:
        """The whitened departures z of a block (None: its region abstains)."""
        rows = self.rows[region]
        if rows is None:
            return None
        return [_departure(row, x, features) for row, x in zip(rows, means, strict=True)]

    def on_block(self, t_s: float, region: int, means: Means, features: Features,
                 segment: int) -> None:
        del segment
        z = self.departures(region, means, features)
        self._count(z is not None)
        if z is None:
            self.abstained_blocks += 1
            return
        self.judged_blocks += 1
        for i, c in enumerate(self.cusums):
            side = c.update(z[i])
            if side:
                self.alarm = True
                self.alarms.append((t_s, RESIDUALS[i], side))

    def restart(self) -> None:
        """The CUSUMs from zero (after the reconstructions restarted, a quiet period)."""
        for c in self.cusums:
            c.reset()


def blocks_for(fdi: FdiConfig, model: ModelConfig, period_s: float,
               consumer: BlockConsumer) -> BlockMeans:
    """The blocks a consumer takes: the learnt table's length and bands when the config
    has one (the detector judges blocks as they were learnt), else the config's."""
    table = fdi.normal_behaviour
    if table is not None:
        block, load, speed = (int(table["block_samples"]), table["load_edges"],
                              table["speed_edges_m_per_s"])
    else:
        block = block_samples(fdi, period_s)
        load, speed = list(fdi.normal.load_edges), list(fdi.normal.speed_edges_m_per_s)
    regions = Regions(load, speed, model.supply_pressure_pa, model.area_head_m2)
    return BlockMeans(block, regions, model.area_head_m2, model.area_rod_m2, consumer)


@dataclass(frozen=True, slots=True)
class BlockFeed:
    """What the monitor feeds: the blocks, the row of the variant whose residuals they
    take, and the learnt variant's detector among their consumers (None: learning)."""

    blocks: BlockMeans
    row: int
    detector: "NormalBehaviourDetector | None"
