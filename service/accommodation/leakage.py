"""Internal-leakage accommodation, seed Theorem 2: u_Ra with the leakage parameter adapted
on line, the pressure estimates held at the batch-LS identification (docs/accommodation.md,
"Leakage")."""

from typing import TYPE_CHECKING

from service.accommodation.strategy import Room
from service.fdi.decision import FdiStatus

if TYPE_CHECKING:
    from service.accommodation.core import Accommodation


class Leakage:
    """The controller's leakage compensation, from the identified size."""

    room = Room.CONTROLLER

    def start(self, acc: "Accommodation", t_s: float, fault: FdiStatus) -> bool:
        arc, monitor = acc.arc, acc.monitor
        if monitor is None or arc is None:
            return False
        cfg = acc.cfg.accommodation
        if fault.size > cfg.max_internal_leakage_m3_per_s_pa:
            acc.safe_stop(t_s, f"leakage {fault.size:.3g} beyond "
                          f"{cfg.max_internal_leakage_m3_per_s_pa:.3g} m^3/(s Pa)")
        tb, tq = monitor.ident.healthy_pressure_parameters()
        beta_n = acc.model.beta_n
        beta = tb * beta_n
        theta0 = beta * fault.size / (beta_n * 1e-12)
        theta_max = beta * cfg.max_internal_leakage_m3_per_s_pa / (beta_n * 1e-12)
        arc.start_leakage_compensation(theta0, theta_max, cfg.ramp_s, (tb, tq),
                                       cfg.identified_band, cfg.leakage_adaptation_rate)
        return True
