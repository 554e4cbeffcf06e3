"""What a calibration fits to (docs/calibrate.md): residual vectors of a case against

- a measured frequency response (``[[measured]]`` with ``kind = "frf"``): gain [dB] and phase
  [deg, divided by :data:`PHASE_SCALE_DEG`] at the log's frequencies inside its band, where the
  coherence is at least ``coherence_min``, against the model's linearised discrete loop
  (:func:`model_response`: the same loop, notch, delay and amplifier as the frequency analysis of
  ``shakecli run``, :func:`shakecli.analysis.analyses.linear_loop`);
- the case's ``[reference]`` figures that are closed forms or derived values of the model (the
  ``derived.*`` rows of :data:`shakecli.case.schema.REFERENCE`): the relative difference of
  :func:`shakecli.analysis.criteria.reference_table`.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shakecli.errors import DataError

#: degrees of phase that weigh as much as one dB of gain in the FRF residual
PHASE_SCALE_DEG = 10.0
DIR_SIGN = {"extend": 1, "retract": -1}


# ----------------------------------------------------------------------------------------------
# the model's frequency responses
# ----------------------------------------------------------------------------------------------
def _loop(case, direction: str, notch: str, cache: dict):
    """The linearised discrete loop of ``case`` about ``direction``'s operating point, with the
    case's fixed notch or none (cached per evaluation in ``cache``)."""
    from shakecli.analysis.analyses import linear_loop, notch_design
    from shakecli.model.plant import Plant

    key = (direction, notch)
    if key not in cache:
        if "plant" not in cache:
            cache["plant"] = Plant.from_case(case)
        sign = DIR_SIGN[direction]
        lin = cache["plant"].for_direction(sign).linearize(sign)
        design = notch_design(case, case.notch.fixed_frequency) if notch == "fixed" else None
        cache[key] = linear_loop(case, lin, design)
    return cache[key]


def model_response(case, direction: str, path: str, f_hz, notch: str = "off", cache: dict | None = None) -> np.ndarray:
    """The model's complex frequency response at ``f_hz`` [Hz] for ``direction`` ("extend" /
    "retract"): ``path`` "closed-loop" reference → table displacement ``T`` [m/m] (with the
    notch ``notch``: "off" or "fixed"), "plant" valve current → table displacement ``G_y``
    [m/A], "valve" valve current → spool displacement [m/A] (both ZOH-discretised at the
    controller rate, as the controller sees them)."""
    from shakecli.analysis.analyses import loop_responses

    cache = {} if cache is None else cache
    f = np.asarray(f_hz, float)
    if path == "closed-loop":
        return loop_responses(case, _loop(case, direction, notch, cache), f, loop_only=True)["T"]
    R = loop_responses(case, _loop(case, direction, "off", cache), f)
    return R["G_y"] if path == "plant" else R["G_xv"]


# ----------------------------------------------------------------------------------------------
# measured FRF logs
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FrfTarget:
    """One ``[[measured]]`` FRF log, the points that are fitted."""

    name: str  #: "measured[i]"
    direction: str
    path: str
    notch: str
    f_hz: np.ndarray
    gain_db: np.ndarray
    phase_deg: np.ndarray
    dropped: int = 0  #: points outside the band or below the coherence limit
    file: str = ""

    @property
    def size(self) -> int:
        return 2 * self.f_hz.size

    def describe(self) -> str:
        return f"{self.name} ({self.path} {self.direction}, {self.f_hz.size} points)"


def _columns(file: Path) -> tuple[list[str], list[list[str]]]:
    with file.open(encoding="utf-8", errors="replace", newline="") as fh:
        text = fh.read().removeprefix("\ufeff")
    first = text.split("\n", 1)[0]
    sep = max((",", ";", "\t"), key=first.count)
    rows = [r for r in csv.reader(text.splitlines(), delimiter=sep) if r and any(c.strip() for c in r)]
    if not rows:
        raise DataError(f"{file}: empty file")
    return [c.strip() for c in rows[0]], rows[1:]


def read_frf_log(case, index: int) -> FrfTarget:
    """The fitted points of ``case.measured[index]`` (kind "frf"). Raises
    :class:`~shakecli.errors.DataError` naming the file, the line and the column."""
    m = case.measured[index]
    base = Path(case.file).parent if case.file not in ("", "<memory>") else Path(".")
    file = base / m.file
    header, rows = _columns(file)
    low = [h.lower() for h in header]

    def col(name, required=True):
        if name is None or name.lower() not in low:
            if required:
                raise DataError(f"{m.file}: no column {name!r} (its columns: {', '.join(header)})")
            return None
        j = low.index(name.lower())
        out = np.empty(len(rows))
        for i, r in enumerate(rows):
            try:
                out[i] = float(r[j])
            except (ValueError, IndexError):
                raise DataError(f"{m.file}: line {i + 2}, column {header[j]!r}: not a number "
                                f"({r[j] if j < len(r) else 'missing'!r})") from None
        return out

    f, g, ph = col(m.frequency_column), col(m.gain_column), col(m.phase_column)
    coh = col(m.coherence_column, required=False)
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise DataError(f"{m.file}: column {m.frequency_column!r}: every frequency must be positive and finite")
    keep = np.isfinite(g) & np.isfinite(ph)
    if m.f_min is not None:
        keep &= f >= m.f_min
    if m.f_max is not None:
        keep &= f <= m.f_max
    if coh is not None:
        keep &= coh >= m.coherence_min
    nyq = case.controller.sample_rate / 2
    keep &= f < nyq
    if not np.any(keep):
        raise DataError(f"{m.file}: no point left to fit (band, coherence >= {m.coherence_min:g}, below half the "
                        f"sample rate {nyq:g} Hz)")
    return FrfTarget(f"measured[{index}]", m.direction, m.path, m.notch, f[keep], g[keep], ph[keep],
                     int(np.sum(~keep)), str(m.file))


def frf_residuals(case, target: FrfTarget, cache: dict | None = None) -> np.ndarray:
    """Gain [dB] and phase [deg] / :data:`PHASE_SCALE_DEG` differences, model − measured (the
    phase difference wrapped to ±180°)."""
    H = model_response(case, target.direction, target.path, target.f_hz, target.notch, cache)
    a = np.abs(H)
    g = 20 * np.log10(np.where(a > 0, a, 1e-300))
    dph = (np.degrees(np.angle(H)) - target.phase_deg + 180.0) % 360.0 - 180.0
    return np.concatenate([g - target.gain_db, dph / PHASE_SCALE_DEG])


def frf_summary(r: np.ndarray) -> dict:
    """RMS of the gain [dB] and phase [deg] parts of an :func:`frf_residuals` vector."""
    n = r.size // 2
    return {"gain_rms_db": float(np.sqrt(np.mean(r[:n] ** 2))),
            "phase_rms_deg": float(np.sqrt(np.mean((r[n:] * PHASE_SCALE_DEG) ** 2)))}


# ----------------------------------------------------------------------------------------------
# [reference] figures
# ----------------------------------------------------------------------------------------------
def cheap_reference_names(case) -> tuple[list[str], list[str]]:
    """The case's ``[reference]`` names that are closed forms / derived values (fitted), and
    the others (they need the time-domain runs; skipped)."""
    from shakecli.case.schema import REFERENCE

    fit = [n for n in case.reference if REFERENCE[n][0].startswith("derived.")]
    return fit, [n for n in case.reference if n not in fit]


@dataclass(frozen=True)
class ReferenceTarget:
    """The ``[reference]`` figures fitted (relative difference, 0 inside a [low, high] range)."""

    names: tuple[str, ...]
    skipped: tuple[str, ...] = field(default=())

    @property
    def size(self) -> int:
        return len(self.names)

    def describe(self) -> str:
        return f"reference ({len(self.names)} figures)"


def reference_residuals(case, target: ReferenceTarget) -> np.ndarray:
    """(model − reference) / reference of each figure, as the report's reproduction table has it."""
    from shakecli.analysis.criteria import reference_table
    from shakecli.model.derived import derived_quantities

    rows = dict(zip(case.reference, reference_table(case, {"derived": derived_quantities(case)})))
    out = []
    for n in target.names:
        d = rows[n].difference if n in rows else None
        out.append(d if d is not None and math.isfinite(d) else 1e3)
    return np.asarray(out, float)


# ----------------------------------------------------------------------------------------------
# synthetic logs (tests, benchmark, docs/calibrate.md)
# ----------------------------------------------------------------------------------------------
def synthetic_frf(case, path_csv, f_hz, *, direction: str = "extend", path: str = "closed-loop", notch: str = "off",
                  noise_db: float = 0.0, noise_deg: float = 0.0, seed: int = 0) -> Path:
    """Write the model's FRF of ``case`` at ``f_hz`` as a measured log (columns frequency_hz,
    gain_db, phase_deg, coherence = 1), with Gaussian noise of ``noise_db`` [dB] on the gain and
    ``noise_deg`` [deg] on the phase (seeded). Returns the path."""
    f = np.asarray(f_hz, float)
    H = model_response(case, direction, path, f, notch)
    rng = np.random.default_rng(seed)
    g = 20 * np.log10(np.abs(H)) + noise_db * rng.standard_normal(f.size)
    ph = np.degrees(np.angle(H)) + noise_deg * rng.standard_normal(f.size)
    p = Path(path_csv)
    with p.open("w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frequency_hz", "gain_db", "phase_deg", "coherence"])
        for row in zip(f, g, ph):
            w.writerow([f"{v:.10g}" for v in row] + ["1"])
    return p
