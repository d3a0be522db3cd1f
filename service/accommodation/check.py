"""The accommodation check (docs/accommodation.md, "The check"): does the hypothesis explain
the data? The tracking after the hand-over against the healthy tracking before the
detection."""

from service.config import AccommodationConfig


class TrackingCheck:
    """The healthy tracking's mean square (a first-order average while no alarm is
    raised) and the tracking over the check's window."""

    def __init__(self, cfg: AccommodationConfig, period_s: float) -> None:
        self.cfg = cfg
        self.period_s = period_s
        self.baseline_ms: float | None = None  # healthy tracking, mean square [m^2]
        self.sum_m2 = 0.0
        self.samples = 0
        self.done = False

    def learn(self, error_m: float) -> None:
        """A healthy sample (no alarm raised)."""
        e2 = error_m * error_m
        if self.baseline_ms is None:
            self.baseline_ms = e2
        else:
            self.baseline_ms += (e2 - self.baseline_ms) * (self.period_s
                                                           / self.cfg.check_baseline_tau_s)

    def add(self, since_s: float, error_m: float) -> bool:
        """A sample ``since_s`` after the window opened; True when the window is complete
        (the verdict is due, once)."""
        if self.done or since_s < 0.0:
            return False
        if since_s < self.cfg.check_window_s:
            self.sum_m2 += error_m * error_m
            self.samples += 1
            return False
        self.done = True
        return self.samples > 0

    def verdict(self) -> tuple[float, float, float]:
        """(tracking RMS over the window, the healthy RMS, the limit) [m]."""
        rms = (self.sum_m2 / self.samples) ** 0.5
        base = (self.baseline_ms or 0.0) ** 0.5
        return rms, base, max(self.cfg.check_ratio * base, self.cfg.check_floor_m)
