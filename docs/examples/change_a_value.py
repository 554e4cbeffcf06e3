"""Change case values from Python: `Case.with_values` re-resolves the case, so values derived
from the one you change follow it, and a bad value is refused as the file would be.

    python docs/examples/change_a_value.py
"""
from pathlib import Path

import shakecli
from shakecli.errors import CaseError
from shakecli.model.derived import derived_quantities

ROOT = Path(__file__).resolve().parents[2]

case = shakecli.load_case(ROOT / "cases" / "paper-14mpa.toml")
for p_s in ("18 MPa", "21 MPa", "28 MPa"):
    c = case.with_values({"operating.supply_pressure": p_s})
    d = derived_quantities(c)
    # the valve bench pressure defaults to the supply pressure: it follows
    print(f"p_s = {p_s}: bench at {c.tests.valve.supply_pressure / 1e6:.0f} MPa, "
          f"hydraulic mode {d['hydraulic_frequency_hz_extend']:.2f} Hz, "
          f"damping {d['hydraulic_damping_extend']:.4f}")

try:
    case.with_values({"operating.supply_pressure": "21 mPa"})  # millipascal: a typo
except CaseError as exc:
    print("refused:", exc.problems[0][1], "-", exc.problems[0][2])
