"""The ``derived`` block of results.json (INTERFACE.md §3): the paper's closed forms evaluated
on the case (MODEL.md §3), and the hydraulic mode of the linearised plant in each direction."""
from __future__ import annotations

from shakecli.model import cylinder as cyl
from shakecli.model.plant import Plant, hydraulic_mode


def derived_quantities(case, plant: Plant | None = None) -> dict[str, float]:
    """Closed forms (``kc`` … ``kh_retract``) and linearised-plant mode (``hydraulic_*``).

    ``kh_retract`` uses the paper's own formula ``4 β_e A_1² / V_e`` with the retract volume;
    whether it matches the paper's printed 3e7 N/m is for the reproduction table to show.
    """
    cy, fl = case.cylinder, case.fluid
    n = cy.area_ratio
    kc = case.valve.spool.null_flow_pressure_coefficient
    ctc_e = cyl.ctc_extend(n, cy.internal_leakage, cy.external_leakage)
    ctc_r = cyl.ctc_retract(n, cy.internal_leakage, cy.external_leakage)
    out = {
        "kc": kc,
        "ctc_extend": ctc_e,
        "ctc_retract": ctc_r,
        "kce_extend": kc + ctc_e,
        "kce_retract": kc + ctc_r,
        "kh_extend": cyl.kh_paper(fl.bulk_modulus, cy.piston_area, cy.volume_extend),
        "kh_retract": cyl.kh_paper(fl.bulk_modulus, cy.piston_area, cy.volume_retract),
    }
    plant = plant or Plant.from_case(case)
    for d, name in ((1, "extend"), (-1, "retract")):
        f_h, z_h = hydraulic_mode(plant.linearize(d))
        out[f"hydraulic_frequency_hz_{name}"] = f_h
        out[f"hydraulic_damping_{name}"] = z_h
    return out
