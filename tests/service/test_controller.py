"""Service model and ARC math: derivative checks against the simulator's right-hand side
and finite differences, projection bounds under adversarial input, observer poles."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.arc import ArcController, _step
from service.config import ServiceConfig, load_service_config
from service.model import TH_BETA, TH_Q, ScaledModel
from service.trajectory import Trajectory, TrajectoryConfig, TrajectoryPoint
from service.velocity import VelocityObserver
from sim_node.params import PlantConfig, to_array
from sim_node.plant import rhs


@pytest.fixture(scope="module")
def cfg(cfg: ServiceConfig) -> ServiceConfig:
    """The shared config with adaptation at every reference speed: these tests check the
    law itself; the rest gate (arc.adapt_min_speed_m_per_s) has a test of its own."""
    return dataclasses.replace(cfg, arc=dataclasses.replace(cfg.arc, adapt_min_speed_m_per_s=0.0))


@pytest.fixture(scope="module")
def model(cfg: ServiceConfig) -> ScaledModel:
    return ScaledModel(cfg.model, cfg.arc.pressure_scale_pa)


def _nominal_lossless_plant(plant: PlantConfig) -> np.ndarray:
    h = dataclasses.replace(plant.hydraulics, internal_leakage_m3_per_s_pa=0.0)
    return to_array(dataclasses.replace(plant, hydraulics=h))


@settings(max_examples=300, deadline=None)
@given(x1=st.floats(-0.09, 0.09), x2=st.floats(-0.3, 0.3), p1=st.floats(0.5e6, 6.5e6),
       p2=st.floats(0.5e6, 6.5e6), u=st.floats(-1.0, 1.0))
def test_model_matches_simulator_rhs(plant, model: ScaledModel, x1, x2, p1, p2, u) -> None:
    """(M1), (M2) at nominal parameters against sim_node.plant.rhs (spool at x_v = u)."""
    p = _nominal_lossless_plant(plant)
    _, acc, dp1, dp2, _, _ = rhs(x1, x2, p1, p2, u, 0.0, u, 0.0, p)
    th = model.theta.nominal
    pl = model.load_pressure(p1, p2)
    assert model.acceleration(th, pl, x2) * th[0] == pytest.approx(acc * th[0], abs=1e-9)
    pl_dot = (dp1 - model.abar * dp2) / model.sc
    g = model.flow_gain(x1, p1, p2, u >= 0.0)
    motion, valve = -th[TH_BETA] * model.f_v(x1) * x2, th[TH_Q] * g * u
    want = motion + valve
    # the simulator regularises the square root (10 kPa linear region): it moves the valve
    # term by up to ~1e-4 of itself at a 0.5 MPa drop. The rate can be a small difference
    # of the two terms, so the tolerance scales with them (a wrong sign or factor would be
    # of their size)
    assert pl_dot == pytest.approx(want, rel=3e-3, abs=5e-4 * (abs(motion) + abs(valve)) + 1e-6)


@settings(max_examples=200, deadline=None)
@given(x1=st.floats(-0.09, 0.09), x2=st.floats(-0.3, 0.3), p1=st.floats(1.0e6, 6.0e6),
       p2=st.floats(1.0e6, 6.0e6), u=st.floats(-1.0, 1.0), leaky=st.booleans())
def test_prediction_rates_match_simulator_rhs(plant, model: ScaledModel, x1, x2, p1, p2, u,
                                              leaky) -> None:
    """The delay prediction's pressure rates are the plant's (nominal, x_v = u), internal
    leakage included when it is passed (land drops >= 0.5 MPa: the simulator regularises
    the square root near zero drop, see above)."""
    ctm = 3e-12 if leaky else 0.0
    h = dataclasses.replace(plant.hydraulics, internal_leakage_m3_per_s_pa=ctm)
    p = to_array(dataclasses.replace(plant, hydraulics=h))
    _, acc, dp1, dp2, _, _ = rhs(x1, x2, p1, p2, u, 0.0, u, 0.0, p)
    th = model.theta.nominal
    t = 1e-3
    y1, y2, q1, q2 = model.predict(th, x1, x2, p1, p2, u, acc, t, model.beta_n * ctm)
    assert y2 == pytest.approx(x2 + t * acc) and y1 == pytest.approx(x1 + t * x2 + 0.5 * t * t * acc)
    # a rate can be a small difference of the valve and piston terms (1e-3 of them seen):
    # the tolerance scales with the terms, where a wrong sign or factor would show, by the
    # simulator's square-root regularisation (~2.5e-5 of the valve term at a 1 MPa drop)
    _, _, m1, m2, _, _ = rhs(x1, x2, p1, p2, 0.0, 0.0, 0.0, 0.0, p)  # without the valve
    for got, want, motion in (((q1 - p1) / t, dp1, m1), ((q2 - p2) / t, dp2, m2)):
        terms = abs(motion) + abs(want - motion)
        assert got == pytest.approx(want, rel=3e-3, abs=5e-4 * terms + 1e-6)


def _ref(t: float) -> TrajectoryPoint:
    return Trajectory(TrajectoryConfig(taper_s=0.0)).sample(t)


@pytest.mark.parametrize("kind", ["sine", "point_to_point"])
def test_trajectory_derivatives_match_finite_differences(kind: str) -> None:
    tr = Trajectory(TrajectoryConfig(kind=kind, taper_s=1.0, move_s=0.8, dwell_s=0.5))
    h = 1e-6
    for t in np.linspace(0.05, 3.9, 40):
        a, b, c = tr.sample(t - h), tr.sample(t), tr.sample(t + h)
        assert (c.position_m - a.position_m) / (2 * h) == pytest.approx(b.velocity_m_per_s, abs=1e-6)
        assert (c.velocity_m_per_s - a.velocity_m_per_s) / (2 * h) == pytest.approx(
            b.acceleration_m_per_s2, abs=1e-5)
        assert (c.acceleration_m_per_s2 - a.acceleration_m_per_s2) / (2 * h) == pytest.approx(
            b.jerk_m_per_s3, abs=1e-3, rel=1e-5)


def test_the_commissioning_run_is_smooth_bounded_and_rest_to_rest() -> None:
    """Every derivative matches finite differences across the whole run, including the
    sweep's tapers and the seams between segments; position and velocity stay within
    their bounds; it starts and ends at rest at 0."""
    cfg = TrajectoryConfig(kind="commissioning", amplitude_m=0.04, sweep_s=8.0, taper_s=1.0,
                           slow_move_s=3.0, move_s=0.5, dwell_s=0.5, max_velocity_m_per_s=0.12)
    tr = Trajectory(cfg)
    assert tr.duration_s is not None and tr.duration_s > 8.0 + 3 * 3.0
    h = 1e-6
    for t in np.linspace(0.01, tr.duration_s - 0.01, 3001):
        a, b, c = tr.sample(t - h), tr.sample(t), tr.sample(t + h)
        assert abs(b.position_m) <= cfg.amplitude_m + 1e-12
        assert abs(b.velocity_m_per_s) <= cfg.max_velocity_m_per_s * 1.05  # tapers add w' x
        assert (c.position_m - a.position_m) / (2 * h) == pytest.approx(b.velocity_m_per_s, abs=1e-6)
        assert (c.velocity_m_per_s - a.velocity_m_per_s) / (2 * h) == pytest.approx(
            b.acceleration_m_per_s2, abs=1e-5)
        assert (c.acceleration_m_per_s2 - a.acceleration_m_per_s2) / (2 * h) == pytest.approx(
            b.jerk_m_per_s3, abs=2e-3, rel=1e-5)
    for t in (0.0, tr.duration_s, tr.duration_s + 5.0):
        assert tr.sample(t) == (0.0, 0.0, 0.0, 0.0)
    # it reaches both ends of the excursion (fast moves) and moves slowly (slow moves)
    xs = [tr.sample(t) for t in np.linspace(0.0, tr.duration_s, 20001)]
    assert max(p.position_m for p in xs) == pytest.approx(cfg.amplitude_m, rel=1e-6)
    assert min(p.position_m for p in xs) == pytest.approx(-cfg.amplitude_m, rel=1e-6)


def test_alpha2_partials_match_finite_differences(cfg: ServiceConfig, model: ScaledModel) -> None:
    arc = ArcController(model, cfg.arc, cfg.runtime.period_s)
    rng = np.random.default_rng(0)
    for _ in range(50):
        th = model.theta.lower + rng.random(6) * (model.theta.upper - model.theta.lower)
        t, x1, x2 = rng.uniform(0, 2), rng.uniform(-0.05, 0.05), rng.uniform(-0.2, 0.2)
        _, _, _, _, da_dx1, da_dx2 = arc.alpha2_terms(_ref(t), x1, x2, th)
        h = 1e-7
        f = lambda t_, x1_, x2_, th=th: arc.alpha2_terms(_ref(t_), x1_, x2_, th)[3]  # noqa: E731
        assert (f(t, x1 + h, x2) - f(t, x1 - h, x2)) / (2 * h) == pytest.approx(da_dx1, rel=1e-5)
        assert (f(t, x1, x2 + h) - f(t, x1, x2 - h)) / (2 * h) == pytest.approx(da_dx2, rel=1e-4)
        ht = 1e-6
        dt_num = (f(t + ht, x1, x2) - f(t - ht, x1, x2)) / (2 * ht)
        assert dt_num == pytest.approx(arc.alpha2_dt(_ref(t), th), rel=1e-4, abs=1e-3)


def test_alpha2_total_derivative_along_a_motion(cfg: ServiceConfig, model: ScaledModel) -> None:
    """d alpha2/dt along x1(t), x2(t) = chain rule with the true x2' (no estimate error)."""
    arc = ArcController(model, cfg.arc, cfg.runtime.period_s)
    th = model.theta.nominal
    x1 = lambda t: 0.04 * math.sin(2.0 * t) + 0.001  # noqa: E731
    x2 = lambda t: 0.08 * math.cos(2.0 * t)  # noqa: E731
    x2dot = lambda t: -0.16 * math.sin(2.0 * t)  # noqa: E731
    h = 1e-6
    for t in np.linspace(0.1, 3.0, 20):
        a = lambda s: arc.alpha2_terms(_ref(s), x1(s), x2(s), th)[3]  # noqa: E731
        num = (a(t + h) - a(t - h)) / (2 * h)
        _, _, _, _, dx1, dx2 = arc.alpha2_terms(_ref(t), x1(t), x2(t), th)
        ana = dx1 * x2(t) + dx2 * x2dot(t) + arc.alpha2_dt(_ref(t), th)
        assert num == pytest.approx(ana, rel=1e-4, abs=1e-3)


def test_command_sign_follows_alpha3_and_is_continuous(cfg: ServiceConfig, model: ScaledModel) -> None:
    """u = alpha3 / (thq G(sign alpha3)): no jump when alpha3 crosses zero. The sweep of P1
    (10 Pa steps) takes alpha3 through zero at P1 = 2.00225 MPa (it used to end just before,
    at alpha3 = +0.078, so neither the sign nor the switch was exercised). Measured with
    the gains of config/service.yaml (k1 60, k2s 30): the command changes by 1.57e-6 per
    step on one side of the switch and 1.22e-6 on the other (the other land's G), nothing
    more at the switch; bound 1.5x the larger."""
    arc = ArcController(model, dataclasses.replace(cfg.arc, adapt=False), cfg.runtime.period_s)
    ref = TrajectoryPoint(0.0, 0.0, 0.0, 0.0)
    us, alpha3 = [], []
    for p1 in np.linspace(1.998e6, 2.006e6, 801):
        out = arc.step(ref, 0.0, 0.0, p1, 3.39e6, 1)
        us.append(out.command)
        alpha3.append(out.alpha3)
        assert math.copysign(1.0, out.command) == math.copysign(1.0, out.alpha3) or out.command == 0
    assert min(alpha3) < -1.0 and max(alpha3) > 1.0  # both lands: the switch is crossed
    assert np.max(np.abs(np.diff(us))) < 2.4e-6  # smooth through the land switch


@settings(max_examples=300, deadline=None)
@given(x1=st.floats(-0.09, 0.09), x2=st.floats(-0.3, 0.3), p1=st.floats(0.2e6, 6.8e6),
       p2=st.floats(0.2e6, 6.8e6), t=st.floats(0.0, 4.0), frac=st.lists(
           st.floats(0.0, 1.0), min_size=6, max_size=6), leak=st.floats(0.0, 20.0))
def test_compiled_step_is_the_checked_control_law(cfg, model, x1, x2, p1, p2, t, frac,
                                                  leak) -> None:
    """ArcController.step (compiled) against C1-C6 written with the Python terms whose
    derivatives the tests above check: z's, alpha's, command, u_Ra and the projected
    gradient update."""
    arc = ArcController(model, cfg.arc, cfg.runtime.period_s)
    lo, hi = model.theta.lower, model.theta.upper
    th = lo + np.array(frac) * (hi - lo)
    arc.theta_hat = th.copy()
    if leak > 0.0:
        arc.start_leakage_compensation(leak, 50.0, 0.0)
        arc.compensation.blend = 1.0  # type: ignore[union-attr]
        arc.compensation.blend_step = 0.0  # type: ignore[union-attr]
    ref = Trajectory(cfg.trajectory).sample(t)
    out = arc.step(ref, x1, x2, p1, p2, 1)
    c = cfg.arc
    z1, z2, x2eq_dot, alpha2, da1, da2 = arc.alpha2_terms(ref, x1, x2, th)
    pl = model.load_pressure(p1, p2)
    z3 = pl - alpha2
    alpha2_dot = da1 * x2 + da2 * model.acceleration(th, pl, x2) + arc.alpha2_dt(ref, th)
    sf, _ = model.friction_shape(x2)
    if c.alpha2_with_adaptation and c.adapt:
        # d alpha2/d theta = phi2 = (x2eq', x2, S_f, -1, 0, 0) and theta_hat' = -Gamma tau
        # unprojected, tau = phi2 z2 + w3 phi3 z3 with phi2 . phi3 = 0 componentwise
        phi2 = np.array((x2eq_dot, x2, sf, -1.0, 0.0, 0.0))
        alpha2_dot -= float(phi2 @ (np.array(c.adaptation_rates) * phi2)) * z2
    fv = model.f_v(x1)
    alpha3 = th[TH_BETA] * fv * x2 + alpha2_dot - z2 / c.w3 - c.k3s * z3
    v1, v2 = model.volumes(x1)
    lam = model.beta_n * 1e-12 * (1.0 / v1 + model.abar / v2) * (p1 - p2) / model.sc
    alpha3 += leak * lam
    g = model.flow_gain(x1, p1, p2, alpha3 >= 0.0)
    u_free = alpha3 / (th[TH_Q] * g)
    u = min(max(u_free, -1.0), 1.0)
    for got, want in ((out.z1, z1), (out.z2, z2), (out.z3, z3), (out.alpha2, alpha2),
                      (out.alpha3, alpha3), (out.command, u), (arc.u_r, leak * lam / (th[TH_Q] * g))):
        assert got == pytest.approx(want, rel=1e-9, abs=1e-12)
    if u == u_free:
        tau = np.array((x2eq_dot * z2, x2 * z2, sf * z2, -z2, c.w3 * fv * x2 * z3,
                        -c.w3 * g * u * z3))
        want_th = np.clip(th - cfg.runtime.period_s * np.array(c.adaptation_rates) * tau, lo, hi)
        np.testing.assert_allclose(arc.theta_hat, want_th, rtol=1e-12, atol=1e-15)
    else:  # saturated: adaptation held
        np.testing.assert_array_equal(arc.theta_hat, th)


FAST = (1e3, 1e3, 1e3, 1e4, 1e3, 1e3)  # adaptation rates that leave the set in one step


def _unprojected(arc: ArcController, ref: TrajectoryPoint, x1: float, x2: float, p1: float,
                 p2: float, dt: float) -> np.ndarray:
    """The gradient step of (C6) without the projection: the compiled law with unbounded
    sets (its gradient is checked against the Python terms above)."""
    free = np.empty(arc.theta_hat.size)
    _step(arc._consts, arc.theta_hat.copy(), ref.position_m, ref.velocity_m_per_s,
          ref.acceleration_m_per_s2, ref.jerk_m_per_s3, x1, x2, p1, p2, 0.0, False, True, dt,
          arc.gamma, np.full(free.size, -np.inf), np.full(free.size, np.inf), free)
    return free


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.2, 0.2), st.floats(-5.0, 5.0), st.floats(0.0, 1e7),
                          st.floats(0.0, 1e7), st.floats(0.0, 5.0)), min_size=1, max_size=60),
       st.booleans(), st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6))
def test_projection_is_the_clip_of_the_gradient_step_under_adversarial_input(
        cfg, model, samples, fast, truth) -> None:
    """Discontinuous projection in discrete time: each adapted estimate is exactly the
    unprojected gradient step clipped into its set (not merely "in bounds", which the clip
    makes true whatever it clips), and it never ends farther from any parameter vector of
    the set than the unprojected step (the discrete form of theta~^T (Gamma^-1 Proj(.) +
    tau) <= 0: projection never increases V). Adversarial states, configured and very fast
    rates; saturated samples do not adapt."""
    c = dataclasses.replace(cfg.arc, adaptation_rates=FAST) if fast else cfg.arc
    arc = ArcController(model, c, cfg.runtime.period_s)
    tr = Trajectory(cfg.trajectory)
    lo, hi = model.theta.lower, model.theta.upper
    theta = lo + np.array(truth) * (hi - lo)
    for x1, x2, p1, p2, t in samples:
        ref, before = tr.sample(t), arc.theta_hat.copy()
        free = _unprojected(arc, ref, x1, x2, p1, p2, 3 * cfg.runtime.period_s)
        out = arc.step(ref, x1, x2, p1, p2, 3)
        assert math.isfinite(out.command) and (not out.saturated or abs(out.command) == 1.0)
        if out.saturated:
            np.testing.assert_array_equal(arc.theta_hat, before)
            continue
        np.testing.assert_array_equal(arc.theta_hat, np.clip(free, lo, hi))
        assert np.all(np.abs(arc.theta_hat - theta) <= np.abs(free - theta))


def test_projection_engages_under_adversarial_input(cfg, model) -> None:
    """The test above is not vacuous: with the fast rates the adapted steps of this seeded
    sequence (states near the reference, load pressures within +-10 bar) leave the set
    before the projection (measured: 324 of 324 adapted steps of 400 samples), so the clip
    is what keeps the estimates in; each such estimate ends exactly on the bound it
    crossed."""
    lo, hi = model.theta.lower, model.theta.upper
    rng = np.random.default_rng(2)
    arc = ArcController(model, dataclasses.replace(cfg.arc, adaptation_rates=FAST),
                        cfg.runtime.period_s)
    tr = Trajectory(cfg.trajectory)
    engaged = adapted = 0
    for _ in range(400):
        ref = tr.sample(rng.uniform(0.0, 5.0))
        x1 = ref.position_m + rng.uniform(-2e-3, 2e-3)
        x2 = ref.velocity_m_per_s + rng.uniform(-0.05, 0.05)
        p2 = rng.uniform(1e6, 6e6)
        p1 = model.abar * p2 + rng.uniform(-1e6, 1e6)
        free = _unprojected(arc, ref, x1, x2, p1, p2, 3 * cfg.runtime.period_s)
        if arc.step(ref, x1, x2, p1, p2, 3).saturated:
            continue
        adapted += 1
        below, above = free < lo, free > hi
        if (below | above).any():
            engaged += 1
            assert np.all(arc.theta_hat[below] == lo[below])
            assert np.all(arc.theta_hat[above] == hi[above])
    assert adapted > 300 and engaged > 0.9 * adapted, (adapted, engaged)


def test_velocity_observer_poles_and_convergence() -> None:
    obs = VelocityObserver(300.0, 1e-3)
    p = math.exp(-0.3)
    a = np.array([[1.0, 1e-3], [0.0, 1.0]])
    lc = np.array([[obs.l1, 0.0], [obs.l2, 0.0]])
    eig = np.linalg.eigvals((np.eye(2) - lc) @ a)
    assert np.allclose(eig, [p, p], atol=1e-6)
    # known motion x = 0.05 sin(pi t), exact acceleration: the estimate converges to v
    obs.reset(0.0)
    for k in range(1, 2000):
        t = k * 1e-3
        v = obs.update(0.05 * math.sin(math.pi * t), -0.05 * math.pi**2 * math.sin(math.pi * t))
    # measured: -4.69e-6 m/s at the end (the largest |error| of the last 0.5 s); 1.5x
    assert v == pytest.approx(0.05 * math.pi * math.cos(math.pi * t), abs=7e-6)


def test_adaptation_rests_while_the_reference_is_at_rest(model: ScaledModel) -> None:
    """arc.adapt_min_speed_m_per_s (config/service.yaml): with the reference slower than the
    gate the estimates do not move however large the errors (a standing error at rest is
    stiction and leakage the model does not hold, not information on theta); above it the
    same state adapts."""
    gated = dataclasses.replace(load_service_config().arc, adapt_min_speed_m_per_s=0.005)
    arc = ArcController(model, gated, 1e-3)
    before = arc.theta_hat.copy()
    for _ in range(200):
        arc.step(TrajectoryPoint(0.0, 0.004, 0.0, 0.0), 2e-4, 0.0, 2.0e6, 3.4e6, 1)
    assert np.array_equal(arc.theta_hat, before)
    for _ in range(200):
        arc.step(TrajectoryPoint(0.0, 0.006, 0.0, 0.0), 2e-4, 0.0, 2.0e6, 3.4e6, 1)
    assert not np.array_equal(arc.theta_hat, before)
