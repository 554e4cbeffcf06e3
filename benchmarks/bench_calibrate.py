"""Wall time of ``shakecli calibrate`` (docs/calibrate.md) on three keys against a measured FRF.

Run::

    .venv/bin/python benchmarks/bench_calibrate.py            # --jobs 1 and 2, and the peer
    .venv/bin/python benchmarks/bench_calibrate.py --json

The synthetic log is the paper case with a stiff specimen (load.stiffness = 3e7 N/m, where
load.mass, fluid.bulk_modulus and load.viscous_damping are all identifiable from the closed
loop), its extend closed-loop FRF at the 796 bins of a 0.25 Hz H1 estimate (1-200 Hz) with 0.05 dB / 0.3 deg noise; the fit
starts 30 % off. Timed in this process, each once after a warm-up:

- ``peer``: the same least_squares with scipy's own forward-difference Jacobian (``jac =
  "2-point"``, serial);
- ``jobs=1``: shakecli's Jacobian (the same forward differences), serial;
- ``jobs=2``: its columns on a pool of two processes (pool start-up included).

It prints wall time, model evaluations and each time as a ratio to the peer. Goal: under 2
minutes. A script, not a timed test.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
THREE = ("load.mass", "fluid.bulk_modulus", "load.viscous_damping")


def _setup(folder: Path) -> Path:
    from shakecli.calibrate.targets import synthetic_frf
    from shakecli.case.case import load_case

    src = (ROOT / "cases" / "paper-14mpa.toml").read_text()
    src = src.replace('viscous_damping = "1000 N*s/m"', 'viscous_damping = "1000 N*s/m"\nstiffness = "3e7 N/m"')
    (folder / "true.toml").write_text(src)
    # the bins of an H1 estimate at 0.25 Hz from 1 to 200 Hz, as tests/test_calibrate.py
    synthetic_frf(load_case(folder / "true.toml"), folder / "frf.csv", np.arange(1.0, 200.0, 0.25),
                  noise_db=0.05, noise_deg=0.3, seed=3)
    off = (src.replace('mass = "400 kg"  ', 'mass = "520 kg"  ')
           .replace('bulk_modulus = "8.2e8 Pa"', 'bulk_modulus = "5.74e8 Pa"')
           .replace('viscous_damping = "1000 N*s/m"', 'viscous_damping = "1300 N*s/m"'))
    off = off.replace("[table]  ", '[[measured]]\nkind = "frf"\nfile = "frf.csv"\n\n[table]  ', 1)
    (folder / "off.toml").write_text(off)
    return folder / "off.toml"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    from shakecli.calibrate import fit
    from shakecli.case.case import load_case

    with tempfile.TemporaryDirectory() as tmp:
        case = load_case(_setup(Path(tmp)))
        keys = fit.parse_free(case, THREE)
        fit.calibrate(case, keys, "measured", max_nfev=2)  # warm-up (imports, caches)
        rows = {}
        for name, kw in (("peer", {"jac": "2-point"}), ("jobs=1", {"jobs": 1}), ("jobs=2", {"jobs": 2})):
            t0 = time.perf_counter()
            res = fit.calibrate(case, keys, "measured", **kw)
            wall = time.perf_counter() - t0
            rows[name] = {"seconds": wall, "evaluations": res.nfev, "jacobians": res.njev, "ok": res.ok,
                          "values": {f.key: f.value for f in res.fitted}}
    peer = rows["peer"]["seconds"]
    for r in rows.values():
        r["ratio_to_peer"] = r["seconds"] / peer
    speedup = rows["jobs=1"]["seconds"] / rows["jobs=2"]["seconds"]
    doc = {"cpus": os.cpu_count(), "rows": rows, "speedup_jobs2_vs_jobs1": speedup}
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(f"calibrate 3 keys against a 796-bin closed-loop FRF ({os.cpu_count()} CPUs)")
        for name, r in rows.items():
            vals = ", ".join(f"{k.split('.')[-1]} {v:.5g}" for k, v in r["values"].items())
            print(f"  {name:7s} {r['seconds']:7.2f} s  {r['evaluations']:4d} evaluations  {r['ratio_to_peer']:.2f} x peer  "
                  f"ok={r['ok']}  ({vals})")
        print(f"  speed-up --jobs 2 vs 1: {speedup:.2f}")
    return 0 if all(r["ok"] for r in rows.values()) and max(r["seconds"] for r in rows.values()) < 120 else 1


if __name__ == "__main__":
    sys.exit(main())
