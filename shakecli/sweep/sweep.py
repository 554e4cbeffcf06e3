"""Batch sweeps: a grid of case variants, run on local processes or a Dask cluster.

A sweep takes one case file and varies any of its keys. Each *point* of the sweep is the case
with the swept keys replaced; it is validated like a case file, run with
:func:`shakecli.run.run_case`, and reduced to one table row: the swept values, a status, and
every scalar metric of ``results.json`` flattened to dotted keys
(``frequency.extend.adaptive.attenuation_at_resonance_db``, see
:func:`shakecli.results.flatten`), plus the ``linear.*`` quantities of the linearised plant
(:func:`linear_quantities`).

Varying keys (``--vary KEY=SPEC`` or the case's ``[sweep]`` table)
------------------------------------------------------------------
``KEY`` is any dotted case key (``operating.supply_pressure``, ``valve.spool.mass``,
``notch.algorithm``), an item key of an array of tables (``tests.sine[0].amplitude`` or
``tests.sine[sin_t].amplitude``, ``vibration.environment[0].amplitude``) or an alias
(:data:`ALIASES`: ``supply``, ``load``, ``return``, ``mass``, ``kp``, ``ki``, ``bulk_modulus``,
``coupling``, ``seed``). ``SPEC`` is

- ``START:STOP:N`` — N values from START to STOP inclusive, evenly spaced
  (``START:STOP:N:log`` for geometric spacing);
- ``a,b,c`` — a list (a single value is a list of one).

Each value is a number in SI (``0``, ``1.4e7``), a value with a unit (``14MPa``, ``"21 MPa"``),
or a value relative to another key *of the same point*: ``0.8*supply`` is 0.8 times the point's
``operating.supply_pressure`` (swept or not), ``supply`` alone is 1 times it. Enumerations,
strings and booleans take lists only (``notch.algorithm=regalia,least-squares``); integer keys
take integer grids: ``sensors.seed=0:99:100`` is the seeds 0 … 99 (a linear range is computed in
integers; a value within 1e-9 of a whole number is that number), and a range whose step is not
whole (``seed=0:10:4``) is bad input naming the option.

Absolute values are checked against the key's dimension and plausible range when the sweep is
parsed: a bad unit or an implausible value is bad input (exit code 2), as in a case file. A
point whose combination fails validation (e.g. ``load_pressure >= supply_pressure``) is
``skipped`` with the validator's reason; the other points run.

The full grid (every combination, the first key varying slowest) is the default; ``zip``
pairs the k-th values of every key (all keys must have the same number of values).

Plans stream: :func:`plan_sweep` parses the keys and counts the points without making them;
the points are generated (and validated) one at a time as the workers take them
(:meth:`Plan.iter_points`; :meth:`Plan.values_at` for one), so a plan of a million points costs
no more memory than one of nine. A plan of more than :data:`MAX_POINTS` (10⁴) points is refused
(exit 2, its size and an estimated time at :data:`SECONDS_PER_POINT`) unless ``yes``
(``--yes``).

The ``[sweep]`` table of a case file (ignored by ``run``/``validate``; read here)::

    [sweep]
    zip = false                            # optional; true pairs the values instead of a grid
    [sweep.vary]                           # in order: the first two keys are the report's axes
    "operating.supply_pressure" = "14 MPa:28 MPa:8"
    "operating.load_pressure" = "0:0.8*supply:9"
    "notch.algorithm" = ["regalia", "least-squares"]   # an array is a list of values

``--vary`` options on the command line replace the case's ``[sweep.vary]`` table as a whole;
``--zip`` switches to pairing.

Statuses
--------
``ok`` (ran; no time-domain run diverged), ``unstable`` (ran, but a time-domain simulation
diverged or left the stroke: :func:`shakecli.run.simulation_failed`), ``failed`` (``run_case``
raised; the message is in ``error``), ``skipped`` (the point failed validation; the reason is in
``error``). ``passed`` is the case's acceptance criteria on the point (``None`` unless it ran).

Execution
---------
One ``concurrent.futures`` code path (:func:`_drive`): a local process pool
(``ProcessPoolExecutor``, forkserver start method with :mod:`shakecli.sweep.sweep` preloaded) by
default, or ``distributed.Client.get_executor(pure=False)`` for a Dask cluster (``scheduler``:
an address such as ``tcp://10.0.0.5:8786``, a ``Client`` or a ``LocalCluster``) or a local Dask
cluster of ``dask_local`` worker processes. Workers receive plain data — the case's TOML
document (its values already converted to SI numbers) and the point's overrides — never pint
quantities or the resolved :class:`~shakecli.case.case.Case` (its generated dataclasses do not pickle).
The seeds are part of that document (``sensors.seed``, ``vibration.environment[i].seed``), so
seeded noise belongs to the point, not to the worker or the order of execution. Workers return
one row of plain floats and strings; the bulky parts of ``CaseResults`` (``traces``, ``bode``,
``sensitivity``) are dropped in the worker unless ``keep_traces`` asks for them (they are then
written to ``OUT/traces/point-NNNNN.npz`` by the parent and not kept in memory). Each worker
process runs OpenBLAS with one thread (:func:`single_thread_blas`): the analyses' many small
LAPACK calls run faster that way, and the workers do not compete for the cores. The local
pool's workers end with the sweep (:func:`_worker_init`: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``,
and for ``forkserver`` workers a pidfd watch of the sweep process), so a killed sweep leaves no
worker running. A ``--scheduler`` address is checked for its form (:func:`check_scheduler_address`)
before anything starts, and the output folder is created only once the backend is up: a bad or
unreachable scheduler is bad input that leaves nothing behind.

Files (``OUT``)
---------------
A sweep writes only into a folder that is its own: one it creates (or an empty one), marked by
:data:`MARKER` (``.shakecli-output``, JSON ``{"tool": "shakecli", "kind": "sweep", ...}``, the
same file ``run`` and ``valve`` mark their folders with). Into a folder that holds an earlier
sweep it writes only with ``resume`` (complete it) or ``force`` (replace it: the earlier
sweep's own files, :data:`OUT_FILES` and ``traces/``, are removed, nothing else); a folder
without the marker, one of another command, or a file is refused unless ``force``. The checks
come before anything runs and write or delete nothing (:class:`OutDir`); a sweep holds a lock
on its folder while it runs, and removes the ``.NAME.partial-PID`` files a killed sweep left.

``journal.jsonl`` — append-only: a header line (the plan), then one line per finished point,
each written with one ``write`` and ``fsync``-ed, so a killed sweep loses no finished point; a
torn last line is ignored. ``resume=True`` reuses every journal row that matches its point of
the plan (index, swept values, key) and whose checksum (``sha``, of the row as written) is
intact, and runs only the other points: a row edited by hand is computed again, with a warning
naming the point and the line; a line that is not a point record (``[1,2,3]``, broken JSON) is
skipped with a warning naming the line; an empty or unreadable header (line 1) is bad input
saying so. ``results.parquet`` and ``results.csv`` (sorted by point index) and ``sweep.html``
are written at the end, each atomically (temporary file + rename). The final table is always
built from the rows as they are journaled (a JSON round trip, read back from the journal a chunk
at a time), so a resumed sweep gives the same table as an uninterrupted one.

Verdicts
--------
A point is ``passed`` (ran, every criterion met), ``failed criteria`` (ran, a criterion
failed: ``criteria_failed`` names them), ``diverged`` (``unstable``), ``failed to run``
(``failed``) or ``skipped`` (:func:`verdict_counts`); the summary and the report count them
separately, and the report's pass/fail map labels each point with the criteria it failed.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import copy
import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import os
import re
import socket
import time
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd

from shakecli import __version__
from shakecli.case.case import Case, resolve
from shakecli.case.schema import ENV_KEYS, SINE_KEYS, Key, key_index
from shakecli.case.units import si_unit, to_si
from shakecli.errors import CaseError, OptionError, UnitError
from shakecli.outdir import _atomic_write
from shakecli.results import VERDICTS, criteria_counts, dumps, exit_code, verdict_counts  # noqa: F401  (part of this module's interface)

try:  # an output path that cannot or must not be written: exit 2
    from shakecli.errors import OutputError
except ImportError:  # pragma: no cover - an errors module without it
    OutputError = OptionError

#: Short names accepted for the most-swept keys.
ALIASES: dict[str, str] = {
    "supply": "operating.supply_pressure",
    "load": "operating.load_pressure",
    "return": "operating.return_pressure",
    "mass": "load.mass",
    "kp": "controller.kp",
    "ki": "controller.ki",
    "bulk_modulus": "fluid.bulk_modulus",
    "coupling": "vibration.coupling",
    "seed": "sensors.seed",
}

STATUSES = ("ok", "failed", "unstable", "skipped")
JOURNAL = "journal.jsonl"
JOURNAL_FORMAT = 2  #: 2: every point line carries ``sha``, the checksum of its row
#: the marker file of a folder shakecli created (the same name as ``run`` / ``valve`` output)
MARKER = ".shakecli-output"
#: the files a sweep writes in OUT (``--force`` removes these, and only these, of an old sweep)
OUT_FILES = ("journal.jsonl", "journal.jsonl.prev", "results.parquet", "results.csv", "sweep.html")
#: a plan with more points than this is refused unless ``yes`` (``--yes``)
MAX_POINTS = 10_000
#: the per-point time the refusal's estimate uses: the paper case on one core (README)
SECONDS_PER_POINT = 5.0
#: a value of an integer key within this (relative) distance of a whole number is that number
INT_TOLERANCE = 1e-9
#: how long to wait for a Dask scheduler to answer, and for its first worker [s]
SCHEDULER_TIMEOUT_S = 15.0
WORKER_WAIT_S = 60.0
#: a Dask scheduler address: [PROTOCOL://]HOST:PORT
_ADDRESS = re.compile(r"^(?:(?P<proto>[A-Za-z][A-Za-z0-9+.-]*)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+)"
                      r":(?P<port>\d+)/?$")
_PROTOCOLS = ("tcp", "tls", "ws", "wss", "ucx")
#: temporary names of a sweep's own files: ``.results.csv.partial-<pid>`` (and the
#: ``.results.csv.tmp-<pid>`` of older versions)
_PARTIAL = re.compile(r"^\.(?P<name>.+)\.(?:partial|tmp)-(?P<pid>\d+)$")
_NUMERIC_DIMS_EXCLUDED = ("str", "enum", "bool", "int")
_ITEM = re.compile(r"^(tests\.sine|vibration\.environment)\[([^\]]+)\]\.([A-Za-z_]+)$")
_REL = re.compile(r"^\s*(?:([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*\*\s*)?([A-Za-z_][\w.\[\]-]*)"
                  r"(?:\s*\*\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?))?\s*$")
_NUMBER = re.compile(r"^\s*[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*$")


# ============================================================================================
# what a swept key names
# ============================================================================================
@dataclass(frozen=True)
class Target:
    """A case key a sweep varies.

    ``path`` is the column name in the sweep table (``operating.supply_pressure``,
    ``tests.sine[sin_t].amplitude``); ``doc_path`` the path into the TOML document;
    ``key`` the schema :class:`~shakecli.case.schema.Key` (dimension, plausible range).
    """

    path: str
    key: Key
    doc_path: tuple

    @property
    def dim(self) -> str:
        return self.key.dim

    @property
    def numeric(self) -> bool:
        return self.dim not in _NUMERIC_DIMS_EXCLUDED and not self.dim.endswith("_list")

    @property
    def unit(self) -> str:
        if self.numeric:
            return si_unit(self.dim)
        return ""


def _known_names(doc: dict) -> list[str]:
    names = list(ALIASES) + [k.path for k in key_index().values()]
    for i, s in enumerate((doc.get("tests") or {}).get("sine") or []):
        for k in SINE_KEYS:
            names.append(f"tests.sine[{i}].{k.name}")
            if isinstance(s, dict) and isinstance(s.get("name"), str):
                names.append(f"tests.sine[{s['name']}].{k.name}")
    for i, _ in enumerate((doc.get("vibration") or {}).get("environment") or []):
        names += [f"vibration.environment[{i}].{k.name}" for k in ENV_KEYS]
    return names


def resolve_target(name: str, doc: dict, where: str) -> Target:
    """The :class:`Target` a key name (dotted key, item key or alias) denotes in ``doc``.

    Raises :class:`OptionError` naming ``where`` (e.g. ``--vary supply=...``) for an unknown key.
    """
    name = name.strip()
    path = ALIASES.get(name, name)
    idx = key_index()
    if path in idx:
        k = idx[path]
        if k.path == "schema" or k.dim.endswith("_list"):
            raise OptionError(f"{where}: {path} cannot be swept")
        return Target(path, k, tuple(path.split(".")))
    m = _ITEM.match(path)
    if m:
        section, sel, field_name = m.groups()
        keys = SINE_KEYS if section == "tests.sine" else ENV_KEYS
        by_name = {k.name: k for k in keys}
        top, sub = section.split(".")
        items = (doc.get(top) or {}).get(sub) or []
        if field_name not in by_name:
            raise OptionError(f"{where}: unknown key {path}{_suggest(field_name, by_name)}")
        if sel.isdigit():
            i = int(sel)
        else:
            found = [j for j, it in enumerate(items) if isinstance(it, dict) and it.get("name") == sel]
            if not found:
                raise OptionError(f"{where}: unknown key {path}: the case has no [[{section}]] named {sel!r}")
            i = found[0]
        if not 0 <= i < len(items):
            raise OptionError(f"{where}: unknown key {path}: the case has {len(items)} [[{section}]] tables")
        k = by_name[field_name]
        if field_name == "name" or k.dim in ("str",):
            raise OptionError(f"{where}: {path} cannot be swept")
        return Target(path, k, (top, sub, i, field_name))
    raise OptionError(f"{where}: unknown key {name}{_suggest(name, _known_names(doc))}")


def _suggest(name, options) -> str:
    m = difflib.get_close_matches(name, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{m[0]}'?)" if m else ""


# ============================================================================================
# values and --vary specs
# ============================================================================================
@dataclass(frozen=True)
class Expr:
    """One value of a spec: an absolute value (``ref`` None; SI float, int, str or bool) or
    ``factor × (the point's value of ref)``."""

    value: object
    ref: Target | None = None
    text: str = ""

    def evaluate(self, env: dict):
        if self.ref is None:
            return self.value
        return self.value * env[self.ref.path]


@dataclass(frozen=True)
class Vary:
    """One swept key: ``kind`` ``"range"`` (start, stop, n, log) or ``"list"`` (items)."""

    target: Target
    kind: str
    items: tuple = ()
    start: Expr | None = None
    stop: Expr | None = None
    n: int = 0
    log: bool = False
    where: str = ""  #: the option or case-file location, for messages
    text: str = ""  #: the spec as given

    @property
    def n_values(self) -> int:
        return self.n if self.kind == "range" else len(self.items)

    @property
    def refs(self) -> set[str]:
        exprs = (self.start, self.stop) if self.kind == "range" else self.items
        return {e.ref.path for e in exprs if e is not None and e.ref is not None}

    def value(self, k: int, env: dict):
        """The k-th value at a point whose other values are ``env`` (path -> value)."""
        if self.kind == "list":
            v = self.items[k].evaluate(env)
        else:
            a, b = self.start.evaluate(env), self.stop.evaluate(env)
            if self.n == 1:
                v = a
            elif k == self.n - 1:
                v = b
            elif (self.target.dim == "int" and not self.log and isinstance(a, int) and isinstance(b, int)
                  and (b - a) % (self.n - 1) == 0):
                v = a + (b - a) // (self.n - 1) * k  # exact: no float rounding (13.000000000000002)
            elif self.log:
                if not (a > 0 and b > 0) and not (a < 0 and b < 0):
                    raise _PointSkip(f"{self.target.path}: log spacing needs start and stop of one sign "
                                     f"(got {a:.6g} and {b:.6g})")
                v = a * (b / a) ** (k / (self.n - 1))
            else:
                v = a + (b - a) * (k / (self.n - 1))
        if self.target.dim == "int":
            if isinstance(v, float):
                r = round(v) if math.isfinite(v) else None
                if r is None or abs(v - r) > INT_TOLERANCE * max(1.0, abs(v)):
                    raise _PointSkip(f"{self.target.path}: {v:.6g} is not an integer")
                v = int(r)
        elif self.target.numeric:
            v = float(v)
        return v

    def describe(self) -> str:
        return f"{self.target.path}={self.text}"


class _PointSkip(Exception):
    """A point whose value cannot be formed (e.g. a relative integer that is not whole)."""


def _parse_value(item, target: Target, doc: dict, where: str) -> Expr:
    """One value of a spec (string from the command line, or a TOML scalar)."""
    dim = target.dim
    text = item if isinstance(item, str) else repr(item)
    bad = f"{where}: {target.path}: "
    if dim == "bool":
        if isinstance(item, bool):
            return Expr(item, None, text)
        s = str(item).strip().lower()
        if s in ("true", "false"):
            return Expr(s == "true", None, text)
        raise OptionError(bad + f"expected true or false, got {text!r}")
    if dim in ("enum", "str"):
        s = str(item).strip()
        if dim == "enum" and s not in target.key.choices:
            raise OptionError(bad + f"must be one of {', '.join(repr(c) for c in target.key.choices)}; "
                                    f"got {s!r}{_suggest(s, target.key.choices)}")
        return Expr(s, None, text)
    if isinstance(item, bool):
        raise OptionError(bad + f"expected a number, got {text!r}")
    if isinstance(item, (int, float)):
        return _absolute(item, target, bad, text)
    s = str(item).strip()
    if not s:
        raise OptionError(bad + "empty value")
    m = _REL.match(s)
    if m and not _NUMBER.match(s):
        name = m.group(2)
        if name in ALIASES or name in key_index() or _ITEM.match(name):
            if dim == "int":
                raise OptionError(bad + f"{s!r}: an integer key takes absolute values only")
            ref = resolve_target(name, doc, where)
            if not ref.numeric:
                raise OptionError(bad + f"{s!r}: {ref.path} is not a number")
            if ref.dim != dim and not {ref.dim, dim} <= {"dimensionless", "fraction"}:
                raise OptionError(bad + f"{s!r}: {ref.path} is a {ref.dim} ({ref.unit}), "
                                        f"{target.path} a {dim} ({target.unit})")
            if ref.path == target.path:
                raise OptionError(bad + f"{s!r} refers to the key itself")
            if m.group(1) and m.group(3):
                raise OptionError(bad + f"cannot read {s!r}: write FACTOR*KEY")
            factor = float(m.group(1) or m.group(3) or 1.0)
            return Expr(factor, ref, s)
    if _NUMBER.match(s):
        return _absolute(float(s) if dim != "int" or not s.lstrip("+-").isdigit() else int(s), target, bad, s)
    if dim == "int":
        raise OptionError(bad + f"expected an integer, got {s!r}")
    try:
        v = to_si(s, dim)
    except UnitError as exc:
        raise OptionError(bad + str(exc)) from None
    return _absolute(v, target, bad, s)


def _absolute(v, target: Target, bad: str, text: str) -> Expr:
    k = target.key
    if k.dim == "int":
        if isinstance(v, float):
            if not v.is_integer():
                raise OptionError(bad + f"expected an integer, got {text!r}")
            v = int(v)
        if (k.lo is not None and v < k.lo) or (k.hi is not None and v > k.hi):
            raise OptionError(bad + f"{v} is outside the allowed range [{k.lo}, {k.hi}]")
        return Expr(v, None, text)
    v = float(v)
    unit = si_unit(k.dim)
    if not math.isfinite(v):
        raise OptionError(bad + f"must be finite, got {text!r}")
    if k.check == "positive" and v <= 0:
        raise OptionError(bad + f"must be positive, got {text!r}")
    if k.check == "nonneg" and v < 0:
        raise OptionError(bad + f"must not be negative, got {text!r}")
    if k.check == "fraction01" and not (0 < v <= 1):
        raise OptionError(bad + f"must be in (0, 1], got {text!r}")
    if (k.lo is not None and v < k.lo) or (k.hi is not None and v > k.hi):
        raise OptionError(bad + f"{text!r} = {v:.4g} {unit} is outside the plausible range "
                                f"[{k.lo:.4g}, {k.hi:.4g}] {unit}; check the unit")
    return Expr(v, None, text)


def parse_vary(text: str, doc: dict | None = None, where: str | None = None) -> Vary:
    """Parse one ``KEY=START:STOP:N[:log]`` or ``KEY=a,b,c`` option.

    ``doc`` is the case document (it names the ``[[tests.sine]]`` items); ``where`` names the
    option in messages (default ``--vary TEXT``). Raises :class:`OptionError` (exit code 2).
    """
    doc = doc or {}
    where = where or f"--vary {text}"
    key, sep, spec = text.partition("=")
    if not sep or not key.strip():
        raise OptionError(f"{where}: expected KEY=START:STOP:N or KEY=a,b,c")
    return parse_spec(key.strip(), spec.strip(), doc, where)


def parse_spec(key: str, spec, doc: dict, where: str) -> Vary:
    """A :class:`Vary` from a key and a spec: a string (``START:STOP:N[:log]`` or ``a,b,c``) or a
    list of values (a ``[sweep.vary]`` array)."""
    target = resolve_target(key, doc, where)
    if isinstance(spec, list):
        if not spec:
            raise OptionError(f"{where}: {target.path}: empty list")
        items = tuple(_parse_value(v, target, doc, where) for v in spec)
        return Vary(target, "list", items=items, where=where, text=",".join(e.text for e in items))
    if not isinstance(spec, str) and not isinstance(spec, bool) and isinstance(spec, (int, float)):
        items = (_parse_value(spec, target, doc, where),)
        return Vary(target, "list", items=items, where=where, text=items[0].text)
    if not isinstance(spec, str):
        raise OptionError(f"{where}: {target.path}: expected \"START:STOP:N\", \"a,b,c\" or an array")
    if not spec:
        raise OptionError(f"{where}: {target.path}: no values after '='")
    if ":" in spec:
        parts = [p.strip() for p in spec.split(":")]
        if len(parts) not in (3, 4):
            raise OptionError(f"{where}: {target.path}: expected START:STOP:N or START:STOP:N:log, got {spec!r}")
        if not target.numeric and target.dim != "int":
            raise OptionError(f"{where}: {target.path} is a {target.dim}; give a list of values (a,b,c)")
        spacing = parts[3].lower() if len(parts) == 4 else "lin"
        if spacing not in ("lin", "log"):
            raise OptionError(f"{where}: {target.path}: the fourth field must be 'lin' or 'log', got {parts[3]!r}")
        try:
            n = int(parts[2])
        except ValueError:
            raise OptionError(f"{where}: {target.path}: N must be a whole number, got {parts[2]!r}") from None
        if n < 1:
            raise OptionError(f"{where}: {target.path}: N must be at least 1, got {n}")
        start = _parse_value(parts[0], target, doc, where)
        stop = _parse_value(parts[1], target, doc, where)
        vary = Vary(target, "range", start=start, stop=stop, n=n, log=spacing == "log", where=where, text=spec)
        if start.ref is None and stop.ref is None:
            # absolute ranges are checked now (bad input, not skipped points), without walking a
            # long range value by value: a linear range of floats cannot fail
            a, b = start.value, stop.value
            if target.dim == "int" and not vary.log and n > 1 and (b - a) % (n - 1):
                raise OptionError(f"{where}: {target.path}: the step ({b} - {a})/({n} - 1) = {(b - a) / (n - 1):.6g} "
                                  f"is not an integer, and an integer key takes whole values; choose N so that "
                                  f"N - 1 divides {b - a} (N = {abs(b - a) + 1} gives a step of 1)")
            if vary.log:  # the signs of the bounds; an integer key: every value whole
                for k in range(1, n - 1) if target.dim == "int" else range(1, min(2, n - 1)):
                    try:
                        vary.value(k, {})
                    except _PointSkip as exc:
                        raise OptionError(f"{where}: {exc}") from None
        return vary
    items = tuple(_parse_value(v, target, doc, where) for v in spec.split(","))
    return Vary(target, "list", items=items, where=where, text=spec)


def sweep_table(doc: dict, fname: str) -> tuple[list[Vary], bool]:
    """The ``[sweep]`` table of a case document: (varies, zip). Empty if there is none."""
    raw = doc.get("sweep")
    if raw is None:
        return [], False
    if not isinstance(raw, dict):
        raise OptionError(f"{fname}: sweep: expected a table")
    for k in raw:
        if k not in ("vary", "zip"):
            raise OptionError(f"{fname}: sweep.{k}: unknown key{_suggest(k, ('vary', 'zip'))}")
    zipped = raw.get("zip", False)
    if not isinstance(zipped, bool):
        raise OptionError(f"{fname}: sweep.zip: expected true or false")
    vary = raw.get("vary", {})
    if not isinstance(vary, dict):
        raise OptionError(f"{fname}: sweep.vary: expected a table of \"dotted.key\" = \"START:STOP:N\" | [values]")

    from shakecli.case.case import flat_items

    out = [parse_spec(k, v, doc, f"{fname}: sweep.vary.{k}") for k, v in flat_items(vary)]
    return out, zipped


# ============================================================================================
# the plan: points of the grid
# ============================================================================================
@dataclass(frozen=True)
class Point:
    """One point: ``index`` in the table, ``values`` (swept path -> value, in vary order),
    ``grid`` (index of each vary's value), ``skip`` (the reason it cannot run, or None)."""

    index: int
    values: dict
    grid: tuple
    skip: str | None = None

    @property
    def key(self) -> str:
        """Identity of the point (its index and exact values), to match journal rows on resume."""
        return hashlib.sha256(_dumps([self.index, list(self.values.items())]).encode()).hexdigest()[:16]


def _canon(e: Expr | None):
    """A spec value independent of its spelling (``14MPa`` / ``14 MPa`` / ``1.4e7``,
    ``0.8*supply`` / ``supply*0.8``)."""
    if e is None:
        return None
    return ["abs", e.value] if e.ref is None else ["rel", e.value, e.ref.path]


@dataclass(frozen=True)
class Plan:
    """A parsed sweep: the base case and the swept keys. Its points are generated on demand
    (:meth:`iter_values`, :meth:`values_at`, :meth:`point`), never all at once: a plan of a
    million points costs no more memory than one of nine. :attr:`points` materialises them (for
    small plans and tests)."""

    case_path: str
    sha256: str
    doc: dict  #: the case document with values in SI, without [sweep] (what workers receive)
    base: Case
    varies: tuple
    zip: bool
    base_dir: str

    @property
    def keys(self) -> list[str]:
        return [v.target.path for v in self.varies]

    @cached_property
    def counts(self) -> list[int]:
        return [v.n_values for v in self.varies]

    @property
    def shape(self) -> list[int]:
        """Values per key (grid), or ``[n]`` (zip)."""
        return [self.counts[0]] if self.zip else list(self.counts)

    @cached_property
    def n_points(self) -> int:
        return self.counts[0] if self.zip else math.prod(self.counts)

    @cached_property
    def plan_hash(self) -> str:
        """Identity of the plan for ``--resume``: the case file, and each swept key's values as
        numbers (not their spelling: ``14MPa`` or ``14 MPa``, aliases, ``0.8*supply`` or
        ``supply*0.8``), the order of the keys and grid or zip. Computed from the specs, not by
        walking the points."""
        varies = [{"key": v.target.path, "kind": v.kind, "n": v.n_values, "log": v.log,
                   "start": _canon(v.start), "stop": _canon(v.stop), "items": [_canon(e) for e in v.items]}
                  for v in self.varies]
        body = {"version": __version__, "format": JOURNAL_FORMAT, "case_sha256": self.sha256, "zip": self.zip,
                "varies": varies}
        return hashlib.sha256(_dumps(body).encode()).hexdigest()

    @cached_property
    def _eval(self):
        """(evaluation order, values of the referenced keys that are not swept)."""
        order = _order(self.varies)
        swept = {v.target.path for v in self.varies}
        targets = {}
        for v in self.varies:
            for e in ((v.start, v.stop) if v.kind == "range" else v.items):
                if e is not None and e.ref is not None:
                    targets[e.ref.path] = e.ref
        base_env = {path: base_value(self.base, t) for path, t in targets.items() if path not in swept}
        return order, base_env

    def combo(self, index: int) -> tuple:
        """The index of each key's value at point ``index`` (first key slowest)."""
        if not 0 <= index < self.n_points:
            raise IndexError(f"point {index} is not in the plan ({self.n_points} points)")
        if self.zip:
            return (index,) * len(self.varies)
        out = []
        for c in reversed(self.counts):
            index, r = divmod(index, c)
            out.append(r)
        return tuple(reversed(out))

    def _values(self, combo) -> tuple[dict, str | None]:
        order, base_env = self._eval
        env = dict(base_env)
        vals, skip = {}, None
        for i in order:
            path = self.varies[i].target.path
            try:
                vals[path] = env[path] = self.varies[i].value(combo[i], env)
            except _PointSkip as exc:
                skip = str(exc)
                vals[path] = None
                env[path] = float("nan")
        return {v.target.path: vals[v.target.path] for v in self.varies}, skip

    def values_at(self, index: int) -> tuple[tuple, dict, str | None]:
        """``(combo, values, skip)`` of point ``index``, without validating the point's case
        (``skip`` is set only when a value cannot be formed)."""
        combo = self.combo(index)
        return (combo, *self._values(combo))

    def iter_values(self):
        """``(index, combo, values, skip)`` of every point in order, lazily (see
        :meth:`values_at`)."""
        for index, combo in enumerate(self._combos()):
            yield (index, combo, *self._values(combo))

    def _combos(self):
        """Every combo in point order (an odometer: ``itertools.product`` would first make a
        tuple of each key's indices, a million of them for ``kp=3:5:1000000``)."""
        m = len(self.varies)
        if self.zip:
            yield from ((k,) * m for k in range(self.counts[0]))
            return
        idx = [0] * m
        for _ in range(self.n_points):
            yield tuple(idx)
            for j in range(m - 1, -1, -1):
                idx[j] += 1
                if idx[j] < self.counts[j]:
                    break
                idx[j] = 0

    def validate(self, values: dict) -> str | None:
        """Why the case with these swept values fails validation, or None."""
        overrides = [(v.target.doc_path, values[v.target.path]) for v in self.varies]
        try:
            resolve(apply_overrides(self.doc, overrides), self.case_path, self.sha256, base_dir=Path(self.base_dir))
        except CaseError as exc:
            return _problems_text(exc)
        return None

    def point(self, index: int) -> Point:
        """Point ``index``, validated (``skip`` is the reason it cannot run)."""
        combo, values, skip = self.values_at(index)
        return Point(index, values, combo, skip if skip is not None else self.validate(values))

    def iter_points(self):
        """Every point in order, validated, lazily."""
        for index, combo, values, skip in self.iter_values():
            yield Point(index, values, combo, skip if skip is not None else self.validate(values))

    @cached_property
    def points(self) -> tuple:
        """Every point, validated (materialised: for small plans)."""
        return tuple(self.iter_points())


def _order(varies) -> list[int]:
    """Evaluation order: a key relative to another swept key is evaluated after it."""
    paths = {v.target.path: i for i, v in enumerate(varies)}
    done, order = set(), []
    pending = list(range(len(varies)))
    while pending:
        progressed = False
        for i in list(pending):
            deps = {paths[r] for r in varies[i].refs if r in paths}
            if deps <= done:
                order.append(i)
                done.add(i)
                pending.remove(i)
                progressed = True
        if not progressed:
            cyc = ", ".join(varies[i].target.path for i in pending)
            raise OptionError(f"{varies[pending[0]].where}: circular relative values among {cyc}")
    return order


def base_value(case: Case, t: Target):
    """The resolved SI value of a target in the base case."""
    if len(t.doc_path) == 4:
        items = case.sine_tests if t.doc_path[1] == "sine" else case.environment
        return getattr(items[t.doc_path[2]], t.doc_path[3])
    return case.get(t.path)


def _check_zip(varies) -> None:
    counts = [v.n_values for v in varies]
    if len(set(counts)) > 1:
        desc = ", ".join(f"{v.target.path} {c}" for v, c in zip_(varies, counts))
        raise OptionError(f"--zip: every swept key needs the same number of values ({desc})")


def grid_points(varies, base: Case, zip: bool = False) -> list[tuple[tuple, dict, str | None]]:
    """Every point of the sweep as ``(grid index, values, skip reason)`` (a list: for small
    plans; :meth:`Plan.iter_values` generates them lazily).

    Full grid (first key slowest) or, with ``zip``, the k-th value of every key. Relative values
    are evaluated per point against the point's own values (swept keys) or the base case.
    """
    varies = tuple(varies)
    if not varies:
        return [((), {}, None)]
    if zip:
        _check_zip(varies)
    plan = Plan("", "", {}, base, varies, zip, "")
    return [(combo, values, skip) for _, combo, values, skip in plan.iter_values()]


zip_ = zip  # the builtin, under a name the ``zip`` parameters do not shadow


def _si_document(doc: dict, case: Case) -> dict:
    """A copy of ``doc`` whose values are the resolved SI values (same keys present), so each
    point's validation skips the unit parsing. Resolving it gives the same Case."""
    out = copy.deepcopy(doc)
    out.pop("sweep", None)
    idx = key_index()
    for path in idx:
        parts = path.split(".")
        node = out
        for p in parts[:-1]:
            node = node.get(p) if isinstance(node, dict) else None
            if node is None:
                break
        if not isinstance(node, dict) or parts[-1] not in node or isinstance(node[parts[-1]], dict):
            continue
        v = case.get(path)
        node[parts[-1]] = list(v) if isinstance(v, tuple) else v
    for top, sub, keys, items in (("tests", "sine", SINE_KEYS, case.sine_tests),
                                  ("vibration", "environment", ENV_KEYS, case.environment)):
        raw = (out.get(top) or {}).get(sub)
        if isinstance(raw, list):
            for item, resolved in zip_(raw, items):
                for k in keys:
                    if k.name in item:
                        item[k.name] = getattr(resolved, k.name)
    if isinstance(out.get("criteria"), dict):
        for name in list(out["criteria"]):
            if name in case.criteria:
                out["criteria"][name] = case.criteria[name]
    return out


def apply_overrides(doc: dict, overrides) -> dict:
    """A copy of ``doc`` with ``overrides`` (``[(doc_path, value), ...]``) set."""
    out = copy.deepcopy(doc)
    for doc_path, value in overrides:
        node = out
        for p in doc_path[:-1]:
            if isinstance(p, int):
                node = node[p]
            else:
                node = node.setdefault(p, {})
        node[doc_path[-1]] = value
    return out


def _problems_text(exc: CaseError) -> str:
    return "; ".join(f"{k}: {r}" for _, k, r in exc.problems)


def plan_sweep(case_path, varies=None, zip: bool = False) -> Plan:
    """Read the case and parse the swept keys. The points are not built here: the plan
    generates them on demand (:class:`Plan`; each validated when it is generated, an invalid
    point gets a skip reason). ``varies``: ``--vary`` strings or :class:`Vary` objects; empty or
    None takes the case's ``[sweep]`` table. Raises :class:`CaseError` / :class:`OptionError`
    (exit 2)."""
    case_path = Path(case_path)
    fname = str(case_path)
    try:
        data = case_path.read_bytes()
    except FileNotFoundError:
        raise CaseError([(fname, "-", "file not found")]) from None
    except OSError as exc:
        raise CaseError([(fname, "-", f"cannot read: {exc.strerror}")]) from None
    from shakecli.case.case import load_case

    base = load_case(case_path)  # the base case must be valid; it gives every value not swept
    doc = tomllib.loads(data.decode("utf-8").removeprefix("\ufeff"))  # load_case took it: it parses
    sha = hashlib.sha256(data).hexdigest()
    parsed = []
    for v in varies or []:
        parsed.append(v if isinstance(v, Vary) else parse_vary(v, doc))
    case_zip = False
    if not parsed:
        parsed, case_zip = sweep_table(doc, fname)
    else:
        sweep_table(doc, fname)  # still reject a malformed [sweep] table
    if not parsed:
        raise OptionError(f"--vary: nothing to sweep: give --vary KEY=START:STOP:N or a [sweep.vary] table in {fname}")
    seen = set()
    for v in parsed:
        if v.target.path in seen:
            raise OptionError(f"{v.where}: {v.target.path} is swept twice")
        seen.add(v.target.path)
    zipped = bool(zip or case_zip)
    if zipped:
        _check_zip(parsed)
    _order(parsed)  # circular relative values are bad input now, not at the first point
    si_doc = _si_document(doc, base)
    return Plan(fname, sha, si_doc, base, tuple(parsed), zipped, str(case_path.parent))


# ============================================================================================
# the worker side
# ============================================================================================
def linear_quantities(case: Case) -> dict[str, float | None]:
    """Hydraulic quantities of the linearised plant at each direction's operating point.

    Per direction (``extend``, ``retract``), read off the complex-step Jacobian ``A`` of
    :class:`shakecli.model.plant.Plant` — the model and the linearisation the analyses use — at
    its operating point (``Plant.operating_point``), through the chamber equations of docs/model.md
    §3, ``(V_1/β_e) p_1' = q_1 − A_1 y' − C_ip (p_1 − p_2) − C_ep p_1`` (and chamber 2):

    - ``kq1 = (V_1/β_e) ∂p_1'/∂x_v = ∂q_1/∂x_v`` and ``kq2 = −(V_2/β_e) ∂p_2'/∂x_v = ∂q_2/∂x_v``:
      flow gains of the two metering edges [m²/s]. docs/model.md/§3: ``K_q = C_d W sqrt(2 Δp/ρ)``
      and in steady extension without leakage ``Δp_1 = (p_s − p_L)/(1 + n³)``, so
      ``K_q ∝ sqrt(p_s − p_L)``.
    - ``kc1 = −(V_1/β_e) ∂p_1'/∂p_1 − C_ip − C_ep = −∂q_1/∂p_1``: flow-pressure coefficient of
      that edge at the operating point (orifice plus null leakage) [m⁵/(N·s)].
    - ``velocity_per_current``, ``spool_per_current``: DC gains of the linearised plant, table
      velocity and spool displacement per coil current [m/(s·A)], [m/A] (the table position, a
      pure integrator without a load spring, is left out).
    - ``velocity``: the operating point's table velocity [m/s]; ``x_v``: its spool opening [m];
      ``p1``, ``p2``: its chamber pressures [Pa].
    """
    from shakecli.model import plant as pm

    plant = pm.Plant.from_case(case)
    p = plant.p
    beta = p[pm.P_BETA_E]
    out: dict[str, float | None] = {}
    for d, name in ((1, "extend"), (-1, "retract")):
        op = plant.operating_point(d)
        x = op.x
        A, B, C, _ = plant.jacobians(x, op.i, 0.0)
        V_1 = p[pm.P_V_10] + p[pm.P_A_1] * x[pm.S_Y]
        V_2 = p[pm.P_V_20] - p[pm.P_A_2] * x[pm.S_Y]
        out[f"linear.kq1_{name}"] = float(A[pm.S_P1, pm.S_XV] * V_1 / beta)
        out[f"linear.kq2_{name}"] = float(-A[pm.S_P2, pm.S_XV] * V_2 / beta)
        out[f"linear.kc1_{name}"] = float(-A[pm.S_P1, pm.S_P1] * V_1 / beta - p[pm.P_C_IP] - p[pm.P_C_EP])
        # without a load spring the table position is a free integrator: leave it out of the DC gains
        keep = [s for s in pm.active_states(p) if not (s == pm.S_Y and p[pm.P_K] == 0.0)]
        iv, ix = pm.OUTPUT_NAMES.index("y_dot"), pm.OUTPUT_NAMES.index("x_v")
        try:
            xs = -np.linalg.solve(A[np.ix_(keep, keep)], B[keep, 0])
            out[f"linear.velocity_per_current_{name}"] = float(C[iv, keep] @ xs)
            out[f"linear.spool_per_current_{name}"] = float(C[ix, keep] @ xs)
        except np.linalg.LinAlgError:
            out[f"linear.velocity_per_current_{name}"] = None
            out[f"linear.spool_per_current_{name}"] = None
        out[f"linear.velocity_{name}"] = float(op.velocity)
        out[f"linear.x_v_{name}"] = float(x[pm.S_XV])
        out[f"linear.p1_{name}"] = float(x[pm.S_P1])
        out[f"linear.p2_{name}"] = float(x[pm.S_P2])
    return out


def _trace_arrays(res) -> dict[str, np.ndarray]:
    arrays = {}
    for tr in res.traces:
        stem = f"{tr.kind}.{tr.name}.{tr.mode}"
        for f in ("t", "ref", "y", "acc", "i", "notch_hz"):
            arrays[f"{stem}.{f}"] = np.asarray(getattr(tr, f))
    for b in res.bode:
        stem = f"bode.{b.direction}.{b.mode}.{b.path.replace(' ', '_')}"
        arrays[f"{stem}.f_hz"] = np.asarray(b.f_hz)
        arrays[f"{stem}.response"] = np.asarray(b.response)
    return arrays


_BLAS_LIMITED = [False]


def single_thread_blas() -> bool:
    """Limit OpenBLAS (numpy's and scipy's) to one thread in this process; True if it could.

    The analyses make many small LAPACK calls (eigenvalues, matrix exponentials, solves), on
    which OpenBLAS's threads only add synchronisation: one thread per worker process leaves the
    cores to the other workers (paper case on 2 cores: 2 % faster per point on idle cores, about
    30 % on cores shared with other jobs, where the extra BLAS threads compete; same numbers).
    Called once per worker (it is a no-op afterwards); Linux only (reads ``/proc/self/maps``).
    """
    if _BLAS_LIMITED[0]:
        return True
    import ctypes

    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return False
    done = False
    for path in sorted(set(re.findall(r"(/\S*openblas\S*\.so[.\d]*)", maps))):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                    "openblas_set_num_threads64_", "openblas_set_num_threads"):
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn(1)
                done = True
                break
    _BLAS_LIMITED[0] = done
    return done


PR_SET_PDEATHSIG = 1  #: linux/prctl.h


def die_with_parent(parent_pid: int | None = None) -> bool:
    """Have the kernel SIGKILL this process when its parent dies (Linux
    ``prctl(PR_SET_PDEATHSIG, SIGKILL)``), so that a worker of a killed sweep does not run on
    (and hold its memory) as an orphan. True if it could. If the parent is already gone
    (``parent_pid`` given and no longer the parent: it died between the fork and this call), the
    process exits at once."""
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        ok = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return False
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)
    return ok


def exit_with(pid: int) -> None:
    """Exit this process (``os._exit``) as soon as process ``pid`` ends: a daemon thread waits on
    a pidfd of it (Linux >= 5.3; it becomes readable when the process ends, even if nobody reaps
    it), or polls once a second where there is none. For a worker whose parent is not the sweep
    (a ``forkserver`` worker's parent is the fork server, which stays up as long as its workers
    hold its pipe), so :func:`die_with_parent` alone would not end it."""
    import select
    import threading

    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        os._exit(1)  # already gone
    except (AttributeError, OSError):  # pragma: no cover - no pidfd: poll
        fd = None

    def watch():
        if fd is not None:
            select.select([fd], [], [])
        else:  # pragma: no cover
            while _pid_alive(pid):
                time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name=f"shakecli-exit-with-{pid}", daemon=True).start()


def _worker_init(sweep_pid: int | None = None, direct: bool = True) -> None:
    """Initializer of the local pool's worker processes: end with the sweep process
    ``sweep_pid`` — :func:`die_with_parent` when the sweep is the parent (``fork``), else
    :func:`exit_with` it (``forkserver``: the worker's parent is the fork server, which then
    exits too) — and run OpenBLAS with one thread (:func:`single_thread_blas`)."""
    if direct:
        die_with_parent(sweep_pid)
    else:
        die_with_parent()
        if sweep_pid is not None:
            exit_with(sweep_pid)
    single_thread_blas()


def run_point(task: dict) -> dict:
    """Run one point (in a worker). ``task`` is plain data: ``index``, ``values`` (path ->
    value), ``overrides`` (``[(doc_path, value)]``), ``doc`` (the SI case document), ``fname``,
    ``sha256``, ``base_dir``, ``keep_traces``. Returns ``{"row": {...}, "meta": {...}}`` and,
    with ``keep_traces``, ``"arrays"``; never raises for a failure of the point itself."""
    t0, c0 = time.perf_counter(), time.process_time()
    from shakecli.results import flatten
    from shakecli.run import run_case, simulation_failed

    if task.get("single_thread_blas", True) and os.getpid() != task.get("parent_pid"):
        single_thread_blas()  # in worker processes only, not in a caller hosting threaded Dask workers

    row = {"point": task["index"], **task["values"]}
    meta = {"worker": f"{socket.gethostname()}:{os.getpid()}"}
    out = {"row": row, "meta": meta}
    try:
        case = resolve(apply_overrides(task["doc"], task["overrides"]), task["fname"], task["sha256"],
                       base_dir=Path(task["base_dir"]))
    except CaseError as exc:
        row.update(status="skipped", error=_problems_text(exc))
        meta.update(elapsed_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0)
        return out
    row["seed"] = case.sensors.seed
    try:
        res = run_case(case)
        lin = linear_quantities(case)
    except Exception as exc:  # noqa: BLE001 - a failed point is a result, not the end of the sweep
        row.update(status="failed", error=f"{exc.__class__.__name__}: {exc}")
        meta.update(elapsed_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0)
        return out
    doc = res.to_json()
    bad = simulation_failed(res)
    failed_criteria = [c.name for c in res.criteria if not c.passed]
    row.update(status="unstable" if bad else "ok", error="; ".join(bad) if bad else None, passed=bool(res.passed),
               criteria_failed=", ".join(failed_criteria) or None, n_warnings=len(res.warnings),
               envelope_violations=len(res.envelope))
    row.update(lin)
    flat = flatten(doc)
    flat.pop("schema", None)
    if doc.get("valve") is None:
        flat.pop("valve", None)
    row.update(flat)
    row["warnings"] = " | ".join(res.warnings) or None
    if task.get("keep_traces"):
        out["arrays"] = _trace_arrays(res)
    meta.update(elapsed_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0)
    meta["timings"] = {k: float(v) for k, v in res.timings.items()}
    del res  # traces, bode and sensitivity stay in the worker
    return out


# ============================================================================================
# executors: one concurrent.futures code path
# ============================================================================================
class _Backend:
    """An executor factory plus its parallelism; ``name`` describes it for the report."""

    def __init__(self, make, parallelism, name, close=lambda: None, restartable=False):
        self.make = make
        self.parallelism = parallelism
        self.name = name
        self.close = close
        self.restartable = restartable


def _pool_context():
    """The start method of the local pool: ``fork`` when this process runs no other thread (the
    workers then inherit the imported modules and start at once; CPython launches every worker
    of a fork pool before its own manager thread), else ``forkserver`` with :mod:`shakecli.run`
    preloaded (a fork next to running threads could inherit a held lock). Either way each point
    sees the same inputs, so the results are the same."""
    import multiprocessing as mp
    import threading

    if threading.active_count() == 1 and "fork" in mp.get_all_start_methods():
        return mp.get_context("fork")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["shakecli.sweep.sweep", "shakecli.run"])
    return ctx


def _process_backend(jobs: int) -> _Backend:
    def make():
        ctx = _pool_context()
        backend.name = f"local process pool ({jobs} worker{'s' if jobs != 1 else ''}, {ctx.get_start_method()})"
        direct = ctx.get_start_method() == "fork"  # else the workers are the fork server's children
        return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init,
                                      initargs=(os.getpid(), direct))

    backend = _Backend(make, lambda: jobs, f"local process pool ({jobs} worker{'s' if jobs != 1 else ''})",
                       restartable=True)
    return backend


def check_scheduler_address(addr) -> str:
    """A Dask scheduler address as given to ``--scheduler``, checked for its form
    (``[PROTOCOL://]HOST:PORT``, PROTOCOL one of tcp, tls, ws, wss, ucx) before anything is
    started or created; raises :class:`OptionError` naming the address and what is wrong."""
    text = str(addr).strip()
    where = f"--scheduler {addr}"
    m = _ADDRESS.match(text)
    if not m:
        rest = text.split("://", 1)[-1]
        why = "no host and port" if not rest else "no port" if ":" not in rest else "cannot read it"
        raise OptionError(f"{where}: not a scheduler address ({why}; expected tcp://HOST:PORT, e.g. "
                          "tcp://10.0.0.5:8786)")
    proto = (m.group("proto") or "tcp").lower()
    if proto not in _PROTOCOLS:
        raise OptionError(f"{where}: unknown protocol {proto!r} (expected one of {', '.join(_PROTOCOLS)}: "
                          "tcp://HOST:PORT)")
    port = int(m.group("port"))
    if not 1 <= port <= 65535:
        raise OptionError(f"{where}: port {port} is outside 1..65535")
    return text


def _dask_backend(scheduler=None, dask_local: int | None = None) -> _Backend:
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - distributed is a dependency
        raise OptionError(f"--scheduler: the distributed package is not installed ({exc})") from None
    cluster = None
    own_client = True
    if dask_local is not None:
        cluster = LocalCluster(n_workers=dask_local, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)
        client = Client(cluster)
        name = f"local Dask cluster ({dask_local} worker process{'es' if dask_local != 1 else ''})"
    elif isinstance(scheduler, Client):
        client, own_client = scheduler, False
        name = f"Dask cluster at {client.scheduler.address}"
    else:
        addr = getattr(scheduler, "scheduler_address", scheduler)
        try:
            client = Client(addr, timeout=f"{SCHEDULER_TIMEOUT_S:g}s")
        except (OSError, TimeoutError, ValueError) as exc:
            why = " ".join(str(exc).split()) or exc.__class__.__name__
            raise OptionError(f"--scheduler {addr}: cannot connect to the Dask scheduler ({why})") from None
        name = f"Dask cluster at {addr}"
    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT_S)
    except (TimeoutError, OSError) as exc:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
        where = "--dask-local" if dask_local is not None else f"--scheduler {name.removeprefix('Dask cluster at ')}"
        why = " ".join(str(exc).split()) or exc.__class__.__name__
        raise OptionError(f"{where}: no Dask worker joined within {WORKER_WAIT_S:g} s ({why})") from None

    def parallelism():
        try:
            return max(1, sum(client.nthreads().values()))
        except Exception:  # noqa: BLE001 - a transient scheduler hiccup keeps the old window
            return 1

    def close():
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()

    return _Backend(lambda: client.get_executor(pure=False), parallelism, name, close)


def _drive(backend: _Backend, tasks, on_result, on_start=None):
    """Run ``tasks`` (plain dicts for :func:`run_point`) on the backend's executor and call
    ``on_result(task, result)`` in the parent as each finishes (any order).

    At most ``2 × parallelism`` tasks are in flight, so the parent holds a bounded number of
    pending results. An exception from the execution machinery itself (a worker that died, a
    lost Dask worker) becomes a ``failed`` row; when a local process pool breaks, the points
    that were in flight are retried one at a time in a new pool, and a point that breaks the
    pool on its own is ``failed`` ("worker process died"). ``on_start()`` is called once the first
    tasks are submitted (the workers exist), e.g. to start a progress display's thread.

    ``tasks`` may be any iterable, and is consumed lazily: a task is taken only when there is
    room in flight for it (a generator of a million points is never materialised).
    """
    end = object()
    it = iter(tasks)
    nxt = next(it, end)
    suspects: list[dict] = []
    executor = backend.make()
    try:
        inflight: dict = {}
        while nxt is not end or inflight or suspects:
            isolate = bool(suspects)
            limit = 1 if isolate else max(1, 2 * backend.parallelism())
            while len(inflight) < limit and (suspects or (nxt is not end and not isolate)):
                if suspects:
                    task = suspects.pop()
                else:
                    task, nxt = nxt, next(it, end)
                inflight[executor.submit(run_point, task)] = task
            if on_start is not None:
                on_start()
                on_start = None
            if not inflight:
                break
            done, _ = cf.wait(list(inflight), return_when=cf.FIRST_COMPLETED)
            broken = []
            for fut in done:
                task = inflight.pop(fut)
                try:
                    result = fut.result()
                except cf.process.BrokenProcessPool as exc:
                    broken.append((task, exc))
                    continue
                except Exception as exc:  # noqa: BLE001 - machinery failure of one point
                    result = _machinery_failure(task, exc)
                on_result(task, result)
            if broken and backend.restartable:
                # the pool is dead: every future in flight fails the same way
                for fut, task in list(inflight.items()):
                    broken.append((task, None))
                    inflight.pop(fut)
                executor.shutdown(wait=False, cancel_futures=True)
                executor = backend.make()
                for task, exc in broken:
                    if len(broken) == 1 and isolate:
                        on_result(task, _machinery_failure(task, exc, "worker process died while running this point"))
                    else:
                        suspects.append(task)
            else:
                for task, exc in broken:
                    on_result(task, _machinery_failure(task, exc))
    except BaseException:
        executor.shutdown(wait=False, cancel_futures=True)
        raise
    executor.shutdown(wait=True)


def _machinery_failure(task, exc, text=None) -> dict:
    msg = text or f"{exc.__class__.__name__}: {exc}"
    return {"row": {"point": task["index"], **task["values"], "status": "failed", "error": msg}, "meta": {}}


# ============================================================================================
# journal and table
# ============================================================================================
def _dumps(obj) -> str:
    return dumps(obj, compact=True)


def _row_digest(row: dict) -> str:
    """Checksum of a journal row (as written: :func:`_dumps`), to tell a row edited after it was
    written."""
    return hashlib.sha256(_dumps(row).encode()).hexdigest()[:16]


_JSON_TYPES = {list: "an array", str: "a string", int: "a number", float: "a number", bool: "true or false",
               type(None): "null", dict: "an object"}


def _record_problem(rec) -> str | None:
    """Why a parsed journal line is not a point record, or None."""
    if not isinstance(rec, dict):
        return f"not a point record (it is {_JSON_TYPES.get(type(rec), 'not an object')})"
    if rec.get("type") != "point":
        return f"not a point record (type {rec.get('type')!r})"
    row = rec.get("row")
    if not isinstance(row, dict):
        return "a point record without a row"
    i = row.get("point")
    if not isinstance(i, int) or isinstance(i, bool) or i < 0:
        return "a point record whose row has no point number"
    if not isinstance(rec.get("key"), str):
        return f"the record of point {i} has no key"
    return None


class Journal:
    """The append-only ``journal.jsonl`` of a sweep (see the module docstring).

    Reading is separate from writing: :meth:`load` reads and checks an existing journal (for
    ``--resume``) and changes nothing; :meth:`create` writes a new journal's header (atomically)
    and :meth:`append` appends a point line (the first append to a loaded journal drops a torn
    last line). Only the byte offset of each point's accepted line is kept in memory
    (:attr:`offsets`); :meth:`records` reads the records back from the file, in point order.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.offsets: dict[int, int] = {}  #: point -> byte offset of its accepted line
        self.skipped: set[int] = set()  #: the done points whose accepted line is a skipped one
        self._fd: int | None = None
        self._end: int | None = None  #: length of the whole lines of a loaded journal (a torn tail after it)

    @property
    def done(self):
        """The points that have an accepted line."""
        return self.offsets.keys()

    def load(self, header: dict, check=None, warn=None) -> None:
        """Read an existing journal for ``--resume``: its header must be this plan's
        (``header["plan_hash"]``), else :class:`OptionError` says what differs or what is wrong
        with line 1. A point line is accepted if it is well formed, ``check(record)`` (the plan's
        test: its point, values and key) returns None and its checksum matches its row; else the
        point is computed again and ``warn(message)`` says why, naming the line. A line that is
        not a point record (``[1,2,3]``, broken JSON) is skipped with a warning; a torn last line
        (a killed sweep) is ignored silently. Reads the file; changes nothing."""
        warn = warn or (lambda msg: None)
        where = f"--resume: {self.path}"
        try:
            fh = open(self.path, "rb")  # noqa: SIM115 - closed by the with below
        except OSError as exc:
            raise OptionError(f"{where}: cannot read the journal: {exc.strerror or exc}") from None
        with fh:
            first = fh.readline()
            if not first.strip():
                what = "is empty" if not first else "has an empty line 1"
                raise OptionError(f"{where} {what}: no header at line 1, so it cannot say which sweep it "
                                  "belongs to; rerun with --force instead of --resume to start the sweep over")
            if not first.endswith(b"\n"):
                raise OptionError(f"{where}: line 1 (the header) is incomplete; rerun with --force instead of "
                                  "--resume to start the sweep over")
            try:
                head = json.loads(first)
            except (ValueError, UnicodeDecodeError):
                raise OptionError(f"{where}: line 1 is not a journal header (not valid JSON): the journal is "
                                  "damaged; rerun with --force instead of --resume to start the sweep over") from None
            if not isinstance(head, dict) or head.get("type") != "header":
                what = (f"its type is {head.get('type')!r}" if isinstance(head, dict)
                        else f"it is {_JSON_TYPES.get(type(head), 'not an object')}")
                raise OptionError(f"{where}: line 1 is not a journal header ({what}): the journal is damaged; "
                                  "rerun with --force instead of --resume to start the sweep over")
            if head.get("plan_hash") != header["plan_hash"]:
                why = []
                if head.get("case_sha256") != header.get("case_sha256"):
                    why.append("the case file changed")
                if head.get("keys") != header.get("keys") or head.get("n_points") != header.get("n_points"):
                    why.append("the swept keys or the number of points differ")
                elif head.get("case_sha256") == header.get("case_sha256"):
                    why.append("the swept values differ")
                if head.get("shakecli_version") != header.get("shakecli_version"):
                    why.append("another shakecli version wrote it")
                elif head.get("format") != header.get("format"):
                    why.append(f"it is journal format {head.get('format')!r}, not {header.get('format')!r}")
                raise OptionError(f"{where} belongs to a different sweep ({'; '.join(why) or 'another plan'}); "
                                  "rerun without --resume (with --force to replace it) or choose another --out")
            pos = len(first)
            problems: dict[int, tuple[int, str]] = {}
            for lineno, line in enumerate(fh, start=2):
                offset, pos = pos, pos + len(line)
                if not line.endswith(b"\n"):  # a torn last line from a killed sweep: dropped
                    self._end = offset
                    break
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                except (ValueError, UnicodeDecodeError):
                    warn(f"{self.path} line {lineno}: not valid JSON; line skipped")
                    continue
                bad = _record_problem(rec)
                if bad:
                    warn(f"{self.path} line {lineno}: {bad}; line skipped")
                    continue
                i = rec["row"]["point"]
                why = check(rec) if check is not None else None
                if why is None and rec.get("sha") != _row_digest(rec["row"]):
                    why = ("its row was changed after it was written (the checksum does not match)" if rec.get("sha")
                           else "its row has no checksum")
                if why is None and rec["row"].get("status") not in STATUSES:
                    why = f"unknown status {rec['row'].get('status')!r}"
                if why is not None:
                    problems[i] = (lineno, why)
                    continue
                self.offsets[i] = offset
                (self.skipped.add if rec["row"]["status"] == "skipped" else self.skipped.discard)(i)
        for i, (lineno, why) in sorted(problems.items()):
            if i not in self.offsets:  # a point with no good line left: it runs again
                warn(f"{self.path} line {lineno}: point {i}: {why}; the point is computed again")

    def create(self, header: dict) -> None:
        """Write a new journal: the header line (replacing any file of that name, atomically)."""
        tmp = self.path.with_name(f".{self.path.name}.partial-{os.getpid()}")
        try:
            with open(tmp, "w") as fh:
                fh.write(_dumps({"type": "header", **header}) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            raise
        self.offsets.clear()
        self.skipped.clear()
        self._end = None

    def _open(self) -> None:
        if self._end is not None:  # drop the torn last line of a killed sweep before appending
            with open(self.path, "r+b") as fh:
                fh.truncate(self._end)
            self._end = None
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)

    def append(self, record: dict) -> dict:
        """Append one point line (``key``, ``row``, ``meta``; its checksum is added): one
        ``write`` and ``fsync``, so a kill leaves whole lines or a torn last one. Returns the
        record as it reads back (a JSON round trip)."""
        if self._fd is None:
            self._open()
        row = record["row"]
        data = (_dumps({"type": "point", "key": record["key"], "sha": _row_digest(row), "row": row,
                        "meta": record.get("meta", {})}) + "\n").encode()
        offset = os.lseek(self._fd, 0, os.SEEK_END)
        os.write(self._fd, data)
        os.fsync(self._fd)
        self.offsets[row["point"]] = offset
        (self.skipped.add if row.get("status") == "skipped" else self.skipped.discard)(row["point"])
        return json.loads(data)

    def records(self):
        """The accepted record of every done point, in point order (read from the file)."""
        with open(self.path, "rb") as fh:
            for i in sorted(self.offsets):
                fh.seek(self.offsets[i])
                yield json.loads(fh.readline())

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


_HEAD = ("point",)
_STATUS_COLS = ("status", "error", "passed", "criteria_failed", "n_warnings", "envelope_violations", "seed")
_TAIL = ("warnings",)


def table(rows, keys: list[str], kinds: dict[str, str] | None = None, chunk: int = 5000) -> pd.DataFrame:
    """The sweep table from (JSON round-tripped) rows: sorted by point; columns ``point``, the
    swept keys, the status columns, the metrics (``linear.*``, then results.json order) and
    ``warnings``. Metric columns are float64, ``passed`` nullable boolean, texts ``string``.
    ``kinds`` gives each swept key's column type (``float``, ``int``, ``bool``, ``string``).

    ``rows`` is a list (sorted here) or any iterable in point order (e.g. read from the journal
    as it goes): it is converted ``chunk`` rows at a time, so a long sweep's rows are never all
    held as Python dicts at once."""
    kinds = kinds or {}
    if isinstance(rows, list):
        rows = sorted(rows, key=lambda r: r["point"])
    fixed = list(_HEAD) + list(keys) + list(_STATUS_COLS)
    metric_cols: list[str] = []
    seen = set(fixed) | set(_TAIL)
    parts = []
    it = iter(rows)
    while batch := list(itertools.islice(it, chunk)):
        for r in batch:
            for k in r:
                if k not in seen:
                    seen.add(k)
                    metric_cols.append(k)
        cols = fixed + metric_cols + list(_TAIL)
        part = pd.DataFrame({c: [r.get(c) for r in batch] for c in cols}, columns=cols)
        for c in metric_cols:
            part[c] = pd.to_numeric(part[c], errors="coerce").astype("float64")
        parts.append(part)
        del batch
    cols = fixed + metric_cols + list(_TAIL)
    if not parts:
        df = pd.DataFrame(columns=cols)
    elif len(parts) == 1:
        df = parts[0]
    else:
        df = pd.concat(parts, ignore_index=True, sort=False)[cols]
    del parts
    df["point"] = df["point"].astype("int64")
    for c in metric_cols:
        df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
    for c in ("n_warnings", "envelope_violations", "seed"):
        df[c] = pd.to_numeric(df[c], errors="coerce").astype("Int64")
    df["passed"] = df["passed"].astype("boolean")
    for c in ("status", "error", "criteria_failed", "warnings"):
        df[c] = df[c].astype("string")
    for k in keys:
        kind = kinds.get(k, "float")
        if kind == "float":
            df[k] = pd.to_numeric(df[k], errors="coerce").astype("float64")
        elif kind == "int":
            df[k] = pd.to_numeric(df[k], errors="coerce").astype("Int64")
        elif kind == "bool":
            df[k] = df[k].astype("boolean")
        else:
            df[k] = df[k].astype("string")
    df = df.sort_values("point", kind="stable") if not df["point"].is_monotonic_increasing else df
    return df.reset_index(drop=True).copy()  # one block per dtype (the casts above fragment it)


def _kind(t: Target) -> str:
    if t.dim == "int":
        return "int"
    if t.dim == "bool":
        return "bool"
    return "float" if t.numeric else "string"


def _save_npz(path: Path, arrays: dict) -> None:
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def write_tables(df: pd.DataFrame, out: Path) -> None:
    """``results.parquet`` and ``results.csv`` in ``out``, each atomically."""
    _atomic_write(out / "results.parquet", lambda p: df.to_parquet(p, index=False))
    _atomic_write(out / "results.csv", lambda p: df.to_csv(p, index=False))


# ============================================================================================
# the output folder
# ============================================================================================
def _read_marker(folder: Path) -> dict | None:
    """The :data:`MARKER` of ``folder`` (a dict with ``tool`` shakecli), or None."""
    try:
        doc = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("tool") == "shakecli" else None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):
        return False
    except OSError:
        return True
    return True


def _os_reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or exc.__class__.__name__


class OutDir:
    """A sweep's output folder ``OUT`` and the rules for writing into it (module docstring,
    "Files"). The constructor only looks (and takes the folder's lock if it exists): a refusal
    is :class:`OutputError` (exit 2) with nothing written or deleted. :meth:`prepare` creates the
    folder, its marker and lock, removes a killed sweep's ``.partial-*`` files and (``force``
    without ``resume``) the files of the sweep it replaces; :meth:`undo` removes what
    :meth:`prepare` created; :meth:`close` releases the lock."""

    def __init__(self, path, resume: bool = False, force: bool = False):
        self.path = Path(path)
        self.resume, self.force = resume, force
        self.state = ""  #: new | file (a file --force replaces) | empty | sweep | adopt (--force)
        self.created: list[Path] = []  #: folders :meth:`prepare` created, outermost first
        self.wrote_marker = False
        self._lock_fd: int | None = None
        self._check()

    def _check(self) -> None:
        p, where = self.path, f"--out {self.path}"
        if p.is_symlink() and not p.exists():
            raise OutputError(f"{where}: is a broken symbolic link; choose another --out")
        if p.exists() and not p.is_dir():
            if not self.force:
                raise OutputError(f"{where}: is a file, not a folder; choose another --out (or give --force to "
                                  "replace the file by the sweep's folder)")
            self.state = "file"
            return
        if not p.exists():
            q = p.parent
            while not q.exists() and q != q.parent:
                q = q.parent
            if not q.is_dir():
                raise OutputError(f"{where}: cannot create the folder: {q} is a file, not a folder")
            if not os.access(q, os.W_OK | os.X_OK):
                raise OutputError(f"{where}: cannot create the folder: {q} is not writable")
            self.state = "new"
            return
        if not os.access(p, os.W_OK | os.X_OK):
            raise OutputError(f"{where}: the folder is not writable")
        marker = _read_marker(p)
        if marker is not None:
            kind = str(marker.get("kind") or "?")
            if kind != "sweep":
                if not self.force:
                    raise OutputError(f"{where}: holds the output of `shakecli {kind}`, not a sweep; choose another "
                                      "--out (or give --force to write the sweep into it)")
                self.state = "adopt"
            else:
                if not (self.resume or self.force):
                    of = f" of {marker['case']}" if isinstance(marker.get("case"), str) else ""
                    raise OutputError(f"{where}: holds an earlier sweep{of}; give --resume to complete it or --force "
                                      "to replace it (or choose another --out)")
                self.state = "sweep"
        else:
            try:
                entries = os.listdir(p)
            except OSError as exc:
                raise OutputError(f"{where}: cannot list the folder: {_os_reason(exc)}") from None
            if not entries:
                self.state = "empty"
            elif not self.force:
                hint = " (with --resume to continue its journal.jsonl)" if JOURNAL in entries else ""
                raise OutputError(f"{where}: is a folder shakecli sweep did not create (no {MARKER} marker); choose "
                                  f"another --out, or give --force to write into it{hint}")
            else:
                self.state = "adopt"
        self._lock()

    def _lock(self) -> None:
        import fcntl

        fd = os.open(self.path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise OutputError(f"--out {self.path}: another shakecli sweep is running in this folder; wait for it "
                              "to finish or choose another --out") from None
        self._lock_fd = fd

    def prepare(self, case: str, replace: bool = False) -> None:
        """Make the folder ready for a sweep of ``case`` (see the class docstring); ``replace``:
        remove the files of the sweep it holds (``force`` and nothing to resume)."""
        p, where = self.path, f"--out {self.path}"
        try:
            if self.state == "file":
                p.unlink()
            if self.state in ("new", "file"):
                missing = []
                q = p
                while not q.exists():
                    missing.append(q)
                    q = q.parent
                for d in reversed(missing):
                    d.mkdir()
                    self.created.append(d)
                self._lock()
            if self.state != "sweep" or _read_marker(p) is None:
                doc = {"tool": "shakecli", "kind": "sweep", "version": __version__, "case": str(case),
                       "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
                _atomic_write(p / MARKER, lambda t: t.write_text(json.dumps(doc) + "\n", encoding="utf-8"))
                self.wrote_marker = True
            self.remove_partials()
            if replace:
                self.remove_old()
        except OSError as exc:
            self.undo()
            raise OutputError(f"{where}: cannot prepare the output folder: {_os_reason(exc)}") from None

    def remove_partials(self) -> list[Path]:
        """Remove the ``.NAME.partial-PID`` files a killed sweep left (its own file names only,
        and only when that process is gone)."""
        removed = []
        for d in (self.path, self.path / "traces"):
            try:
                names = os.listdir(d)
            except OSError:
                continue
            for name in names:
                m = _PARTIAL.match(name)
                if not m:
                    continue
                own = m["name"] in OUT_FILES or m["name"] == MARKER if d == self.path else \
                    re.fullmatch(r"point-\d+\.npz", m["name"]) is not None
                pid = int(m["pid"])
                if own and (pid == os.getpid() or not _pid_alive(pid)):
                    with contextlib.suppress(FileNotFoundError):
                        (d / name).unlink()
                        removed.append(d / name)
        return removed

    def remove_old(self) -> None:
        """Remove the files of the sweep ``--force`` replaces (:data:`OUT_FILES`,
        ``traces/point-*.npz``), nothing else."""
        for name in OUT_FILES:
            with contextlib.suppress(FileNotFoundError):
                (self.path / name).unlink()
        traces = self.path / "traces"
        if traces.is_dir() and not traces.is_symlink():
            for f in traces.glob("point-*.npz"):
                with contextlib.suppress(FileNotFoundError):
                    f.unlink()
            with contextlib.suppress(OSError):
                traces.rmdir()

    def undo(self) -> None:
        """Remove what :meth:`prepare` (and a sweep that then ran no point) created: the journal
        of a new folder, the marker it wrote, the folders it made."""
        if self.created or self.state == "empty":
            for name in (JOURNAL, MARKER):
                with contextlib.suppress(OSError):
                    (self.path / name).unlink()
            with contextlib.suppress(OSError):
                (self.path / "traces").rmdir()
        elif self.wrote_marker:
            with contextlib.suppress(OSError):
                (self.path / MARKER).unlink()
        for d in reversed(self.created):
            with contextlib.suppress(OSError):
                d.rmdir()
        self.created = []

    def close(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None


# ============================================================================================
# the sweep
# ============================================================================================
@dataclass
class SweepInfo:
    """What :func:`run_sweep` did (``df.attrs["sweep"]``)."""

    n_points: int = 0
    computed: int = 0  #: points run by this call
    reused: int = 0  #: points that ran, taken from the journal (resume)
    skipped: int = 0
    backend: str = ""
    wall_s: float = 0.0
    worker_s: float = 0.0  #: sum of the points' run times in the workers
    exit_code: int = 0
    counts: dict = field(default_factory=dict)  #: points per status (ok, failed, unstable, skipped)
    verdicts: dict = field(default_factory=dict)  #: points per verdict (:data:`VERDICTS`)
    criteria: dict = field(default_factory=dict)  #: points that failed each criterion
    keys: list = field(default_factory=list)
    shape: list = field(default_factory=list)  #: values per key (grid), or [n] (zip)
    out: str | None = None
    warnings: list = field(default_factory=list)  #: what the sweep warned about (journal lines not reused)


def _default_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.0f} minutes"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.0f} hours"
    return f"{seconds / 86400:,.0f} days"


def _too_big(plan: Plan, where: str, workers: int | None) -> str:
    n = plan.n_points
    dims = f" ({' x '.join(f'{c:,}' for c in plan.shape)})" if len(plan.shape) > 1 else ""
    if workers:
        t, on = n * SECONDS_PER_POINT / workers, f"on {workers} worker{'s' if workers != 1 else ''}"
    else:
        t, on = n * SECONDS_PER_POINT, "on one worker (the cluster's size is not known before it runs)"
    return (f"{where}: the plan has {n:,} points{dims}, more than {MAX_POINTS:,}: at about {SECONDS_PER_POINT:g} s "
            f"per point (the paper case on one core) {on} that is about {_duration(t)}; give --yes to run it, "
            "or sweep fewer points")


def _plan_check(plan: Plan):
    """The journal's test of a point record against the plan (:meth:`Journal.load`): the point
    is in the plan, its row's swept values are the plan's, and its key is the point's."""

    def fmt(v):
        return f"{v:.6g}" if isinstance(v, float) else repr(v)

    def check(rec) -> str | None:
        row = rec["row"]
        i = row["point"]
        if i >= plan.n_points:
            return f"not in the plan (it has {plan.n_points} points)"
        combo, values, _ = plan.values_at(i)
        for k, v in values.items():
            if k not in row:
                return f"its row has no {k}"
            if _dumps(row[k]) != _dumps(v):
                return f"{k} is {fmt(row[k])} in the journal but {fmt(v)} in the plan"
        if rec["key"] != Point(i, values, combo).key:
            return "its key is not the plan's point's"
        return None

    return check


def run_sweep(case_path, varies=None, *, jobs: int | None = None, scheduler=None, dask_local: int | None = None,
              out=None, resume: bool = False, force: bool = False, yes: bool = False, zip: bool = False,
              progress=None, keep_traces: bool = False, report: bool = True, warn=None) -> pd.DataFrame:
    """Run a sweep of a case (see the module docstring) and return its table.

    Parameters
    ----------
    case_path : the case file (TOML)
    varies : ``["KEY=START:STOP:N", "KEY=a,b,c", ...]`` or :class:`Vary` objects; None or empty
        uses the case's ``[sweep]`` table
    jobs : local worker processes (default: the usable cores)
    scheduler : a Dask scheduler address (``tcp://host:8786``), ``Client`` or ``LocalCluster``
    dask_local : run on a local Dask cluster of this many worker processes
    out : folder for the journal, ``results.parquet``, ``results.csv``, ``sweep.html``
        (None: nothing is written and ``resume`` is not possible). It must not exist, be empty,
        or hold a sweep (with ``resume`` or ``force``); see the module docstring, "Files"
    resume : reuse the rows of ``out``'s journal and run only the missing points
    force : write into ``out`` even if it holds an earlier sweep (replaced, unless ``resume``),
        another shakecli output or a folder shakecli did not create (or is a file)
    yes : run a plan of more than :data:`MAX_POINTS` points
    zip : pair the k-th values of every key instead of the full grid
    progress : called as ``progress(done, total, row)`` in the parent (``row`` None for the
        initial call, made once the workers exist)
    keep_traces : keep each point's time series and frequency responses in
        ``out/traces/point-NNNNN.npz``
    report : write ``sweep.html``
    warn : called as ``warn(message)`` for each warning (a journal line not reused, and why);
        they are also in ``SweepInfo.warnings``

    Returns
    -------
    pandas.DataFrame, one row per point sorted by ``point``; ``df.attrs["sweep"]`` is a
    :class:`SweepInfo` as a dict (``exit_code``, ``computed``, ``reused``, ``verdicts``, ...).

    Raises
    ------
    CaseError, OptionError, OutputError : bad input (nothing was run, nothing written or
        deleted); also when every point is skipped.
    """
    t_start = time.perf_counter()
    if sum(x is not None for x in (scheduler, dask_local)) > 1:
        raise OptionError("--scheduler and --dask-local: give one of them")
    if jobs is not None and (scheduler is not None or dask_local is not None):
        raise OptionError("--jobs: applies to the local process pool; a Dask cluster's workers set the parallelism")
    if jobs is not None and jobs < 1:
        raise OptionError(f"--jobs: must be at least 1, got {jobs}")
    if dask_local is not None and dask_local < 1:
        raise OptionError(f"--dask-local: must be at least 1, got {dask_local}")
    if resume and out is None:
        raise OptionError("--resume: needs --out (the folder that holds the journal)")
    if force and out is None:
        raise OptionError("--force: needs --out (the folder to write into)")
    if isinstance(scheduler, (str, os.PathLike)):
        scheduler = check_scheduler_address(scheduler)
    plan = plan_sweep(case_path, varies, zip=zip)
    keys = plan.keys
    n = plan.n_points
    where = "--vary" if varies else f"{plan.case_path}: sweep.vary"
    if n > MAX_POINTS and not yes:
        workers = jobs or dask_local or (None if scheduler is not None else _default_jobs())
        raise OptionError(_too_big(plan, where, workers))
    header = {"format": JOURNAL_FORMAT, "shakecli_version": __version__, "case": plan.case_path,
              "case_sha256": plan.sha256, "varies": [v.describe() for v in plan.varies], "zip": plan.zip,
              "keys": keys, "n_points": n, "plan_hash": plan.plan_hash}
    info = SweepInfo(n_points=n, keys=keys, shape=plan.shape, out=None if out is None else str(out))

    def note(msg: str) -> None:
        info.warnings.append(msg)
        if warn is not None:
            warn(msg)

    outdir = OutDir(out, resume=resume, force=force) if out is not None else None  # looks; refuses
    journal = Journal(outdir.path / JOURNAL) if outdir is not None else None
    mem_rows: dict[int, dict] = {}
    prepared = False
    ran = [0]  #: points run and journaled by this call
    try:
        resuming = bool(resume and journal is not None and journal.path.exists())
        if resume and not resuming and not force and outdir.state == "sweep":
            left = [f for f in OUT_FILES if f != JOURNAL and (outdir.path / f).exists()]
            if left:
                raise OutputError(f"--resume: {outdir.path} has no {JOURNAL} to resume, only the results of an "
                                  f"earlier sweep ({', '.join(left)}); give --force to replace that sweep")
        if resuming:
            journal.load(header, check=_plan_check(plan), warn=note)  # reads; refuses another sweep's
        done = journal.done if journal is not None else mem_rows.keys()
        n_done = len(done)
        info.reused = n_done - (len(journal.skipped) if journal is not None else 0)

        # the points still to do, generated and validated lazily, up to the first one that runs
        def pending():
            for index, combo, values, skip in plan.iter_values():
                if index not in done:
                    yield Point(index, values, combo, skip if skip is not None else plan.validate(values))

        gen = pending()
        head: list[Point] = []
        for p in gen:
            head.append(p)
            if p.skip is None:
                break
        has_work = bool(head) and head[-1].skip is None
        if not has_work and info.reused == 0:
            reasons = sorted({p.skip for p in head})
            raise OptionError(f"{where}: every one of the {n} points fails validation, e.g. {reasons[0]}")

        backend = None
        if has_work:  # the backend first: an unreachable scheduler leaves nothing behind
            if scheduler is not None or dask_local is not None:
                backend = _dask_backend(scheduler, dask_local)
            else:
                import shakecli.run  # noqa: F401  (imported once here, inherited by fork-started workers)

                backend = _process_backend(jobs or _default_jobs())
            info.backend = backend.name
        try:
            if outdir is not None:
                outdir.prepare(plan.case_path, replace=force and not resuming)
                prepared = True
                if not resuming:
                    journal.create(header)
            count = [n_done]
            started = [False]

            def record(point: Point, result: dict):
                rec = {"key": point.key, "row": result["row"], "meta": result.get("meta", {})}
                if journal is not None:
                    journal.append(rec)
                else:
                    mem_rows[point.index] = json.loads(_dumps({"type": "point", **rec}))
                if result["row"].get("status") != "skipped":
                    ran[0] += 1
                count[0] += 1
                if progress and started[0]:
                    progress(count[0], n, result["row"])

            def on_start():
                started[0] = True
                if progress:
                    progress(count[0], n, None)

            def tasks():
                for p in itertools.chain(head, gen):
                    if p.skip is not None:  # skipped points are rows too
                        record(p, {"row": {"point": p.index, **p.values, "status": "skipped", "error": p.skip}})
                        continue
                    yield {"index": p.index, "values": p.values,
                           "overrides": [(v.target.doc_path, p.values[v.target.path]) for v in plan.varies],
                           "doc": plan.doc, "fname": plan.case_path, "sha256": plan.sha256, "base_dir": plan.base_dir,
                           "keep_traces": bool(keep_traces and out is not None), "parent_pid": os.getpid()}

            def on_result(task, result):
                point = Point(task["index"], task["values"], ())
                arrays = result.pop("arrays", None)
                if arrays is not None:
                    tdir = outdir.path / "traces"
                    tdir.mkdir(exist_ok=True)
                    _atomic_write(tdir / f"point-{point.index:05d}.npz", lambda pth: _save_npz(pth, arrays))
                record(point, result)
                info.computed += 1

            if backend is None:
                for _ in tasks():  # only skipped points are left
                    raise AssertionError("a point to run without a backend")  # pragma: no cover
                on_start()
            else:
                _drive(backend, tasks(), on_result, on_start=on_start)
                info.backend = backend.name
        finally:
            if backend is not None:
                backend.close()
        if journal is not None:
            journal.close()
        worker_s = [0.0]

        def rows():
            recs = journal.records() if journal is not None else (mem_rows[i] for i in sorted(mem_rows))
            for rec in recs:
                worker_s[0] += float((rec.get("meta") or {}).get("elapsed_s") or 0.0)
                yield rec["row"]

        df = table(rows(), keys, {v.target.path: _kind(v.target) for v in plan.varies})
        info.worker_s = worker_s[0]
        info.counts = {s: int((df["status"] == s).sum()) for s in STATUSES}
        info.verdicts = verdict_counts(df)
        info.criteria = criteria_counts(df)
        info.skipped = info.counts["skipped"]
        info.exit_code = exit_code(df)
        info.wall_s = time.perf_counter() - t_start
        df.attrs["sweep"] = dataclasses.asdict(info)
        if outdir is not None:
            write_tables(df, outdir.path)
            if report:
                from shakecli.report.sweep import render_sweep_report

                render_sweep_report(df, outdir.path, keys=keys, info=dataclasses.asdict(info),
                                    case_name=plan.base.name, varies=[v.describe() for v in plan.varies], zip=plan.zip)
    except BaseException:
        if journal is not None:
            journal.close()
        if prepared and ran[0] == 0 and not resuming:
            outdir.undo()  # nothing of value was written: leave no folder or journal behind
        raise
    finally:
        if outdir is not None:
            outdir.close()
    return df
