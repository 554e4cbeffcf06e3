"""`shakecli analyze DATA.csv --kind sine|step`: the engine's metrics on measured data.

A thin edge over :mod:`shakecli.metrics` (the README's exit codes): it reads the log with
:func:`shakecli.metrics.read_measured_columns`, calls :func:`shakecli.metrics.step_metrics` or
:func:`shakecli.metrics.sine_metrics`, and prints

- with ``--json``: the ``step`` or ``sine`` keys of ``results.json`` (docs/metrics.md) to
  stdout and nothing else;
- otherwise: a small table to stderr.

Notes (an estimated fundamental, the window used, a signal column picked by its name...) always
go to stderr. Bad input exits with code 2 and a one-line message naming the file or the option:
a log of more than two columns none of which is named like a measured signal (and no
``--signal-column``) is bad input, never read as its command column.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Optional

import typer
from rich.table import Table

from shakecli.cli.common import SIGNAL_NAMES_HELP, data_console, err_console, guarded, print_json, term
from shakecli.errors import DataError, OptionError, UnitError

# numpy and shakecli.metrics are imported in the functions that use them: ``shakecli --help``
# and the case commands load this module too


class Kind(StrEnum):
    """``--kind``: which test the log is."""

    SINE = "sine"
    STEP = "step"


class Quantity(StrEnum):
    """``--quantity``: what a sine log's signal is."""

    DISPLACEMENT = "displacement"
    ACCELERATION = "acceleration"
    OTHER = "other"


# the option stays a string parsed here (not a typer Enum choice) so that the accepted spellings
# (any case, surrounding blanks) and the one-line messages stay the same
KINDS = tuple(k.value for k in Kind)
QUANTITIES = tuple(q.value for q in Quantity)


def _number(option: str, text: Optional[str], dimension: Optional[str] = None) -> Optional[float]:
    """Parse an option value: a plain number (SI, or signal units) or, with a dimension, a
    string with units (``"2 Hz"``)."""
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        if dimension is None:
            raise OptionError(f"{option}: not a number: {text!r}") from None
        from shakecli.case.units import to_si

        try:
            value = to_si(text, dimension)
        except UnitError as exc:
            raise OptionError(f"{option}: {exc}") from None
    if not math.isfinite(value):
        raise OptionError(f"{option}: must be finite, got {text!r}")
    return value


def _check_kind_options(kind, given: dict) -> None:
    only = {
        "sine": ("--fundamental", "--settle-time", "--max-harmonic-hz", "--quantity"),
        "step": ("--initial", "--final", "--step-time"),
    }
    other = "step" if kind == "sine" else "sine"
    for opt in only[other]:
        if given.get(opt) is not None:
            raise OptionError(f"{opt}: only valid with --kind {other}")


def _step_time_from_reference(t, r, name, path) -> tuple[float, float]:
    """Step time (first sample past half the reference's step) [s] and the reference's final
    value [signal units]."""
    import numpy as np

    n_tail = max(1, int(round(0.05 * (r.size - 1))))
    r_end = float(np.mean(r[-n_tail:]))
    r0 = float(r[0])
    span = r_end - r0
    if abs(span) <= 1e-12 * max(1.0, abs(r0), abs(r_end)):
        raise DataError(f"{path}: column '{name}': the reference has no step (it starts and ends at {r0:.6g})")
    k = int(np.flatnonzero(np.abs(r - r0) >= 0.5 * abs(span))[0])
    return float(t[k]), r_end


def _fmt(v, digits=5) -> str:
    import numpy as np

    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return str(v)
    return f"{v:.{digits}g}"


def _table(title: str, rows) -> Table:
    tab = Table(title=title, show_header=True, header_style="bold")
    tab.add_column("quantity")
    tab.add_column("value", justify="right")
    tab.add_column("unit")
    for name, value, unit in rows:
        tab.add_row(name, _fmt(value), unit)
    return tab


def _note(text: str) -> None:
    err_console.print(f"note: {term(text)}", markup=False)


@guarded
def analyze(
    data: str = typer.Argument(..., metavar="DATA.csv", help="Measured log: a time column (s) and a signal column."),
    kind: Optional[str] = typer.Option(None, "--kind", help="Which test the log is: sine or step."),
    fundamental: Optional[str] = typer.Option(
        None, "--fundamental", help="Sine: fundamental frequency, e.g. 1 or '1 Hz'. Estimated from the spectrum if left out."
    ),
    time_column: Optional[str] = typer.Option(
        None, "--time-column", help="Time column (seconds): name or 0-based index. Default: the first column."
    ),
    signal_column: Optional[str] = typer.Option(
        None, "--signal-column", help="Signal column: name or 0-based index. Default: the second column of a two-column "
        "log; of more columns the one left besides the time and --reference-column, else the first column named "
        f"{SIGNAL_NAMES_HELP} (case and a trailing unit such as [mm] ignored); otherwise exit 2 asking for "
        "this option."
    ),
    reference_column: Optional[str] = typer.Option(
        None,
        "--reference-column",
        help="The command. Sine: amplitude ratio and phase lag against it. Step: the step time and the commanded value "
        "(the target of the steady-state error and, without --final, the final value of the figures).",
    ),
    initial: Optional[str] = typer.Option(None, "--initial", help="Step: value before the step (signal units)."),
    final: Optional[str] = typer.Option(
        None, "--final", help="Step: commanded final value (signal units), which rise, overshoot and settling refer to "
        "(MATLAB stepinfo yfinal). Default: the reference column's final value, else the measured end value."
    ),
    step_time: Optional[str] = typer.Option(
        None, "--step-time", help="Step: time of the step (s). Default: from the reference column, else the first sample."
    ),
    settle_time: Optional[str] = typer.Option(None, "--settle-time", help="Sine: leading time skipped as transient (s)."),
    max_harmonic_hz: Optional[str] = typer.Option(
        None, "--max-harmonic-hz", help="Sine: THD analysis bandwidth (Hz) (default 500 Hz)."
    ),
    quantity: Optional[str] = typer.Option(
        None,
        "--quantity",
        help="Sine: what the signal is, displacement (default), acceleration or other; sets distortion_accel_percent.",
    ),
    json_out: bool = typer.Option(False, "--json", help="Print the results.json keys to stdout and nothing else."),
):
    """Compute the step or sine metrics of the engine on measured test data.

    The signal column, unless ``--signal-column`` names it: the second column of a two-column
    log; of a log with more columns, the one left besides the time and ``--reference-column``,
    else the first column named (case-insensitively, a trailing unit such as ``[mm]`` ignored)
    signal, response, measured, measurement, y, output, feedback, actual, displacement, disp,
    position, pos, x_p, table, acceleration, accel (:data:`shakecli.metrics.logs.SIGNAL_NAMES`).
    A command column is never taken for the signal: without such a name the command exits 2
    with one line naming the file, listing its columns and asking for ``--signal-column``.
    """
    kind_ = _parse_kind(kind)
    _check_kind_options(
        kind_.value,
        {
            "--fundamental": fundamental,
            "--settle-time": settle_time,
            "--max-harmonic-hz": max_harmonic_hz,
            "--quantity": quantity,
            "--initial": initial,
            "--final": final,
            "--step-time": step_time,
        },
    )
    extra = (reference_column,) if reference_column is not None else ()
    columns = _Columns(data, extra, time_column, signal_column, reference_column)
    if kind_ is Kind.STEP:
        _analyze_step(columns, initial, final, step_time, json_out)
    else:
        _analyze_sine(columns, fundamental, settle_time, max_harmonic_hz, quantity, json_out)


def _parse_kind(kind: Optional[str]) -> Kind:
    """``--kind`` (case and surrounding blanks ignored) as a :class:`Kind`."""
    if kind is None:
        raise OptionError("--kind: required: sine or step")
    kind = kind.strip().lower()
    if kind not in KINDS:
        raise OptionError(f"--kind: must be sine or step, got {kind!r}")
    return Kind(kind)


def _parse_quantity(quantity: Optional[str]) -> Quantity:
    """``--quantity`` (default displacement) as a :class:`Quantity`."""
    qty = "displacement" if quantity is None else quantity.strip().lower()
    if qty not in QUANTITIES:
        raise OptionError(f"--quantity: must be displacement, acceleration or other, got {quantity!r}")
    return Quantity(qty)


@dataclass(frozen=True)
class _Columns:
    """Where the log is and which of its columns to read."""

    data: str
    extra: tuple
    time_column: Optional[str]
    signal_column: Optional[str]
    reference_column: Optional[str]

    def read(self):
        """``(t, signals, fs, names, notes)``: :func:`shakecli.metrics.read_measured_columns`, and
        the lines to say on stderr once every check passed (a signal column picked by its name)."""
        from shakecli import metrics

        notes: list[str] = []
        t, signals, fs, names = metrics.read_measured_columns(self.data, self.extra, time_col=self.time_column,
                                                              signal_col=self.signal_column,
                                                              signal_option="--signal-column", notes=notes)
        return t, signals, fs, names, notes


def _analyze_step(columns: _Columns, initial, final, step_time, json_out: bool) -> None:
    """``--kind step``: the step figures of the signal, printed as JSON or a table."""
    from shakecli import metrics

    data, reference_column = columns.data, columns.reference_column
    y_initial = _number("--initial", initial)
    y_final = _number("--final", final)
    t_step = _number("--step-time", step_time, "time")
    t, signals, fs, names, notes = columns.read()
    y = signals[0]
    reference = None
    if reference_column is not None:
        ts_ref, reference = _step_time_from_reference(t, signals[1], names[2], data)
        if t_step is None:
            t_step = ts_ref
            _note(f"step time {t_step:.6g} s and commanded value {reference:.6g} from column '{names[2]}'")
    if t_step is None:
        t_step = float(t[0])
    if not t[0] <= t_step < t[-1]:
        raise OptionError(f"--step-time: {t_step:.6g} s is outside the record of {data} [{t[0]:.6g}, {t[-1]:.6g}] s")
    try:
        res = metrics.step_metrics(
            t, y, y_initial=y_initial, y_final=y_final, reference=reference, step_time=t_step
        )
    except DataError as exc:
        raise DataError(f"{data}: {exc}") from None
    for text in notes:
        _note(text)
    if json_out:
        print_json(res.to_dict())
        return
    data_console().print(
        _table(
            f"step: {data} (column '{names[1]}', {fs:.6g} Hz)",
            [
                ("rise time (10–90 %)", res.rise_time_s, "s"),
                ("overshoot", res.overshoot_percent, "%"),
                ("settling time (2 %)", res.settling_time_s, "s"),
                ("peak time", res.peak_time_s, "s"),
                ("steady-state error (command − final value)", res.steady_state_error, "signal"),
                ("initial value", res.initial_value, "signal"),
                ("final value (measured, mean of the last 5 %)", res.measured_final_value, "signal"),
                ("final value the figures refer to" + (" (command)" if (y_final is not None or reference is not None)
                                                       else " (measured)"), res.final_value, "signal"),
                ("peak value", res.peak_value, "signal"),
                ("undershoot", res.undershoot_percent, "%"),
                ("step time", res.step_time_s, "s"),
            ],
        )
    )
    if not math.isfinite(res.steady_state_error):
        _note("steady-state error needs a target: give --reference-column or --final")


def _sine_options(fundamental, settle_time, max_harmonic_hz, quantity):
    """The sine options parsed and checked on their own: (f1 or None, settle time or None,
    f_max, quantity)."""
    f1 = _number("--fundamental", fundamental, "frequency")
    if f1 is not None and not f1 > 0:
        raise OptionError(f"--fundamental: must be > 0 Hz, got {fundamental!r}")
    t_settle = _number("--settle-time", settle_time, "time")
    if t_settle is not None and t_settle < 0:
        raise OptionError(f"--settle-time: must be >= 0 s, got {settle_time!r}")
    f_max = _number("--max-harmonic-hz", max_harmonic_hz, "frequency")
    if f_max is None:
        f_max = 500.0
    elif not f_max > 0:
        raise OptionError(f"--max-harmonic-hz: must be > 0 Hz, got {max_harmonic_hz!r}")
    return f1, t_settle, f_max, _parse_quantity(quantity)


def _sine_fundamental(data, t, y, fs, names, f1, f_max, t_settle) -> float:
    """The fundamental [Hz] (given, or estimated from the spectrum), checked against the record."""
    from shakecli import metrics

    if t_settle is not None and t_settle >= t[-1] - t[0]:
        raise OptionError(f"--settle-time: {t_settle:.6g} s is not shorter than the {t[-1] - t[0]:.6g} s record of {data}")
    if f1 is None:
        try:
            f1 = metrics.estimate_fundamental(t, y)
        except DataError as exc:
            raise DataError(f"{data}: {exc}") from None
        _note(f"no --fundamental given: estimated {f1:.7g} Hz from the spectrum of column '{names[1]}'")
    elif f1 >= fs / 2:
        raise OptionError(f"--fundamental: {f1:.6g} Hz is not below the Nyquist frequency {fs / 2:.6g} Hz of {data}")
    if f_max < 2 * f1:
        raise OptionError(f"--max-harmonic-hz: {f_max:.6g} Hz is below the second harmonic ({2 * f1:.6g} Hz)")
    if t_settle is not None:
        i0 = metrics._settle_index(t, f1, t_settle, None, fs)
        if (t.size - i0) * f1 / fs < 1.0 - 1e-9:
            raise OptionError(f"--settle-time: {t_settle:.6g} s leaves less than one whole cycle of {f1:.6g} Hz of the "
                              f"{t[-1] - t[0]:.6g} s record of {data}")
    return f1


def _analyze_sine(columns: _Columns, fundamental, settle_time, max_harmonic_hz, quantity, json_out: bool) -> None:
    """``--kind sine``: the sine figures of the signal, printed as JSON or a table."""
    from shakecli import metrics

    data = columns.data
    f1, t_settle, f_max, qty = _sine_options(fundamental, settle_time, max_harmonic_hz, quantity)
    t, signals, fs, names, notes = columns.read()
    y = signals[0]
    reference = signals[1] if columns.reference_column is not None else None
    f1 = _sine_fundamental(data, t, y, fs, names, f1, f_max, t_settle)
    try:
        res = metrics.sine_metrics(t, y, f1, reference=reference, settle_time=t_settle, max_harmonic_hz=f_max)
        accel = None
        distortion = res.distortion_percent
        if qty is Quantity.DISPLACEMENT:
            accel = metrics.acceleration_distortion(t, y, f1, settle_time=t_settle, max_frequency_hz=f_max)
        elif qty is Quantity.ACCELERATION:
            accel, distortion = res.distortion_percent, None
    except DataError as exc:
        raise DataError(f"{data}: {exc}") from None
    out = res.to_dict(distortion_accel_percent=accel)
    out["distortion_percent"] = None if distortion is None else out["distortion_percent"]
    for text in notes:
        _note(text)
    _note(
        f"analysed the last {res.cycles_used} whole cycle(s) of {f1:.6g} Hz, "
        f"{'coherent, rectangular' if res.coherent else res.window} window; "
        f"thd_percent sums harmonics 2..{res.harmonics_used} (up to {f_max:.6g} Hz), "
        f"thd_matlab_percent harmonics 2..6 (MATLAB thd)"
    )
    if qty is Quantity.DISPLACEMENT:
        _note(f"distortion_accel_percent: the acceleration's IEC distortion from the displacement "
              f"(f^4 weighting up to {f_max:.6g} Hz)")
    elif qty is Quantity.ACCELERATION:
        _note("--quantity acceleration: thd and distortion_accel_percent are of the acceleration; "
              "distortion_percent (displacement) is null")
    if json_out:
        print_json(out)
        return
    data_console().print(
        _table(
            f"sine: {data} (column '{names[1]}', {fs:.6g} Hz)",
            [
                ("fundamental", f1, "Hz"),
                (f"THD, harmonics 2..{res.harmonics_used}", res.thd_percent, "%"),
                ("THD, harmonics 2..6 (MATLAB thd)", res.thd5_percent, "%"),
                ("IEC 60068-2-6 distortion", out["distortion_percent"], "%"),
                ("acceleration distortion", out["distortion_accel_percent"], "%"),
                ("amplitude", res.amplitude, "signal"),
                ("phase", res.phase_deg, "deg"),
                ("amplitude ratio", res.amplitude_ratio, "1"),
                ("phase lag", res.phase_lag_deg, "deg"),
                ("DC", res.dc, "signal"),
                ("whole cycles analysed", res.cycles_used, "1"),
            ],
        )
    )


def register(app) -> None:
    """Add the ``analyze`` command to the typer app."""
    app.command(
        "analyze",
        help="Compute the step or sine metrics on measured data: a CSV log with a time column and a signal column "
             "(of more columns, the signal is the column named like one: see --signal-column).",
    )(analyze)
