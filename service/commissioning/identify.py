"""Identify an axis from healthy logs: the model's parameters and their uncertainty sets,
and the valve's dynamics from a CiA 408 log's spool readings (docs/commissioning.md,
"Identification").

The equations and their filtered forms are the batch-LS detector's (service/fdi/bls.py,
docs/fdi.md F1-F4), solved once over whole logs instead of over sliding windows: every
sample's regressor row (the detector's compiled row builder) goes into one Gram matrix.
The detector's own fit routine runs on it for the persistence-of-excitation levels: a fit
below its level is refused with that level named. The estimates come from :func:`solve`
(the chamber fit with its leakage columns free, the flow balance, the force equation).

Pure: samples in, estimates out. Reading the logs and writing the YAML are the CLI's
(ehfdi/cli/identify.py).
"""

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from service.commissioning.least_squares import (
    CHAMBER_EQUATIONS,
    EQUATIONS,
    FLOW_EQUATION,
    FORCE_EQUATION,
    Solved,
    bias_bounds,
    ratio,
    solve,
)
from service.commissioning.rest_noise import noise_at_rest
from service.config import Bounds, ServiceConfig
from service.fdi import arsr, bls, kernels, regressors
from service.fdi.monitor import FaultMonitor
from service.supply import SupplySet

#: samples skipped at the start: the regressor filters (lam = 50 /s: 5 time constants
#: are 0.1 s) and the spool model start from rest, and the loop settles onto the trajectory
WARMUP_S = 1.0
#: the shortest log identified: below it the force equation's window of the detector
#: (1 s) is not filled ten times over, and the slowest sweep component (0.2 Hz) not twice
MIN_LOG_S = 10.0
#: half-width of a written set, in standard deviations of its estimate: 3 sigma is 99.7 %
#: of a Gaussian estimate
SET_SIGMAS = 3.0
#: and at least this fraction of the estimate. The filtered equations' residuals are
#: coloured (neighbouring rows share their filters' memory), so the white-noise covariance,
#: even inflated by fdi.bls.covariance_inflation, understates the error by far (measured on the
#: first test axis: mass sd 0.3 %, its error 6 %). Until the error distribution over drawn
#: plants is measured, a set is at least twice the 5 % precision the identification is
#: held to: 10 %
SET_MIN_FRACTION = 0.10


#: parameters that cannot be negative
NON_NEGATIVE = frozenset({"internal_leakage_m3_per_s_pa", "viscous_damping_n_s_per_m",
                          "coulomb_friction_n", "mass_kg", "bulk_modulus_pa",
                          "flow_gain_m3_per_s_sqrt_pa"})


@dataclass(frozen=True, slots=True)
class Parameter:
    """One identified parameter: estimate, standard deviation, its fit's excitation level
    against the level it needs, and the set written for it."""

    key: str          # the model section's key
    value: float
    sd: float
    lambda_min: float
    pe_min: float
    #: False: reported only (the two lands' gains; the service models their mean)
    written: bool = True
    #: added to the set's half-width: half the lands' difference for the one flow gain
    spread: float = 0.0
    #: how far its fit's unexplained residual could move it at most (:func:`bias_bounds`)
    bias_bound: float = 0.0
    #: the least half-width of its set (the lumped force's: below)
    floor: float = 0.0
    #: the config's set for it (min, max), where the config has one
    config_set: tuple[float, float] | None = None

    @property
    def identifiable(self) -> bool:
        return math.isfinite(self.value) and self.lambda_min >= self.pe_min

    @property
    def informative(self) -> bool:
        """What the fit leaves unexplained could not move it across the config's whole set.
        Else the log does not pin it: the config's set stands."""
        if self.config_set is None:
            return True
        lo, hi = self.config_set
        return self.bias_bound < hi - lo

    @property
    def physical(self) -> bool:
        """Not negative where the physics forbids it (a fit can return a negative friction
        or leakage when the log leaves its term below the equation's residual)."""
        return self.key not in NON_NEGATIVE or self.value >= 0.0

    def half_width(self) -> float:
        return max(SET_SIGMAS * self.sd, SET_MIN_FRACTION * abs(self.value), self.floor) \
            + self.spread

    def bounds(self) -> tuple[float, float]:
        """The set written for it: the estimate +- max(SET_SIGMAS sd, SET_MIN_FRACTION of
        it, its floor) (+ the lands' spread), not below 0 where the physics forbids it."""
        half = self.half_width()
        lo = self.value - half
        if self.key in NON_NEGATIVE:
            lo = max(lo, 0.0)
        return lo, self.value + half


#: one log's sample columns, as ``identify`` and ``validate`` take them
Samples = dict[str, np.ndarray]


@dataclass(frozen=True, slots=True)
class Identified:
    duration_s: float
    samples: int
    parameters: dict[str, Parameter]
    #: per equation, its fit over all logs (fit quality in the report)
    fits: dict[str, Solved]
    position_noise_std_m: float | None
    pressure_noise_std_pa: float | None
    rest_s: float
    #: per log, (sample times, regressor rows) after the warm-up: the report's residuals
    rows: list[tuple[np.ndarray, np.ndarray]]

    def refusals(self) -> list[str]:
        """Why parameters are not identifiable, one line each (empty: all are)."""
        return [f"{p.key}: excitation {p.lambda_min:.3g} below the {p.pe_min:.3g} its fit "
                "needs (the log does not move what it multiplies enough)"
                for p in self.parameters.values() if not p.identifiable]

    def kept(self) -> dict[str, str]:
        """Written parameters whose config set stands, and why."""
        why: dict[str, str] = {}
        for p in self.parameters.values():
            if not p.written:
                continue
            if not p.identifiable:
                why[p.key] = (f"excitation {p.lambda_min:.3g} below {p.pe_min:.3g}")
            elif not p.physical:
                why[p.key] = f"estimate {p.value:.3g} not physical"
            elif not p.informative:
                assert p.config_set is not None
                lo, hi = p.config_set
                why[p.key] = (f"the fit's unexplained residual could move it by "
                              f"{p.bias_bound:.3g}, more than the config's whole set"
                              + ("" if lo <= p.value <= hi else
                                            "; the estimate lies outside the config's set: "
                                            "check it"))
        return why

    def residuals(self, equation: str) -> tuple[np.ndarray, np.ndarray]:
        """(time, residual) of one equation of :attr:`fits` over the logs, one after the
        other (chamber 1's and chamber 2's rows side by side for F2+F3: columns 0, 1)."""
        eqs = EQUATIONS[equation]
        theta = self.fits[equation].theta
        ts, rs = [], []
        for t, rows in self.rows:
            cols = []
            for z, idx in eqs:
                r = rows[:, z].copy()
                for th, c in zip(theta, idx, strict=True):
                    if c >= 0:
                        r -= th * rows[:, c]
                cols.append(r)
            ts.append(t)
            rs.append(np.column_stack(cols))
        return np.concatenate(ts), np.concatenate(rs)


def identify(cfg: ServiceConfig, logs: list[Samples]) -> Identified:
    """Estimates from healthy runs' samples (each the service's own: measured position and
    pressures, its velocity estimate, the command it sent at each sample, which acts from
    the next one; see :func:`ehfdi.cli.identify`): every log's rows, after its own warm-up,
    go into one Gram matrix. Raises ValueError when the logs are too short."""
    period = cfg.runtime.period_s
    gram = np.zeros((regressors.N_COLS, regressors.N_COLS))
    used_rows: list[tuple[np.ndarray, np.ndarray]] = []
    duration, used, mon = 0.0, 0, None
    for log in logs:
        t_s = log["t_s"]
        if len(t_s) == 0 or t_s[-1] - t_s[0] <= WARMUP_S:
            continue
        duration += float(t_s[-1] - t_s[0])
        mon = FaultMonitor(cfg.fdi, cfg.model, period)
        rows = _rows(mon, log, period, SupplySet.of(cfg))
        first = int(np.searchsorted(t_s, t_s[0] + WARMUP_S))
        blocks = np.zeros((1, regressors.N_COLS, regressors.N_COLS))
        bls._block_gram(rows, first, len(t_s) - first, blocks, 0)  # compiled: rows^T rows
        gram += blocks[0]
        used += len(t_s) - first
        used_rows.append((t_s[first:], rows[first:]))
    if duration < MIN_LOG_S or mon is None:
        raise ValueError(f"the log holds {duration:.1f} s of samples; identification needs at "
                         f"least {MIN_LOG_S:g} s of a commissioning run")
    params, fits = _fits(cfg, gram, used, mon.ident.pe_min, mon.builder.sdm, used_rows)
    pos_sd, p_sd, rest = noise_at_rest(logs)
    return Identified(duration, used, params, fits, pos_sd, p_sd, rest, used_rows)


def _rows(mon: FaultMonitor, log: Samples, period_s: float, supply_set: SupplySet
          ) -> np.ndarray:
    """The detector's regressor row of every sample (kernels.front, as the live service),
    with the supply reading in force at each (``supply_pa``, NaN: none yet)."""
    b, sp = mon.builder, mon.spool
    x, p1, p2, v, u = (log["position_m"], log["p1_pa"], log["p2_pa"], log["velocity_m_per_s"],
                       log["command"])
    rows = np.zeros((len(x), regressors.N_COLS))
    supply = log.get("supply_pa")
    in_force = math.nan
    u_prev = 0.0
    for k, periods in enumerate(sample_periods(log["t_s"], period_s)):
        if supply is not None:
            reading = float(supply[k])
            # as the live service: the latest plausible reading, else the datasheet set point
            if reading != in_force and math.isfinite(reading) and supply_set.plausible(reading):
                in_force = reading
                b.set_supply(*supply_set.measured(reading)[:4])
        kernels.front(float(x[k]), float(p1[k]), float(p2[k]), float(v[k]), u_prev, periods,
                      sp.state, sp.k, b.consts, b.h1, b.h2, b.started, b.matrix, b.stack,
                      rows, k)
        u_prev = float(u[k])
    return rows


def sample_periods(t_s: np.ndarray, period_s: float) -> list[int]:
    """Sample times since the previous sample (1 for the first): > 1 where frames were
    lost, as the live service counts them."""
    gaps = np.rint(np.diff(t_s, prepend=t_s[0] - period_s) / period_s)
    return [max(1, int(g)) for g in gaps]


def _fits(cfg: ServiceConfig, gram: np.ndarray, n: int, pe_min: dict[str, float],
          force_scale_n: float, rows: list[tuple[np.ndarray, np.ndarray]]
          ) -> tuple[dict[str, Parameter], dict[str, Solved]]:
    lam = _excitation_levels(cfg, gram, n, pe_min)
    infl = cfg.fdi.bls.covariance_inflation
    fl = solve(gram, [FLOW_EQUATION], n, infl)
    fo = solve(gram, [FORCE_EQUATION], n, infl)
    # the leakage columns are free in the chamber fit: what they take up (the leakages,
    # and whatever else is proportional to the pressures) does not move beta and k_q
    ch = solve(gram, CHAMBER_EQUATIONS, n, infl)
    fits = {"F1 flow balance": fl, "F2+F3 chambers": ch, "F4 force": fo}
    assert fits.keys() == EQUATIONS.keys()
    bb = {name: bias_bounds(f, EQUATIONS[name], rows) for name, f in fits.items()}
    params = _hydraulic_parameters(cfg, fl, ch, lam, pe_min, bb)
    params += _force_parameters(cfg, fo, lam["force"], pe_min["force"], bb["F4 force"],
                                force_scale_n)
    params = _with_config_sets(cfg, params)
    return {p.key: p for p in params}, fits


def _excitation_levels(cfg: ServiceConfig, gram: np.ndarray, n: int,
                       pe_min: dict[str, float]) -> dict[str, float]:
    """The detector's own fits over ``gram``: their excitation levels, by fit name (the
    refusal rule)."""
    held = np.zeros((len(bls.FITS), bls._ROW))
    out = np.zeros((len(bls.FITS), bls._ROW))
    k = np.array([pe_min["leak"], pe_min["chambers"], pe_min["force"],
                  cfg.fdi.bls.covariance_inflation, 0.0, 0.0])
    bls._window(gram[None, :, :].copy(), 0, 1, n, n, bls.REF, k, held, out)
    return {name: float(out[i, bls._LAM]) for i, name in enumerate(bls.FITS)}


def _hydraulic_parameters(cfg: ServiceConfig, fl: Solved, ch: Solved, lam: dict[str, float],
                          pe_min: dict[str, float], bb: dict[str, np.ndarray]
                          ) -> list[Parameter]:
    """From the chamber fit ``ch`` and the flow balance ``fl``: the bulk modulus, each land's
    flow gain (reported), the one flow gain the service models, the internal leakage."""
    m = cfg.model
    c_i = float(fl.theta[1])  # F1: beta C_tm / (beta_n 1e-12) (column C_IA)
    th, cv = ch.theta, ch.covariance
    beta_n, kq_n = m.bulk_modulus_pa.nominal, m.flow_gain_m3_per_s_sqrt_pa.nominal
    tb = th[0]
    pc, pl = pe_min["chambers"], pe_min["leak"]
    params = [Parameter("bulk_modulus_pa", tb * beta_n, math.sqrt(cv[0, 0]) * beta_n,
                        lam["chambers"], pc, bias_bound=bb["F2+F3 chambers"][0] * beta_n)]
    lands = []
    for j in (1, 2):
        q, q_sd = ratio(th[j], tb, cv[j, j], cv[0, 0], cv[0, j]) if tb > 0 else (math.nan,
                                                                                 math.inf)
        # |d(a / b)| <= (|da| + |a / b| |db|) / b
        q_bb = (bb["F2+F3 chambers"][j] + abs(q) * bb["F2+F3 chambers"][0]) / tb
        lands.append(Parameter(f"flow_gain_land_{j}", q * kq_n, q_sd * kq_n, lam["chambers"],
                               pc, written=False, bias_bound=q_bb * kq_n))
    params += lands
    q1, q2 = lands[0].value, lands[1].value
    # the service models one gain for both lands: their mean, its set covering both
    params.append(Parameter("flow_gain_m3_per_s_sqrt_pa", 0.5 * (q1 + q2),
                            0.5 * math.hypot(lands[0].sd, lands[1].sd), lam["chambers"], pc,
                            spread=0.5 * abs(q1 - q2),
                            bias_bound=0.5 * (lands[0].bias_bound + lands[1].bias_bound)))
    # C_tm = c_i 1e-12 beta_n / beta, beta from the chambers
    c, c_sd = ratio(c_i, tb, fl.covariance[1, 1], cv[0, 0], 0.0) if tb > 0 else (math.nan,
                                                                                math.inf)
    params.append(Parameter("internal_leakage_m3_per_s_pa", c * regressors.LEAK_SCALE,
                            c_sd * regressors.LEAK_SCALE, lam["leak_I"], pl,
                            bias_bound=bb["F1 flow balance"][1] / tb * regressors.LEAK_SCALE))
    return params


def _force_parameters(cfg: ServiceConfig, fo: Solved, lam: float, pe_min: float,
                      bb: np.ndarray, force_scale_n: float) -> list[Parameter]:
    """From the force fit ``fo``: mass, viscous and Coulomb friction, the lumped force."""
    m = cfg.model
    scales = (m.mass_kg.nominal, m.viscous_damping_n_s_per_m.nominal,
              m.coulomb_friction_n.nominal, force_scale_n)
    params = []
    for j, key in enumerate(("mass_kg", "viscous_damping_n_s_per_m", "coulomb_friction_n",
                             "lumped_force_n")):
        # a constant force is pinned no closer than the force the fit leaves unexplained
        # (load variations, disturbances), which the service's d_n must follow: its set is
        # at least SET_SIGMAS x F4's residual RMS wide either side
        floor = SET_SIGMAS * math.sqrt(fo.rss / fo.rows) if key == "lumped_force_n" else 0.0
        params.append(Parameter(key, fo.theta[j] * scales[j],
                                math.sqrt(fo.covariance[j, j]) * scales[j], lam, pe_min,
                                bias_bound=bb[j] * scales[j], floor=floor))
    return params


def _with_config_sets(cfg: ServiceConfig, params: list[Parameter]) -> list[Parameter]:
    """Each parameter with the config's set for it, where the config has one."""
    m = cfg.model
    sets = {key: (b.min, b.max) for key in (p.key for p in params)
            if isinstance(b := getattr(m, key, None), Bounds)}
    return [dataclasses.replace(p, config_set=sets[p.key]) if p.key in sets else p
            for p in params]


#: the spool's delay behind its setpoint searched, in cycles: CiA 408 applies an RPDO at the
#: next SYNC (1); up to 3 admits a device that takes one or two cycles more
MAX_SPOOL_DELAY_CYCLES = 3
#: the least setpoint excitation for the valve fit: the setpoint's standard deviation, as a
#: fraction of the spool stroke; 1e-3 is 16 steps of the profile's spool scaling (16384
#: for 100 %), so quantisation stays a small part of the signal
SPOOL_MIN_STD = 1.0e-3


@dataclass(frozen=True, slots=True)
class Valve:
    """The spool's second-order dynamics, identified from its setpoint and its reading."""

    natural_frequency_rad_per_s: Parameter
    damping_ratio: Parameter
    delay_cycles: int
    #: the fit's steady-state gain spool / setpoint (1 for a valve that follows)
    static_gain: float
    residual_rms: float


def identify_valve(period_s: float, runs: list[tuple[np.ndarray, np.ndarray]]) -> Valve | str:
    """x_v'' = w^2 (u - x_v) - 2 zeta w x_v' sampled with the setpoint held over each cycle
    is, exactly, y[k+1] = a1 y[k] + a2 y[k-1] + b1 u[k-d] + b2 u[k-d-1] (docs/commissioning.md,
    "The valve"). Fitted over ``runs`` ((setpoint, reading) per cycle, per log) for every
    delay d up to MAX_SPOOL_DELAY_CYCLES, the one of least residual kept; the discrete poles
    give w and zeta (s = ln z / T), their sd by the first-order propagation of the fit's
    covariance. A string says why not."""
    setpoints = np.concatenate([u for u, _ in runs]) if runs else np.zeros(0)
    if setpoints.size < 100 or float(np.std(setpoints)) < SPOOL_MIN_STD:
        return (f"the spool setpoint varies by {float(np.std(setpoints)) if setpoints.size else 0:.2g}"
                f" of the stroke (needs {SPOOL_MIN_STD:g})")
    best: tuple[float, int, np.ndarray, np.ndarray] | None = None
    for d in range(MAX_SPOOL_DELAY_CYCLES + 1):
        phis, targets = [], []
        for u, y in runs:
            k = np.arange(2 + d, len(y) - 1)
            if k.size == 0:
                continue
            phis.append(np.column_stack([y[k], y[k - 1], u[k - d], u[k - d - 1]]))
            targets.append(y[k + 1])
        phi, z = np.concatenate(phis), np.concatenate(targets)
        gram = phi.T @ phi
        theta = np.linalg.solve(gram, phi.T @ z)
        rss = float(np.sum((z - phi @ theta) ** 2))
        cov = rss / max(len(z) - 4, 1) * np.linalg.inv(gram)
        if best is None or rss < best[0]:
            best = (rss, d, theta, cov)
    assert best is not None
    rss, d, theta, cov = best
    w_z = _omega_zeta(theta[0], theta[1], period_s)
    if w_z is None:
        return "the fitted spool dynamics have no stable second-order poles"
    jac = np.zeros((2, 2))
    for j in range(2):  # d(w, zeta) / d(a1, a2)
        h = 1e-6 * max(abs(theta[j]), 1e-3)
        th = theta[:2].copy()
        th[j] += h
        moved = _omega_zeta(th[0], th[1], period_s)
        if moved is None:
            return "the spool dynamics fit is at the edge of stability"
        jac[:, j] = (np.array(moved) - np.array(w_z)) / h
    sd = np.sqrt(np.maximum(np.diag(jac @ cov[:2, :2] @ jac.T), 0.0))
    gain = float((theta[2] + theta[3]) / (1.0 - theta[0] - theta[1]))
    n = sum(len(y) for _, y in runs)
    level = float(np.std(setpoints))
    return Valve(Parameter("valve_natural_frequency_rad_per_s", w_z[0], float(sd[0]), level,
                           SPOOL_MIN_STD),
                 Parameter("valve_damping_ratio", w_z[1], float(sd[1]), level, SPOOL_MIN_STD),
                 d, gain, math.sqrt(rss / max(n, 1)))


def _omega_zeta(a1: float, a2: float, period_s: float) -> tuple[float, float] | None:
    """(w, zeta) of the continuous poles s = ln z / T of z^2 - a1 z - a2 (None when unstable
    or a pole is not positive real or complex: no continuous second-order equivalent)."""
    poles = np.roots([1.0, -a1, -a2]).astype(complex)
    if np.any(np.abs(poles) >= 1.0) or np.any((np.abs(poles.imag) < 1e-12) & (poles.real <= 0)):
        return None
    s = np.log(poles) / period_s
    w = math.sqrt(abs(s[0] * s[1]))
    return w, float(-(s[0] + s[1]).real / (2.0 * w))


@dataclass(frozen=True, slots=True)
class Validation:
    """The detectors on a second healthy log with a config: what they decided, and how
    close the pressure reconstructions' residuals came to their thresholds."""

    duration_s: float
    #: (time, detected class, isolated fault) of each new detection
    alarms: list[tuple[float, str, str]]
    #: per channel (P1, P2): the largest |residual| / threshold after the warm-up
    peak_ratio: tuple[float, float]


def validate(cfg: ServiceConfig, t_s: np.ndarray, position_m: np.ndarray, p1_pa: np.ndarray,
             p2_pa: np.ndarray, velocity_m_per_s: np.ndarray, command: np.ndarray,
             reference_velocity_m_per_s: np.ndarray) -> Validation:
    """The service's detectors (cfg.fdi.variant) run on a log's samples with the commands
    that were sent (open loop: the axis' response is the log's, whatever this config would
    have commanded). The supply is taken as unmeasured (its set bounds it): the observer
    bank, which needs a measured supply, stays off."""
    del reference_velocity_m_per_s  # the same samples as identify; the detectors need none
    mon = FaultMonitor(cfg.fdi, cfg.model, cfg.runtime.period_s)
    variant = cfg.fdi.variant
    vi = mon.variants.index(variant)
    alarms: list[tuple[float, str, str]] = []
    peak = [0.0, 0.0]
    seen: tuple[str, str] | None = None
    u_prev = 0.0
    start = t_s[0] + WARMUP_S
    for k, periods in enumerate(sample_periods(t_s, cfg.runtime.period_s)):
        t = float(t_s[k])
        mon.step(t, float(position_m[k]), float(p1_pa[k]), float(p2_pa[k]),
                 float(velocity_m_per_s[k]), u_prev, periods)
        u_prev = float(command[k])
        st = mon.status(variant)
        now = (st.detected_class.name, st.isolated.name) if st.alarm else None
        if now is not None and now != seen:
            alarms.append((t, *now))
        seen = now
        if t >= start:
            for ch in (0, 1):
                c = mon.pstate[vi, ch]
                if c[arsr.THR] > 0:
                    peak[ch] = max(peak[ch], abs(float(c[arsr.RES])) / float(c[arsr.THR]))
    return Validation(float(t_s[-1] - t_s[0]), alarms, (peak[0], peak[1]))


__all__ = [
    "Identified",
    "Parameter",
    "Validation",
    "Valve",
    "identify",
    "identify_valve",
    "validate",
]
