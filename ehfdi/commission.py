"""``ehfdi commission``'s runs and what it makes of them (docs/commissioning.md, "The
workflow"): the commissioning run (the identification trajectory, then the standstill
tests), the identification and the tests' analysis, the controller's gains for the
identified axis, the learning run with the identified model, the normal behaviour learnt
from it; each step's result merged into one axis profile.

The runs go over the bus, the service driving the axis, so the same steps commission the
simulated axis (in-process, either device profile: :class:`SimulatedAxis`) and a live one
(the service's own runtime on the user's bus: :class:`LiveAxis`). The analysis reads only
the logs the runs wrote.
"""

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ehfdi.axis_profile import AxisProfile, merged_config
from ehfdi.scenario import Scenario, load_scenario
from service.config import ServiceConfig
from service.trajectory import TrajectoryConfig
from sim_node.params import PlantOverrides

if TYPE_CHECKING:
    from service.commissioning.identify import Valve
    from service.config import ModelConfig

#: the commissioning run's trajectory (config/scenarios/commissioning.yaml)
COMMISSIONING_SCENARIO = "commissioning"


class Axis(Protocol):
    """Where the runs go: ``run`` drives the axis with ``cfg`` for ``duration_s`` and
    records the service's log at ``record``."""

    @property
    def description(self) -> str: ...

    def run(self, cfg: ServiceConfig, duration_s: float, record: Path) -> None: ...


@dataclass(frozen=True, slots=True)
class SimulatedAxis:
    """The simulated axis (the plant ``plant``; ``supply_sensor`` False: no supply
    transducer) driven in lockstep over a virtual bus, with the device profile of the
    service config."""

    plant: PlantOverrides = dataclasses.field(default_factory=PlantOverrides)
    supply_sensor: bool = True
    seed: int = 1
    description: str = "the simulated axis"

    def run(self, cfg: ServiceConfig, duration_s: float, record: Path) -> None:
        from ehfdi.demo import run_axes

        scenario = Scenario(name=record.stem, duration_s=duration_s, seed=self.seed,
                            trajectory=cfg.trajectory, plant=self.plant,
                            supply_sensor=self.supply_sensor)
        run_axes([scenario], [cfg], records=[record])


@dataclass(frozen=True, slots=True)
class LiveAxis:
    """A live axis: the service's runtime on the bus ``bus_arguments`` name (the options of
    ``ehfdi service``), for the run's duration in wall time."""

    bus_arguments: tuple[str, ...]
    description: str = "the axis on the bus"

    def run(self, cfg: ServiceConfig, duration_s: float, record: Path) -> None:
        from ehfdi.cli.main import build_parser
        from ehfdi.service_run import serve

        args = build_parser(["service"]).parse_args(
            ["service", "--record", str(record), "--duration", f"{duration_s:g}",
             *self.bus_arguments])
        code = serve(args, [cfg], several=False)
        if code != 0:
            raise RuntimeError(f"the service's run on {self.description} ended with {code}")


def _undisturbed(cfg: ServiceConfig) -> ServiceConfig:
    """``cfg`` for a run that learns the axis: no active test pauses its trajectory (an
    alarm on the sets it is to replace must not change the data it learns from)."""
    return dataclasses.replace(cfg, fdi=dataclasses.replace(cfg.fdi, active_tests="never"))


def commissioning_config(base: ServiceConfig) -> tuple[ServiceConfig, float]:
    """The service config of the commissioning run and the run's length: the identification
    trajectory, accommodation off and no active test (an alarm on the old sets must not stop
    or pause the run that is to replace them), the standstill tests after the trajectory."""
    from service.commissioning.script import longest_scripts_s, standstill_start_s

    trajectory = dataclasses.replace(load_scenario(COMMISSIONING_SCENARIO).trajectory,
                                     standstill_tests=True)
    cfg = _undisturbed(dataclasses.replace(
        base, trajectory=trajectory,
        accommodation=dataclasses.replace(base.accommodation, enabled=False)))
    start = standstill_start_s(cfg)
    assert start is not None
    return cfg, start + longest_scripts_s(cfg)


def learning_config(base: ServiceConfig, profile: AxisProfile,
                    trajectory: TrajectoryConfig | None) -> ServiceConfig:
    """The service config of a learning run: the base with the profile so far applied, on
    ``trajectory`` (None: the config's own), no active test pausing it."""
    cfg = _undisturbed(merged_config(base, profile))
    return cfg if trajectory is None else dataclasses.replace(cfg, trajectory=trajectory)


@dataclass(slots=True)
class Commissioning:
    """The steps, each printing one line through ``say`` and growing ``profile``."""

    axis: Axis
    base: ServiceConfig
    log_dir: Path
    say: Callable[[str], None] = print
    profile: AxisProfile = dataclasses.field(default_factory=AxisProfile)
    timings_s: dict[str, float] = dataclasses.field(default_factory=dict)

    def _timed(self, name: str, started: float) -> None:
        self.timings_s[name] = time.perf_counter() - started

    def commissioning_run(self) -> Path:
        cfg, duration = commissioning_config(self.base)
        log = self.log_dir / "commissioning.mcap"
        self.say(f"commissioning run on {self.axis.description}: {duration:.1f} s "
                 f"(identification trajectory, standstill tests) -> {log}")
        t0 = time.perf_counter()
        self.axis.run(cfg, duration, log)
        self._timed("commissioning_run", t0)
        return log

    def identify(self, log: Path) -> str | None:
        """Identify from the commissioning log into the profile; the reason when refused."""
        from ehfdi.cli.identify import identify_logs

        t0 = time.perf_counter()
        axis = identify_logs([log])
        self._timed("identify", t0)
        if isinstance(axis, str):
            return axis
        valve = "identified" if axis.valve is not None and not isinstance(axis.valve, str) \
            else axis.valve
        self.profile = with_identified(self.profile, axis.partial, axis.kept, str(log),
                                       axis.result.duration_s, valve)
        self.say(f"identified: {len(axis.partial.get('model', {}))} model parameters written"
                 + (f", {len(axis.kept)} keep the config's set" if axis.kept else ""))
        self._standstill(log)
        if axis.valve is not None and not isinstance(axis.valve, str):
            self.profile = with_gains(self.profile, self.base, axis.valve)
            self.say("controller gains designed for the identified valve: "
                     + str(self.profile.commissioning["controller_gains"]["reason"]))
        else:
            self.say("controller gains kept (the valve's dynamics were not identified: "
                     "the config's set is what they are designed for)")
        return None

    def _standstill(self, log: Path) -> None:
        """The standstill tests' analysis of the commissioning log into the profile."""
        from ehfdi.cli.identify import read_identification_log

        t0 = time.perf_counter()
        read = read_identification_log(log)
        assert not isinstance(read, str)  # identified from it just now
        results = standstill_results(read.cfg, merged_config(read.cfg, self.profile).model,
                                     read.samples)
        self._timed("standstill_analysis", t0)
        if results is None:
            return
        self.profile = with_standstill(self.profile, results)
        self.say("standstill tests: " + standstill_line(results))

    def learn(self, logs: list[Path]) -> str | None:
        """Learn the normal behaviour from the learning runs' logs; the reason when refused."""
        from ehfdi.cli.identify import read_identification_log

        t0 = time.perf_counter()
        samples = []
        for log in logs:
            read = read_identification_log(log)
            if isinstance(read, str):
                return read
            samples.append(read.samples)
        learnt = profile_with_learning(merged_config(self.base, self.profile), self.profile,
                                       samples, [str(x) for x in logs])
        self._timed("learn", t0)
        if isinstance(learnt, str):
            return learnt
        self.profile = learnt
        self.say("normal behaviour learnt from " + ", ".join(x.name for x in logs))
        return None

    def learning_runs(self, count: int, duration_s: float,
                      trajectory: TrajectoryConfig | None) -> list[Path]:
        cfg = learning_config(self.base, self.profile, trajectory)
        logs = []
        t0 = time.perf_counter()
        for k in range(count):
            log = self.log_dir / f"learn{k + 1}.mcap"
            self.say(f"learning run {k + 1}/{count}: {duration_s:.1f} s of the production "
                     f"trajectory with the identified model -> {log}")
            self.axis.run(cfg, duration_s, log)
            logs.append(log)
        self._timed("learning_runs", t0)
        return logs

    def summary(self) -> dict[str, Any]:
        return {k: round(v, 2) for k, v in self.timings_s.items()}


def with_identified(profile: AxisProfile, partial: dict[str, Any], kept: dict[str, str],
                    source: str, duration_s: float, valve: str | None) -> AxisProfile:
    """``profile`` with the identification's partial config and its record."""
    return profile.with_service(partial, (source,)).with_commissioning(
        {"identification": {"log": source, "duration_s": round(duration_s, 3),
                            "kept_config_sets": dict(kept), "valve": valve}})


def profile_from_commissioning(cfg: ServiceConfig, samples: dict[str, np.ndarray],
                               source: str) -> AxisProfile | str:
    """The profile of a commissioning run's samples (the per-sample entries of its log,
    ``cfg`` the config it ran with), or why the axis could not be commissioned."""
    from ehfdi.cli.identify import identified_config, identify_samples, trajectory_part

    result = identify_samples(cfg, [trajectory_part(cfg, samples)], source)
    if isinstance(result, str):
        return result
    kept = result.kept()
    partial = identified_config(result, None, kept)
    profile = with_identified(AxisProfile(), partial, kept, source, result.duration_s, None)
    results = standstill_results(cfg, merged_config(cfg, profile).model, samples)
    return profile if results is None else with_standstill(profile, results)


#: the identified null's healthy spread for the active tests, fraction of the stroke:
#: three times the worst fitted-null error over the drawn plants (6e-4,
#: docs/standstill_tests.md), which also covers the null's drift with temperature
#: over a shift (a few 1e-4 on servovalves' datasheets)
COMMISSIONED_NULL_TOLERANCE = 2e-3


def with_standstill(profile: AxisProfile, results: dict[str, Any]) -> AxisProfile:
    """``profile`` with the standstill tests' results, and their null map as the active
    tests' (``fdi.tests.null_map``) where the fit gave the null and the four edges."""
    profile = profile.with_commissioning({"standstill": results})
    null = results.get("null_map") or {}
    edges = [null.get(f"conductance_{e}_m3_per_s_sqrt_pa") for e in ("pa", "at", "pb", "bt")]
    command, width = null.get("hydraulic_null_command"), null.get("underlap_width")
    if command is None:
        return profile
    mapped: dict[str, Any] = {"command": float(f"{command:.6g}"),
                              "tolerance": COMMISSIONED_NULL_TOLERANCE}
    if width is not None and all(g is not None for g in edges):
        mapped["conductances_m3_per_s_sqrt_pa"] = [float(f"{g:.6g}") for g in edges]
        mapped["underlap_width"] = float(f"{width:.6g}")
    return profile.with_service({"fdi": {"tests": {"null_map": mapped}}})


def profile_with_learning(cfg: ServiceConfig, profile: AxisProfile,
                          samples: list[dict[str, np.ndarray]], sources: list[str]
                          ) -> AxisProfile | str:
    """``profile`` with the normal behaviour learnt from healthy runs' samples (``cfg``: the
    config with the profile so far applied), or why it could not be learnt."""
    from service.commissioning.normal import learn_normal_behaviour

    try:
        table = learn_normal_behaviour(cfg, samples)
    except ValueError as exc:
        return f"{', '.join(sources)}: {exc}"
    # the service reports the learnt variant from now on: detection at the designed rate
    # (``fdi.variant: adaptive`` in the profile restores the seed's thresholds)
    return profile.with_service({"fdi": {"normal_behaviour": table, "variant": "learnt"}},
                                tuple(sources))


def with_gains(profile: AxisProfile, base: ServiceConfig, valve: "Valve") -> AxisProfile:
    """``profile`` with the ARC's gains designed for the identified valve
    (docs/controller.md, "Gains for the identified axis"): the phase lag the shipped
    gains are verified for over the config's realism set, kept over the identified set."""
    from service.commissioning.controller_gains import design_for_valve

    design = design_for_valve(valve, base.realism, base.model, base.arc, base.runtime.period_s)
    gains = design.partial_config()
    return profile.with_service({"arc": {k: float(f"{v:.4g}") for k, v in gains["arc"].items()}}
                                ).with_commissioning({"controller_gains": {
                                    "scale": round(design.scale, 4), "reason": design.reason}})


def standstill_results(run_cfg: ServiceConfig, model: "ModelConfig",
                       samples: dict[str, np.ndarray]) -> dict[str, Any] | None:
    """What the standstill tests of a commissioning run measured (its per-sample entries,
    ``run_cfg`` the config it ran with, ``model`` the identified one the flows are
    computed with), as the profile's ``commissioning.standstill`` entry; None when the run
    had no standstill tests."""
    from service.commissioning.script import standstill_start_s
    from service.commissioning.standstill import StandstillSample
    from service.commissioning.standstill_analysis import analyse

    start = standstill_start_s(run_cfg)
    if start is None:
        return None
    first = int(np.searchsorted(samples["t_s"], start))
    supply = samples.get("supply_pa")
    tests = [StandstillSample(float(samples["t_s"][k]), float(samples["position_m"][k]),
                              float(samples["p1_pa"][k]), float(samples["p2_pa"][k]),
                              float(samples["command"][k]),
                              float(supply[k]) if supply is not None and np.isfinite(supply[k])
                              else None)
             for k in range(first, samples["t_s"].size)]
    try:
        return analyse(run_cfg.standstill, model, tests, run_model=run_cfg.model).as_dict()
    except ValueError as exc:  # the log is not of this sequence (another config or model)
        return {"refusals": [{"test": "replay", "parameter": "all", "reason": str(exc)}]}


def standstill_line(results: dict[str, Any]) -> str:
    """One line on what the standstill tests measured and refused."""
    parts = []
    bulk = results.get("bulk_modulus")
    if bulk:
        parts.append(f"oil bulk modulus {bulk['oil_bulk_modulus_pa'] / 1e6:.0f} MPa, air "
                     f"fraction {bulk['air_fraction']:.4f}")
    null = results.get("null_map")
    if null and null.get("hydraulic_null_command") is not None:
        parts.append(f"hydraulic null {null['hydraulic_null_command']:+.4f}")
    parts.append(f"{len(results.get('decay', []))} decay signatures")
    refusals = results.get("refusals", [])
    if refusals:
        parts.append("not pinned: " + "; ".join(f"{r['test']} {r['parameter']} ({r['reason']})"
                                                for r in refusals))
    if results.get("aborted"):
        parts.append(f"aborted: {results['aborted']}")
    return ", ".join(parts)
