"""An unconfirmed position drift on an axis without a reference mark is held before the
true rod is 2 mm from where the service believes it is (accommodation.drift_hold_m)."""

import dataclasses
import logging

import numpy as np
import pytest

from ehfdi.harness import run_closed_loop
from ehfdi.scenario import load_scenario
from service.config import load_service_config


@pytest.mark.parametrize("drift_m_per_s", [5e-4, 2e-3])
def test_an_unconfirmed_drift_is_held_within_2_mm(drift_m_per_s: float,
                                                  caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR)
    cfg = load_service_config(None)
    cfg = dataclasses.replace(cfg, accommodation=dataclasses.replace(
        cfg.accommodation, confirmed_only=True))
    sc = load_scenario("S3")
    sc = dataclasses.replace(sc, faults=(dataclasses.replace(sc.faults[0],
                                                             magnitude=drift_m_per_s),))
    run = run_closed_loop(sc, cfg)
    stop = next((t for t, e in run.events if e.kind == "safe_stop"), None)
    assert stop is not None, [(t, e.kind, e.detail) for t, e in run.events]
    assert run.believed_m is not None
    k = int(np.searchsorted(run.t_s, stop))
    gap = np.abs(run.believed_m[: k + 1] - run.position_m[: k + 1])
    assert gap.max() <= 2e-3
    assert "accommodation_on" not in [e.kind for _, e in run.events]  # held, not corrected
    assert run.pipeline is not None and run.pipeline.accommodation.correction_capped
