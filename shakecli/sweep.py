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
(``sensors.seed=1:5:5``) need integer values.

Absolute values are checked against the key's dimension and plausible range when the sweep is
parsed: a bad unit or an implausible value is bad input (exit code 2), as in a case file. A
point whose combination fails validation (e.g. ``load_pressure >= supply_pressure``) is
``skipped`` with the validator's reason; the other points run.

The full grid (every combination, the first key varying slowest) is the default; ``zip``
pairs the k-th values of every key (all keys must have the same number of values).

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
(``ProcessPoolExecutor``, forkserver start method with :mod:`shakecli.sweep` preloaded) by
default, or ``distributed.Client.get_executor(pure=False)`` for a Dask cluster (``scheduler``:
an address such as ``tcp://10.0.0.5:8786``, a ``Client`` or a ``LocalCluster``) or a local Dask
cluster of ``dask_local`` worker processes. Workers receive plain data — the case's TOML
document (its values already converted to SI numbers) and the point's overrides — never pint
quantities or the resolved :class:`~shakecli.case.Case` (its generated dataclasses do not pickle).
The seeds are part of that document (``sensors.seed``, ``vibration.environment[i].seed``), so
seeded noise belongs to the point, not to the worker or the order of execution. Workers return
one row of plain floats and strings; the bulky parts of ``CaseResults`` (``traces``, ``bode``,
``sensitivity``) are dropped in the worker unless ``keep_traces`` asks for them (they are then
written to ``OUT/traces/point-NNNNN.npz`` by the parent and not kept in memory). Each worker
process runs OpenBLAS with one thread (:func:`single_thread_blas`): the analyses' many small
LAPACK calls run faster that way, and the workers do not compete for the cores.

Files (``OUT``)
---------------
``journal.jsonl`` — append-only: a header line (the plan), then one line per finished point,
each written with one ``write`` and ``fsync``-ed, so a killed sweep loses no finished point; a
torn last line is ignored. ``resume=True`` reuses every journal row whose point (index and
values) matches the plan and runs only the missing points. ``results.parquet`` and
``results.csv`` (sorted by point index) and ``sweep.html`` are written at the end, each
atomically (temporary file + rename). The final table is always built from the rows as they
are journaled (a JSON round trip), so a resumed sweep gives the same table as an uninterrupted
one.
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
from pathlib import Path

import numpy as np
import pandas as pd

from shakecli import __version__
from shakecli.case import Case, resolve
from shakecli.errors import CaseError, OptionError, UnitError
from shakecli.schema import ENV_KEYS, SINE_KEYS, Key, key_index
from shakecli.units import si_unit, to_si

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
JOURNAL_FORMAT = 1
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
    ``key`` the schema :class:`~shakecli.schema.Key` (dimension, plausible range).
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
            elif self.log:
                if not (a > 0 and b > 0) and not (a < 0 and b < 0):
                    raise _PointSkip(f"{self.target.path}: log spacing needs start and stop of one sign "
                                     f"(got {a:.6g} and {b:.6g})")
                v = a * (b / a) ** (k / (self.n - 1))
            else:
                v = a + (b - a) * (k / (self.n - 1))
        if self.target.dim == "int":
            if isinstance(v, float):
                if not v.is_integer():
                    raise _PointSkip(f"{self.target.path}: {v:.6g} is not an integer")
                v = int(v)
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
            for k in range(n):  # absolute ranges are checked now: bad input, not skipped points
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

    from shakecli.case import flat_items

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


@dataclass(frozen=True)
class Plan:
    case_path: str
    sha256: str
    doc: dict  #: the case document with values in SI, without [sweep] (what workers receive)
    base: Case
    varies: tuple
    zip: bool
    points: tuple
    base_dir: str

    @property
    def keys(self) -> list[str]:
        return [v.target.path for v in self.varies]

    @property
    def plan_hash(self) -> str:
        # the points' exact values, not the spelling of the specs ("14MPa" or "14 MPa", aliases)
        body = {"version": __version__, "case_sha256": self.sha256, "keys": self.keys,
                "points": [p.key for p in self.points]}
        return hashlib.sha256(_dumps(body).encode()).hexdigest()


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


def grid_points(varies, base: Case, zip: bool = False) -> list[tuple[tuple, dict, str | None]]:
    """Every point of the sweep as ``(grid index, values, skip reason)``.

    Full grid (first key slowest) or, with ``zip``, the k-th value of every key. Relative values
    are evaluated per point against the point's own values (swept keys) or the base case.
    """
    varies = list(varies)
    if not varies:
        return [((), {}, None)]
    counts = [v.n_values for v in varies]
    if zip:
        if len(set(counts)) != 1:
            desc = ", ".join(f"{v.target.path} {c}" for v, c in zip_(varies, counts))
            raise OptionError(f"--zip: every swept key needs the same number of values ({desc})")
        combos = [(k,) * len(varies) for k in range(counts[0])]
    else:
        combos = list(itertools.product(*[range(c) for c in counts]))
    order = _order(varies)
    refs = {r for v in varies for r in v.refs}
    swept = {v.target.path for v in varies}
    all_targets = {}
    for v in varies:
        for e in ((v.start, v.stop) if v.kind == "range" else v.items):
            if e is not None and e.ref is not None:
                all_targets[e.ref.path] = e.ref
    out = []
    for combo in combos:
        env = {p: base_value(base, all_targets[p]) for p in refs - swept}
        skip = None
        vals = {}
        for i in order:
            try:
                vals[varies[i].target.path] = env[varies[i].target.path] = varies[i].value(combo[i], env)
            except _PointSkip as exc:
                skip = str(exc)
                vals[varies[i].target.path] = None
                env[varies[i].target.path] = float("nan")
        out.append((combo, {v.target.path: vals[v.target.path] for v in varies}, skip))
    return out


zip_ = zip  # the builtin, under a name the ``zip`` parameters do not shadow


def _si_document(doc: dict, case: Case) -> dict:
    """A copy of ``doc`` whose values are the resolved SI values (same keys present), so each
    point's validation skips the unit parsing. Resolving it gives the same Case."""
    out = copy.deepcopy(doc)
    out.pop("sweep", None)
    idx = key_index()
    for path, k in idx.items():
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
    """Read the case, parse the swept keys and build every point (validated; invalid points get
    a skip reason). ``varies``: ``--vary`` strings or :class:`Vary` objects; empty or None takes
    the case's ``[sweep]`` table. Raises :class:`CaseError` / :class:`OptionError` (exit 2)."""
    case_path = Path(case_path)
    fname = str(case_path)
    try:
        data = case_path.read_bytes()
    except FileNotFoundError:
        raise CaseError([(fname, "-", "file not found")]) from None
    except OSError as exc:
        raise CaseError([(fname, "-", f"cannot read: {exc.strerror}")]) from None
    from shakecli.case import load_case

    base = load_case(case_path)  # the base case must be valid; it gives every value not swept
    doc = tomllib.loads(data.decode("utf-8"))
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
    si_doc = _si_document(doc, base)
    base_dir = str(case_path.parent)
    points = []
    for i, (combo, values, skip) in enumerate(grid_points(parsed, base, zipped)):
        if skip is None:
            overrides = [(v.target.doc_path, values[v.target.path]) for v in parsed]
            try:
                resolve(apply_overrides(si_doc, overrides), fname, sha, base_dir=Path(base_dir))
            except CaseError as exc:
                skip = _problems_text(exc)
        points.append(Point(i, values, combo, skip))
    return Plan(fname, sha, si_doc, base, tuple(parsed), zipped, tuple(points), base_dir)


# ============================================================================================
# the worker side
# ============================================================================================
def linear_quantities(case: Case) -> dict[str, float | None]:
    """Hydraulic quantities of the linearised plant at each direction's operating point.

    Per direction (``extend``, ``retract``), read off the complex-step Jacobian ``A`` of
    :class:`shakecli.model.plant.Plant` — the model and the linearisation the analyses use — at
    its operating point (``Plant.operating_point``), through the chamber equations of MODEL.md
    §3, ``(V_1/β_e) p_1' = q_1 − A_1 y' − C_ip (p_1 − p_2) − C_ep p_1`` (and chamber 2):

    - ``kq1 = (V_1/β_e) ∂p_1'/∂x_v = ∂q_1/∂x_v`` and ``kq2 = −(V_2/β_e) ∂p_2'/∂x_v = ∂q_2/∂x_v``:
      flow gains of the two metering edges [m²/s]. MODEL.md §2.4/§3: ``K_q = C_d W sqrt(2 Δp/ρ)``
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
    ctx.set_forkserver_preload(["shakecli.sweep", "shakecli.run"])
    return ctx


def _process_backend(jobs: int) -> _Backend:
    def make():
        ctx = _pool_context()
        backend.name = f"local process pool ({jobs} worker{'s' if jobs != 1 else ''}, {ctx.get_start_method()})"
        return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx)

    backend = _Backend(make, lambda: jobs, f"local process pool ({jobs} worker{'s' if jobs != 1 else ''})",
                       restartable=True)
    return backend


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
            client = Client(addr, timeout="15s")
        except (OSError, TimeoutError) as exc:
            raise OptionError(f"--scheduler {addr}: cannot connect to the Dask scheduler ({exc})") from None
        name = f"Dask cluster at {addr}"
    try:
        client.wait_for_workers(1, timeout=60)
    except (TimeoutError, OSError) as exc:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
        raise OptionError(f"--scheduler: no Dask worker joined within 60 s ({exc})") from None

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
    """
    queue = list(tasks)
    queue.reverse()
    suspects: list[dict] = []
    executor = backend.make()
    try:
        inflight: dict = {}
        while queue or inflight or suspects:
            isolate = bool(suspects)
            limit = 1 if isolate else max(1, 2 * backend.parallelism())
            while len(inflight) < limit and (suspects or (queue and not isolate)):
                task = suspects.pop() if suspects else queue.pop()
                inflight[executor.submit(run_point, task)] = task
            if on_start is not None:
                on_start()
                on_start = None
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
def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _dumps(obj) -> str:
    return json.dumps(_clean(obj), allow_nan=False, separators=(",", ":"))


class Journal:
    """The append-only ``journal.jsonl`` of a sweep (see the module docstring)."""

    def __init__(self, path: Path, header: dict, resume: bool):
        self.path = Path(path)
        self.rows: dict[int, dict] = {}
        self.replaced: Path | None = None
        if resume and self.path.exists():
            self._load(header)
        else:
            if self.path.exists():
                self.replaced = self.path.with_name(self.path.name + ".prev")
                os.replace(self.path, self.replaced)
            tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
            with open(tmp, "w") as fh:
                fh.write(_dumps({"type": "header", **header}) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)

    def _load(self, header: dict):
        raw = self.path.read_bytes()
        end = raw.rfind(b"\n") + 1
        if end < len(raw):  # a torn last line from a killed sweep: drop it
            with open(self.path, "r+b") as fh:
                fh.truncate(end)
        lines = raw[:end].decode("utf-8", errors="replace").splitlines()
        try:
            head = json.loads(lines[0]) if lines else {}
        except json.JSONDecodeError:
            head = {}
        if head.get("type") != "header" or head.get("plan_hash") != header["plan_hash"]:
            why = []
            if head.get("case_sha256") != header["case_sha256"]:
                why.append("the case file changed")
            if head.get("keys") != header.get("keys") or head.get("n_points") != header.get("n_points"):
                why.append("the swept keys or the number of points differ")
            elif head.get("case_sha256") == header["case_sha256"]:
                why.append("the swept values differ")
            if head.get("shakecli_version") != header["shakecli_version"]:
                why.append("another shakecli version wrote it")
            raise OptionError(f"--resume: {self.path} belongs to a different sweep ({'; '.join(why) or 'another plan'}); "
                              "rerun without --resume or choose another --out")
        for line in lines[1:]:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if rec.get("type") == "point":
                self.rows[rec["row"]["point"]] = rec

    def append(self, record: dict):
        data = (_dumps({"type": "point", **record}) + "\n").encode()
        os.write(self._fd, data)  # one write per line: a kill leaves whole lines or a torn last one
        os.fsync(self._fd)
        self.rows[record["row"]["point"]] = json.loads(data)

    def close(self):
        os.close(self._fd)


_HEAD = ("point",)
_STATUS_COLS = ("status", "error", "passed", "criteria_failed", "n_warnings", "envelope_violations", "seed")
_TAIL = ("warnings",)


def table(rows: list[dict], keys: list[str], kinds: dict[str, str] | None = None) -> pd.DataFrame:
    """The sweep table from (JSON round-tripped) rows: sorted by point; columns ``point``, the
    swept keys, the status columns, the metrics (``linear.*``, then results.json order) and
    ``warnings``. Metric columns are float64, ``passed`` nullable boolean, texts ``string``.
    ``kinds`` gives each swept key's column type (``float``, ``int``, ``bool``, ``string``)."""
    kinds = kinds or {}
    rows = sorted(rows, key=lambda r: r["point"])
    metric_cols: list[str] = []
    seen = set(_HEAD) | set(keys) | set(_STATUS_COLS) | set(_TAIL)
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                metric_cols.append(k)
    cols = list(_HEAD) + list(keys) + list(_STATUS_COLS) + metric_cols + list(_TAIL)
    df = pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)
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
    return df.reset_index(drop=True).copy()  # one block per dtype (the casts above fragment it)


def _kind(t: Target) -> str:
    if t.dim == "int":
        return "int"
    if t.dim == "bool":
        return "bool"
    return "float" if t.numeric else "string"


def exit_code(df: pd.DataFrame) -> int:
    """INTERFACE.md exit code of a finished sweep: 3 if a point failed or went unstable, else 1
    if a point that ran failed a criterion, else 0. Skipped points do not count."""
    st = df["status"].astype(str)
    if st.isin(["failed", "unstable"]).any():
        return 3
    ok = df[st == "ok"]
    if len(ok) and not ok["passed"].fillna(False).astype(bool).all():
        return 1
    return 0


def _save_npz(path: Path, arrays: dict) -> None:
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def _atomic_write(path: Path, write):
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_tables(df: pd.DataFrame, out: Path) -> None:
    """``results.parquet`` and ``results.csv`` in ``out``, each atomically."""
    _atomic_write(out / "results.parquet", lambda p: df.to_parquet(p, index=False))
    _atomic_write(out / "results.csv", lambda p: df.to_csv(p, index=False))


def read_table(path) -> pd.DataFrame:
    """Read a sweep's ``results.parquet``."""
    return pd.read_parquet(path)


# ============================================================================================
# the sweep
# ============================================================================================
@dataclass
class SweepInfo:
    """What :func:`run_sweep` did (``df.attrs["sweep"]``)."""

    n_points: int = 0
    computed: int = 0  #: points run by this call
    reused: int = 0  #: points taken from the journal (resume)
    skipped: int = 0
    backend: str = ""
    wall_s: float = 0.0
    worker_s: float = 0.0  #: sum of the points' run times in the workers
    exit_code: int = 0
    counts: dict = field(default_factory=dict)
    keys: list = field(default_factory=list)
    shape: list = field(default_factory=list)  #: values per key (grid), or [n] (zip)
    out: str | None = None


def _default_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def run_sweep(case_path, varies=None, *, jobs: int | None = None, scheduler=None, dask_local: int | None = None,
              out=None, resume: bool = False, zip: bool = False, progress=None, keep_traces: bool = False,
              report: bool = True) -> pd.DataFrame:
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
        (None: nothing is written and ``resume`` is not possible)
    resume : reuse the rows of ``out``'s journal and run only the missing points
    zip : pair the k-th values of every key instead of the full grid
    progress : called as ``progress(done, total, row)`` in the parent (``row`` None for the
        initial call)
    keep_traces : keep each point's time series and frequency responses in
        ``out/traces/point-NNNNN.npz``
    report : write ``sweep.html``

    Returns
    -------
    pandas.DataFrame, one row per point sorted by ``point``; ``df.attrs["sweep"]`` is a
    :class:`SweepInfo` as a dict (``exit_code``, ``computed``, ``reused``, ...).

    Raises
    ------
    CaseError, OptionError : bad input (nothing was run); also when every point is skipped.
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
    plan = plan_sweep(case_path, varies, zip=zip)
    keys = plan.keys
    runnable = [p for p in plan.points if p.skip is None]
    if not runnable:
        reasons = sorted({p.skip for p in plan.points})
        raise OptionError(f"--vary: every one of the {len(plan.points)} points fails validation, e.g. {reasons[0]}")
    header = {"format": JOURNAL_FORMAT, "shakecli_version": __version__, "case": plan.case_path,
              "case_sha256": plan.sha256, "varies": [v.describe() for v in plan.varies], "zip": plan.zip,
              "keys": keys, "n_points": len(plan.points), "plan_hash": plan.plan_hash}
    shape = [plan.varies[0].n_values] if plan.zip else [v.n_values for v in plan.varies]
    info = SweepInfo(n_points=len(plan.points), keys=keys, shape=shape, out=None if out is None else str(out))
    journal = None
    mem_rows: dict[int, dict] = {}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if not resume:
            for name in ("results.parquet", "results.csv", "sweep.html"):
                with contextlib.suppress(FileNotFoundError):
                    (out / name).unlink()
        journal = Journal(out / JOURNAL, header, resume)
    try:
        have = journal.rows if journal is not None else mem_rows
        by_index = {p.index: p for p in plan.points}
        # journal rows that do not match the plan's point are stale: run the point again
        for i in [i for i, rec in have.items() if i not in by_index or rec.get("key") != by_index[i].key]:
            have.pop(i)
        info.reused = sum(1 for i in have if by_index[i].skip is None)

        def record(point: Point, result: dict):
            rec = {"key": point.key, "row": result["row"], "meta": result.get("meta", {})}
            if journal is not None:
                journal.append(rec)
            else:
                mem_rows[point.index] = json.loads(_dumps({"type": "point", **rec}))

        for p in plan.points:  # skipped points are rows too
            if p.skip is not None and p.index not in have:
                record(p, {"row": {"point": p.index, **p.values, "status": "skipped", "error": p.skip}})
        info.skipped = sum(1 for p in plan.points if p.skip is not None)
        todo = [p for p in runnable if p.index not in have]
        total = len(plan.points)
        done_count = [total - len(todo)]

        def started():
            if progress:
                progress(done_count[0], total, None)

        if not todo:
            started()
        else:
            if scheduler is not None or dask_local is not None:
                backend = _dask_backend(scheduler, dask_local)
            else:
                import shakecli.run  # noqa: F401  (imported once here, inherited by fork-started workers)

                backend = _process_backend(jobs or _default_jobs())
            info.backend = backend.name
            tasks = [{"index": p.index, "values": p.values,
                      "overrides": [(v.target.doc_path, p.values[v.target.path]) for v in plan.varies],
                      "doc": plan.doc, "fname": plan.case_path, "sha256": plan.sha256, "base_dir": plan.base_dir,
                      "keep_traces": bool(keep_traces and out is not None), "parent_pid": os.getpid()} for p in todo]

            def on_result(task, result):
                point = by_index[task["index"]]
                arrays = result.pop("arrays", None)
                if arrays is not None:
                    tdir = out / "traces"
                    tdir.mkdir(exist_ok=True)
                    _atomic_write(tdir / f"point-{point.index:05d}.npz", lambda pth: _save_npz(pth, arrays))
                record(point, result)
                info.computed += 1
                done_count[0] += 1
                if progress:
                    progress(done_count[0], total, result["row"])

            try:
                _drive(backend, tasks, on_result, on_start=started)
            finally:
                backend.close()
            info.backend = backend.name
        rows = [rec["row"] for rec in have.values()]
        info.worker_s = float(sum((rec.get("meta") or {}).get("elapsed_s") or 0.0 for rec in have.values()))
    finally:
        if journal is not None:
            journal.close()
    df = table(rows, keys, {v.target.path: _kind(v.target) for v in plan.varies})
    info.counts = {s: int((df["status"] == s).sum()) for s in STATUSES}
    info.exit_code = exit_code(df)
    info.wall_s = time.perf_counter() - t_start
    df.attrs["sweep"] = dataclasses.asdict(info)
    if out is not None:
        write_tables(df, out)
        if report:
            from shakecli.sweep_report import render_sweep_report

            render_sweep_report(df, out, keys=keys, info=dataclasses.asdict(info), case_name=plan.base.name,
                                varies=[v.describe() for v in plan.varies], zip=plan.zip)
    return df
