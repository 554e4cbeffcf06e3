"""The one pint registry, and text -> SI float conversion with a dimension check.

pint is used here, at the file boundary, and nowhere else: everything past
:func:`to_si` is a plain float in SI units (m, kg, s, N, Pa, A, rad).

Conventions beyond pint's defaults:

- ``"g"`` on an acceleration key means standard gravity (9.80665 m/s^2), not gram, and
  ``"g^2/Hz"`` / ``"g²/Hz"`` on a PSD key means (standard gravity)^2 per hertz;
- ``"dB"`` values are kept in dB (a float), ``"%"`` values become fractions (``"3 %"`` -> 0.03),
  angles on an ``angle_deg`` key are kept in degrees (``"0.5 rad"`` -> 28.6);
- a bare number is taken to be SI already; a bare numeric *string* (``"21"``) is refused on a
  dimensional key, because pint would read it as dimensionless;
- a string must start with one number and hold no other: pint would read ``"21,5 MPa"`` as
  215 MPa and ``"21 MPa 3"`` as 63 MPa, and a unit without a number (``"MPa"``) as 1 MPa;
- on a frequency key an angular unit is an angular frequency: ``"628 rad/s"`` and
  ``"6000 rpm"`` are 100 Hz (pint treats the radian as dimensionless and would give 628 Hz).
"""
from __future__ import annotations

import math
import re
from functools import cache
from typing import TYPE_CHECKING, Any

from shakecli.errors import UnitError

if TYPE_CHECKING:
    import pint


@cache
def _registry() -> pint.UnitRegistry:
    """The single registry of the package (module attribute ``ureg``), built at the first unit
    string: importing pint and building the registry takes a few tenths of a second, which
    ``shakecli keys`` and a case of plain SI numbers do not need."""
    import pint

    ureg: pint.UnitRegistry = pint.UnitRegistry(autoconvert_offset_to_baseunit=True)
    ureg.define("standard_gravity_g = 9.80665 m/s^2")
    return ureg


def __getattr__(name: str):
    if name == "ureg":  # the single registry of the package, as it was a module attribute
        return _registry()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

#: Dimensions used in the case schema: name -> (pint dimensionality string, SI unit label)
DIMENSIONS: dict[str, tuple[str | None, str]] = {
    "pressure": ("[mass] / [length] / [time] ** 2", "Pa"),
    "length": ("[length]", "m"),
    "area": ("[length] ** 2", "m²"),
    "volume": ("[length] ** 3", "m³"),
    "mass": ("[mass]", "kg"),
    "density": ("[mass] / [length] ** 3", "kg/m³"),
    "dynamic_viscosity": ("[mass] / [length] / [time]", "Pa·s"),
    "time": ("[time]", "s"),
    "frequency": ("1 / [time]", "Hz"),
    "current": ("[current]", "A"),
    "force": ("[mass] * [length] / [time] ** 2", "N"),
    "velocity": ("[length] / [time]", "m/s"),
    "acceleration": ("[length] / [time] ** 2", "m/s²"),
    "stiffness": ("[mass] / [time] ** 2", "N/m"),
    "damping": ("[mass] / [time]", "N·s/m"),
    "inertia": ("[mass] * [length] ** 2", "kg·m²"),
    "rot_damping": ("[mass] * [length] ** 2 / [time]", "N·m·s/rad"),
    "rot_stiffness": ("[mass] * [length] ** 2 / [time] ** 2", "N·m/rad"),
    "torque_constant": ("[mass] * [length] ** 2 / [time] ** 2 / [current]", "N·m/A"),
    "first_moment": ("[mass] * [length]", "kg·m"),
    "flow": ("[length] ** 3 / [time]", "m³/s"),
    "flow_gain_pilot": ("[length] ** 2 / [time]", "m²/s"),
    "flow_pressure": ("[length] ** 4 * [time] / [mass]", "m⁵/(N·s)"),
    "kp": ("[current] / [length]", "A/m"),
    "ki": ("[current] / [length] / [time]", "A/(m·s)"),
    "kv": ("[current] * [time] / [length]", "A·s/m"),
    "ka": ("[current] * [time] ** 2 / [length]", "A·s²/m"),
    "psd_accel": ("[length] ** 2 / [time] ** 3", "(m/s²)²/Hz"),
    "accel_sensitivity": ("[time] ** 2", "m/(m/s²)"),
    "frequency_rate": ("1 / [time] ** 2", "Hz/s"),
    "dimensionless": ("", "1"),
    "fraction": ("", "1"),  # accepts "3 %"
    "angle_deg": ("", "deg"),  # an angle kept in degrees: "45 deg", "0.785 rad" or a number in degrees
    "db": (None, "dB"),  # accepts "40 dB" or a number in dB
}

_G_TOKEN = re.compile(r"(?<![A-Za-z_])g(?![A-Za-z_0-9])")
_LEADING_NUMBER = re.compile(r"^[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|infinity|inf)",
                             re.IGNORECASE)
_EXPONENT = re.compile(r"(?:\^|\*\*)\s*\(?\s*[+-]?\d+(?:\.\d+)?\s*\)?")
_RECIPROCAL = re.compile(r"(?<![\w.])1\s*/")


def si_unit(dimension: str) -> str:
    """SI unit label of a schema dimension (for tables and docs)."""
    return DIMENSIONS[dimension][1]


@cache
def _dimensionality(dimension: str):
    ureg = _registry()
    dim_str = DIMENSIONS[dimension][0]
    if not dim_str:
        return ureg.dimensionless.dimensionality
    return ureg.parse_expression("1").dimensionality if dim_str == "" else ureg.get_dimensionality(dim_str)


def _prep(text: str, dimension: str) -> str:
    s = text.strip().replace("²", "^2").replace("³", "^3").replace("µ", "u").replace("μ", "u")
    s = s.replace("·", "*")
    if dimension in ("acceleration", "psd_accel", "accel_sensitivity"):
        s = _G_TOKEN.sub("standard_gravity_g", s)
    return s


def to_si(value, dimension: str) -> float:
    """Convert a case-file value to a float in SI units of ``dimension``.

    Parameters
    ----------
    value : float, int or str
        A number (taken as SI) or a string with units (``"21 MPa"``).
    dimension : str
        A key of :data:`DIMENSIONS`.

    Returns
    -------
    float
        The value in SI (``db``: in dB; ``fraction``: as a fraction).

    Raises
    ------
    UnitError
        Unknown unit, unparsable text, or a unit of the wrong dimension.
    """
    if isinstance(value, bool):
        raise UnitError("expected a number or a string with units, got a boolean")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):
        raise UnitError(f"expected a number or a string with units, got {type(value).__name__}")
    text = value.strip()
    if dimension == "db":
        m = re.fullmatch(r"([-+0-9.eE]+)\s*(dB)?", text)
        if not m:
            raise UnitError(f"cannot read {value!r} as a level in dB")
        try:
            return float(m.group(1))
        except ValueError as exc:
            raise UnitError(f"cannot read {value!r} as a level in dB") from exc
    try:
        number = float(text)
    except ValueError:
        number = None
    if number is not None:
        if DIMENSIONS[dimension][0]:
            raise UnitError(
                f"{value!r} has no unit; write a number (SI, {si_unit(dimension)}) or a string with a unit"
            )
        return number
    if "," in text:
        raise UnitError(f"cannot read {value!r}: use a decimal point, not a comma")
    lead = _LEADING_NUMBER.match(text)
    if not lead:
        raise UnitError(f"cannot read {value!r}: write a number followed by a unit, e.g. '21 MPa'")
    rest = _RECIPROCAL.sub("", _EXPONENT.sub("", text[lead.end():].replace("²", "^2").replace("³", "^3")))
    if re.search(r"(?<![A-Za-z_])\d", rest):  # a digit that is not part of a unit name
        raise UnitError(f"cannot read {value!r}: more than one number (write one number and one unit)")
    ureg = _registry()
    try:
        q: Any = ureg.Quantity(_prep(text, dimension))
    except Exception as exc:  # pint raises several types (UndefinedUnitError, DimensionalityError...)
        raise UnitError(f"cannot read {value!r} as a quantity ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(q, ureg.Quantity):
        return float(q)
    want = _dimensionality(dimension)
    if q.dimensionality != want:
        raise UnitError(
            f"{value!r} has dimension {q.dimensionality}, expected {dimension} ({si_unit(dimension)})"
        )
    base = q.to_base_units()
    mag = base.magnitude
    if dimension == "angle_deg":
        if dict(base.unit_items()).get("radian", 0) != 1:
            raise UnitError(f"{value!r} is not an angle; write degrees ('45 deg', or a number) or radians ('0.8 rad')")
        mag = q.to("degree").magnitude
    elif dimension in ("dimensionless", "fraction"):
        mag = q.to("dimensionless").magnitude
    elif dimension in ("frequency", "frequency_rate"):
        # Hz are cycles per second; pint's radian is dimensionless, so rad/s and rpm would
        # otherwise pass for Hz, 2 pi too large.
        rad = dict(base.unit_items()).get("radian", 0)
        if rad == 1:
            mag = mag / (2.0 * math.pi)
        elif rad != 0:
            raise UnitError(f"{value!r} has an angle to the power {rad}, expected {dimension} ({si_unit(dimension)})")
    return float(mag)
