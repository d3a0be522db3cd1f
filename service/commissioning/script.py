"""Open-loop command scripts the pipeline runs in place of the controller (the standstill
tests of commissioning), and the return to the trajectory's rest position after one.

A script is asked once per sample for the valve command to send (None: it has finished).
It sees only the measurement and its own state, so running it again over a log's samples
gives the same commands and phases (the analysis recovers the phases so).
"""

import logging
import math
from dataclasses import dataclass
from typing import Protocol

from service.commissioning.standstill import StandstillTests
from service.config import ServiceConfig
from service.trajectory import Trajectory

#: rest after the identification trajectory before the standstill tests: the loop settles
#: onto the rest position (the ARC's error decays within a few tens of milliseconds; 0.5 s
#: is ten times that)
STANDSTILL_AFTER_S = 0.5

log = logging.getLogger(__name__)


class CommandScript(Protocol):
    @property
    def phase(self) -> str:
        """What the script is doing at the last sample (for the log)."""
        ...

    def step(self, t_s: float, position_m: float, p1_pa: float, p2_pa: float) -> float | None:
        """The valve command for this sample, None once the script has finished."""
        ...


@dataclass(slots=True)
class ReturnHome:
    """After a script: a gentle proportional move back to ``home_m`` (the trajectory's rest
    position), so the controller takes over without a step of its error.

    ``gain_per_m``: command per metre of error. With the rod's velocity about K_v u (K_v the
    valve's full-opening speed, 0.1-1 m/s on axes of this kind) the move is a first-order
    loop of time constant 1 / (gain K_v): 20 /m gives 0.05-0.5 s, slow against the 1 ms
    of transport delay (no overshoot), quick against the tests. ``max_command`` (0.1) caps
    the speed at a tenth of the valve's; done once within ``tolerance_m`` for ``settle_s``,
    or after ``timeout_s`` (the controller then takes over from where the rod is)."""

    home_m: float = 0.0
    gain_per_m: float = 20.0
    max_command: float = 0.1
    tolerance_m: float = 0.5e-3
    settle_s: float = 0.2
    timeout_s: float = 10.0
    _started_s: float = math.nan
    _inside_since_s: float = math.nan
    null_command: float = 0.0

    @property
    def phase(self) -> str:
        return "return"

    def step(self, t_s: float, position_m: float, p1_pa: float, p2_pa: float) -> float | None:
        if math.isnan(self._started_s):
            self._started_s = t_s
        error = position_m - self.home_m
        if abs(error) <= self.tolerance_m:
            if math.isnan(self._inside_since_s):
                self._inside_since_s = t_s
            if t_s - self._inside_since_s >= self.settle_s:
                return None
        else:
            self._inside_since_s = math.nan
        if t_s - self._started_s > self.timeout_s:
            return None
        u = -self.gain_per_m * error
        return self.null_command + max(-self.max_command, min(self.max_command, u))


def standstill_start_s(cfg: ServiceConfig) -> float | None:
    """When the standstill tests start in a commissioning run (None: the config runs none)."""
    if cfg.trajectory.kind != "commissioning" or not cfg.trajectory.standstill_tests:
        return None
    duration = Trajectory(cfg.trajectory).duration_s
    assert duration is not None
    return duration + STANDSTILL_AFTER_S


def commissioning_scripts(cfg: ServiceConfig) -> tuple[list[CommandScript], float]:
    """The scripts a commissioning run's pipeline runs and from when: the standstill tests,
    then the return to the trajectory's rest position (none for other configs)."""
    start = standstill_start_s(cfg)
    if start is None:
        return [], math.inf
    return [StandstillTests(cfg.standstill, cfg.model), ReturnHome()], start


def longest_scripts_s(cfg: ServiceConfig) -> float:
    """The longest the scripts of :func:`commissioning_scripts` can take [s]."""
    return cfg.standstill.longest_s() + ReturnHome().timeout_s + ReturnHome().settle_s


class ScriptRunner:
    """The scripts a pipeline runs in place of its controller from ``from_s`` on, one after
    the other."""

    def __init__(self, scripts: list[CommandScript], from_s: float) -> None:
        self.scripts = list(scripts)
        self.from_s = from_s

    def due(self, t_s: float) -> bool:
        """A script commands this sample."""
        return bool(self.scripts) and t_s >= self.from_s

    def step(self, t_s: float, position_m: float, p1_pa: float, p2_pa: float) -> float | None:
        """The running script's command, finished ones dropped (None: all have finished)."""
        while self.scripts:
            u = self.scripts[0].step(t_s, position_m, p1_pa, p2_pa)
            if u is not None:
                return max(-1.0, min(1.0, u))
            log.info("%s finished at t=%.3f s", self.scripts.pop(0).phase, t_s)
        return None
