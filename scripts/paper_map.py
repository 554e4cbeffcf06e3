"""Measured map behind the paper case's calibration (docs/model.md, "The paper case").

For each proportional gain k_p and vibration environment it runs the paper case through
`run_case` (the same analyses as `shakecli run`) and prints every reproduction row that the
calibration can move: attenuation at the resonance (adaptive notch, extend / retract) and the
THD of the two sines without notch and with the adaptive notch, each against the paper's
value, with the count of rows inside the tolerance (±10 %, or inside / within 10 % of a range's
nearer edge).

    python scripts/paper_map.py [--quick]

Reads cases/paper-14mpa.toml and overrides controller.kp and [[vibration.environment]].
"""
from __future__ import annotations

import argparse
import copy
import math
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from shakecli.case.case import resolve  # noqa: E402
from shakecli.errors import ShakeError  # noqa: E402
from shakecli.run import run_case  # noqa: E402

ROWS = (("att ext", "frequency.extend.adaptive.attenuation_at_resonance_db", (39.5,)),
        ("att ret", "frequency.retract.adaptive.attenuation_at_resonance_db", (40.4,)),
        ("THD t off", "sine.sin_t.off.thd_percent", (12, 13)),
        ("THD t ad", "sine.sin_t.adaptive.thd_percent", (2, 2.5)),
        ("THD 2pi off", "sine.sin_2pi_t.off.thd_percent", (14, 15)),
        ("THD 2pi ad", "sine.sin_2pi_t.adaptive.thd_percent", (2.5, 3)))


def within(v, ref):
    if v is None or not math.isfinite(v):
        return False
    if len(ref) == 1:
        return abs(v - ref[0]) <= 0.1 * abs(ref[0])
    lo, hi = ref
    return lo * 0.9 <= v <= hi * 1.1


def get(doc, path):
    for p in path.split("."):
        doc = (doc or {}).get(p)
    return doc


def variant(base, kp, env):
    d = copy.deepcopy(base)
    d["controller"]["kp"] = kp
    d.setdefault("vibration", {})["environment"] = env
    d.pop("criteria", None)
    return resolve(d, str(ROOT / "cases" / "map.toml"), base_dir=ROOT / "cases")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default=str(ROOT / "cases" / "paper-14mpa.toml"))
    ap.add_argument("--quick", action="store_true", help="a 3 x 3 map")
    a = ap.parse_args(argv)
    base = tomllib.loads(Path(a.case).read_text())
    kps = [0.6, 0.9, 1.05] if a.quick else [0.5, 0.7, 0.85, 0.95, 1.0, 1.05]
    envs = {"none": [],
            "sine 43 Hz 2 m/s2": [{"kind": "sine", "amplitude": "2 m/s^2", "frequency": "43 Hz"}],
            "sine 43 Hz 6 m/s2": [{"kind": "sine", "amplitude": "6 m/s^2", "frequency": "43 Hz"}],
            "random 30-60 Hz 0.02 g2/Hz": [{"kind": "random", "psd": "0.02 g^2/Hz", "f_low": "30 Hz",
                                             "f_high": "60 Hz", "seed": 3}],
            "random 30-60 Hz 0.1 g2/Hz": [{"kind": "random", "psd": "0.1 g^2/Hz", "f_low": "30 Hz",
                                            "f_high": "60 Hz", "seed": 3}]}
    if a.quick:
        envs = {k: envs[k] for k in ("none", "sine 43 Hz 6 m/s2", "random 30-60 Hz 0.1 g2/Hz")}
    print("| kp A/m | vibration | " + " | ".join(r[0] for r in ROWS) + " | rows within |")
    print("|---" * (len(ROWS) + 3) + "|")
    print("| paper | | " + " | ".join("-".join(f"{x:g}" for x in r[2]) for r in ROWS) + " | |")
    t0 = time.perf_counter()
    for kp in kps:
        for name, env in envs.items():
            try:
                doc = run_case(variant(base, kp, env)).to_json()
                vals = [get(doc, r[1]) for r in ROWS]
            except ShakeError as e:
                print(f"| {kp:g} | {name} | failed: {e} |")
                continue
            n_ok = sum(within(v, r[2]) for v, r in zip(vals, ROWS))
            cells = ["—" if v is None else f"{v:.3g}" + ("*" if within(v, r[2]) else "") for v, r in zip(vals, ROWS)]
            print(f"| {kp:g} | {name} | " + " | ".join(cells) + f" | {n_ok} of {len(ROWS)} |", flush=True)
    print(f"\n(* inside the tolerance; {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
