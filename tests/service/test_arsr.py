"""ARSR state reconstruction and its residual thresholds (service/fdi/arsr.py, docs/fdi.md
section A): the threshold rho' = -k rho + e_bar against its exact solution, its
properties (non-negative, linear and monotone in e_bar, converges to e_bar / k), the
persistence rule, and the residual of a reconstruction against the bound it is compared
with, synthetic and on the simulator's true states."""

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.config import ServiceConfig
from service.fdi import arsr
from service.fdi.monitor import FaultMonitor
from sim_node.params import PlantOverrides, load_plant
from sim_node.simulator import Simulator

T = 1e-3


@pytest.fixture(scope="module")
def consts(cfg: ServiceConfig) -> tuple[np.ndarray, np.ndarray]:
    """The monitor's model constants and the fixed (worst-case) variant's coefficients as
    the monitor builds them: nominal parameters, full widths of the uncertainty sets."""
    fdi = dataclasses.replace(cfg.fdi, variant="fixed", compare_variants=False)
    mon = FaultMonitor(fdi, cfg.model, T)
    return mon.rec.model_consts.copy(), mon.rec.coef[0].copy()


def _reference(ys: np.ndarray, rates: np.ndarray, ebars: np.ndarray, k: float, noise: float,
               persistence: int) -> dict[str, np.ndarray]:
    """docs/fdi.md section A written out independently of the compiled channel: x_hat'
    = k (y - x_hat) + rate by forward Euler over each period, and the threshold as the
    solution of the same Euler step of rho' = -k rho + e_bar, written as its convolution
    sum (not a recursion), rho(0) = 0, x_hat(0) = y(0)."""
    n = ys.size
    est = np.empty(n)
    est[0] = ys[0]
    for i in range(n - 1):
        est[i + 1] = est[i] + T * (k * (ys[i] - est[i]) + rates[i])
    # rho_i = sum_{j<i} T e_bar_j (1 - kT)^(i-1-j)
    rho = np.zeros(n)
    for i in range(1, n):
        j = np.arange(i)
        rho[i] = np.sum(T * ebars[:i] * (1.0 - k * T) ** (i - 1 - j))
    res = est - ys
    innov = -res
    jump = np.diff(innov, prepend=0.0)
    thr = rho + noise
    over = np.zeros(n)
    count = 0
    for i in range(n):
        count = count + 1 if abs(res[i]) > thr[i] else 0
        over[i] = count
    return {"est": est, "res": res, "innov": innov, "jump": jump, "rho": rho, "thr": thr,
            "over": over, "alarm": (over >= persistence).astype(float)}


def _run(ys: np.ndarray, rates: np.ndarray, ebars: np.ndarray, g: np.ndarray) -> dict[str, np.ndarray]:
    """The compiled channel over a sequence: its fields after each sample (RHO: the bound
    the threshold of that sample used, i.e. before its own propagation)."""
    c = arsr.fresh()
    out: dict[str, list[float]] = {f: [] for f in ("est", "res", "innov", "jump", "rho", "thr",
                                                    "over", "alarm")}
    alarms = []
    for y, r, e in zip(ys, rates, ebars, strict=True):
        est_before = c[arsr.EST]
        alarms.append(arsr.channel_step(c, float(y), float(r), float(e), g))
        out["est"].append(y if math.isnan(est_before) else est_before)
        for f, i in (("res", arsr.RES), ("innov", arsr.INNOV), ("jump", arsr.JUMP), ("thr", arsr.THR),
                     ("over", arsr.OVER), ("alarm", arsr.ALARM)):
            out[f].append(float(c[i]))
        out["rho"].append(float(c[arsr.THR]) - float(g[3]))
    got = {f: np.array(v) for f, v in out.items()}
    assert np.array_equal(got["alarm"] == 1.0, np.array(alarms))  # return value = field
    return got


# the channel constants of the shipped config: pressure (k = 200 /s) and velocity (50 /s)
@pytest.mark.parametrize(("k", "noise"), [(200.0, 25e3), (50.0, 2e-3)])
def test_channel_equals_the_reference_recursion_on_random_input(k: float, noise: float) -> None:
    """Every field of the compiled channel against the reference, on a random signal,
    random model rates and a random (non-negative, piecewise constant) bound. Mutations
    caught: the exact exponential step for rho instead of the reconstruction's Euler step
    (10 % off at kT = 0.2), a wrong decay factor, the threshold taken after the
    propagation (one sample late), the sign of the innovation in the x_hat update."""
    rng = np.random.default_rng(7)
    n = 400
    scale = 1e6 if k == 200.0 else 0.1
    ys = scale * (1.0 + np.cumsum(rng.normal(0.0, 0.01, n)))
    rates = scale * rng.normal(0.0, 30.0, n)
    # blocks of no, small and large bound: the residual is over the threshold in some
    ebars = scale * np.repeat(rng.choice([0.0, 1.0, 5.0, 100.0], n // 20), 20)
    g = arsr.gains(k, T, noise, 5)
    got, want = _run(ys, rates, ebars, g), _reference(ys, rates, ebars, k, noise, 5)
    for f in ("est", "res", "innov", "jump", "rho", "thr"):
        np.testing.assert_allclose(got[f], want[f], rtol=1e-9, atol=1e-12 * scale, err_msg=f)
    np.testing.assert_array_equal(got["over"], want["over"])
    np.testing.assert_array_equal(got["alarm"], want["alarm"])
    # the input is rough enough that the comparison of OVER/ALARM is not vacuous
    assert want["alarm"].any() and not want["alarm"].all()


def test_threshold_converges_to_bound_over_gain_for_a_constant_bound() -> None:
    """Constant e_bar from rho = 0: rho_n = e_bar / k (1 - (1 - kT)^n) at every sample,
    increasing, and e_bar / k to 1e-12 after 320 samples (0.8^320 ~ 1e-31)."""
    k, ebar = 200.0, 3.0e7
    c = arsr.fresh()
    g = arsr.gains(k, T, 0.0, 5)
    rho = []
    for _ in range(320):  # 1/k = 5 ms = 5 samples: 64 time constants
        arsr.channel_step(c, 1e6, 0.0, ebar, g)
        rho.append(c[arsr.THR])
    n = np.arange(len(rho))
    np.testing.assert_allclose(rho, ebar / k * (1.0 - (1.0 - k * T) ** n), rtol=1e-12, atol=1e-9)
    assert np.all(np.diff(rho[:100]) > 0) and np.all(np.diff(rho) >= 0)
    assert rho[-1] == pytest.approx(ebar / k, rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(a=st.lists(st.floats(0.0, 1e8), min_size=2, max_size=60),
       d=st.lists(st.floats(0.0, 1e8), min_size=60, max_size=60))
def test_threshold_is_non_negative_linear_and_monotone_in_the_bound(a: list[float],
                                                                    d: list[float]) -> None:
    """rho is a positive linear functional of the e_bar history (rho(0) = 0): never
    negative, rho[a + d] = rho[a] + rho[d], and rho[a] <= rho[a + d] for d >= 0. A sign
    error in either term of the rho update, or a bias in it, breaks one of these."""
    ea = np.array(a)
    ed = np.array(d[:ea.size])
    g = arsr.gains(200.0, T, 0.0, 5)

    def rho(e: np.ndarray) -> np.ndarray:
        c = arsr.fresh()
        out = []
        for x in e:
            arsr.channel_step(c, 1e6, 0.0, float(x), g)
            out.append(c[arsr.THR])
        return np.array(out)

    ra, rd, rs = rho(ea), rho(ed), rho(ea + ed)
    assert np.all(ra >= 0.0) and np.all(rd >= 0.0)
    np.testing.assert_allclose(rs, ra + rd, rtol=1e-12, atol=1e-6)
    assert np.all(ra <= rs * (1 + 1e-12) + 1e-6)


def test_persistence_fires_after_exactly_n_samples_over_and_resets_below() -> None:
    """The alarm needs |r| > threshold (strictly) in ``persistence`` consecutive samples:
    runs of 1..N-1 never alarm, the N-th sample of a run does (either sign of r), one
    sample at or below the threshold restarts the count. The residual is placed by setting
    the reconstruction just before each sample (rho = 0 here: threshold = the noise band)."""
    n, band = 5, 25e3
    g = arsr.gains(200.0, T, band, n)
    c = arsr.fresh()
    arsr.channel_step(c, 1e6, 0.0, 0.0, g)  # initialised: x_hat = y, rho = 0

    def sample(r: float) -> bool:
        c[arsr.EST] = 1e6 + r  # the residual of this sample is x_hat - y = r
        return arsr.channel_step(c, 1e6, 0.0, 0.0, g)

    over, at, under = 1.01 * band, band, 0.5 * band
    for run in range(1, n):  # runs shorter than N: no alarm
        assert not any(sample(over if i % 2 else -over) for i in range(run))
        assert not sample(under)
    alarms = [sample(-over) for _ in range(n + 3)]
    assert alarms == [False] * (n - 1) + [True] * 4  # fires at the N-th, stays while over
    assert c[arsr.OVER] == n + 3
    assert not sample(at)  # equal to the threshold is not over: the count restarts
    assert c[arsr.OVER] == 0.0
    assert [sample(over) for _ in range(n)] == [False] * (n - 1) + [True]


@pytest.mark.parametrize("k", [200.0, 50.0])
def test_residual_of_a_bounded_model_error_stays_within_the_threshold(k: float) -> None:
    """A signal whose model rate is exact up to an error |e_n| <= e_bar_n (random sign and
    size, random time-varying bound): the residual stays inside rho at every sample (the
    Euler residual r+ = (1 - kT) r + T e and rho+ = (1 - kT) rho + T e_bar: induction), and
    with the worst-case error e_n = +e_bar it reaches rho exactly (the bound is tight, so a
    threshold scaled down by more than 1e-9 fails). Before rho was stepped like the
    reconstruction (it was the exact exponential solution) the residual reached
    kT / (1 - exp(-kT)) rho, 10 % above it at k = 200: this test found it. A model error
    1.5 x the bound leaves the threshold and raises the alarm after the persistence."""
    rng = np.random.default_rng(3)
    n = 600
    t = np.arange(n + 1) * T
    y = 2e6 + 5e5 * np.sin(2 * math.pi * 3.0 * t) + 1e5 * np.sin(2 * math.pi * 17.0 * t)
    exact = np.diff(y) / T  # the rate that reproduces the samples exactly
    ebar = np.repeat(rng.uniform(1e6, 2e7, n // 30), 30)
    c = 1.0
    g = arsr.gains(k, T, 0.0, 5)
    err = ebar * rng.uniform(-1.0, 1.0, n)
    got = _run(y[:-1], exact + err, ebar, g)
    assert np.all(np.abs(got["res"]) <= c * got["rho"] * (1 + 1e-9) + 1e-6)
    worst = _run(y[:-1], exact + ebar, ebar, g)
    ratio = np.abs(worst["res"][1:]) / worst["rho"][1:]
    assert ratio[0] == pytest.approx(c, rel=1e-9)  # the bound is attained: it is tight
    assert np.all(ratio <= c * (1 + 1e-9))
    steady = np.full(n, 1e7)  # (constant: after a drop of a varying bound rho lags)
    beyond = _run(y[:-1], exact + 1.5 * steady, steady, g)
    outside = np.abs(beyond["res"]) > beyond["rho"]
    assert outside[1:].all()
    assert beyond["alarm"][5] == 1.0 and not beyond["alarm"][:5].any()


# --- residuals_step: the model rates and bounds of docs/fdi.md section A ---------------------


def _first_sample(cfg: ServiceConfig, mc: np.ndarray,
                  state: tuple[float, float, float, float, float],
                  row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(model rate, e_bar) of P1, P2 and the velocity as residuals_step uses them, read back
    from one variant's channels after their first sample: then the innovation is 0, so
    x_hat = y + T rate, and rho = T e_bar."""
    ps, vs = arsr.fresh(1, 2), arsr.fresh(1)
    pg = arsr.gains(cfg.fdi.residuals.arsr_gain_per_s, T, 0.0, 5)
    vg = arsr.gains(cfg.fdi.residuals.velocity_arsr_gain_per_s, T, 0.0, 5)
    x, p1, p2, v, xv = state
    arsr.residuals_step(x, p1, p2, v, xv, mc, np.ascontiguousarray(row[None, :]), ps, vs, pg, vg,
                     math.inf)
    chans = (ps[0, 0], ps[0, 1], vs[0])
    ys = (p1, p2, v)
    gs = (pg, pg, vg)
    rate = np.array([(c[arsr.EST] - y) / T for c, y in zip(chans, ys, strict=True)])
    ebar = np.array([c[arsr.RHO] * g[1] / (1.0 - g[2]) for c, g in zip(chans, gs, strict=True)])
    return rate, ebar


STATES = dict(x=st.floats(-0.09, 0.09), p1=st.floats(0.2e6, 6.8e6), p2=st.floats(0.2e6, 6.8e6),
              v=st.floats(-0.3, 0.3), xv=st.floats(-1.0, 1.0))


@settings(max_examples=150, deadline=None)
@given(**STATES, frac=st.lists(st.floats(0.0, 1.0), min_size=10, max_size=10))
def test_pressure_rates_and_bounds_are_the_documented_formulas(cfg: ServiceConfig, consts, x,
                                                               p1, p2, v, xv, frac) -> None:
    """P1_hat', P2_hat' (seed eqs 2-3 with volumes) and e_bar_1, e_bar_2 of docs/fdi.md
    section A, written out here, against residuals_step for a random coefficient row
    (estimates and widths). Mutations caught: a sign in either model (leak, velocity, valve
    term), a missing |.| or factor in the bound, the wrong land's pressure drop."""
    m = cfg.model
    lo = np.array([1.4e8, 8.0e-8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    hi = np.array([2.8e8, 9.8e-8, 5e-13, 2e-13, 2e-13, 0.4, 0.54, 5e-13, 2e-13, 2e-13])
    row = lo + np.array(frac) * (hi - lo)
    beta, kq, ctm, ce1, ce2, wb, wq, wl, we1, we2 = row
    a1, a2, ps, pr = m.area_head_m2, m.area_rod_m2, m.supply_pressure_pa, m.return_pressure_pa
    v1, v2 = m.volume_head_m3 + a1 * x, m.volume_rod_m3 - a2 * x
    d1, d2 = (ps - p1, p2 - pr) if xv >= 0 else (p1 - pr, ps - p2)
    q1 = kq * xv * math.sqrt(max(d1, 1e5))  # drops floored at 0.1 MPa (docs/controller.md)
    q2 = kq * xv * math.sqrt(max(d2, 1e5))
    dp = p1 - p2
    want_rate = (beta / v1 * (-a1 * v + q1 - ctm * dp - ce1 * (p1 - pr)),
                 beta / v2 * (a2 * v - q2 + ctm * dp - ce2 * (p2 - pr)))
    bmax = m.bulk_modulus_pa.max
    dq = m.flow_uncertainty_fraction * m.flow_gain_m3_per_s_sqrt_pa.nominal * math.sqrt(
        m.rated_pressure_drop_pa)
    ev = cfg.fdi.residuals.velocity_error_bound_m_per_s
    want_ebar = (
        (wb * beta * (a1 * abs(v) + abs(q1)) + wq * beta * abs(q1)
         + bmax * (wl * abs(dp) + we1 * abs(p1 - pr) + dq + a1 * ev)) / v1,
        (wb * beta * (a2 * abs(v) + abs(q2)) + wq * beta * abs(q2)
         + bmax * (wl * abs(dp) + we2 * abs(p2 - pr) + dq + a2 * ev)) / v2)
    rate, ebar = _first_sample(cfg, consts[0], (x, p1, p2, v, xv), row)
    # (x_hat - y) / T of a ~MPa reading: round-off ~1e-9 of y / T relative to the rate
    for got, want, y in zip(rate[:2], want_rate, (p1, p2), strict=True):
        assert got == pytest.approx(want, rel=1e-6, abs=1e-9 * y / T)
    np.testing.assert_allclose(ebar[:2], want_ebar, rtol=1e-9)


UNIT = st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0))  # corners often
SIGNED = st.one_of(st.sampled_from([-1.0, 1.0]), st.floats(-1.0, 1.0))


@settings(max_examples=300, deadline=None)
@given(**STATES, truth=st.lists(UNIT, min_size=9, max_size=9),
       errs=st.lists(SIGNED, min_size=3, max_size=3), balanced=st.booleans())
def test_fixed_bounds_cover_every_plant_in_the_uncertainty_sets(cfg: ServiceConfig, consts, x,
                                                                p1, p2, v, xv, truth, errs,
                                                                balanced) -> None:
    """The fixed variant's e_bar is a bound of |true rate - model rate| for any true plant
    inside the service's sets (beta_e, k_q, C_tm, C_em1, C_em2, m, b, F_c, lumped force),
    a flow error up to 2 % of rated flow and a velocity-estimate error up to eps_v (the
    pressure channels; the velocity channel gets the true velocity). Land drops >= 0.2 MPa
    here (the model floors them at 0.1 MPa, which the bound does not cover). ``balanced``:
    A1 P1 = A2 P2, where the mass term of the velocity bound (which has 2x slack at m_min)
    vanishes and the damping and force terms are seen alone (a bound divided by the nominal
    instead of the minimum mass, or without F_c max, fails there)."""
    m = cfg.model
    if balanced:
        p2 = min(p1 * m.area_head_m2 / m.area_rod_m2, 6.8e6)
        p1 = p2 * m.area_rod_m2 / m.area_head_m2
    sets = (m.bulk_modulus_pa, m.flow_gain_m3_per_s_sqrt_pa, m.internal_leakage_m3_per_s_pa,
            m.external_leakage_1_m3_per_s_pa, m.external_leakage_2_m3_per_s_pa, m.mass_kg,
            m.viscous_damping_n_s_per_m, m.coulomb_friction_n, m.lumped_force_n)
    beta, kq, ctm, ce1, ce2, mass, damp, fc, d = (s.min + f * (s.max - s.min)
                                                  for s, f in zip(sets, truth, strict=True))
    dq = m.flow_uncertainty_fraction * m.flow_gain_m3_per_s_sqrt_pa.nominal * math.sqrt(
        m.rated_pressure_drop_pa)
    v_true = v + errs[0] * cfg.fdi.residuals.velocity_error_bound_m_per_s
    a1, a2, ps, pr = m.area_head_m2, m.area_rod_m2, m.supply_pressure_pa, m.return_pressure_pa
    v1, v2 = m.volume_head_m3 + a1 * x, m.volume_rod_m3 - a2 * x
    d1, d2 = (ps - p1, p2 - pr) if xv >= 0 else (p1 - pr, ps - p2)
    dp = p1 - p2
    true_rate = (
        beta / v1 * (-a1 * v_true + kq * xv * math.sqrt(d1) - ctm * dp - ce1 * (p1 - pr)
                     + errs[1] * dq),
        beta / v2 * (a2 * v_true - kq * xv * math.sqrt(d2) + ctm * dp - ce2 * (p2 - pr)
                     + errs[2] * dq))
    mc, fixed = consts
    rate, ebar = _first_sample(cfg, mc, (x, p1, p2, v, xv), fixed)
    for i in range(2):
        assert abs(true_rate[i] - rate[i]) <= ebar[i] * (1 + 1e-9) + 1e-9 * (p1, p2)[i] / T
    rate_v, ebar_v = _first_sample(cfg, mc, (x, p1, p2, v_true, xv), fixed)
    fp = a1 * p1 - a2 * p2
    accel_true = (fp - damp * v_true - fc * math.tanh(v_true / m.coulomb_smoothing_m_per_s) + d
                  + errs[1] * m.force_uncertainty_n) / mass
    assert abs(accel_true - rate_v[2]) <= ebar_v[2] * (1 + 1e-9) + 1e-6


def test_velocity_bound_covers_the_corners_of_the_mechanical_sets(cfg: ServiceConfig,
                                                                  consts) -> None:
    """The same for the velocity channel at every corner of (m, b, F_c, lumped force,
    force uncertainty), where the random draws above seldom go: 32 corners x 5 velocities x
    a balanced (A1 P1 = A2 P2) and an unbalanced pressure pair. Measured: the largest
    |error| / bound is 0.83 (balanced, m = 30 kg, F_c = 100 N, the forces against the
    motion); dividing the damping and force terms by the nominal instead of the minimum
    mass (bound x 0.75) fails here."""
    m = cfg.model
    mc, fixed = consts
    a1, a2, vc = m.area_head_m2, m.area_rod_m2, m.coulomb_smoothing_m_per_s
    sets = (m.mass_kg, m.viscous_damping_n_s_per_m, m.coulomb_friction_n, m.lumped_force_n)
    worst = 0.0
    for corner in itertools.product(*((s.min, s.max) for s in sets),
                                    (-m.force_uncertainty_n, m.force_uncertainty_n)):
        mass, damp, fc, d, delta = corner
        for v in (-0.3, -0.05, 0.0, 0.05, 0.3):
            for p1, p2 in ((2.0e6, 2.0e6 * a1 / a2), (5.0e6, 1.0e6)):
                rate, ebar = _first_sample(cfg, mc, (0.0, p1, p2, v, 0.0), fixed)
                fp = a1 * p1 - a2 * p2
                accel = (fp - damp * v - fc * math.tanh(v / vc) + d + delta) / mass
                worst = max(worst, abs(accel - rate[2]) / ebar[2])
    assert worst <= 1.0, worst
    assert worst > 0.5  # the corners do reach the bound's order (it is not vacuous here)


# --- the pressure reconstructions of the monitor, on the simulator's true states --------------


def _drive(cfg: ServiceConfig, mc: np.ndarray, overrides: PlantOverrides, coef: np.ndarray,
           external: float = 0.0, seconds: float = 3.0) -> tuple[np.ndarray, int]:
    """residuals_step with the monitor's model constants and the given coefficient rows,
    on the TRUE position, pressures, velocity and spool of the simulator (no sensor noise:
    the noise band is set to 0, so only the model-error bound rho is tested). Returns the
    max |r| / rho per variant and channel (after the first sample) and the alarm bits."""
    plant = load_plant().with_overrides(overrides)
    h = dataclasses.replace(plant.hydraulics, external_leakage_1_m3_per_s_pa=external,
                            external_leakage_2_m3_per_s_pa=external)
    sim = Simulator(dataclasses.replace(plant, hydraulics=h), 1)
    nv = coef.shape[0]
    ps, vs = arsr.fresh(nv, 2), arsr.fresh(nv)
    pg = arsr.gains(cfg.fdi.residuals.arsr_gain_per_s, T, 0.0, cfg.fdi.residuals.persistence_samples)
    vg = arsr.gains(cfg.fdi.residuals.velocity_arsr_gain_per_s, T, 1.0, cfg.fdi.residuals.persistence_samples)
    worst = np.zeros((nv, 2))
    flags = 0
    for k in range(round(seconds / T)):
        s = sim.state
        flags |= arsr.residuals_step(s.position_m, s.p1_pa, s.p2_pa, s.velocity_m_per_s, s.spool,
                                  mc, coef, ps, vs, pg, vg, math.inf)
        if k > 0:
            worst = np.maximum(worst, np.abs(ps[:, :, arsr.RES]) / ps[:, :, arsr.THR])  # band 0: THR = rho
        sim.step(0.3 * math.sin(2 * math.pi * 0.7 * k * T) - 20.0 * s.position_m)
    return worst, flags


CORNERS = list(itertools.product((1.4e8, 2.8e8), (0.9, 1.1), (0.0, 5e-13), (0.0, 2e-13)))


@pytest.mark.slow
def test_worst_case_threshold_holds_at_every_corner_of_the_uncertainty_set(
        cfg: ServiceConfig, consts) -> None:
    """The fixed variant's bound is built for every plant inside the service's sets: at all
    16 corners (beta_e, k_q, C_tm, C_em1 = C_em2) the reconstruction of the true states
    stays inside rho. Measured max |r| / rho: 0.29 (0.15-0.29 over the corners); a sign or
    a factor error in the model or a missing |.| in the bound makes it exceed 1."""
    mc, fixed = consts
    coef = np.ascontiguousarray(fixed[None, :])
    for beta, kq, ctm, cem in CORNERS:
        worst, flags = _drive(cfg, mc, PlantOverrides(bulk_modulus_pa=beta, flow_gain_factor=kq,
                                                  internal_leakage_m3_per_s_pa=ctm), coef, cem)
        assert worst.max() < 1.0 and not flags & 1, (beta, kq, ctm, cem, worst)


def test_a_model_mismatch_beyond_the_bound_leaves_the_threshold(cfg: ServiceConfig,
                                                               consts) -> None:
    """Two models: the fixed worst-case one, and the exact one (the plant's true
    parameters, widths 0: rho is only the flow-uncertainty and velocity-error part). On the
    healthy plant both hold (measured max |r| / rho: fixed 0.026, exact 0.070); a leakage
    beyond each bound leaves it and alarms: 5e-12 (L1) beyond the exact model's (measured
    1.71; the fixed one's bound covers it, 0.77: why the fixed variant misses L1), 2e-11 (L2)
    beyond the fixed one's (measured 1.47)."""
    mc, fixed = consts
    exact = fixed.copy()
    exact[2] = load_plant().hydraulics.internal_leakage_m3_per_s_pa  # the plant's C_tm
    exact[5:] = 0.0
    coef = np.ascontiguousarray(np.array([fixed, exact]))
    healthy, flags = _drive(cfg, mc, PlantOverrides(), coef)
    assert healthy.max() < 1.0 and not flags & arsr.ALARMS, healthy
    l1, flags = _drive(cfg, mc, PlantOverrides(internal_leakage_m3_per_s_pa=5e-12), coef)
    assert l1[1].max() > 1.2 and flags & (1 << 2), l1  # exact model: out, alarm
    assert l1[0].max() < 1.0 and not flags & 1, l1  # inside the worst case
    l2, flags = _drive(cfg, mc, PlantOverrides(internal_leakage_m3_per_s_pa=2e-11), coef)
    assert l2[0].max() > 1.2 and flags & 1, l2


def test_adaptive_thresholds_stay_below_the_worst_case_ones_on_a_healthy_run(
        cfg: ServiceConfig) -> None:
    """Both variants side by side in the closed loop (healthy, seeded draw of the plant):
    once a batch-LS window is accepted the adaptive widths min(set width, max(k_sigma sd,
    floor)) are below the full ones, so the pressure thresholds are too. This is measured,
    not a theorem: the adaptive model also uses beta_hat and k_q_hat (up to 1.4 / 1.1 x
    nominal), so with a poor confidence (k_sigma sd > 40 % of beta_n) and beta_hat >
    beta_n it could exceed the fixed one. Measured over seeds 1-6 x 10 s: never above,
    median ratio ~0.2 (min 0.15); the velocity channel is the same in both."""
    from ehfdi.evaluation import draw_plant
    from ehfdi.scenario import load_scenario
    from service.device import Measurement
    from service.pipeline import Pipeline

    c = dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, compare_variants=True),
                            trajectory=load_scenario("healthy").trajectory)
    pipe = Pipeline(c)
    mon = pipe.monitor
    assert mon is not None
    ia, jf = mon.variants.index("adaptive"), mon.variants.index("fixed")
    sim = Simulator(load_plant().with_overrides(draw_plant(3)), 3)
    pending, ratios = 0.0, []
    for _ in range(4000):
        r = sim.measure()
        out = pipe.step(sim.t_s, Measurement(r.position_m, r.p1_pa, r.p2_pa))
        pipe.set_supply_pressure(sim.t_s, sim.supply_reading_pa())  # the node's transducer
        sim.step(pending)
        pending = out.command
        if mon.est.accepted_windows:
            ratios.append(mon.pstate[ia, :, arsr.THR] / mon.pstate[jf, :, arsr.THR])
    q = np.array(ratios)
    assert q.shape[0] > 3000  # the first window is accepted within the first second
    assert np.all(q <= 1.0 + 1e-12)
    assert np.median(q) < 0.5  # and narrowed for real (measured 0.2)
