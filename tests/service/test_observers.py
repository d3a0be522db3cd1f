"""The sensor observer bank (service/fdi/observers.py, docs/fdi.md "The observer bank"):
its regressors are the sensitivities of the chambers' flow residuals to each sensor fault
(checked against the regressor builder by finite differences), and its fits recover each
hypothesis exactly from data that follow it."""

import math

import numpy as np
import pytest

from service.config import ServiceConfig
from service.fdi import observers as ob
from service.fdi import regressors as rg
from service.fdi.monitor import FaultMonitor

T = 1e-3


def _bank(cfg: ServiceConfig) -> ob.ObserverBank:
    m = cfg.model
    return ob.ObserverBank(1.0, T, cfg.fdi.regressors.filter_rad_per_s, m.area_head_m2, m.area_rod_m2,
                           m.bulk_modulus_pa.nominal, m.flow_gain_m3_per_s_sqrt_pa.nominal,
                           m.supply_pressure_pa, m.return_pressure_pa)


def _signals(k: int) -> tuple[float, float, float, float, float]:
    """A moving axis: x, P1, P2, v, xv (consistent enough for the filters; the check is
    on differences)."""
    t = k * T
    v = 0.09 * math.cos(3.0 * t)  # dx/dt
    return (0.03 * math.sin(3.0 * t), 3.5e6 + 4e5 * math.sin(5.0 * t),
            2.0e6 - 3e5 * math.sin(5.0 * t), v, 0.3 * math.cos(3.0 * t + 0.1))


def bank_step(row: np.ndarray, bank: ob.ObserverBank, th: tuple[float, float, float],
              sig: tuple[float, float, float, float, float] = (0.0, 3.5e6, 2e6, 0.0, 0.0)) -> None:
    _x, p1, p2, _v, xv = sig
    ob.bank_step(row, p1, p2, xv, th[0], th[1], th[2], bank.consts, bank.gram, bank.filt,
                 bank.out, bank.rows, bank.scratch, bank.cols)


def _builder(cfg: ServiceConfig) -> rg.RegressorBuilder:
    mon = FaultMonitor(cfg.fdi, cfg.model, T)
    return mon.builder


def _r(row: np.ndarray, cfg: ServiceConfig, th: tuple[float, float, float]) -> tuple[float, float]:
    m = cfg.model
    bn = m.bulk_modulus_pa.nominal
    model1 = th[0] * row[rg.C_BB1] + th[1] * row[rg.C_QB1] + th[2] * row[rg.C_DB1]
    model2 = th[0] * row[rg.C_BB2] + th[1] * row[rg.C_QB2] + th[2] * row[rg.C_DB2]
    return ((row[rg.C_ZB1] - model1) / (th[0] * bn * m.area_head_m2),
            -(row[rg.C_ZB2] - model2) / (th[0] * bn * m.area_rod_m2))


@pytest.mark.parametrize("channel", [0, 1])
def test_bias_regressor_is_the_residuals_sensitivity(cfg: ServiceConfig, channel: int) -> None:
    """A constant offset b on one pressure reading moves both chambers' residuals by the
    bank's bias column times b (checked at 1 kPa and 10 kPa)."""
    th = (0.98, 1.02, 0.1)
    errs = []
    for b in (1e3, 1e4):
        healthy, biased = _builder(cfg), _builder(cfg)
        bank = _bank(cfg)
        for k in range(3000):
            x, p1, p2, v, xv = _signals(k)
            row0 = healthy.update(x, p1, p2, v, xv).copy()
            q1, q2 = (p1 + b, p2) if channel == 0 else (p1, p2 + b)
            row1 = biased.update(x, q1, q2, v, xv).copy()
            bank_step(row1, bank, th, (x, q1, q2, v, xv))
            if k > 500 and abs(xv) > 0.05:
                r0, r1 = np.array(_r(row0, cfg, th)), np.array(_r(row1, cfg, th))
                m = cfg.model
                kq = m.flow_gain_m3_per_s_sqrt_pa.nominal
                leak = th[2] * rg.LEAK_SCALE / th[0] * b  # the known leakage's part
                l1, l2 = leak / m.area_head_m2, leak / m.area_rod_m2
                if channel == 0:
                    g = th[1] * kq * bank.filt[ob.F_G1] / (th[0] * m.area_head_m2) * b
                    pred = np.array((g + l1, l2))
                else:
                    g = -th[1] * kq * bank.filt[ob.F_G2] / (th[0] * m.area_rod_m2) * b
                    pred = np.array((-l1, g - l2))
                errs.append((b, float(np.max(np.abs(r1 - r0 - pred))) / abs(g)))
    small = max(e[1] for e in errs if e[0] == 1e3)
    large = max(e[1] for e in errs if e[0] == 1e4)
    # measured 0.07-0.1 % at 1 kPa, 0.16-0.17 % at 10 kPa: the discrete filters' derivative
    # against the exact one, and the second-order term b / (4 dP) (0.1 % at 10 kPa)
    assert small < 2e-3 and large < 4e-3


def test_fits_recover_each_hypothesis(cfg: ServiceConfig) -> None:
    """Residuals built from one hypothesis' column give that hypothesis exactly, with the
    smallest residual sum of squares of all."""
    th = (1.0, 1.0, 0.0)
    m = cfg.model
    kq = m.flow_gain_m3_per_s_sqrt_pa.nominal
    bn = m.bulk_modulus_pa.nominal
    for hyp, size in ((0, 1e-3), (1, 6e4), (2, -5e4)):
        bank = _bank(cfg)
        rng = np.random.default_rng(3)
        for k in range(4000):
            x, p1, p2, v, xv = _signals(k)
            row = np.zeros(rg.N_COLS)
            row[[rg.C_BB1, rg.C_QB1, rg.C_DB1, rg.C_PB1, rg.C_BB2, rg.C_QB2, rg.C_PB2]] = (
                rng.normal(size=7) * 1e4)
            # the filter state the bank will have after this sample
            f = bank.filt.copy()
            d1 = m.supply_pressure_pa - p1 if xv >= 0 else p1
            d2 = p2 if xv >= 0 else m.supply_pressure_pa - p2
            a = bank.consts[1]
            g1 = abs(xv) / (2 * math.sqrt(d1)) if f[ob.F_STARTED] == 0 else (
                a * f[ob.F_G1] + (1 - a) * abs(xv) / (2 * math.sqrt(d1)))
            g2 = abs(xv) / (2 * math.sqrt(d2)) if f[ob.F_STARTED] == 0 else (
                a * f[ob.F_G2] + (1 - a) * abs(xv) / (2 * math.sqrt(d2)))
            r1 = r2 = 0.0
            if hyp == 0:
                r1 = r2 = size
            elif hyp == 1:
                r1 = kq * g1 / m.area_head_m2 * size
            else:
                r2 = -kq * g2 / m.area_rod_m2 * size
            model1 = row[rg.C_BB1] + row[rg.C_QB1]
            model2 = row[rg.C_BB2] + row[rg.C_QB2]
            row[rg.C_ZB1] = model1 + r1 * bn * m.area_head_m2
            row[rg.C_ZB2] = model2 - r2 * bn * m.area_rod_m2
            bank_step(row, bank, th, (x, p1, p2, v, xv))
        est = bank.estimates()
        assert est is not None
        assert est[hyp] == pytest.approx(size, rel=1e-6)
        rss = bank.out[ob.OUT_RSS + 1:ob.OUT_RSS + 1 + len(ob.HYPOTHESIS_COLS)]
        assert int(np.nanargmin(rss)) == hyp
        assert rss[hyp] < 1e-9 * bank.out[ob.OUT_RSS]
        # the unit variances: the inverse Gram's diagonal at each sensor column, against
        # numpy on the same Gram (columns: the hypothesis and the nuisances)
        for m_ in range(len(ob.SENSOR_HYPOTHESES)):
            cols = [ob.HYPOTHESIS_COLS[m_], *ob.NUISANCE_COLS]
            unit = 1.0 if m_ == 0 else ob.BIAS_SCALE_PA
            inv = np.linalg.inv(bank.gram[np.ix_(cols, cols)])[0, 0] * unit * unit
            assert bank.out[ob.OUT_UNIT_VAR + m_] == pytest.approx(inv, rel=1e-6)
        # and what it means: a deviation dev of the estimate explains dev^2 / unit
        # variance of the rss (here the whole fault: rss(nuisance) - rss(hypothesis))
        u = bank.out[ob.OUT_UNIT_VAR + hyp]
        assert size * size / u == pytest.approx(bank.out[ob.OUT_RSS] - rss[hyp], rel=1e-6)
