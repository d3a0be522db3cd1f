"""One active test forced on a simulated axis (tests, ``scripts/active_tests_pairs.py``):
the in-process closed loop runs the scenario's trajectory and, at ``at_s``, asks the
pipeline for the test a suspicion of ``suspected`` names, as a detection would."""

import dataclasses

from dbc.messages import DetectedClass, IsolatedFault
from ehfdi.scenario import Scenario
from ehfdi.wiring import build_axis
from service.active_tests.programs import TestContext
from service.active_tests.report import TestReport
from service.active_tests.runner import Stage
from service.config import ServiceConfig
from service.device import Measurement
from service.fdi.decision import FdiStatus
from service.pipeline import Pipeline
from sim_node.params import PlantOverrides


@dataclasses.dataclass(frozen=True, slots=True)
class ProbeRun:
    report: TestReport | None
    pipeline: Pipeline
    #: the true rod's largest distance, during the open-loop phases, from where they began [m]
    true_motion_m: float
    #: the true rod's largest distance from the held position while the closed loop holds
    #: it (before the open-loop phases and after them) [m]
    hold_drift_m: float


def force_test(scenario: Scenario, cfg: ServiceConfig, suspected: IsolatedFault,
               plant: PlantOverrides | None = None, at_s: float = 5.0,
               lose_frame_after_s: float | None = None,
               withdraw_after_s: float | None = None) -> ProbeRun:
    """Run until the forced test has ended and the loop resumed (or the scenario ends).
    ``lose_frame_after_s``: that long into the test a sample comes two periods after the
    last (a lost frame)."""
    cfg = dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, active_tests="on_detection"))
    if plant is not None:
        scenario = dataclasses.replace(scenario, plant=plant)
    axis = build_axis(scenario, service=cfg)
    sim, pipe = axis.sim, axis.pipeline()
    pipe.test_permitted = True
    tests = pipe.active_tests
    assert tests is not None
    pending, started_s = 0.0, None
    true_motion, run_start_m, hold_drift = 0.0, None, 0.0
    for _ in range(axis.periods):
        r = sim.measure()
        m = Measurement(r.position_m, r.p1_pa, r.p2_pa, False)
        if started_s is None and sim.t_s >= at_s and tests.stage is Stage.IDLE:
            tests.want(sim.t_s, FdiStatus(True, DetectedClass.UNKNOWN, suspected, 0.0, sim.t_s,
                                          sim.t_s, 0.0))
            ctx = TestContext(cfg.model, cfg.fdi.tests, cfg.fdi, pipe.supply_in_force.pressure_pa)
            pipe.begin_test(sim.t_s, ctx, cfg.fdi.tests.null_map.command)
            started_s = sim.t_s
        periods = 1
        if (lose_frame_after_s is not None and started_s is not None
                and abs(sim.t_s - started_s - lose_frame_after_s) < 0.5e-3):
            periods = 2
        if (withdraw_after_s is not None and started_s is not None
                and sim.t_s - started_s >= withdraw_after_s):
            pipe.test_permitted = False
        res = pipe.step(sim.t_s, m, periods)
        if tests.stage in (Stage.SETTLE, Stage.RESUME) and tests.hold_position_m is not None:
            hold_drift = max(hold_drift, abs(sim.state.position_m - tests.hold_position_m))
        if tests.stage is Stage.RUN:
            if run_start_m is None:
                run_start_m = sim.state.position_m
            true_motion = max(true_motion, abs(sim.state.position_m - run_start_m))
        else:
            run_start_m = None
        sim.step(pending)
        pending = res.command
        if started_s is not None and not tests.busy and pipe.test_reports:
            break
    # the forced test's report (the monitor may have asked for one of its own before)
    report = next((r for r in pipe.test_reports if started_s is not None
                   and r.requested_s >= started_s - 1e-9), None)
    return ProbeRun(report, pipe, true_motion, hold_drift)
