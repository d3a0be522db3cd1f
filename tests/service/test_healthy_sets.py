"""The component test's healthy edges learnt from healthy windows
(service/commissioning/healthy_sets.py): widened to what every learnt window needs plus
what a held-out log reached beyond the others, never narrowed, and used by the test."""

import dataclasses

import pytest

from dbc.messages import IsolatedFault
from service.commissioning.healthy_sets import WindowEdges, learnt_sets
from service.config import ServiceConfig, load_service_config
from service.fdi.identification import Estimates
from service.fdi.isolation import ComponentIsolation


@pytest.fixture(scope="module")
def base() -> ServiceConfig:
    return load_service_config()


def _window(beta_pa: float, gain: float) -> Estimates:
    """A window's estimates without spread: its confidence edges are the estimates."""
    return Estimates(bulk_modulus_pa=beta_pa, bulk_modulus_sd=0.0, flow_gain_factor=gain,
                     flow_gain_sd=0.0)


def test_sets_widen_to_the_windows_and_what_a_held_out_log_reached(base: ServiceConfig) -> None:
    b = base.model.bulk_modulus_pa
    q = base.model.flow_gain_m3_per_s_sqrt_pa
    marg = base.fdi.bls.relative_margin
    edges = WindowEdges()
    # log 1 reads down to 0.8 x the set's minimum, log 2 down to 0.7 x: log 2 went
    # 0.1 x b.min beyond log 1, so the learnt edge is 0.6 x b.min
    for low, gain in ((0.8, 1.0), (0.7, 0.5)):
        edges.new_log()
        for beta in (b.nominal, low * b.min):
            edges.add(_window(beta, 1.0), base.fdi)
        edges.add(_window(b.nominal, gain * q.min / q.nominal), base.fdi)
    sets = learnt_sets(base.model, base.fdi, edges)
    assert sets["learnt_bulk_modulus_min_pa"] == pytest.approx(0.6 * b.min / (1.0 - marg))
    assert "learnt_bulk_modulus_max_pa" not in sets
    # the gain: log 1 read the set's minimum factor, log 2 half of it: half beyond, edge 0
    assert sets["learnt_flow_gain_factor_min"] == pytest.approx(0.0)
    # every learnt window passes the component test with the learnt edges
    fdi = dataclasses.replace(base.fdi, bls=dataclasses.replace(base.fdi.bls, **sets))
    candidates = ComponentIsolation(fdi, base.model)
    assert candidates.healthy_edges()[0] == sets["learnt_bulk_modulus_min_pa"]
    for log in edges.logs:
        for w in log:
            e = _window(w[0], w[2])
            assert candidates._parameter_candidate(e)[0] is IsolatedFault.NONE
    # the component test compares with the learnt edges only: the model's set unchanged
    assert learnt_sets(base.model, fdi, edges) == {}


def test_windows_inside_the_sets_change_nothing(base: ServiceConfig) -> None:
    b = base.model.bulk_modulus_pa
    edges = WindowEdges()
    edges.new_log()
    for beta in (b.min, b.nominal, b.max):
        edges.add(_window(beta, 1.0), base.fdi)
    assert learnt_sets(base.model, base.fdi, edges) == {}
    assert learnt_sets(base.model, base.fdi, WindowEdges()) == {}
