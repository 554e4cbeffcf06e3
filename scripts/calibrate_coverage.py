"""Coverage of calibrate's 95 % intervals (docs/calibrate.md): the synthetic FRF of
tests/test_calibrate.py (three hidden keys, 796 bins at 0.25 Hz, 0.05 dB / 0.3 deg noise) redrawn with N
noise seeds; prints per key how often the interval missed the true value, the worst and the RMS
relative error and the mean relative half-width.

    python scripts/calibrate_coverage.py 40      # about a minute
"""
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import test_calibrate as T  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from shakecli.calibrate.targets import synthetic_frf  # noqa: E402
from shakecli.case.case import load_case  # noqa: E402
from shakecli.cli import app  # noqa: E402


def main(n: int) -> None:
    runner = CliRunner()
    d = Path(tempfile.mkdtemp(prefix="shakecli-coverage-"))
    (d / "true.toml").write_text(T.PAPER.read_text().replace(*T.STIFF))
    true = load_case(d / "true.toml")
    (d / "off.toml").write_text(T._text(T.OFF))
    miss = dict.fromkeys(T.THREE, 0)
    err: dict[str, list[float]] = {k: [] for k in T.THREE}
    width: dict[str, list[float]] = {k: [] for k in T.THREE}
    for seed in range(n):
        synthetic_frf(true, d / "frf.csv", T.GRID_HZ, **T.NOISE, seed=seed)
        r = runner.invoke(app, ["calibrate", str(d / "off.toml"), *T._free(*T.THREE), "--json", "--quiet"])
        for f in json.loads(r.stdout)["fitted"]:
            t = T.TRUE[f["key"]]
            lo, hi = f["ci95"]
            miss[f["key"]] += not (lo <= t <= hi)
            err[f["key"]].append(f["value"] / t - 1)
            width[f["key"]].append((hi - lo) / 2 / t)
    for k in T.THREE:
        e = np.asarray(err[k])
        print(f"{k}: interval missed {miss[k]} / {n}; worst |error| {np.max(np.abs(e)):.4f}, "
              f"RMS error {np.sqrt(np.mean(e ** 2)):.4f}, mean half-width {np.mean(width[k]):.4f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 12)
