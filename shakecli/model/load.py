"""The table's moving mass and static load (docs/model.md): the one place every user of the load
(the plant's parameter vector, the envelope, the derived quantities, the validator) takes them.

The dynamics move ``m = m_t + m_payload`` (``load.mass``: table, piston and rod;
``load.payload_mass``: the specimen bolted to the table). The static force on the table, positive
resisting extension, is

    F_ext = W + A_1 p_L,extra,    W = m g  (table.orientation = "vertical"),  W = 0 (horizontal)

with ``g`` the standard acceleration of gravity and ``p_L,extra`` = ``operating.load_pressure``:
on a horizontal table the whole static load, on a vertical one an additional process load on
top of the weight (the cylinder lifts the table, ``+y`` is up). The model's load pressure is
``p_L = F_ext / A_1``; it sets the valve drop ``p_s − p_L`` of the flow forces, the operating
points and the standstill the engine starts from.

Plain Python on floats (no kernels): the validator imports it.
"""
from __future__ import annotations

#: standard acceleration of gravity [m/s²] (CGPM 1901, ISO 80000-3)
STANDARD_GRAVITY = 9.80665


def moving_mass(case) -> float:
    """Moving mass of the dynamics ``m = m_t + m_payload`` [kg] (``load.mass + load.payload_mass``)."""
    return case.load.mass + case.load.payload_mass


def table_weight(m: float, orientation: str) -> float:
    """Weight along the cylinder axis [N] of a moving mass ``m`` [kg]: ``m g`` on a vertical
    table (resisting extension), 0 on a horizontal one (gravity across the axis)."""
    return m * STANDARD_GRAVITY if orientation == "vertical" else 0.0


def weight(case) -> float:
    """Weight of the moving mass along the cylinder axis [N] (:func:`table_weight` of
    :func:`moving_mass`)."""
    return table_weight(moving_mass(case), case.table.orientation)


def static_load_force(case) -> float:
    """Static load ``F_ext = W + A_1 p_L,extra`` [N], positive resisting extension: the weight
    (vertical tables) plus ``operating.load_pressure`` across the piston area."""
    return weight(case) + case.cylinder.piston_area * case.operating.load_pressure


def effective_load_pressure(case) -> float:
    """The model's load pressure ``p_L = F_ext / A_1`` [Pa] (weight included)."""
    return static_load_force(case) / case.cylinder.piston_area
