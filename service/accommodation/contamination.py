"""Contamination accommodation, seed Theorem 3: the projection sets of theta_beta and
theta_q moved outside the healthy ones (air below, water above), held at the
identification (docs/accommodation.md, "Contamination")."""

from typing import TYPE_CHECKING

from dbc.messages import IsolatedFault
from service.accommodation.strategy import Room
from service.fdi.decision import FdiStatus

if TYPE_CHECKING:
    from service.accommodation.core import Accommodation

_AIR, _WATER = IsolatedFault.CONTAMINATION_AIR, IsolatedFault.CONTAMINATION_WATER


class Contamination:
    """The controller's bulk-modulus sets moved to the identified value."""

    room = Room.CONTROLLER

    def start(self, acc: "Accommodation", t_s: float, fault: FdiStatus) -> bool:
        arc = acc.arc
        if arc is None:
            return False
        cfg = acc.cfg.accommodation
        if fault.isolated is _WATER and not cfg.compensate_water:
            return False  # reported only (config/service.yaml says why)
        b = acc.cfg.model.bulk_modulus_pa
        f = cfg.max_contamination_fraction
        if not b.min * (1.0 - f) <= fault.size <= b.max * (1.0 + f):
            acc.safe_stop(t_s, f"bulk modulus {fault.size:.3g} Pa beyond the tolerable range")
        kq = acc.monitor.est.flow_gain_factor if acc.monitor is not None else 1.0
        arc.start_contamination_compensation(
            fault.isolated is _AIR, fault.size / acc.model.beta_n, kq,
            cfg.max_contamination_fraction, cfg.ramp_s, cfg.identified_band)
        return True
