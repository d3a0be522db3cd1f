"""The standstill tests of commissioning: a deterministic state machine, one sample in, one
valve command out (docs/standstill_tests.md).

Sequence: ``approach`` (slow open-loop move to the end stop, until the rod stalls),
``preload`` (the stop pressed: the holding chamber to supply, the other to tank),
``sweep_release`` and ``sweep_press`` (both chambers swept through their pressure range at a
critical-land opening, ports blocked by the stop: the bulk modulus), ``null_map[i]`` (a
staircase of commands inside the null region, each held until the pressures settle: the
pressure-gain curve), then for each decay position ``reposition[j]``, ``decay_settle[j]``
(held there in closed loop) and ``decay[j]`` (valve at the identified null, rod free:
the leakage signatures); ``done`` (command None) or ``aborted`` (command 0, the hold).

Pure: time comes in with each sample, nothing is read but the samples, the config and the
service's model. The same samples give the same commands and phases, so the analysis
recovers the phases by running it again over a log (:func:`replay_phases`).
"""

import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from service.commissioning.standstill_config import StandstillConfig
from service.config import ModelConfig

DONE = "done"
ABORTED = "aborted"


@dataclass(frozen=True, slots=True)
class NullPoint:
    """One step of the null staircase: its command, the pressures' means over its last
    settle window, whether they had settled, and the index of its last sample."""

    command: float
    p1_pa: float
    p2_pa: float
    settled: bool
    last_sample: int


@dataclass(frozen=True, slots=True)
class StandstillSample:
    """One logged sample and the command the tests sent in reply (None: finished); the
    supply pressure at the valve's P port where the axis has a transducer there (the state
    machine does not use it, the analysis's flows do)."""

    t_s: float
    position_m: float
    p1_pa: float
    p2_pa: float
    command: float | None
    supply_pa: float | None = None


def slope_per_s(t_s: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of ``y`` over ``t_s`` (0 for fewer than two samples)."""
    n = len(t_s)
    if n < 2:
        return 0.0
    tm = sum(t_s) / n
    ym = sum(y) / n
    num = sum((t - tm) * (v - ym) for t, v in zip(t_s, y, strict=True))
    den = sum((t - tm) ** 2 for t in t_s)
    return num / den if den > 0.0 else 0.0


def hydraulic_null(commands: Sequence[float], load_pa: Sequence[float]) -> float | None:
    """The command where P1 - P2 crosses zero on the pressure-gain curve (commands with
    their equilibrium P1 - P2), linearly between the two neighbours around the crossing
    that are nearest zero command; None without a crossing."""
    pts = sorted(zip(commands, load_pa, strict=True))
    best: float | None = None
    for (u0, d0), (u1, d1) in itertools.pairwise(pts):
        if d0 == 0.0:
            cand = u0
        elif d0 * d1 < 0.0:
            cand = u0 + (u1 - u0) * d0 / (d0 - d1)
        else:
            continue
        if best is None or abs(cand) < abs(best):
            best = cand
    if best is None and pts and pts[-1][1] == 0.0:
        best = pts[-1][0]
    return best


class StandstillTests:
    """The sequence as a state machine; :meth:`step` per sample, ``phase`` after it."""

    def __init__(self, config: StandstillConfig, model: ModelConfig) -> None:
        self.config = config
        self.model = model
        self.side = float(config.end_stop_side)
        self.phase = "approach"
        self.abort_reason: str | None = None
        self.stall_position_m: float | None = None
        self.null_command: float = 0.0
        self.null_points: list[NullPoint] = []
        self._count = -1  # index of the current sample
        self._hist: deque[tuple[float, float, float, float]] = deque(
            maxlen=max(config.rate_window_samples, 2 * config.stop.settle_window_samples))
        self._phase_t0: float | None = None
        self._anchor_m: float | None = None  # where the current test started
        self._slow_since: float | None = None
        self._index = 0

    # -- per sample --------------------------------------------------------------------

    def step(self, t_s: float, position_m: float, p1_pa: float, p2_pa: float) -> float | None:
        """The command to send for this sample (None once the tests are done)."""
        self._count += 1
        if self.phase == DONE:
            return None
        if self.phase == ABORTED:
            return 0.0
        reason = self._out_of_range(position_m, p1_pa, p2_pa)
        if reason is not None:
            return self._abort(reason)
        self._hist.append((t_s, position_m, p1_pa, p2_pa))
        if self._phase_t0 is None:
            self._phase_t0 = t_s
            if self._anchor_m is None:
                self._anchor_m = position_m
        return self._dispatch(t_s, position_m, p1_pa, p2_pa)

    def _dispatch(self, t: float, x: float, p1: float, p2: float) -> float | None:
        name = self.phase.split("[")[0]
        if name == "approach":
            return self._approach(t, x)
        guard = self._motion_guard(x)
        if guard is not None:
            return self._abort(guard)
        if name == "preload":
            return self._preload(t, p1, p2)
        if name in ("sweep_release", "sweep_press"):
            return self._sweep(name, t, p1, p2)
        if name == "null_map":
            return self._null_map(t, p1, p2)
        return self._decay_tests(name, t, x)

    # -- guards ------------------------------------------------------------------------

    def _out_of_range(self, x: float, p1: float, p2: float) -> str | None:
        c = self.config
        if not all(math.isfinite(v) for v in (x, p1, p2)):
            return "a reading is not finite"
        if abs(x) > self.model.position_limit_m + c.guards.position_margin_m:
            return f"position {x:.4f} m beyond the stroke"
        for name, p in (("P1", p1), ("P2", p2)):
            if not c.guards.pressure_min_pa <= p <= c.guards.pressure_max_pa:
                return f"{name} {p:.0f} Pa out of range"
        return None

    def _motion_guard(self, x: float) -> str | None:
        name = self.phase.split("[")[0]
        if name == "reposition" or self._anchor_m is None:
            return None
        if abs(x - self._anchor_m) > self.config.guards.max_test_motion_m:
            return f"{self.phase}: the rod moved {abs(x - self._anchor_m):.4f} m"
        return None

    def _abort(self, reason: str) -> float:
        self.phase = ABORTED
        self.abort_reason = reason
        return 0.0

    def _timed_out(self, t: float, limit_s: float) -> bool:
        assert self._phase_t0 is not None
        return t - self._phase_t0 > limit_s

    def _goto(self, phase: str, anchor_m: float | None = None) -> None:
        self.phase = phase
        self._phase_t0 = None
        self._slow_since = None
        if anchor_m is not None:
            self._anchor_m = anchor_m

    # -- rates -------------------------------------------------------------------------

    def _recent(self, n: int) -> list[tuple[float, float, float, float]]:
        return list(self._hist)[-n:]

    def _rate(self, column: int) -> float:
        """Slope over the last rate window (velocity: column 1)."""
        rows = self._recent(self.config.rate_window_samples)
        return slope_per_s([h[0] for h in rows], [h[column] for h in rows])

    def _full(self) -> bool:
        return len(self._hist) >= self.config.rate_window_samples

    def _mean(self, column: int) -> float:
        """Mean over the last settle window."""
        rows = self._recent(self.config.stop.settle_window_samples)
        return sum(h[column] for h in rows) / len(rows)

    def _settled(self) -> bool:
        """Both pressures' means over the last two settle windows differ by less than the
        settle rate times a window's length."""
        n = self.config.stop.settle_window_samples
        if len(self._hist) < 2 * n:
            return False
        rows = list(self._hist)[-2 * n:]
        span_s = rows[-1][0] - rows[n - 1][0]
        for col in (2, 3):
            old = sum(h[col] for h in rows[:n]) / n
            new = sum(h[col] for h in rows[n:]) / n
            if abs(new - old) > self.config.stop.settle_rate_pa_per_s * span_s:
                return False
        return True

    # -- the tests ---------------------------------------------------------------------

    def _approach(self, t: float, x: float) -> float:
        c, m = self.config, self.model
        assert self._anchor_m is not None
        if abs(x - self._anchor_m) > c.approach.approach_max_stroke_m:
            return self._abort("approach: no stop within the stroke limit")
        if self._timed_out(t, c.approach.approach_timeout_s):
            return self._abort("approach: timeout, never stalled")
        v = self._rate(1) if self._full() else 0.0
        if abs(v) > c.approach.approach_max_speed_m_per_s:
            return self._abort(f"approach: speed {abs(v):.3f} m/s above the maximum")
        if self._full() and abs(v) < c.approach.stall_speed_m_per_s:
            self._slow_since = t if self._slow_since is None else self._slow_since
            if t - self._slow_since >= c.approach.stall_time_s:
                self.stall_position_m = x
                self._goto("preload", anchor_m=x)
                return self._press()
        else:
            self._slow_since = None
        area = m.area_head_m2 if self.side > 0 else m.area_rod_m2
        kq = m.flow_gain_m3_per_s_sqrt_pa.nominal
        a = c.approach
        opening = area * a.approach_speed_m_per_s / (kq * math.sqrt(a.approach_pressure_drop_pa))
        assert self._phase_t0 is not None
        ramp = min((t - self._phase_t0) / a.approach_ramp_s, 1.0) if a.approach_ramp_s > 0 else 1.0
        return self.side * min(opening, 1.0) * ramp

    def _press(self) -> float:
        return self.side * self.config.stop.sweep_opening

    def _holding_force_n(self, p1: float, p2: float) -> float:
        m = self.model
        return self.side * (p1 * m.area_head_m2 - p2 * m.area_rod_m2)

    def _at_rails(self, p1: float, p2: float) -> bool:
        m, margin = self.model, self.config.stop.preload_margin_pa
        high, low = (p1, p2) if self.side > 0 else (p2, p1)
        return (high > m.supply_pressure_pa - margin) and (low < m.return_pressure_pa + margin)

    def _preload(self, t: float, p1: float, p2: float) -> float:
        if self._at_rails(p1, p2) or self._timed_out(t, self.config.stop.preload_timeout_s):
            self._goto("sweep_release")
            return -self._press()
        return self._press()

    def _sweep(self, name: str, t: float, p1: float, p2: float) -> float | None:
        c = self.config
        if name == "sweep_release":
            if (self._holding_force_n(p1, p2) <= c.stop.hold_force_n
                    or self._timed_out(t, c.stop.sweep_timeout_s)):
                self._goto("sweep_press")
                return self._press()
            return -self._press()
        if self._at_rails(p1, p2) or self._timed_out(t, c.stop.sweep_timeout_s):
            return self._start_null_step(0)
        return self._press()

    def _start_null_step(self, i: int) -> float | None:
        cmds = self.config.stop.null_map_commands
        if i >= len(cmds):
            return self._finish_null_map()
        self._goto(f"null_map[{i}]")
        self._index = i
        self._hist.clear()
        return self.side * cmds[i]

    def _null_map(self, t: float, p1: float, p2: float) -> float | None:
        c = self.config
        u = self.side * c.stop.null_map_commands[self._index]
        if self._holding_force_n(p1, p2) < c.stop.hold_force_n:
            # the next steps would only lower the holding force further: the staircase ends
            return self._finish_null_map()
        assert self._phase_t0 is not None
        held = t - self._phase_t0
        settled = self._settled()
        if (held >= c.stop.null_step_min_s and settled) or held >= c.stop.null_step_timeout_s:
            self.null_points.append(NullPoint(u, self._mean(2), self._mean(3), settled,
                                              self._count))
            return self._start_null_step(self._index + 1)
        return u

    def _finish_null_map(self) -> float | None:
        pts = self.null_points
        null = hydraulic_null([q.command for q in pts], [q.p1_pa - q.p2_pa for q in pts])
        self.null_command = 0.0 if null is None else null
        return self._start_reposition(0)

    def _start_reposition(self, j: int) -> float | None:
        if j >= len(self.config.decay.decay_positions_m):
            self._goto(DONE)
            return None
        self._index = j
        self._goto(f"reposition[{j}]")
        return 0.0

    def _position_loop(self, x: float) -> float:
        c = self.config
        e = c.decay.decay_positions_m[self._index] - x
        u = self.null_command + c.decay.reposition_gain_per_m * e
        return min(max(u, -c.decay.reposition_max_opening), c.decay.reposition_max_opening)

    def _decay_tests(self, name: str, t: float, x: float) -> float | None:
        c, j = self.config, self._index
        if name == "reposition":
            target = c.decay.decay_positions_m[j]
            if abs(target) > self.model.position_limit_m - c.guards.position_margin_m:
                return self._abort(f"decay position {target} m outside the stroke")
            if self._timed_out(t, c.decay.reposition_timeout_s):
                return self._abort(f"{self.phase}: timeout")
            if (self._full() and abs(x - target) < c.decay.reposition_tolerance_m
                    and abs(self._rate(1)) < c.approach.stall_speed_m_per_s):
                self._goto(f"decay_settle[{j}]", anchor_m=x)
            return self._position_loop(x)
        if name == "decay_settle":
            if self._timed_out(t, c.decay.decay_settle_s):
                self._goto(f"decay[{j}]", anchor_m=x)
                return self.null_command
            return self._position_loop(x)
        if self._timed_out(t, c.decay.decay_time_s):
            return self._start_reposition(j + 1)
        return self.null_command


def replay_phases(config: StandstillConfig, model: ModelConfig,
                  samples: Sequence[StandstillSample]) -> list[str]:
    """The phase of each logged sample, by running the tests again over the readings.
    Raises ValueError at the first sample whose recomputed command differs from the logged
    one (the log is not of this sequence, config and model)."""
    return replay(config, model, samples)[0]


def replay(config: StandstillConfig, model: ModelConfig, samples: Sequence[StandstillSample]
           ) -> tuple[list[str], StandstillTests]:
    """:func:`replay_phases` and the tests as they ended (their null points, null command,
    stall position, abort reason); the phases end with the sample the tests finished at
    (the samples after it, the return home and the controller's, are not replayed)."""
    tests = StandstillTests(config, model)
    phases: list[str] = []
    for k, s in enumerate(samples):
        if tests.phase == DONE:
            break  # what follows the tests in the log is not theirs
        u = tests.step(s.t_s, s.position_m, s.p1_pa, s.p2_pa)
        if u is None and tests.phase == DONE:
            phases.append(DONE)
            break
        if u != s.command and not (u is not None and s.command is not None
                                   and abs(u - s.command) <= 1e-12):
            raise ValueError(f"sample {k} (t = {s.t_s:.4f} s): the log sent {s.command}, "
                             f"the tests compute {u}")
        phases.append(tests.phase)
    return phases, tests
