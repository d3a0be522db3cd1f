"""Plant model: physics sanity, derivative checks, RK4 order, physical bounds."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_node import params
from sim_node.params import PlantConfig, to_array
from sim_node.plant import integrate_period, rhs, rhs_vector, signed_sqrt


def _closed_valve_lossless(plant: PlantConfig) -> np.ndarray:
    h = dataclasses.replace(
        plant.hydraulics,
        internal_leakage_m3_per_s_pa=0.0,
        external_leakage_1_m3_per_s_pa=0.0,
        external_leakage_2_m3_per_s_pa=0.0,
    )
    return to_array(dataclasses.replace(plant, hydraulics=h))


def _reference_rhs(y: np.ndarray, u: float, f: float, p: np.ndarray) -> np.ndarray:
    """Seed eqs (1)-(5) written out independently (valid away from stops/relief/cavitation,
    |dP| >> flow_linear_region)."""
    x, v, p1, p2, xv, w = y
    friction = p[params.I_DAMP] * v + p[params.I_FC] * math.tanh(v / p[params.I_VC])
    force = p1 * p[params.I_A1] - p2 * p[params.I_A2] - friction + f
    v1 = p[params.I_VH1] + p[params.I_A1] * x
    v2 = p[params.I_VH2] - p[params.I_A2] * x
    if xv >= 0:
        q1 = p[params.I_KQ1] * xv * math.sqrt(p[params.I_PS] - p1)
        q2 = p[params.I_KQ2] * xv * math.sqrt(p2 - p[params.I_PR])
    else:
        q1 = p[params.I_KQ1] * xv * math.sqrt(p1 - p[params.I_PR])
        q2 = p[params.I_KQ2] * xv * math.sqrt(p[params.I_PS] - p2)
    ql = p[params.I_CTM] * (p1 - p2)
    dp1 = p[params.I_BETA] / v1 * (-p[params.I_A1] * v - ql - p[params.I_CEM1] * (p1 - p[params.I_PR]) + q1)
    dp2 = p[params.I_BETA] / v2 * (p[params.I_A2] * v + ql - p[params.I_CEM2] * (p2 - p[params.I_PR]) - q2)
    wv, zv = p[params.I_WV], p[params.I_ZV]
    return np.array([v, force / p[params.I_MASS], dp1, dp2, w, wv * wv * (u - xv) - 2 * zv * wv * w])


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(-0.09, 0.09), v=st.floats(-0.3, 0.3), p1=st.floats(1e6, 6e6),
    p2=st.floats(1e6, 6e6), xv=st.floats(-1, 1), w=st.floats(-50, 50), u=st.floats(-1, 1),
    f=st.floats(-50, 50),
)
def test_rhs_matches_seed_equations(plant, x, v, p1, p2, xv, w, u, f) -> None:
    p = to_array(plant)
    y = np.array([x, v, p1, p2, xv, w])
    got = rhs_vector(y, u, f, p)
    want = _reference_rhs(y, u, f, p)
    # the regularised sqrt differs from sqrt by < 0.2 % for |dP| >= 1 MPa = 100 dp_lin
    scale = np.abs(want) + np.array([1e-9, 1e-6, 1.0, 1.0, 1e-9, 1e-6])
    # the pressure rates carry the flow regularisation error; the rest must be exact
    flow_slack = 2e-3 * np.abs(want).max() * np.array([0, 0, 1, 1, 0, 0])
    assert np.all(np.abs(got - want) <= 2e-3 * scale + flow_slack)
    assert got[0] == want[0] and got[4] == want[4]


def test_signed_sqrt_is_sqrt_far_from_zero_and_linear_near_it() -> None:
    dl = 1e4
    for dp in (1e5, 1e6, 7e6):
        assert signed_sqrt(dp, dl) == pytest.approx(math.sqrt(dp), rel=5e-3)
        assert signed_sqrt(-dp, dl) == pytest.approx(-math.sqrt(dp), rel=5e-3)
    slope = (signed_sqrt(1.0, dl) - signed_sqrt(-1.0, dl)) / 2.0
    assert slope == pytest.approx(1 / math.sqrt(dl), rel=1e-6)


def test_integrator_derivative_matches_rhs(plant) -> None:
    """(y(h) - y(-h)) / 2h from the integrator equals rhs(y) to O(h^2)."""
    p = to_array(plant)
    y0 = np.array([0.01, 0.05, 2.5e6, 3.2e6, 0.2, 5.0])
    want = rhs_vector(y0, 0.3, 5.0, p)
    errs = []
    for h in (1e-6, 5e-7):
        fwd = y0.copy()
        integrate_period(fwd, 0.3, 5.0, p, h, 1)
        bwd = y0.copy()
        integrate_period(bwd, 0.3, 5.0, p, -h, 1)
        errs.append(np.abs((fwd - bwd) / (2 * h) - want) / (np.abs(want) + 1e-9))
    assert np.all(errs[0] < 1e-4)
    # second order: halving h shrinks the error by about 4 where it is above round-off
    big = errs[0] > 1e-9
    assert np.all(errs[1][big] < errs[0][big] / 2.5)


def test_rk4_convergence_order_is_four(plant) -> None:
    p = to_array(plant)
    y0 = np.array([0.0, 0.02, 2.2e6, 3.3e6, 0.0, 0.0])

    def run(substeps: int) -> np.ndarray:
        y = y0.copy()
        for _ in range(10):
            integrate_period(y, 0.4, 3.0, p, 1e-3, substeps)
        return y

    ref = run(640)
    errs = [np.abs(run(n) - ref) / np.abs(ref).clip(1e-3) for n in (5, 10, 20)]
    e = [float(np.max(x)) for x in errs]
    orders = [math.log2(e[0] / e[1]), math.log2(e[1] / e[2])]
    assert all(3.6 < o < 4.4 for o in orders), orders
    assert e[1] < 1e-6  # the 0.1 ms step used in the simulator is accurate


def test_no_pressure_change_with_valve_closed_and_piston_balanced(plant) -> None:
    p = _closed_valve_lossless(plant)
    p[params.I_FC] = 0.0
    p2 = 3.0e6
    p1 = p2 * p[params.I_A2] / p[params.I_A1]
    y = np.array([0.0, 0.0, p1, p2, 0.0, 0.0])
    for _ in range(1000):
        integrate_period(y, 0.0, 0.0, p, 1e-3, 10)
    assert y[2] == pytest.approx(p1, abs=1e-3)
    assert y[3] == pytest.approx(p2, abs=1e-3)
    assert abs(y[0]) < 1e-12


def _energy(y: np.ndarray, p: np.ndarray, c1: float, c2: float) -> float:
    """Kinetic + stored hydraulic energy for a closed lossless volume, P_i = c_i - beta ln V_i."""
    x, v = y[0], y[1]
    beta = p[params.I_BETA]
    v1 = p[params.I_VH1] + p[params.I_A1] * x
    v2 = p[params.I_VH2] - p[params.I_A2] * x
    u1 = -(c1 * v1 - beta * (v1 * math.log(v1) - v1))
    u2 = -(c2 * v2 - beta * (v2 * math.log(v2) - v2))
    return 0.5 * p[params.I_MASS] * v * v + u1 + u2


def test_closed_valve_conserves_fluid_and_dissipates_energy(plant) -> None:
    """Valve closed, no leakage: P_i + beta ln V_i is invariant (fluid mass conserved) and
    kinetic + hydraulic energy decreases by exactly the friction work."""
    p = _closed_valve_lossless(plant)
    y = np.array([0.0, 0.05, 2.0e6, 3.39e6, 0.0, 0.0])
    beta = p[params.I_BETA]

    def invariants(y: np.ndarray) -> tuple[float, float]:
        v1 = p[params.I_VH1] + p[params.I_A1] * y[0]
        v2 = p[params.I_VH2] - p[params.I_A2] * y[0]
        return y[2] + beta * math.log(v1), y[3] + beta * math.log(v2)

    c1, c2 = invariants(y)
    e0 = _energy(y, p, c1, c2)
    work = 0.0
    h = 1e-4
    for _ in range(2000):
        v_before = y[1]
        integrate_period(y, 0.0, 0.0, p, h, 1)
        vm = 0.5 * (v_before + y[1])
        work += h * (p[params.I_DAMP] * vm * vm + p[params.I_FC] * math.tanh(vm / p[params.I_VC]) * vm)
        i1, i2 = invariants(y)
        assert i1 == pytest.approx(c1, rel=1e-9, abs=1.0)
        assert i2 == pytest.approx(c2, rel=1e-9, abs=1.0)
    e1 = _energy(y, p, c1, c2)
    assert e1 < e0
    assert e0 - e1 == pytest.approx(work, rel=0.02)


def test_pressures_stay_physical_under_bang_bang_into_end_stops(plant) -> None:
    p = to_array(plant)
    y = np.array([0.0, 0.0, 2.0e6, 3.39e6, 0.0, 0.0])
    lo, hi = math.inf, -math.inf
    for k in range(6000):
        u = 1.0 if (k // 1500) % 2 == 0 else -1.0
        integrate_period(y, u, 0.0, p, 1e-3, 10)
        assert np.all(np.isfinite(y))
        lo, hi = min(lo, y[2], y[3]), max(hi, y[2], y[3])
    # measured: lowest pressure 787 Pa (the cavitation floor stops the decompression above
    # 0; without it a chamber goes negative), highest 6.9993 MPa: the supply (7 MPa) is never
    # exceeded, so the relief valve (8 MPa) never opens here ("< 1.05 x relief" could not
    # fail); end-stop penetration 0.38 mm (bound 0.5 mm, 1.3x)
    assert lo > 0.0
    assert hi <= p[params.I_PS]
    assert -0.1005 < y[0] < 0.1005  # held by the end stops


def test_rhs_numba_and_python_agree(plant) -> None:
    p = to_array(plant)
    args = (0.03, -0.1, 2.1e6, 4.0e6, -0.3, 2.0, -0.5, 7.0, p)
    assert rhs(*args) == rhs.py_func(*args)
