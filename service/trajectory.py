"""Reference trajectories with analytic derivatives (pure).

``sample(t)`` returns position, velocity, acceleration and jerk [m, m/s, m/s^2, m/s^3]:
the ARC needs x_d and its first three derivatives (docs/controller.md).

- ``sine``: x_d = A s(t) sin(2 pi f t) with the taper s(t) = 35 r^4 - 84 r^5 + 70 r^6 - 20 r^7,
  r = min(t / taper_s, 1): amplitude fades in over ``taper_s`` with continuous velocity,
  acceleration and jerk (docs/reference_plant.md: 50 mm, 0.5 Hz, 1 s taper).
- ``point_to_point``: rest-to-rest moves (the same 7th-order polynomial: a
  quintic-like profile whose jerk is continuous too) start -> end -> start ..., each lasting
  ``move_s`` and followed by ``dwell_s`` at rest.
- ``multisine``: the sum of sines ``multisine_amplitudes_m[i] sin(2 pi multisine_frequencies_hz[i] t)``
  under the same taper (no single period for a detector to lean on).
- ``commissioning``: the identification run of a new axis (docs/commissioning.md), from
  rest to rest within +-``amplitude_m``: a dwell (sensor noise at rest), a multi-sine sweep
  of ``sweep_s`` tapered in and out (mass, bulk modulus, flow gain, leakages), slow moves
  over half the excursion in ``slow_move_s`` each (friction at low speed), fast moves over
  the whole excursion (viscous friction, the valve's large openings), each followed by a
  dwell, with every velocity below ``max_velocity_m_per_s``.
"""

import bisect
import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

from numba import njit  # explicit signatures: compiled (or loaded from cache) at import

from dbc.config_io import bounded


@dataclass(frozen=True, slots=True)
class TrajectoryConfig:
    kind: Literal["sine", "point_to_point", "multisine", "commissioning"] = "sine"
    amplitude_m: float = bounded(0.05, ge=0.0, le=0.1)
    frequency_hz: float = bounded(0.5, gt=0.0, le=50.0)
    taper_s: float = bounded(1.0, ge=0.0)
    start_m: float = bounded(0.0, ge=-0.1, le=0.1)
    end_m: float = bounded(0.05, ge=-0.1, le=0.1)
    move_s: float = bounded(1.0, gt=0.0)
    dwell_s: float = bounded(1.0, ge=0.0)
    multisine_amplitudes_m: tuple[float, ...] = ()
    multisine_frequencies_hz: tuple[float, ...] = ()
    #: commissioning: the sweep's length, one slow move's, the velocity bound of every part
    sweep_s: float = bounded(20.0, gt=0.0, le=600.0)
    slow_move_s: float = bounded(5.0, gt=0.0, le=600.0)
    max_velocity_m_per_s: float = bounded(0.15, gt=0.0, le=2.0)
    #: commissioning: the standstill tests after the trajectory (docs/commissioning.md), the
    #: controller handing over to them once the trajectory is at rest
    standstill_tests: bool = False

    def __post_init__(self) -> None:
        if self.standstill_tests and self.kind != "commissioning":
            raise ValueError("standstill_tests belong to the commissioning kind")
        if len(self.multisine_amplitudes_m) != len(self.multisine_frequencies_hz):
            raise ValueError("multisine_amplitudes_m and multisine_frequencies_hz need the same length")
        if self.kind == "multisine" and not self.multisine_amplitudes_m:
            raise ValueError("a multisine needs at least one component")
        if any(f <= 0.0 for f in self.multisine_frequencies_hz):
            raise ValueError("multisine_frequencies_hz must be positive")
        if sum(abs(a) for a in self.multisine_amplitudes_m) > 0.1:
            raise ValueError("the multisine's amplitudes add up to more than the 0.1 m half stroke")


class TrajectoryPoint(NamedTuple):
    position_m: float
    velocity_m_per_s: float
    acceleration_m_per_s2: float
    jerk_m_per_s3: float


@njit("UniTuple(f8, 4)(f8)", cache=True)
def _septic(r: float) -> tuple[float, float, float, float]:
    """s(r) = 35 r^4 - 84 r^5 + 70 r^6 - 20 r^7 and its first three derivatives, r in [0, 1].

    Rest to rest with zero velocity, acceleration and jerk at both ends, so the ARC's
    alpha2 derivative (which contains the jerk of x1d) stays continuous.
    """
    q = 1.0 - r
    r2 = r * r
    return (
        r2 * r2 * (35.0 - 84.0 * r + 70.0 * r2 - 20.0 * r2 * r),
        140.0 * r2 * r * q**3,
        420.0 * r2 * q * q * (1.0 - 2.0 * r),
        840.0 * r * q * (1.0 - 5.0 * r + 5.0 * r2),
    )


@njit("UniTuple(f8, 4)(f8, f8, f8, f8)", cache=True)
def _sine(t: float, amplitude: float, frequency: float,
          taper: float) -> tuple[float, float, float, float]:
    w = 2.0 * math.pi * frequency
    sn, cs = math.sin(w * t), math.cos(w * t)
    g0, g1 = amplitude * sn, amplitude * w * cs
    g2, g3 = -amplitude * w * w * sn, -amplitude * w**3 * cs
    if taper <= 0.0 or t >= taper:
        return (g0, g1, g2, g3)
    if t <= 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    s0, s1, s2, s3 = _septic(t / taper)
    k = 1.0 / taper
    s1, s2, s3 = s1 * k, s2 * k * k, s3 * k**3
    # Leibniz rule for the derivatives of s(t) g(t)
    return (s0 * g0, s1 * g0 + s0 * g1, s2 * g0 + 2.0 * s1 * g1 + s0 * g2,
            s3 * g0 + 3.0 * s2 * g1 + 3.0 * s1 * g2 + s0 * g3)


@njit("UniTuple(f8, 4)(f8, f8, f8, f8, f8)", cache=True)
def _p2p(t: float, start: float, end: float, move: float,
         dwell: float) -> tuple[float, float, float, float]:
    if t <= 0.0:
        return (start, 0.0, 0.0, 0.0)
    cycle = move + dwell
    n = int(t // cycle)
    tau = t - n * cycle
    a, b = (start, end) if n % 2 == 0 else (end, start)
    if tau >= move:
        return (b, 0.0, 0.0, 0.0)
    s0, s1, s2, s3 = _septic(tau / move)
    d = b - a
    k = 1.0 / move
    return (a + d * s0, d * s1 * k, d * s2 * k * k, d * s3 * k**3)


#: the septic move's peak velocity over (distance / duration): s'(1/2) = 140/2^7 x 2 = 2.1875
SEPTIC_PEAK_VELOCITY = 2.1875
#: commissioning sweep: components log-spaced over this band [Hz] unless the config names
#: them. 0.2 Hz: slow enough for the leakage flows (a few mm/s) to show against the
#: valve's; 5 Hz: a tenth of the hydraulic resonance of the reference axis (docs/
#: reference_plant.md), where the flow equations still hold without the spool's dynamics
SWEEP_BAND_HZ = (0.2, 5.0)
SWEEP_COMPONENTS = 8
#: each component's share of the velocity bound grows as f^this: 0 would give every
#: component the same velocity (the low ones the largest strokes), 1 the same
#: acceleration. 1/2: the top component's acceleration is 5x the 0.2 Hz one's, so the
#: inertia force (m a) stands above the friction model's error and the load disturbances
#: that hide it at equal velocities (docs/commissioning.md, "Why the sweep is weighted")
SWEEP_VELOCITY_EXPONENT = 0.5


def _sweep_components(c: TrajectoryConfig) -> tuple[tuple[float, float], ...]:
    """(amplitude, frequency) of the sweep: component f's share of the velocity bound
    ~ f^SWEEP_VELOCITY_EXPONENT, all scaled down together if their amplitudes add up to
    more than the excursion."""
    freqs = c.multisine_frequencies_hz or tuple(
        SWEEP_BAND_HZ[0] * (SWEEP_BAND_HZ[1] / SWEEP_BAND_HZ[0]) ** (i / (SWEEP_COMPONENTS - 1))
        for i in range(SWEEP_COMPONENTS))
    weights = [f ** SWEEP_VELOCITY_EXPONENT for f in freqs]
    amps = [c.max_velocity_m_per_s * w / sum(weights) / (2.0 * math.pi * f)
            for w, f in zip(weights, freqs, strict=True)]
    scale = min(1.0, c.amplitude_m / sum(amps))
    return tuple((a * scale, f) for a, f in zip(amps, freqs, strict=True))


class _Commissioning:
    """The ``commissioning`` kind's segments, each a function of its own time from its start
    (see the module doc). The sweep is multiplied by a window rising over ``taper_s`` and
    falling over the last ``taper_s`` (the septic ramp both ways: rest to rest)."""

    def __init__(self, c: TrajectoryConfig) -> None:
        self.components = _sweep_components(c)
        a, dwell, v = c.amplitude_m, c.dwell_s, c.max_velocity_m_per_s
        self.taper_s = min(c.taper_s, c.sweep_s / 2.0) if c.taper_s > 0 else c.sweep_s / 4.0
        slow = max(c.slow_move_s, SEPTIC_PEAK_VELOCITY * (a / 2.0) / v)
        fast = max(c.move_s, SEPTIC_PEAK_VELOCITY * (2.0 * a) / v)
        plan: list[tuple[str, float, float, float]] = [("rest", dwell, 0.0, 0.0),
                                                      ("sweep", c.sweep_s, 0.0, 0.0),
                                                      ("rest", dwell, 0.0, 0.0)]
        for lo, hi, duration in ((0.0, a / 2.0, slow), (a / 2.0, -a / 2.0, slow),
                                 (-a / 2.0, 0.0, slow), (0.0, a, fast), (a, -a, fast),
                                 (-a, 0.0, fast)):
            plan += [("move", duration, lo, hi), ("rest", dwell, hi, hi)]
        self.plan = plan
        self.starts: list[float] = []
        t = 0.0
        for _, duration, _, _ in plan:
            self.starts.append(t)
            t += duration
        self.duration_s = t

    def sample(self, t_s: float) -> tuple[float, float, float, float]:
        if t_s <= 0.0 or t_s >= self.duration_s:
            return (0.0, 0.0, 0.0, 0.0)
        i = bisect.bisect_right(self.starts, t_s) - 1
        kind, duration, start, end = self.plan[i]
        tau = t_s - self.starts[i]
        if kind == "rest":
            return (start, 0.0, 0.0, 0.0)
        if kind == "move":
            s0, s1, s2, s3 = _septic(min(tau / duration, 1.0))
            d, k = end - start, 1.0 / duration
            return (start + d * s0, d * s1 * k, d * s2 * k * k, d * s3 * k**3)
        x = v = a = j = 0.0
        for amplitude, frequency in self.components:
            x1, v1, a1, j1 = _sine(tau, amplitude, frequency, 0.0)
            x, v, a, j = x + x1, v + v1, a + a1, j + j1
        # window w(tau) = s(r_in) s(r_out): both septic ramps, 1 in the middle
        w = [1.0, 0.0, 0.0, 0.0]
        taper = self.taper_s
        for r, sign in ((tau / taper, 1.0), ((duration - tau) / taper, -1.0)):
            if r < 1.0:
                s0, s1, s2, s3 = _septic(max(r, 0.0))
                k = sign / taper
                ramp = (s0, s1 * k, s2 * k * k, s3 * k**3)
                w = [w[0] * ramp[0], w[1] * ramp[0] + w[0] * ramp[1],
                     w[2] * ramp[0] + 2.0 * w[1] * ramp[1] + w[0] * ramp[2],
                     w[3] * ramp[0] + 3.0 * w[2] * ramp[1] + 3.0 * w[1] * ramp[2]
                     + w[0] * ramp[3]]
        return (w[0] * x, w[1] * x + w[0] * v, w[2] * x + 2.0 * w[1] * v + w[0] * a,
                w[3] * x + 3.0 * w[2] * v + 3.0 * w[1] * a + w[0] * j)


class Trajectory:
    """A configured trajectory; ``sample`` is pure in t (compiled, numba)."""

    def __init__(self, cfg: TrajectoryConfig) -> None:
        self.cfg = cfg
        self._is_sine = cfg.kind == "sine"
        self._components = (tuple(zip(cfg.multisine_amplitudes_m, cfg.multisine_frequencies_hz,
                                      strict=True)) if cfg.kind == "multisine" else ())
        self._commissioning = _Commissioning(cfg) if cfg.kind == "commissioning" else None
        #: the trajectory's own time runs at a rate s in [0, 1] of the service's (the active
        #: tests pause it): the rate ramps from ``_rate_from`` to ``_rate_to`` over
        #: ``_ramp_s`` from ``_ramp_start_s``, when the trajectory's time was ``_tau_start_s``
        self._ramp_start_s = 0.0
        self._tau_start_s = 0.0
        self._rate_from = self._rate_to = 1.0
        self._ramp_s = 0.0

    @property
    def duration_s(self) -> float | None:
        """The commissioning run's length (at rest at 0 afterwards); None: unending kinds."""
        return self._commissioning.duration_s if self._commissioning is not None else None

    # --- pause and resume (docs/fdi.md, "Pausing the reference") ----------------------------
    def _warp(self, t_s: float) -> tuple[float, float, float, float]:
        """The trajectory's time at service time ``t_s`` and its rate's value and first two
        derivatives: tau, s, ds/dt, d2s/dt2."""
        dt = t_s - self._ramp_start_s
        a, b, ramp = self._rate_from, self._rate_to, self._ramp_s
        if ramp <= 0.0 or dt >= ramp:
            return self._tau_start_s + ramp * (a + b) / 2.0 + b * (dt - ramp), b, 0.0, 0.0
        r = max(dt, 0.0) / ramp
        d = b - a  # the rate s = a + d h(r), h = 3 r^2 - 2 r^3 (smoothstep)
        tau = self._tau_start_s + ramp * (a * r + d * (r**3 - r**4 / 2.0))
        return (tau, a + d * (3.0 * r * r - 2.0 * r**3), d * (6.0 * r - 6.0 * r * r) / ramp,
                d * (6.0 - 12.0 * r) / (ramp * ramp))

    def ramp_rate(self, t_s: float, rate: float, ramp_s: float) -> None:
        """From ``t_s`` on, ramp the trajectory's rate from where it is to ``rate`` (0:
        stop, 1: go) over ``ramp_s`` (0: at once): the reference follows its own path,
        slowing to rest or speeding up to the trajectory, with continuous position,
        velocity and acceleration."""
        tau, s, _, _ = self._warp(t_s)
        self._ramp_start_s, self._tau_start_s = t_s, tau
        self._rate_from, self._rate_to, self._ramp_s = s, rate, ramp_s

    def at_rest(self, t_s: float) -> bool:
        """Stopped: the rate ramped to 0 and the ramp is over."""
        return self._rate_to == 0.0 and t_s - self._ramp_start_s >= self._ramp_s

    @property
    def paused_s(self) -> float:
        """How far the trajectory's time is behind the service's at the last rate change
        [s]; the reference of a paused trajectory resumes where it stopped."""
        return self._ramp_start_s - self._tau_start_s

    def sample(self, t_s: float) -> TrajectoryPoint:
        """The reference at service time ``t_s``: the trajectory at its own time tau, its
        derivatives by the chain rule through the rate s = dtau/dt."""
        if self._rate_from == self._rate_to == 1.0:  # (running: no warp)
            return self._sample(t_s - self.paused_s)
        if self._rate_to == 1.0 and t_s - self._ramp_start_s >= self._ramp_s:
            self.ramp_rate(t_s, 1.0, 0.0)  # the ramp back up is over: running again
            return self._sample(t_s - self.paused_s)
        tau, s, s1, s2 = self._warp(t_s)
        x, v, a, j = self._sample(tau)
        return TrajectoryPoint(x, v * s, a * s * s + v * s1,
                               j * s**3 + 3.0 * a * s * s1 + v * s2)

    def _sample(self, t_s: float) -> TrajectoryPoint:
        c = self.cfg
        if self._commissioning is not None:
            return TrajectoryPoint._make(self._commissioning.sample(t_s))
        if self._is_sine:
            return TrajectoryPoint._make(_sine(t_s, c.amplitude_m, c.frequency_hz, c.taper_s))
        if self._components:
            x = v = a = j = 0.0
            for amplitude, frequency in self._components:
                x1, v1, a1, j1 = _sine(t_s, amplitude, frequency, c.taper_s)
                x, v, a, j = x + x1, v + v1, a + a1, j + j1
            return TrajectoryPoint(x, v, a, j)
        return TrajectoryPoint._make(_p2p(t_s, c.start_m, c.end_m, c.move_s, c.dwell_s))
