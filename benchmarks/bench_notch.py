"""Per-sample cost of the notch kernels, compiled and pure-Python fallback.

Run::

    /work/venv/bin/python benchmarks/bench_notch.py            # 10 s record at 5 kHz
    /work/venv/bin/python benchmarks/bench_notch.py --seconds 10 --fallback-seconds 1
    /work/venv/bin/python benchmarks/bench_notch.py --tracking  # also the tracking figures

For each algorithm (and the fixed notch through the same kernel) it times
:func:`shakecli.notch.design.track` (a compiled loop over ``notch_step``) on a 47 Hz tone in white
noise, best of ``--repeat`` runs, and prints ns/sample and the ratio to
``scipy.signal.lfilter`` running the fixed notch (b, a) over the same record in the same
process. The fallback (``SHAKECLI_NO_JIT=1``) runs in a subprocess on a shorter record;
per-sample costs do not depend on the length, so they are reported as measured. The goal:
adaptive Regalia within 10x of lfilter. This is a script, not a timed test.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

FS = 5000.0


def _record(seconds: float) -> np.ndarray:
    n = int(round(seconds * FS))
    t = np.arange(n) / FS
    return np.sin(2 * np.pi * 47.0 * t + 0.4) + 0.1 * np.random.default_rng(0).standard_normal(n)


def _best(fn, repeat: int) -> float:
    fn()  # warm-up (compilation, caches)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure(seconds: float, repeat: int) -> dict:
    """ns/sample of lfilter, the lattice filter and each tracker on a record of ``seconds``."""
    import scipy.signal as ss

    from shakecli import _jit
    from shakecli.notch.design import ALGORITHMS, TrackerConfig, design_from_bandwidth, track, tracker_arrays

    x = _record(seconds)
    n = x.size
    d = design_from_bandwidth(FS, 47.0, 10.0)
    out = {"backend": _jit.BACKEND, "samples": n}
    out["lfilter"] = _best(lambda: ss.lfilter(d.b, d.a, x), max(repeat, 5)) / n * 1e9
    out["lattice filter (fixed)"] = _best(lambda: d.filter(x), repeat) / n * 1e9

    def loop_cost(cfg):
        params, state = tracker_arrays(cfg)  # set-up outside the timing: the per-sample loop only
        return _best(lambda: track(cfg, x, arrays=(params, state.copy())), repeat) / n * 1e9

    out["notch_step fixed"] = loop_cost(TrackerConfig(fs=FS, f_init=52.0, adaptive=False))
    for alg in ALGORITHMS:
        out[f"notch_step {alg}"] = loop_cost(TrackerConfig(fs=FS, f_init=52.0, algorithm=alg))
    out["notch_step regalia, 2 sections"] = loop_cost(TrackerConfig(fs=FS, f_init=40.0, sections=2,
                                                                    f_init_sections=(90.0,)))
    cfg = TrackerConfig(fs=FS, f_init=52.0)
    t0 = time.perf_counter()
    tracker_arrays(cfg)
    out["set-up (tracker_arrays), us"] = (time.perf_counter() - t0) * 1e6
    return out


def tracking_figures() -> list:
    """The tracking figures of tests/test_notch.py (same seeded signals), for each algorithm."""
    import math

    from shakecli.notch.design import ALGORITHMS, TrackerConfig, track

    def noisy(clean, snr_db, seed, power=0.5):
        return clean + math.sqrt(power / 10 ** (snr_db / 10)) * np.random.default_rng(seed).standard_normal(clean.size)

    def sine(f_inst):
        return np.sin(2 * np.pi * np.cumsum(f_inst) / FS + 0.4)

    def settle(t, f, target, tol):
        bad = np.flatnonzero(np.abs(f - target) > tol)
        return 0.0 if bad.size == 0 else float(t[bad[-1]] + 1 / FS)

    rows = []
    for alg in ALGORITHMS:
        row = {"algorithm": alg}
        n = int(3.0 * FS); t = np.arange(n) / FS  # noqa: E702
        f = track(TrackerConfig(fs=FS, f_init=55.0, algorithm=alg), noisy(sine(np.full(n, 47.0)), 20, 1)).f0_hz[:, 0]
        row["tone 20 dB: t(+-0.5 %) [s]"] = settle(t, f, 47.0, 0.235)
        n = int(5.0 * FS); t = np.arange(n) / FS  # noqa: E702
        f = track(TrackerConfig(fs=FS, f_init=55.0, algorithm=alg, step_size=5e-4),
                  noisy(sine(np.full(n, 47.0)), 0, 2)).f0_hz[:, 0]
        row["tone 0 dB (mu 5e-4): t(+-0.5 %) [s]"] = settle(t, f, 47.0, 0.235)
        row["tone 0 dB: max |err| after [%]"] = float(np.max(np.abs(f[t > 3.0] - 47.0)) / 47.0 * 100)
        n = int(4.0 * FS); t = np.arange(n) / FS  # noqa: E702
        ft = np.where(t < 1.5, 43.0, 52.0)
        f = track(TrackerConfig(fs=FS, f_init=43.0, algorithm=alg), noisy(sine(ft), 20, 3)).f0_hz[:, 0]
        m = t >= 1.5
        row["step 43->52: t(+-0.5 Hz) [s]"] = settle(t[m], f[m], 52.0, 0.5) - 1.5
        ft = np.clip(30.0 + 15.0 * (t - 1.0), 30.0, 60.0)
        f = track(TrackerConfig(fs=FS, f_init=30.0, algorithm=alg), noisy(sine(ft), 20, 4)).f0_hz[:, 0]
        m = (t > 1.5) & (t < 3.0)
        row["chirp 15 Hz/s: mean lag [Hz]"] = float(np.mean(ft[m] - f[m]))
        row["chirp 15 Hz/s: max lag [Hz]"] = float(np.max(ft[m] - f[m]))
        n = int(3.0 * FS); t = np.arange(n) / FS  # noqa: E702
        x = (10 * np.sin(2 * np.pi * t) + 0.1 * np.sin(2 * np.pi * 45 * t + 0.3)
             + 1e-3 * np.random.default_rng(5).standard_normal(n))
        f = track(TrackerConfig(fs=FS, f_init=55.0, algorithm=alg), x).f0_hz[:, 0]
        row["1 Hz + 45 Hz: min f0 [Hz]"] = float(f.min())
        row["1 Hz + 45 Hz: t(+-0.5 %) [s]"] = settle(t, f, 45.0, 0.225)
        rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="record length, compiled [s]")
    ap.add_argument("--fallback-seconds", type=float, default=1.0, help="record length, fallback [s]")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", action="store_true", help="print the numbers as JSON")
    ap.add_argument("--tracking", action="store_true", help="also print the tracking figures of the tests")
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(measure(a.seconds, a.repeat)))
        return 0
    compiled = measure(a.seconds, a.repeat)
    env = dict(os.environ, SHAKECLI_NO_JIT="1")
    proc = subprocess.run([sys.executable, __file__, "--worker", "--seconds", str(a.fallback_seconds),
                           "--repeat", "1"], env=env, capture_output=True, text=True, check=True)
    fallback = json.loads(proc.stdout.strip().splitlines()[-1])
    if a.json:
        print(json.dumps({"compiled": compiled, "fallback": fallback}, indent=2))
        return 0
    print(f"record: {compiled['samples']} samples compiled ({compiled['backend']}), "
          f"{fallback['samples']} samples fallback ({fallback['backend']}); fs = {FS:g} Hz")
    print(f"{'kernel':34s} {'compiled ns/sample':>19s} {'x lfilter':>10s} {'fallback ns/sample':>19s} {'x lfilter':>10s}")
    for key in compiled:
        if key in ("backend", "samples") or key.startswith("set-up"):
            continue
        c, f = compiled[key], fallback[key]
        print(f"{key:34s} {c:19.1f} {c / compiled['lfilter']:10.2f} {f:19.0f} {f / fallback['lfilter']:10.0f}")
    print(f"set-up of a tracker (tracker_arrays, cached white-noise ratio): "
          f"{compiled['set-up (tracker_arrays), us']:.0f} us")
    r = compiled["notch_step regalia"] / compiled["lfilter"]
    print(f"goal: adaptive Regalia within 10x of lfilter -> {r:.1f}x ({'met' if r <= 10 else 'NOT met'})")
    if a.tracking:
        rows = tracking_figures()
        print()
        print(f"{'tracking (fs 5 kHz, defaults)':38s}" + "".join(f"{r['algorithm']:>15s}" for r in rows))
        for key in rows[0]:
            if key != "algorithm":
                print(f"{key:38s}" + "".join(f"{r[key]:15.3f}" for r in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
