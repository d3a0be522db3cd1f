"""Identify an axis from a healthy log: the model's parameters and their uncertainty sets
(docs/commissioning.md, "Identification").

The equations and their filtered forms are the batch-LS detector's (service/fdi/bls.py,
docs/fdi.md F1-F4), solved once over the whole log instead of over sliding windows: every
sample's regressor row goes into one Gram matrix, and the detector's own fit routine solves
it, with the same persistence-of-excitation levels. A fit below its level is refused with
that level named: the log does not excite what the parameter multiplies.

Pure: samples in, estimates out. Reading the log and writing the YAML are the CLI's
(ehfdi/cli/identify.py).
"""

import math
from dataclasses import dataclass

import numpy as np

from service.config import ServiceConfig
from service.fdi import arsr, bls, kernels, regressors
from service.fdi.identification import ratio_variance
from service.fdi.monitor import FaultMonitor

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
#: even inflated by fdi.covariance_inflation, understates the error by far (measured on the
#: first test axis: mass sd 0.3 %, its error 6 %). Until the error distribution over drawn
#: plants is measured, a set is at least twice the 5 % precision the identification is
#: held to (issue 18): 10 %
SET_MIN_FRACTION = 0.10
#: rest, for the noise levels: the reference still for this long (a dwell), its first
#: half skipped (the axis settles)
REST_MIN_S = 0.5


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

    @property
    def identifiable(self) -> bool:
        return math.isfinite(self.value) and self.lambda_min >= self.pe_min

    @property
    def physical(self) -> bool:
        """Not negative where the physics forbids it (a fit can return a negative friction
        or leakage when the log leaves its term below the equation's residual)."""
        return self.key not in NON_NEGATIVE or self.value >= 0.0

    def bounds(self) -> tuple[float, float]:
        """The set written for it: the estimate +- max(SET_SIGMAS sd, SET_MIN_FRACTION of
        it), not below 0 where the physics forbids it."""
        half = max(SET_SIGMAS * self.sd, SET_MIN_FRACTION * abs(self.value))
        lo = self.value - half
        if self.key in NON_NEGATIVE:
            lo = max(lo, 0.0)
        return lo, self.value + half


@dataclass(frozen=True, slots=True)
class Identified:
    duration_s: float
    samples: int
    parameters: dict[str, Parameter]
    position_noise_std_m: float | None
    pressure_noise_std_pa: float | None
    rest_s: float

    def refusals(self) -> list[str]:
        """Why parameters are not identifiable, one line each (empty: all are)."""
        return [f"{p.key}: excitation {p.lambda_min:.3g} below the {p.pe_min:.3g} its fit "
                "needs (the log does not move what it multiplies enough)"
                for p in self.parameters.values() if not p.identifiable]


def identify(cfg: ServiceConfig, t_s: np.ndarray, position_m: np.ndarray, p1_pa: np.ndarray,
             p2_pa: np.ndarray, velocity_m_per_s: np.ndarray, command: np.ndarray,
             reference_velocity_m_per_s: np.ndarray) -> Identified:
    """Estimates from one healthy run's samples (the service's own: measured position and
    pressures, its velocity estimate, the command it sent at each sample, which acts from
    the next one). Raises ValueError when the log is too short."""
    n = len(t_s)
    period = cfg.runtime.period_s
    duration = float(t_s[-1] - t_s[0]) if n else 0.0
    if duration < MIN_LOG_S:
        raise ValueError(f"the log holds {duration:.1f} s of samples; identification needs at "
                         f"least {MIN_LOG_S:g} s of a commissioning run")
    mon = FaultMonitor(cfg.fdi, cfg.model, period)
    b, sp = mon.builder, mon.spool
    rows = np.zeros((n, regressors.N_COLS))
    u_prev = 0.0
    for k, periods in enumerate(_periods(t_s, period)):
        kernels.front(float(position_m[k]), float(p1_pa[k]), float(p2_pa[k]),
                      float(velocity_m_per_s[k]), u_prev, periods, sp.state, sp.k, b.consts,
                      b.h1, b.h2, b.started, b.matrix, b.stack, rows, k)
        u_prev = float(command[k])
    first = int(np.searchsorted(t_s, t_s[0] + WARMUP_S))
    used = n - first
    blocks = np.zeros((1, regressors.N_COLS, regressors.N_COLS))
    bls._block_gram(rows, first, used, blocks, 0)  # compiled: rows^T rows
    params = _fits(cfg, blocks[0], used, mon.ident.pe_min)
    pos_sd, p_sd, rest = _noise(t_s, position_m, p1_pa, p2_pa, reference_velocity_m_per_s)
    return Identified(duration, used, params, pos_sd, p_sd, rest)


def _periods(t_s: np.ndarray, period_s: float) -> list[int]:
    """Sample times since the previous sample (1 for the first): > 1 where frames were
    lost, as the live service counts them."""
    gaps = np.rint(np.diff(t_s, prepend=t_s[0] - period_s) / period_s)
    return [max(1, int(g)) for g in gaps]


def _fits(cfg: ServiceConfig, gram: np.ndarray, n: int,
          pe_min: dict[str, float]) -> dict[str, Parameter]:
    m = cfg.model
    held = np.zeros((len(bls.FITS), bls._ROW))
    out = np.zeros((len(bls.FITS), bls._ROW))
    k = np.array([pe_min["leak"], pe_min["chambers"], pe_min["force"],
                  cfg.fdi.covariance_inflation, 0.0, 0.0])
    bls._window(gram[None, :, :].copy(), 0, 1, n, n, bls.REF, k, held, out)
    leak, ch, fo = out[bls.FITS.index("leak_I")], out[bls.FITS.index("chambers")], \
        out[bls.FITS.index("force")]
    beta_n, kq_n = m.bulk_modulus_pa.nominal, m.flow_gain_m3_per_s_sqrt_pa.nominal
    th_b, th_q = ch[0], ch[1]
    q = th_q / th_b if th_b > 0 else math.nan
    fitted = th_b > 0 and math.isfinite(ch[4]) and math.isfinite(ch[5])
    q_sd = (math.sqrt(ratio_variance((th_b, th_q), (ch[4], ch[5]), ch[bls._COV])) if fitted
            else math.inf)
    beta = th_b * beta_n
    leak_scale = regressors.LEAK_SCALE * beta_n / max(beta, 1.0)
    lam_ch, lam_leak, lam_f = ch[bls._LAM], leak[bls._LAM], fo[bls._LAM]
    pc, pl, pf = pe_min["chambers"], pe_min["leak"], pe_min["force"]
    out_params = [
        Parameter("bulk_modulus_pa", beta, ch[4] * beta_n, lam_ch, pc),
        Parameter("flow_gain_m3_per_s_sqrt_pa", q * kq_n, q_sd * kq_n, lam_ch, pc),
        Parameter("internal_leakage_m3_per_s_pa", leak[1] * leak_scale, leak[5] * leak_scale,
                  lam_leak, pl),
        Parameter("mass_kg", fo[0] * m.mass_kg.nominal, fo[4] * m.mass_kg.nominal, lam_f, pf),
        Parameter("viscous_damping_n_s_per_m", fo[1] * m.viscous_damping_n_s_per_m.nominal,
                  fo[5] * m.viscous_damping_n_s_per_m.nominal, lam_f, pf),
        Parameter("coulomb_friction_n", fo[2] * m.coulomb_friction_n.nominal,
                  fo[6] * m.coulomb_friction_n.nominal, lam_f, pf),
        Parameter("lumped_force_n", fo[3] * 100.0, fo[7] * 100.0, lam_f, pf),
    ]
    return {p.key: p for p in out_params}


def _noise(t_s: np.ndarray, x: np.ndarray, p1: np.ndarray, p2: np.ndarray,
           ref_v: np.ndarray) -> tuple[float | None, float | None, float]:
    """Sensor noise at rest: over each dwell (the reference still for REST_MIN_S), its
    second half, the readings' deviations from that half's own straight line; pooled."""
    still = np.abs(ref_v) == 0.0
    pos: list[np.ndarray] = []
    pre: list[np.ndarray] = []
    rest = 0.0
    k, n = 0, len(t_s)
    while k < n:
        if not still[k]:
            k += 1
            continue
        j = k
        while j < n and still[j]:
            j += 1
        if t_s[j - 1] - t_s[k] >= REST_MIN_S:
            half = (k + j) // 2
            tt = t_s[half:j]
            rest += float(tt[-1] - tt[0])
            for sig, acc in ((x, pos), (p1, pre), (p2, pre)):
                y = sig[half:j]
                line = np.polyval(np.polyfit(tt - tt[0], y, 1), tt - tt[0])
                acc.append(y - line)
        k = j
    if not pos:
        return None, None, 0.0
    return (float(np.std(np.concatenate(pos))), float(np.std(np.concatenate(pre))), rest)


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
    for k, periods in enumerate(_periods(t_s, cfg.runtime.period_s)):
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


__all__ = ["Identified", "Parameter", "Validation", "identify", "validate"]
