"""Run a case from Python and read its figures: the API behind `shakecli run`.

    python docs/examples/run_a_case.py [OUT]

Loads the shipped paper case, runs every analysis, prints the headline figures and writes
results.json and the CSV tables to OUT/paper-14mpa/ (default: a temporary folder).
"""
import sys
import tempfile
from pathlib import Path

import shakecli

ROOT = Path(__file__).resolve().parents[2]

case = shakecli.load_case(ROOT / "cases" / "paper-14mpa.toml")
res = shakecli.run_case(case)

# the figures are dataclasses of SI floats (None when not computable, with the reason in warnings)
for direction in ("extend", "retract"):
    f = res.frequency[direction]["adaptive"]
    print(f"{direction}: attenuation at the resonance {f.attenuation_at_resonance_db:.1f} dB "
          f"(notch at {f.notch_frequency_hz:.2f} Hz)")
for name, modes in res.sine.items():
    print(f"{name}: THD {modes['off'].thd_percent:.2f} % without notch, "
          f"{modes['adaptive'].thd_percent:.2f} % with the adaptive notch")
failed = [c.name for c in res.criteria if not c.passed]
print("passed" if res.passed else f"failed: {', '.join(failed)}")

# every table as a pandas DataFrame, and the files of `shakecli run`
tables = res.tables()
print(sorted(tables))
out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp())
folder = shakecli.write_outputs(res, out, "paper-14mpa", formats=("json", "csv"))
print(f"wrote {folder}")
