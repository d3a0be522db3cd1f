"""The leakage-compensation adaptation law of the fault-accommodating ARC (seed Theorem 2,
eqs 20-24; docs/accommodation.md, "Leakage"): its regressor is the plant's leakage term, its
sign cancels the leakage's cross term in the Lyapunov function, and in the closed loop the
adapted theta_4f moves towards the true leakage from below and from above.

    PLbar' = ... - theta_4f Lambda,   Lambda = beta_n 1e-12 (1/V1 + Abar/V2)(P1 - P2) / S_c
    u_Ra = theta_4f_hat Lambda / (theta_q_hat G)  =>  z3' = ... + (theta_4f_hat - theta_4f) Lambda
    theta_4f_hat' = -gamma_4f w3 z3 Lambda, projected into [0, theta_4f_max]
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.arc import ArcController
from service.config import ServiceConfig
from service.device import Measurement
from service.model import ScaledModel
from service.pipeline import Pipeline
from service.trajectory import Trajectory
from sim_node.params import PlantConfig, PlantOverrides, load_plant, to_array
from sim_node.plant import rhs

THETA_MAX = 50.0  # theta_4f of the maximum tolerable leakage 5e-11 at beta_n


@pytest.fixture(scope="module")
def cfg(cfg: ServiceConfig) -> ServiceConfig:
    """The shared config with adaptation at every reference speed: these tests check the
    law itself; the rest gate (arc.adapt_min_speed_m_per_s) has a test of its own."""
    return dataclasses.replace(cfg, arc=dataclasses.replace(cfg.arc, adapt_min_speed_m_per_s=0.0))


@pytest.fixture(scope="module")
def model(cfg: ServiceConfig) -> ScaledModel:
    return ScaledModel(cfg.model, cfg.arc.pressure_scale_pa)


def _plant_leak_term(plant: PlantConfig, model: ScaledModel, x1: float, x2: float, p1: float,
                     p2: float) -> float:
    """d PLbar' / d theta_4f of the SIMULATOR (sim_node.plant.rhs, beta_e = beta_n): the
    load-pressure rate with an internal leakage C minus the one without, per unit of
    theta_4f = beta_e C / (beta_n 1e-12). The derivation says this is -Lambda."""
    c = 1e-11
    rates = []
    for ctm in (0.0, c):
        h = dataclasses.replace(plant.hydraulics, internal_leakage_m3_per_s_pa=ctm,
                                bulk_modulus_pa=model.beta_n)
        p = to_array(dataclasses.replace(plant, hydraulics=h))
        _, _, dp1, dp2, _, _ = rhs(x1, x2, p1, p2, 0.0, 0.0, 0.0, 0.0, p)
        rates.append((dp1 - model.abar * dp2) / model.sc)
    theta_4f = model.beta_n * c / (model.beta_n * 1e-12)
    return (rates[1] - rates[0]) / theta_4f


def _arc(cfg: ServiceConfig, model: ScaledModel, theta_f: float, adapt: bool) -> ArcController:
    """An ARC with the leakage compensation fully blended in (no hand-over ramp)."""
    arc = ArcController(model, dataclasses.replace(cfg.arc, adapt=adapt), cfg.runtime.period_s)
    arc.gamma_leak = cfg.accommodation.leakage_adaptation_rate
    arc.start_leakage_compensation(theta_f, THETA_MAX, 0.0)
    return arc


STATES = dict(x1=st.floats(-0.09, 0.09), x2=st.floats(-0.3, 0.3), p1=st.floats(0.5e6, 6.5e6),
              p2=st.floats(0.5e6, 6.5e6), t=st.floats(0.0, 4.0))


@settings(max_examples=200, deadline=None)
@given(**STATES, theta=st.floats(0.0, THETA_MAX - 1.0))
def test_the_compensation_term_cancels_the_plants_leakage_term(cfg, model, plant, x1, x2, p1,
                                                                p2, t, theta) -> None:
    """What u_Ra adds to alpha3 per unit of theta_4f_hat (the compiled ARC, finite
    difference of its alpha3) equals minus what the leakage does to PLbar' per unit of
    theta_4f (the simulator): so theta_4f_hat = theta_4f removes the leakage from z3', and
    z3' is left with (theta_4f_hat - theta_4f) Lambda. A wrong sign of u_Ra, a missing
    volume or scale factor in Lambda, or u_Ra not added to alpha3 fails here."""
    ref = Trajectory(cfg.trajectory).sample(t)
    alpha3 = []
    for th in (theta, theta + 1.0):
        arc = _arc(cfg, model, th, adapt=False)
        alpha3.append(arc.step(ref, x1, x2, p1, p2).alpha3)
    lam_ctrl = alpha3[1] - alpha3[0]
    lam_plant = -_plant_leak_term(plant, model, x1, x2, p1, p2)
    assert lam_ctrl == pytest.approx(lam_plant, rel=1e-6, abs=1e-9 * abs(alpha3[0]))
    if abs(p1 - p2) > 1.0:  # (below, the rates' difference is round-off)
        assert np.sign(lam_plant) == np.sign(p1 - p2)  # the leak flows from the higher pressure


@settings(max_examples=300, deadline=None)
@given(t=st.floats(0.0, 4.0), dx=st.floats(-1e-3, 1e-3), dv=st.floats(-0.02, 0.02),
       p2=st.floats(1.0e6, 6.0e6), dpl=st.floats(-5e5, 5e5),
       theta_hat=st.one_of(st.sampled_from([0.0, THETA_MAX]), st.floats(0.0, THETA_MAX)),
       theta=st.floats(0.0, THETA_MAX))
def test_the_update_has_the_sign_that_cancels_the_leakage_in_v(cfg, model, plant, t, dx, dv,
                                                               p2, dpl, theta_hat,
                                                               theta) -> None:
    """One adaptation step of the compiled ARC against seed eq. (22) with the simulator's
    Lambda: theta_4f_hat moves by -dt gamma w3 z3 Lambda (then clipped into [0, max]), so it
    moves up exactly when z3 Lambda < 0. With theta~ = theta_4f_hat - theta_4f, the cross
    term the leakage puts into d/dt(w3 z3^2 / 2), w3 z3 theta~ Lambda, and d/dt(theta~^2 /
    (2 gamma)) = theta~ theta_hat' / gamma sum to zero for an unprojected step, and the
    projection only brings the estimate closer to any theta_4f in the set. States near the
    reference with a load pressure within +-5 bar (random states saturate the valve, where
    nothing adapts: then ~65 % of the examples adapt freely, ~30 % at a bound)."""
    ref = Trajectory(cfg.trajectory).sample(t)
    x1, x2 = ref.position_m + dx, ref.velocity_m_per_s + dv
    p1 = model.abar * p2 + dpl
    arc = _arc(cfg, model, theta_hat, adapt=True)
    out = arc.step(ref, x1, x2, p1, p2)
    assert arc.compensation is not None
    got = arc.compensation.theta_f
    if out.saturated:  # the adaptation is held while the command saturates
        assert got == theta_hat
        return
    dt, gamma, w3 = cfg.runtime.period_s, cfg.accommodation.leakage_adaptation_rate, cfg.arc.w3
    lam = -_plant_leak_term(plant, model, x1, x2, p1, p2)
    rate = -gamma * w3 * out.z3 * lam  # seed eq. (22), before the projection
    free = theta_hat + dt * rate
    assert got == pytest.approx(min(max(free, 0.0), THETA_MAX), rel=1e-9, abs=1e-12)
    if 0.0 < free < THETA_MAX and abs(rate * dt) > 1e-12:
        assert np.sign(got - theta_hat) == -np.sign(out.z3 * (p1 - p2))
        err = theta_hat - theta
        cross = w3 * out.z3 * err * lam  # from w3 z3 z3', z3' containing theta~ Lambda
        adapt = err * ((got - theta_hat) / dt) / gamma  # d/dt theta~^2 / (2 gamma)
        # (got - theta_hat) / dt carries the round-off of theta_hat (~1e-16 of it) / dt
        tol = (1e-9 * abs(cross) + abs(err) * 4e-16 * max(abs(theta_hat), 1.0) / dt / gamma
               + 1e-300)  # (theta_hat = theta to the last bits: both terms subnormal)
        assert cross + adapt == pytest.approx(0.0, abs=tol)
    assert abs(got - theta) <= abs(free - theta) + 1e-12


def _closed_loop(cfg: ServiceConfig, over: PlantOverrides, seed: int, theta0: float,
                 identified: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The service's pipeline on a leaky plant, FDI off, the leakage compensation started
    at 1 s with theta_4f_hat = theta0 (theta_beta, theta_q held at ``identified`` as after
    an isolation with band 0). Returns theta_4f_hat at 1, 2, ..., 6 s and, from 1 s on, the
    products z3 (P1 - P2) per sample."""
    c = dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, enabled=False))
    from ehfdi.scenario import load_scenario
    from sim_node.simulator import Simulator

    pipe = Pipeline(dataclasses.replace(c, trajectory=load_scenario("healthy").trajectory))
    arc = pipe.arc
    assert arc is not None
    arc.gamma_leak = cfg.accommodation.leakage_adaptation_rate
    sim = Simulator(load_plant().with_overrides(over), seed)
    pending, est, z3dp = 0.0, [], []
    for k in range(6000):
        if k == 1000:
            arc.start_leakage_compensation(theta0, THETA_MAX, 0.0, identified, 0.0)
        r = sim.measure()
        out = pipe.step(sim.t_s, Measurement(r.position_m, r.p1_pa, r.p2_pa))
        sim.step(pending)
        pending = out.command
        if k >= 1000:
            assert arc.compensation is not None
            z3dp.append(out.z3 * (r.p1_pa - r.p2_pa))
            if (k + 1) % 1000 == 0:
                est.append(arc.compensation.theta_f)
    return np.array([theta0, *est]), np.array(z3dp)


# (plant, seed, start as a multiple of the true theta_4f). The nominal plant and one seeded
# draw (ehfdi/evaluation.py draw_plant(1): beta_e 2.28e8, so theta_4f = 22.8), each with
# a leakage of 2e-11 (L2). Measured over these and draws 2, 3: from 0.5x and 1.5x the gap to
# the truth shrinks every second, never overshoots, and by 63-67 % in 5 s; started at the
# truth the estimate stays within 0.75 % of it (19.85-20.00).
CASES = [("nominal", 0.5), ("nominal", 1.5), ("draw1", 0.5), ("draw1", 1.5)]


def _plant(cfg: ServiceConfig, which: str) -> tuple[PlantOverrides, int, float, tuple[float, float]]:
    from ehfdi.evaluation import draw_plant

    over = PlantOverrides() if which == "nominal" else draw_plant(1)
    over = dataclasses.replace(over, internal_leakage_m3_per_s_pa=2e-11)
    beta_n = cfg.model.bulk_modulus_pa.nominal
    tb = (over.bulk_modulus_pa or load_plant().hydraulics.bulk_modulus_pa) / beta_n
    truth = tb * 2e-11 / 1e-12  # theta_4f = beta_e C_tm / (beta_n 1e-12)
    return over, 1, truth, (tb, tb * (over.flow_gain_factor or 1.0))


@pytest.mark.slow
@pytest.mark.parametrize(("which", "start"), CASES)
def test_adapted_leakage_moves_towards_the_true_leakage(cfg: ServiceConfig, which: str,
                                                        start: float) -> None:
    """Closed loop, true leakage larger (start 0.5x) or smaller (1.5x) than the estimate:
    the estimate moves up, resp. down, towards it, every second closer, without crossing
    it, and closes at least 42 % of the gap in 5 s (measured 63-67 %, margin 1.5x). The
    sign behind it: z3 (P1 - P2) averages negative when the estimate is low (so
    -gamma w3 z3 Lambda > 0) and positive when it is high."""
    over, seed, truth, identified = _plant(cfg, which)
    est, z3dp = _closed_loop(cfg, over, seed, start * truth, identified)
    gap = truth - est
    assert np.all(np.sign(gap) == np.sign(gap[0])), est  # no overshoot
    assert np.all(np.diff(np.abs(gap)) < 0), est  # closer every second
    assert abs(gap[-1]) <= (1.0 - 0.42) * abs(gap[0]), est
    assert np.sign(np.mean(z3dp)) == np.sign(start - 1.0)


def test_adapted_leakage_started_at_the_truth_stays_there(cfg: ServiceConfig) -> None:
    """Started at the true theta_4f = 20 (2e-11 at beta_n) the estimate stays within
    1.1 % of it for 5 s (measured: within 0.75 %, 19.85-20.00; margin 1.5x): the law has no
    bias that would walk it off the truth (a wrong Lambda, e.g. without the rod side's
    Abar / V2 term, leaves the loop with a leakage residue that it adapts to)."""
    over, seed, truth, identified = _plant(cfg, "nominal")
    est, _ = _closed_loop(cfg, over, seed, truth, identified)
    assert np.all(np.abs(est - truth) <= 0.011 * truth), est
