"""Benchmark of ``shakecli sweep`` (a script, not a timed test).

A supply x load sweep of the paper case (default 10 x 10: ``supply=14MPa:28MPa:10``,
``load=0:0.8*supply:10``), run through :func:`shakecli.sweep.run_sweep` on a local process pool:

- wall time with 1 and 2 workers, and the parallel speed-up ``T_1 / T_2`` (goal >= 1.8 on 2 cores);
- per-point overhead: the sweep's time per point (wall time with 1 worker / points) against a
  single in-process ``run_case`` of the same points (sampled; goal <= 10 %), and the part of it
  spent in the worker outside ``run_case`` (validation of the point, ``linear.*``);
- peak memory (RSS of the parent plus all its worker processes, sampled every 0.1 s) for a small
  and the full grid (goal: flat in the number of points).

Usage::

    python benchmarks/bench_sweep.py                 # the full 10 x 10 grid
    python benchmarks/bench_sweep.py --grid 4        # 4 x 4, quicker
    python benchmarks/bench_sweep.py --json out.json

The machine's other load matters (the speed-up is only meaningful on idle cores); the script
prints the load average before and after.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parent.parent


_SAMPLER = r"""
import json, select, sys, psutil
me, peak_total, peak_parent, peak_worker = psutil.Process(int(sys.argv[1])), 0, 0, 0
self_pid = psutil.Process().pid
while True:
    r, _, _ = select.select([sys.stdin], [], [], 0.1)
    if r and not sys.stdin.read(1):
        break
    try:
        kids = [k for k in me.children(recursive=True) if k.pid != self_pid]
        rss = []
        for k in kids:
            try:
                rss.append(k.memory_info().rss)
            except psutil.Error:
                pass
        parent = me.memory_info().rss
    except psutil.Error:
        continue
    peak_parent = max(peak_parent, parent)
    peak_worker = max([peak_worker] + rss)
    peak_total = max(peak_total, parent + sum(rss))
print(json.dumps([peak_total, peak_parent, peak_worker]))
"""


class PeakRSS:
    """Peak resident memory of this process and all its descendants, sampled every 0.1 s by a
    separate process (a sampling thread here would make the pool use forkserver instead of fork)."""

    def __enter__(self):
        import subprocess
        import sys

        self._p = subprocess.Popen([sys.executable, "-c", _SAMPLER, str(os.getpid())], stdin=subprocess.PIPE,
                                   stdout=subprocess.PIPE, text=True)
        time.sleep(0.3)
        return self

    def __exit__(self, *exc):
        out, _ = self._p.communicate(timeout=30)
        self.peak_total, self.peak_parent, self.peak_worker = json.loads(out)


def sweep(case, varies, jobs, out):
    import shakecli.run  # noqa: F401  (imports are not part of the sweep, as for the in-process baseline)
    from shakecli.sweep import run_sweep

    with PeakRSS() as mem:
        t0 = time.perf_counter()
        df = run_sweep(case, varies, jobs=jobs, out=out)
        wall = time.perf_counter() - t0
    assert (df["status"] == "ok").all(), df[df["status"] != "ok"][["point", "status", "error"]]
    meta = [json.loads(line) for line in (Path(out) / "journal.jsonl").read_text().splitlines()[1:]]
    per_point = [m["meta"]["elapsed_s"] for m in meta]
    run_case_s = [m["meta"]["timings"]["total"] for m in meta]
    return {"wall_s": wall, "points": len(df), "worker_point_s": per_point, "worker_run_case_s": run_case_s,
            "peak_total_mb": mem.peak_total / 2**20, "peak_parent_mb": mem.peak_parent / 2**20,
            "peak_worker_mb": mem.peak_worker / 2**20, "df": df}


def in_process(case, df, keys, sample):
    """In-process run_case of a sample of the sweep's points (the same values)."""
    import tomllib

    from shakecli.case import resolve
    from shakecli.run import run_case

    raw = tomllib.loads(Path(case).read_text())
    idx = sorted(set(int(round(i)) for i in [k * (len(df) - 1) / max(1, sample - 1) for k in range(sample)]))
    times = {}
    for n, i in enumerate([idx[0]] + idx):  # the first call warms up (numba cache, imports)
        r = df.iloc[i]
        doc = json.loads(json.dumps(raw))
        doc["operating"]["supply_pressure"] = float(r[keys[0]])
        doc["operating"]["load_pressure"] = float(r[keys[1]])
        case_obj = resolve(doc, str(case), "", base_dir=Path(case).parent)
        t0 = time.perf_counter()
        run_case(case_obj)
        if n:
            times[i] = time.perf_counter() - t0
    return times


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default=str(ROOT / "cases" / "paper-14mpa.toml"))
    ap.add_argument("--grid", type=int, default=10, help="N for an N x N supply x load grid (default 10)")
    ap.add_argument("--small", type=int, default=3, help="N of the small grid for the memory comparison (default 3)")
    ap.add_argument("--sample", type=int, default=10, help="points run in process for the baseline (default 10)")
    ap.add_argument("--json", help="write the figures to this file")
    args = ap.parse_args()
    n = args.grid
    varies = [f"supply=14MPa:28MPa:{n}", f"load=0:0.8*supply:{n}"]
    keys = ["operating.supply_pressure", "operating.load_pressure"]
    load0 = os.getloadavg()
    print(f"cores {os.cpu_count()}, load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        res = {}
        for jobs in (1, 2):
            res[jobs] = sweep(args.case, varies, jobs, Path(tmp) / f"j{jobs}")
            print(f"{n}x{n}, {jobs} worker(s): wall {res[jobs]['wall_s']:.1f} s, "
                  f"peak RSS {res[jobs]['peak_total_mb']:.0f} MB (parent {res[jobs]['peak_parent_mb']:.0f} MB, "
                  f"largest worker {res[jobs]['peak_worker_mb']:.0f} MB)")
        small = sweep(args.case, [f"supply=14MPa:28MPa:{args.small}", f"load=0:0.8*supply:{args.small}"], 2,
                      Path(tmp) / "small")
        print(f"{args.small}x{args.small}, 2 workers: wall {small['wall_s']:.1f} s, peak RSS {small['peak_total_mb']:.0f} MB "
              f"(parent {small['peak_parent_mb']:.0f} MB, largest worker {small['peak_worker_mb']:.0f} MB)")
        df = res[1]["df"]
        base = in_process(args.case, df, keys, args.sample)
    t_single = statistics.mean(base.values())
    n_pts = res[1]["points"]
    per_point_sweep = res[1]["wall_s"] / n_pts
    in_worker = [res[1]["worker_point_s"][i] for i in base]
    worker_extra = [(res[1]["worker_point_s"][i] - res[1]["worker_run_case_s"][i]) for i in range(n_pts)]
    speedup = res[1]["wall_s"] / res[2]["wall_s"]
    out = {
        "grid": f"{n}x{n}", "points": n_pts,
        "wall_1_worker_s": res[1]["wall_s"], "wall_2_workers_s": res[2]["wall_s"], "speedup_2_workers": speedup,
        "parallel_efficiency": speedup / 2,
        "in_process_run_case_s_mean": t_single, "in_process_points_sampled": len(base),
        "sweep_s_per_point_1_worker": per_point_sweep,
        "overhead_per_point_percent": 100 * (per_point_sweep / t_single - 1),
        "worker_time_per_point_s_mean_same_sample": statistics.mean(in_worker),
        "worker_outside_run_case_s_mean": statistics.mean(worker_extra),
        "peak_rss_total_mb": {f"{args.small}x{args.small}": small["peak_total_mb"], f"{n}x{n}": res[2]["peak_total_mb"]},
        "peak_rss_parent_mb": {f"{args.small}x{args.small}": small["peak_parent_mb"], f"{n}x{n}": res[2]["peak_parent_mb"]},
        "load_average_before": load0, "load_average_after": os.getloadavg(),
    }
    print(f"speed-up with 2 workers: {speedup:.2f} x (parallel efficiency {100 * speedup / 2:.0f} %; goal 1.8 x)")
    print(f"in-process run_case: {t_single:.3f} s per point (mean of {len(base)} sampled points); "
          f"sweep with 1 worker: {per_point_sweep:.3f} s per point -> overhead {out['overhead_per_point_percent']:.1f} % "
          f"(goal <= 10 %); in the worker outside run_case: {1e3 * out['worker_outside_run_case_s_mean']:.0f} ms per point")
    print(f"peak RSS, 2 workers: {small['peak_total_mb']:.0f} MB for {small['points']} points, "
          f"{res[2]['peak_total_mb']:.0f} MB for {n_pts} points")
    la = out["load_average_after"]
    print(f"load average after {la[0]:.2f} {la[1]:.2f} {la[2]:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
