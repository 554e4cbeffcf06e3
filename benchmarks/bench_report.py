"""Benchmark: `shakecli run cases/paper-14mpa.toml` cold, all formats, with the wall time split
into start-up, simulation, plotting, HTML and PDF.

Each repetition is a fresh `shakecli run` process (a cold interpreter: every import and the
first-figure / first-PDF costs are paid), timed from outside; the split comes from inside the
command through ``SHAKECLI_TIMINGS`` (see shakecli/cli/run.py): ``setup`` … ``frequency`` are the
analyses of run_case, ``report_plots`` / ``report_html`` / ``report_pdf`` are measured in
shakecli.report.render.render_report, ``write_json`` / ``write_csv`` in
shakecli.run.write_outputs_timed (returned with the folder).
"start-up" is the process wall time before the command body (interpreter, imports, case loading).

    python benchmarks/bench_report.py                  # 3 repetitions, numba cache as it is
    python benchmarks/bench_report.py --cold-jit       # also compile the kernels (empty NUMBA_CACHE_DIR)
    python benchmarks/bench_report.py --repeat 5 --json out.json

Goals (issue 5): report rendering (plots + HTML + PDF) under 25 % of the total wall time, and
the whole run under 20 s on the 2-core reference machine. The machine load is printed, since a
busy machine inflates every number.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASE = ROOT / "cases" / "paper-14mpa.toml"
SIM_KEYS = ("setup", "step", "sine", "frequency")
REPORT_KEYS = ("report_plots", "report_html", "report_pdf")


def shakecli_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("shakecli")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "shakecli"]


def one_run(case: Path, cold_jit: bool, formats: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        tmp = Path(tmp)
        env = dict(os.environ, SHAKECLI_TIMINGS=str(tmp / "timings.json"))
        if cold_jit:
            env["NUMBA_CACHE_DIR"] = str(tmp / "numba-cache")
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        proc = subprocess.run(shakecli_cmd() + ["run", str(case), "--out", str(tmp / "out"), "--format", formats,
                                                "--quiet"], env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode not in (0, 1):
            raise SystemExit(f"shakecli run failed with exit code {proc.returncode}:\n{proc.stderr}")
        doc = json.loads((tmp / "timings.json").read_text())
        t = next(iter(doc["cases"].values()))
        folder = tmp / "out" / case.stem
        sizes = {p.name: p.stat().st_size for p in folder.iterdir() if p.is_file()}
    sim = t.get("total", sum(t.get(k, 0.0) for k in SIM_KEYS))
    rep = sum(t.get(k, 0.0) for k in REPORT_KEYS)
    return {
        "wall": wall,
        "startup": wall - doc["command_s"],
        "simulation": sim,
        **{k: t.get(k, 0.0) for k in SIM_KEYS},
        "plots": t.get("report_plots", 0.0),
        "html": t.get("report_html", 0.0),
        "pdf": t.get("report_pdf", 0.0),
        "json_csv": t.get("write_json", 0.0) + t.get("write_csv", 0.0),
        "report": rep,
        "report_share": rep / wall,
        "exit_code": proc.returncode,
        "load_before": load,
        "sizes": sizes,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", type=Path, default=CASE)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cold-jit", action="store_true", help="also run once with an empty numba cache")
    ap.add_argument("--format", default="html,pdf,json,csv")
    ap.add_argument("--json", type=Path, help="write every run's numbers here")
    args = ap.parse_args(argv)

    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; case {args.case.name}; "
          f"formats {args.format}", file=sys.stderr)
    runs = [one_run(args.case, False, args.format) for _ in range(max(1, args.repeat))]
    cold = one_run(args.case, True, args.format) if args.cold_jit else None

    def row(label, key, rs, pct=True):
        vals = [r[key] for r in rs]
        med = statistics.median(vals)
        share = f"{100 * med / statistics.median([r['wall'] for r in rs]):5.1f} %" if pct else ""
        return f"  {label:<28} {med:7.2f} s  {share}   (min {min(vals):.2f}, max {max(vals):.2f})"

    def table(title, rs):
        print(title)
        print(row("total wall", "wall", rs))
        print(row("start-up (imports, load)", "startup", rs))
        print(row("simulation (run_case)", "simulation", rs))
        for k in SIM_KEYS:
            print(row(f"  {k}", k, rs))
        print(row("plots (matplotlib -> SVG)", "plots", rs))
        print(row("HTML (jinja2)", "html", rs))
        print(row("PDF (WeasyPrint)", "pdf", rs))
        print(row("results.json + tables/*.csv", "json_csv", rs))
        print(row("report = plots + HTML + PDF", "report", rs))
        share = statistics.median(r["report_share"] for r in rs)
        wall = statistics.median(r["wall"] for r in rs)
        print(f"  goal: report share < 25 %: {100 * share:.1f} % -> {'met' if share < 0.25 else 'NOT met'}; "
              f"whole run < 20 s: {wall:.1f} s -> {'met' if wall < 20 else 'NOT met'}")
        loads = ", ".join(f"{r['load_before']:.2f}" for r in rs)
        print(f"  load average before each run: {loads}; "
              f"report.html {rs[0]['sizes'].get('report.html', 0) / 1e6:.2f} MB, "
              f"report.pdf {rs[0]['sizes'].get('report.pdf', 0) / 1e6:.2f} MB")

    table(f"shakecli run {args.case.name} (cold process, numba cache as found), median of {len(runs)}:", runs)
    if cold:
        table("cold process and cold numba cache (kernels compiled in the run), 1 run:", [cold])
    if args.json:
        args.json.write_text(json.dumps({"runs": runs, "cold_jit": cold}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
