"""The constants of the ARSR reconstructions and their error bounds (service/fdi/arsr.py),
from the service's config."""

import math

import numpy as np

from service.config import FdiConfig, ModelConfig
from service.fdi import arsr


def residual_model_constants(fdi: FdiConfig, model: ModelConfig) -> np.ndarray:
    """The constants of the reconstructions and their error bounds (service/fdi/arsr.py):
    geometry, the worst-case bulk modulus and flow terms, the nominal force equation and
    the bound of its error from the uncertainty sets."""
    a1, a2 = model.area_head_m2, model.area_rod_m2
    beta_max = model.bulk_modulus_pa.max
    kq_n = model.flow_gain_m3_per_s_sqrt_pa.nominal
    dq = model.flow_uncertainty_fraction * kq_n * math.sqrt(model.rated_pressure_drop_pa)
    ev = fdi.residuals.velocity_error_bound_m_per_s
    mm, bv = model.mass_kg, model.viscous_damping_n_s_per_m
    mc = np.zeros(arsr.N_MODEL)
    mc[[arsr.M_A1, arsr.M_A2, arsr.M_VH1, arsr.M_VH2, arsr.M_PS, arsr.M_PR]] = (
        a1, a2, model.volume_head_m3, model.volume_rod_m3, model.supply_pressure_pa,
        model.return_pressure_pa)
    mc[[arsr.M_BM, arsr.M_C1, arsr.M_C2]] = (beta_max, beta_max * (dq + a1 * ev),
                                             beta_max * (dq + a2 * ev))
    mc[[arsr.M_MASS, arsr.M_B, arsr.M_FC, arsr.M_VC]] = (
        mm.nominal, bv.nominal, model.coulomb_friction_n.nominal, model.coulomb_smoothing_m_per_s)
    mc[arsr.M_DM] = max(mm.max - mm.nominal, mm.nominal - mm.min) / mm.min
    mc[arsr.M_DB] = bv.max - bv.min
    mc[arsr.M_DC] = (model.coulomb_friction_n.max + max(abs(model.lumped_force_n.min),
                                                        abs(model.lumped_force_n.max))
                     + model.force_uncertainty_n)
    mc[arsr.M_MMIN] = mm.min
    # the supply exactly as configured until the pipeline says otherwise (set_supply)
    mc[[arsr.M_PS_LO, arsr.M_PS_HI, arsr.M_DROOP]] = (model.supply_pressure_pa,
                                                      model.supply_pressure_pa, 0.0)
    return mc
