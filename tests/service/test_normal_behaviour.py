"""The learnt normal behaviour (service/fdi/normal_behaviour.py): learnt from healthy
closed-loop runs of an off-datasheet axis (drawn from every set, realism included), judged
on other healthy runs of it at a small designed mean time between false alarms (so that
the false alarms can be counted), abstaining outside the regions learnt, still detecting a
catalogue-size leakage; and the table's validation at config load."""

import dataclasses
from typing import Any

import numpy as np
import pytest

from dbc.config_io import ConfigError, from_mapping
from ehfdi.campaign.draw import draw_plant
from ehfdi.harness import ClosedLoopRun, run_closed_loop
from ehfdi.scenario import Scenario, ScenarioFault
from service.commissioning.normal import learn_normal_behaviour
from service.config import FdiConfig, ServiceConfig, load_service_config
from service.fdi.decision import Detector
from service.fdi.normal_behaviour import Regions
from service.trajectory import TrajectoryConfig

SINE = TrajectoryConfig(kind="sine", amplitude_m=0.05, frequency_hz=0.5, taper_s=1.0)
RUN_S = 60.0
#: the small design of (a): ~ 8 false alarms expected over the judged runs
DESIGN_S = 30.0


@pytest.fixture(scope="module")
def base() -> ServiceConfig:
    return load_service_config()


@pytest.fixture(scope="module")
def plant(base: ServiceConfig) -> Any:
    """Axis 1 of scripts/normal_behaviour_fa.py: every set drawn, realism included.
    Measured in (a): 4 false alarms (P2) in 231 s judged at a design of 30 s: 58 s."""
    return draw_plant(np.random.default_rng(np.random.SeedSequence([7, 1])), base)


def _run(plant: Any, seed: int, cfg: ServiceConfig, faults: tuple[ScenarioFault, ...] = (),
         trajectory: TrajectoryConfig = SINE) -> ClosedLoopRun:
    sc = Scenario(f"axis-{seed}", duration_s=RUN_S, seed=seed, trajectory=trajectory,
                  plant=plant, faults=faults)
    return run_closed_loop(sc, dataclasses.replace(cfg, trajectory=trajectory),
                           service_samples=True)


@pytest.fixture(scope="module")
def table(base: ServiceConfig, plant: Any) -> dict[str, Any]:
    runs = [_run(plant, 100 + i, base) for i in range(3)]
    assert all(r.samples is not None for r in runs)
    return learn_normal_behaviour(base, [r.samples for r in runs if r.samples is not None])


def _judged(base: ServiceConfig, table: dict[str, Any], design_s: float) -> ServiceConfig:
    """Every variant side by side, no accommodation (a false alarm must not stop the run)."""
    fdi = dataclasses.replace(base.fdi, compare_variants=True, normal_behaviour=table,
                              mean_time_between_false_alarms_s=design_s)
    return dataclasses.replace(base, fdi=fdi, accommodation=dataclasses.replace(
        base.accommodation, enabled=False))


@pytest.mark.slow
def test_measured_mean_time_between_false_alarms_within_twice_the_design(
        base: ServiceConfig, plant: Any, table: dict[str, Any]) -> None:
    cfg = _judged(base, table, DESIGN_S)
    alarms, covered_s = 0, 0.0
    for seed in (150, 151, 152, 153):
        mon = _run(plant, seed, cfg).pipeline.monitor  # type: ignore[union-attr]
        assert mon is not None and mon.normal is not None
        alarms += len(mon.normal.alarms)
        covered_s += mon.normal.judged_blocks * table["block_samples"] * base.runtime.period_s
    assert covered_s > 0.9 * 4 * (RUN_S - 3.0)
    measured = covered_s / max(alarms, 1)
    assert alarms >= 1 and DESIGN_S / 2 <= measured <= 2 * DESIGN_S, (alarms, covered_s)


def test_a_region_not_learnt_abstains(base: ServiceConfig, plant: Any,
                                      table: dict[str, Any]) -> None:
    """A 1 mm sine: below 5 mm/s throughout, a speed band the learnt 50 mm sine never
    dwells in long enough. Every block abstains (no CUSUM update): no residual alarm of the
    learnt variant even at a design of 1 s, and the coverage is 0."""
    slow = TrajectoryConfig(kind="sine", amplitude_m=0.001, frequency_hz=0.5, taper_s=1.0)
    judged = _judged(base, table, 1.0)  # (no active test: the monitor judges every block)
    judged = dataclasses.replace(judged, fdi=dataclasses.replace(judged.fdi, active_tests="never"))
    mon = _run(plant, 160, judged, trajectory=slow).pipeline.monitor  # type: ignore[union-attr]
    assert mon is not None and mon.normal is not None
    nb = mon.normal
    assert nb.judged_blocks == 0 and nb.abstained_blocks > 0.9 * (RUN_S - 3.0) / 0.2
    assert nb.coverage == 0.0
    assert nb.alarms == [] and Detector.RESIDUAL not in mon.decision["learnt"].first_alarm_s


def test_abstention_counts_on_synthetic_blocks(base: ServiceConfig,
                                               table: dict[str, Any]) -> None:
    fdi = dataclasses.replace(base.fdi, normal_behaviour=table, variant="learnt")
    from service.fdi.normal_behaviour import NormalBehaviourDetector

    det = NormalBehaviourDetector(fdi, base.model, base.runtime.period_s)
    missing = next(i for i in range(det.regions.count) if not det.learnt[i])
    for _ in range(100):
        det.on_block(0.0, missing, (1e9, -1e9, 1e9), (0.0, 0.0, 0.0), 0)
    assert det.alarms == [] and det.coverage == 0.0 and det.abstained_blocks == 100
    learnt = next(i for i in range(det.regions.count) if det.learnt[i])
    rows = det.rows[learnt]
    assert rows is not None
    far = (rows[0]["mean"] + 1e3 * rows[0]["sd"], rows[1]["mean"], rows[2]["mean"])
    det.on_block(0.0, learnt, far, tuple(rows[0]["centre"]), 0)  # type: ignore[arg-type]
    assert det.alarms == [(0.0, "p1", 1)] and det.coverage == pytest.approx(1 / 50)


@pytest.mark.slow
def test_a_learnt_axis_still_detects_a_catalogue_leakage(base: ServiceConfig, plant: Any,
                                                         table: dict[str, Any]) -> None:
    """Internal leakage 3e-12 m^3/(s Pa) (L1's size) from 30 s, at the default design of
    1e6 s: the learnt variant's residuals detect it. Measured: 0.20 s after the onset (the
    first block; the batch-LS component test of every variant: 0.60 s)."""
    onset = 30.0
    cfg = _judged(base, table, base.fdi.mean_time_between_false_alarms_s)
    mon = _run(plant, 170, cfg, (ScenarioFault(id="L1", magnitude=3e-12, onset_s=onset),)
               ).pipeline.monitor  # type: ignore[union-attr]
    assert mon is not None
    d = mon.decision["learnt"]
    t = d.first_alarm_s.get(Detector.RESIDUAL)
    assert t is not None and onset <= t < onset + 3.0, d.first_alarm_s


def test_regions_and_their_names(base: ServiceConfig) -> None:
    r = Regions([-0.3, 0.0, 0.3], [0.005, 0.05], 7e6, 1e-3)
    assert r.count == 36
    assert r.name(r.index(r.features(0.1, 0.5 * 7e3, 0.1), r.side(0.05, 0.2))) == "u+ load 3/4 speed 2/3"
    assert r.name(r.index(r.features(-0.1, -0.1 * 7e3, 0.0), r.side(-0.2, -0.01))) == "u- load 1/4 speed 0/3"
    # a block whose command crosses the null (a reversal, or a dwell dithering about it)
    assert r.name(r.index(r.features(-0.01, 0.0, 0.06), r.side(-0.3, 0.3))) == "u0 load 2/4 speed 2/3"
    assert r.side(0.0, 0.0) == 0 and r.side(-1e-9, 0.0) == 2


def test_the_learnt_variant_needs_a_table_and_the_table_is_validated(
        table: dict[str, Any]) -> None:
    with pytest.raises(ConfigError, match="variant learnt needs a learnt table"):
        from_mapping(FdiConfig, {"variant": "learnt"}, source="t")
    assert from_mapping(FdiConfig, {"variant": "learnt", "normal_behaviour": table},
                        source="t").variant == "learnt"
    for broken, words in (({**table, "version": 99}, "version 99"),
                          ({**table, "block_samples": 0}, "block_samples"),
                          ({**table, "residuals": {"p1": table["residuals"]["p1"]}}, "exactly")):
        with pytest.raises(ConfigError, match=words):
            from_mapping(FdiConfig, {"normal_behaviour": broken}, source="t")


@pytest.mark.slow
def test_the_evaluation_compares_the_learnt_variant_when_the_config_has_a_table(
        table: dict[str, Any], tmp_path: Any) -> None:
    """``ehfdi evaluate``'s runs list the learnt variant beside the others (the table is
    another axis' here: the evaluation draws a plant per run, so this checks the plumbing,
    not the figures)."""
    import yaml

    from dbc.config_io import repo_config_dir
    from ehfdi.evaluation import RunSpec, run_one, summarise

    data = yaml.safe_load((repo_config_dir() / "service.yaml").read_text())
    data["fdi"]["normal_behaviour"] = table
    path = tmp_path / "service.yaml"
    path.write_text(yaml.safe_dump(data))
    o = run_one(RunSpec("healthy", 1, str(path), duration_s=6.0))
    assert set(o.variants) == {"adaptive", "fixed", "learnt"}
    assert set(summarise([o])["healthy"]) == {"adaptive", "fixed", "learnt"}


def test_the_spread_is_judged_on_logs_the_fit_did_not_see(base: ServiceConfig) -> None:
    """Two logs whose blocks of one region sit 3 sd apart (a region's normal behaviour
    that differs between working cycles): the spread fitted on both is about 1.8 sd, and
    the departures from it have unit variance, but a fit on one log meets the other's
    blocks 1.7 of that spread off, so the inflation (from the held-out departures) is about
    1.7. One log alone: no held-out log, the inflation stays near 1."""
    from service.fdi.normal_behaviour import learn_table, new_record

    rng = np.random.default_rng(3)
    rec = new_record()
    n = 120
    for log in (0, 1):
        rec.current_log = log
        for j in range(n):
            value = 3.0 * log + float(rng.normal())
            rec.on_block(float(j), 0, (value, value, value), (0.0, 0.0, 0.0), log * n + j)
    both = learn_table(rec, base.fdi.normal, 200)["residuals"]["p1"]
    assert 1.5 < both["inflation"] < 2.0, both["inflation"]
    one = new_record()
    for j in range(n):
        value = float(rng.normal())
        one.on_block(float(j), 0, (value, value, value), (0.0, 0.0, 0.0), j)
    alone = learn_table(one, base.fdi.normal, 200)["residuals"]["p1"]
    assert alone["inflation"] < 1.2, alone["inflation"]
