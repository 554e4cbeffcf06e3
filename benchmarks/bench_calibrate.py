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
- ``jobs=2``: two processes on the columns, this one and a worker (pool start-up included).
  An FRF evaluation takes about 5 ms, under ``fit.POOL_MIN_EVAL_S``: calibrate then evaluates
  serially (and says so), so this row measures that decision, not a pool.

A second part times a fit where the pool is used: the paper case's retract step and 0.5 Hz sine
(1 mm, no notch) simulated and written as logs, ``controller.kp`` and ``load.viscous_damping``
fitted from 18 % and 30 % off; an evaluation is two simulations (about 45 ms).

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


def _setup_time(folder: Path) -> Path:
    """true.toml (the paper case with a 0.3 s step and a 0.5 Hz sine), its retract step and sine
    without notch written as logs, and off.toml (kp 1.0 A/m, damping 1300 N s/m) naming them."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_run_cli import small_case_text  # the tests' short paper case (one 0.3 s step, one sine)

    from shakecli.analysis.analyses import PREROLL_S
    from shakecli.case.case import load_case
    from shakecli.run import run_case

    src = small_case_text(criteria="")
    (folder / "true.toml").write_text(src)
    res = run_case(load_case(folder / "true.toml"))
    tr = {(t.kind, t.name, t.mode): t for t in res.traces}
    for stem, trace, shift in (("step", tr[("step", "retract", "off")], PREROLL_S),
                               ("sine", tr[("sine", "sin_half_hz", "off")], 0.0)):
        rows = ["time,response"] + [f"{a - shift:.12g},{b:.12g}" for a, b in zip(trace.t, trace.y)]
        (folder / f"{stem}.csv").write_text("\n".join(rows) + "\n")
    logs = ('[[measured]]\nkind = "step"\nfile = "step.csv"\ndirection = "retract"\nnotch = "off"\n\n'
            '[[measured]]\nkind = "sine"\nfile = "sine.csv"\nnotch = "off"\n\n')
    off = (src.replace('kp = "0.85 A/m"', 'kp = "1.0 A/m"')
           .replace('viscous_damping = "1000 N*s/m"', 'viscous_damping = "1300 N*s/m"'))
    (folder / "off.toml").write_text(off.replace("[table]  ", logs + "[table]  ", 1))
    return folder / "off.toml"


def _rows(fit, case, keys) -> dict:
    fit.calibrate(case, keys, "measured", max_nfev=2)  # warm-up (imports, caches)
    rows = {}
    for name, kw in (("peer", {"jac": "2-point"}), ("jobs=1", {"jobs": 1}), ("jobs=2", {"jobs": 2})):
        t0 = time.perf_counter()
        res = fit.calibrate(case, keys, "measured", **kw)
        wall = time.perf_counter() - t0
        rows[name] = {"seconds": wall, "evaluations": res.nfev, "jacobians": res.njev, "ok": res.ok,
                      "values": {f.key: f.value for f in res.fitted},
                      "notes": [n for n in res.notes if n.startswith("--jobs")]}
    peer = rows["peer"]["seconds"]
    for r in rows.values():
        r["ratio_to_peer"] = r["seconds"] / peer
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    from shakecli.calibrate import fit
    from shakecli.case.case import load_case

    parts = {}
    with tempfile.TemporaryDirectory() as tmp:
        case = load_case(_setup(Path(tmp)))
        parts["frf"] = _rows(fit, case, fit.parse_free(case, THREE))
    with tempfile.TemporaryDirectory() as tmp:
        case = load_case(_setup_time(Path(tmp)))
        parts["time"] = _rows(fit, case, fit.parse_free(case, ["controller.kp", "load.viscous_damping"]))
    titles = {"frf": "3 keys against a 796-bin closed-loop FRF",
              "time": "controller.kp and load.viscous_damping against a step and a sine log"}
    doc = {"cpus": os.cpu_count(), "parts": {}}
    for part, rows in parts.items():
        speedup = rows["jobs=1"]["seconds"] / rows["jobs=2"]["seconds"]
        doc["parts"][part] = {"rows": rows, "speedup_jobs2_vs_jobs1": speedup}
        if not args.json:
            print(f"calibrate {titles[part]} ({os.cpu_count()} CPUs)")
            for name, r in rows.items():
                vals = ", ".join(f"{k.split('.')[-1]} {v:.5g}" for k, v in r["values"].items())
                print(f"  {name:7s} {r['seconds']:7.2f} s  {r['evaluations']:4d} evaluations  "
                      f"{r['ratio_to_peer']:.2f} x peer  ok={r['ok']}  ({vals})")
                for n in r["notes"]:
                    print(f"          {n}")
            print(f"  speed-up --jobs 2 vs 1: {speedup:.2f}")
    if args.json:
        print(json.dumps(doc, indent=2))
    every = [r for p in parts.values() for r in p.values()]
    return 0 if all(r["ok"] for r in every) and max(r["seconds"] for r in every) < 120 else 1


if __name__ == "__main__":
    sys.exit(main())
