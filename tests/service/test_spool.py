"""The spool-follow check (service/fdi/spool.py): a spool with any dynamics of the realism
box, driven by the setpoints as the CiA 408 valve applies them, stays in the envelope; a
spool that sticks or lags beyond the box does not."""

import numpy as np
import pytest

from service.config import ServiceConfig
from service.fdi.spool import PERSISTENCE, SpoolWatch

T = 1e-3


def _spool(w: float, z: float, setpoints: np.ndarray, jam_at: int | None = None) -> np.ndarray:
    """Readings at t_k of x'' = w^2 (u - x) - 2 z w x' (RK4, 100 substeps), the demand over
    [t_k-1, t_k] being the setpoint sent after sample k-2 (one cycle of RPDO latency);
    RK4 at 50 us (w h <= 0.04)."""
    x = v = 0.0
    out = np.empty(len(setpoints))
    h = T / 20
    for k in range(len(setpoints)):
        out[k] = x if jam_at is None or k < jam_at else out[jam_at - 1]
        u = setpoints[k - 1] if k >= 1 else 0.0  # applied at SYNC k, acts over [t_k, t_k+1]
        def f(x_: float, v_: float, u: float = u) -> tuple[float, float]:
            return v_, w * w * (u - x_) - 2 * z * w * v_

        for _ in range(20):
            a1 = f(x, v)
            a2 = f(x + h / 2 * a1[0], v + h / 2 * a1[1])
            a3 = f(x + h / 2 * a2[0], v + h / 2 * a2[1])
            a4 = f(x + h * a3[0], v + h * a3[1])
            x += h / 6 * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0])
            v += h / 6 * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1])
    return out


def _setpoints(seed: int, n: int = 2000) -> np.ndarray:
    """Steps of random size every 50-300 ms and a 4 Hz sine on top: the hardest demand a
    position loop sends the spool (full-scale steps included)."""
    rng = np.random.default_rng(seed)
    u = np.empty(n)
    k, level = 0, 0.0
    while k < n:
        length = int(rng.integers(50, 300))
        level = float(rng.uniform(-1.0, 1.0))
        u[k:k + length] = level
        k += length
    u += 0.2 * np.sin(2 * np.pi * 4.0 * np.arange(n) * T)
    return np.clip(u, -1.0, 1.0)


def _run(watch: SpoolWatch, readings: np.ndarray, setpoints: np.ndarray) -> int | None:
    for k, (x, u) in enumerate(zip(readings, setpoints, strict=True)):
        if watch.update(k * T, float(x)):
            return k
        watch.sent(float(u))
    return None


@pytest.mark.parametrize("w,z", [(400.0, 0.5), (400.0, 0.9), (800.0, 0.5), (800.0, 0.9),
                                 (628.0, 0.7), (500.0, 0.6)])
def test_any_spool_of_the_realism_box_stays_inside(cfg: ServiceConfig, w: float,
                                                   z: float) -> None:
    for seed in (1, 2):
        u = _setpoints(seed)
        watch = SpoolWatch(cfg.realism, T)
        assert _run(watch, _spool(w, z, u), u) is None


def test_a_jammed_spool_trips_after_its_persistence(cfg: ServiceConfig) -> None:
    u = np.full(400, 0.5)
    u[:100] = 0.0  # at rest, then a step to 0.5 at sample 100; the spool jams at 0
    readings = _spool(628.0, 0.7, u, jam_at=50)
    watch = SpoolWatch(cfg.realism, T)
    k = _run(watch, readings, u)
    # the step sent at sample 100 acts from SYNC 101: at sample 102 every model has moved
    # past the margin (the slowest corner by 0.04), so 102 is the first of PERSISTENCE
    # samples outside
    assert k == 102 + PERSISTENCE - 1
    assert watch.residual > 0.0


def test_a_spool_far_slower_than_the_box_trips(cfg: ServiceConfig) -> None:
    u = _setpoints(3)
    watch = SpoolWatch(cfg.realism, T)
    assert _run(watch, _spool(100.0, 0.7, u), u) is not None


def test_reset_restarts_from_the_reading(cfg: ServiceConfig) -> None:
    watch = SpoolWatch(cfg.realism, T)
    watch.reset(0.4)
    for k in range(50):  # at rest at 0.4 with 0.4 sent: inside
        assert not watch.update(k * T, 0.4)
        watch.sent(0.4)
    assert watch.residual == 0.0
