"""The simulated axis: plant + sensors + disturbance + faults, stepped one period at a time.

Pure: no bus, clock or file. Time is the period index k; ``t_s = k * period_s``.
Per period the caller takes :meth:`Simulator.measure` (the sensor reading at t_k, the
same on repeated calls) and then :meth:`Simulator.step` with the valve command held over
[t_k, t_k+1]. Every random draw comes from generators seeded by the scenario seed, so
a run is repeatable bit for bit. :meth:`Simulator.supply_reading_pa` is the supply
pressure as a transducer at the valve's P port reports it (its own random stream).

The plant's ``realism:`` section (docs/plant_model.md, "Realism") adds the
pressure-sensor lag (the readings come from the lagged pressures), the external load force
(added to the disturbance) and, inside the compiled model, the rest; with all of it off
every number is the one computed before the section existed.
"""

import math
from dataclasses import dataclass

import numpy as np

from dbc.messages import FaultKind
from sim_node import params
from sim_node.faults import FaultSpec, FaultState, ScheduledFault, SensorEffects, pending_events
from sim_node.params import PlantConfig
from sim_node.plant import N_STATES, integrate_period, integrate_period_lagged, supply_pressure

NOISE_BLOCK = 4096


@dataclass(frozen=True, slots=True)
class SensorReading:
    """One sample of the three sensors, quantised to their resolution, SI units."""

    position_m: float
    p1_pa: float
    p2_pa: float


@dataclass(frozen=True, slots=True)
class PlantState:
    """True physical state (for evaluation only: the service never sees it)."""

    position_m: float
    velocity_m_per_s: float
    p1_pa: float
    p2_pa: float
    spool: float


def quantise(value: float, resolution: float, low: float, high: float) -> float:
    """Round to the sensor's resolution and clip to its range (sensor saturation)."""
    counts = round(value / resolution)
    lo = math.ceil(low / resolution - 1e-9)
    hi = math.floor(high / resolution + 1e-9)
    return min(max(counts, lo), hi) * resolution


class _NormalStream:
    """Standard normal draws in blocks (fast, and still one fixed sequence per seed)."""

    def __init__(self, rng: np.random.Generator, width: int) -> None:
        self._rng = rng
        self._width = width
        self._block = rng.standard_normal((NOISE_BLOCK, width))
        self._row = 0

    def next_row(self) -> np.ndarray:
        if self._row == NOISE_BLOCK:
            self._block = self._rng.standard_normal((NOISE_BLOCK, self._width))
            self._row = 0
        row: np.ndarray = self._block[self._row]
        self._row += 1
        return row


class _IndexedNormals:
    """The k-th standard normal of one stream, drawn lazily in the blocks of
    :class:`_NormalStream` (k never decreases): the value for period k does not depend on
    which earlier periods asked for theirs, and a stream nobody reads costs nothing."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._start = -NOISE_BLOCK  # index of self._block[0]
        self._block = np.empty(0)

    def at(self, k: int) -> float:
        while k >= self._start + NOISE_BLOCK:
            self._block = self._rng.standard_normal(NOISE_BLOCK)
            self._start += NOISE_BLOCK
        return float(self._block[k - self._start])


class _BandLimitedNoise:
    """The disturbance's band-limited noise, first order: x <- a x + b w (w from
    ``stream``), a = exp(-2 pi f_b T), b = sd sqrt(1 - a^2); started from one draw of
    standard deviation ``std_n``. ``value``: the current period's [N]."""

    __slots__ = ("_a", "_b", "_stream", "value")

    def __init__(self, stream: "_NormalStream", std_n: float, bandwidth_hz: float,
                 period_s: float) -> None:
        self._stream = stream
        self._a = math.exp(-2.0 * math.pi * bandwidth_hz * period_s)
        self._b = std_n * math.sqrt(1.0 - self._a**2)
        self.value = std_n * float(stream.next_row()[0])

    def advance(self) -> None:
        """To the next period."""
        self.value = self._a * self.value + self._b * float(self._stream.next_row()[0])


class Simulator:
    """One simulated servovalve/cylinder axis."""

    def __init__(
        self, plant: PlantConfig, seed: int, schedule: tuple[ScheduledFault, ...] = ()
    ) -> None:
        self.config = plant
        self.period_s = plant.timing.period_s
        self.substeps = plant.timing.substeps
        self._healthy = params.to_array(plant)
        self._params = self._healthy.copy()
        self.faults = FaultState(self._healthy)
        self._events = pending_events(schedule)
        self._next_event = 0
        init = plant.initial
        self._y = np.array(
            [init.position_m, init.velocity_m_per_s, init.pressure_head_pa, init.pressure_rod_pa,
             0.0, 0.0],
            dtype=np.float64,
        )
        assert self._y.shape == (N_STATES,)
        # children 0 and 1 are the streams of the reference model (spawn(3)[i] == spawn(2)[i]);
        # child 2, new, is the supply transducer's, so adding it changed no existing draw
        seeds = np.random.SeedSequence(seed).spawn(3)
        self._sensor_noise = _NormalStream(np.random.default_rng(seeds[0]), 3)
        self._supply_noise = _IndexedNormals(np.random.default_rng(seeds[2]))
        r = plant.realism
        self._lagged = r.pressure_sensor_lag_s > 0.0
        self._load = r.load_force_n != 0.0 or r.load_force_amplitude_n != 0.0
        # what the pressure transducers sense [P1, P2, P_s]: settled at the initial state
        self._sensed = np.array(
            [self._y[2], self._y[3], supply_pressure(self._y[4], self._y[2], self._y[3], self._healthy, 0.0)],
            dtype=np.float64,
        )
        self._supply_reading: float | None = None
        d = plant.disturbance
        self._dist_noise = _BandLimitedNoise(_NormalStream(np.random.default_rng(seeds[1]), 1),
                                             d.noise_std_n, d.noise_bandwidth_hz, self.period_s)
        self.k = 0
        self._reading: SensorReading | None = None
        self._stuck: dict[str, float] = {}
        self.last_command = 0.0
        self._apply_events()

    @property
    def t_s(self) -> float:
        """Simulated time of the current state [s]."""
        return self.k * self.period_s

    @property
    def state(self) -> PlantState:
        y = self._y
        return PlantState(float(y[0]), float(y[1]), float(y[2]), float(y[3]), float(y[4]))

    @property
    def params(self) -> np.ndarray:
        """The parameter vector in force for the current period (read-only view)."""
        view = self._params.view()
        view.flags.writeable = False
        return view

    def inject(self, spec: FaultSpec) -> None:
        """Activate a fault now (onset = t_s)."""
        self.faults.inject(spec, self.t_s)
        self._refresh_params()

    def clear(self, kind: FaultKind | None = None) -> bool:
        """Clear the fault of ``kind`` or, with None, all of them. False if none was active."""
        if kind is None:
            had = bool(self.faults.active)
            self.faults.clear_all()
        else:
            had = self.faults.clear(kind)
        self._refresh_params()
        return had

    def disturbance_n(self) -> float:
        """External force over the current period: sine plus band-limited noise [N]."""
        d = self.config.disturbance
        sine = d.sine_amplitude_n * math.sin(2.0 * math.pi * d.sine_frequency_hz * self.t_s)
        return sine + self._dist_noise.value

    def load_force_n(self) -> float:
        """External load force over the current period (realism): constant plus a slow sine
        [N], held over the period like the disturbance and added to it."""
        r = self.config.realism
        return r.load_force_n + r.load_force_amplitude_n * math.sin(
            2.0 * math.pi * self.t_s / r.load_force_period_s
        )

    @property
    def supply_pressure_pa(self) -> float:
        """True supply pressure at the valve at t_s [Pa] (set point, ripple, droop)."""
        y = self._y
        return float(supply_pressure(y[4], y[2], y[3], self._params, self.t_s))

    @property
    def sensed_pressures_pa(self) -> tuple[float, float, float]:
        """What the pressure transducers sense at t_s before noise and quantisation
        [P1, P2, P_s]: the true values, or the lagged ones with a sensor lag."""
        if self._lagged:
            z = self._sensed
            return float(z[0]), float(z[1]), float(z[2])
        y = self._y
        return float(y[2]), float(y[3]), self.supply_pressure_pa

    def supply_reading_pa(self) -> float:
        """The supply pressure at t_s as a transducer reports it [Pa]: like the chamber
        sensors (lag, noise sigma, resolution, range of ``sensors:``), with its own random
        stream; the same on repeated calls within a period."""
        if self._supply_reading is None:
            s = self.config.sensors
            ps = float(self._sensed[2]) if self._lagged else self.supply_pressure_pa
            self._supply_reading = quantise(
                ps + s.pressure_noise_std_pa * self._supply_noise.at(self.k),
                s.pressure_resolution_pa, *s.pressure_range_pa,
            )
        return self._supply_reading

    def measure(self) -> SensorReading:
        """Sensor reading at t_s (noise, resolution, range, sensor faults)."""
        if self._reading is not None:
            return self._reading
        s = self.config.sensors
        n = self._sensor_noise.next_row()
        fx = self.faults.sensor_effects(self.t_s)
        y = self._y
        if self._lagged:  # (R2) the transducers report the lagged pressures
            z1, z2 = self._sensed[0], self._sensed[1]
        else:
            z1, z2 = y[2], y[3]
        pos = quantise(
            y[0] + s.position_noise_std_m * n[0] + fx.position_bias_m,
            s.position_resolution_m, *s.position_range_m,
        )
        p1 = quantise(
            z1 + s.pressure_noise_std_pa * n[1] + fx.p1_bias_pa,
            s.pressure_resolution_pa, *s.pressure_range_pa,
        )
        p2 = quantise(
            z2 + s.pressure_noise_std_pa * n[2] + fx.p2_bias_pa,
            s.pressure_resolution_pa, *s.pressure_range_pa,
        )
        reading = self._apply_stuck(SensorReading(pos, p1, p2), fx)
        self._reading = reading
        return reading

    def _apply_stuck(self, r: SensorReading, fx: SensorEffects) -> SensorReading:
        if not (fx.position_stuck or fx.p1_stuck or fx.p2_stuck):
            self._stuck.clear()
            return r
        values = {"position_m": r.position_m, "p1_pa": r.p1_pa, "p2_pa": r.p2_pa}
        for name, stuck in (("position_m", fx.position_stuck), ("p1_pa", fx.p1_stuck),
                            ("p2_pa", fx.p2_stuck)):
            if stuck:
                values[name] = self._stuck.setdefault(name, values[name])
            else:
                self._stuck.pop(name, None)
        return SensorReading(**values)

    def step(self, command: float) -> None:
        """Integrate [t_k, t_k+1] with the valve command held (saturated to its range)."""
        v = self.config.valve
        u = float(command)
        u = min(max(u, v.command_min), v.command_max) if math.isfinite(u) else 0.0
        self.measure()  # a period always has its reading, so noise streams stay aligned
        self.last_command = u
        force = self.disturbance_n()
        if self._load:
            force += self.load_force_n()
        if self._lagged:
            integrate_period_lagged(self._y, self._sensed, u, force, self._params, self.period_s,
                                    self.substeps, self.t_s)
        else:
            integrate_period(self._y, u, force, self._params, self.period_s, self.substeps,
                             self.t_s)
        self._dist_noise.advance()
        self.k += 1
        self._reading = None
        self._supply_reading = None
        self._apply_events()
        if self.faults.active:
            self._refresh_params()

    def _apply_events(self) -> None:
        t = self.t_s + 1e-9
        while self._next_event < len(self._events) and self._events[self._next_event][0] <= t:
            _, action, item = self._events[self._next_event]
            self._next_event += 1
            if action == 0:
                self.faults.inject(item.spec, item.onset_s)
            else:
                self.faults.clear(item.spec.kind)
            self._refresh_params()

    def _refresh_params(self) -> None:
        self.faults.plant_params(self.t_s, self._params)
