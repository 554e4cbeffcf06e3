"""The ``derived`` block of results.json (the README): the paper's closed forms evaluated
on the case (docs/model.md), and the hydraulic mode of the linearised plant in each direction."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from shakecli.model import cylinder as cyl
from shakecli.model.plant import S_Y, STATE_NAMES, Plant, active_states, hydraulic_mode


def derived_quantities(case, plant: Plant | None = None) -> dict[str, float]:
    """Closed forms (``kc`` … ``kh_retract``), linearised-plant mode (``hydraulic_*``) and the
    model's static load pressure ``load_pressure_effective = F_ext / A_1`` [Pa] (on a vertical
    table the weight's share included, :mod:`shakecli.model.load`).

    ``kh_extend`` / ``kh_retract`` are the paper's closed form ``4 β_e A_1² / V_e`` (its
    symmetric-cylinder formula) with each direction's ``V_e``; whether the retract one matches
    the paper's printed 3e7 N/m is for the reproduction table to show. ``kh_model_*`` is the
    stiffness the model actually has at that direction's operating point,
    ``β_e (A_1²/V_1 + A_2²/V_2)``, the one its hydraulic frequency comes from.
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
        pd = plant.for_direction(d)  # the direction's static load (operating.load_sense)
        op = pd.operating_point(d)
        f_h, z_h = hydraulic_mode(_state_matrix(pd, op))
        out[f"hydraulic_frequency_hz_{name}"] = f_h
        out[f"hydraulic_damping_{name}"] = z_h
        # the stiffness the model has at that operating point, beta_e (A_1^2/V_1 + A_2^2/V_2),
        # the one its hydraulic frequency comes from (kh_* above is the paper's closed form)
        y = float(op.x[S_Y])
        out[f"kh_model_{name}"] = cyl.kh_general(fl.bulk_modulus, cy.piston_area, n * cy.piston_area,
                                                 cy.chamber_volume_1 + cy.piston_area * y,
                                                 cy.chamber_volume_2 - n * cy.piston_area * y)
    # the model's static load pressure F_ext / A_1 [Pa]: operating.load_pressure, plus the
    # weight (m_t + m_payload) g / A_1 on a vertical table (shakecli.model.load)
    out["load_pressure_effective"] = plant.param("F_ext") / plant.param("A_1")
    return out


def _state_matrix(plant: Plant, op) -> SimpleNamespace:
    """The ``A`` matrix and ``state_labels`` of :meth:`Plant.linearize` at ``op`` (what
    :func:`hydraulic_mode` reads), from :meth:`Plant.jacobians` directly: the same numbers,
    without building a python-control model (importing python-control takes about a second
    and loads matplotlib)."""
    A = plant.jacobians(op.x, op.i, 0.0)[0]
    act = active_states(plant.p)
    return SimpleNamespace(A=A[np.ix_(act, act)], state_labels=[STATE_NAMES[s] for s in act])
