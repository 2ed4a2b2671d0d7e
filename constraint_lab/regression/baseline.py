"""Baseline files: the deterministic metrics of a report, kept as data for ``check``.

A baseline is JSON with sorted keys and floats written by ``repr`` (they read back bit for bit),
so regenerating it on an unchanged tree gives the same bytes and a review diff shows only
numbers that moved::

    {
      "schema": "constraint_lab.baseline", "schema_version": 2,
      "metadata": {"constraint_lab": "0.1.0", "numpy": ..., "sympy": ..., "python": ...,
                   "platform": ..., "report_schema_version": ...},
      "plugins": {"folder": "plugins", "loaded": [{"name": "spring", "kind": "directory",
                                                    "source": "plugins/spring.py",
                                                    "constraints": ["spring"]}, ...]},
      "settings": {"samples": 64, "seed": 0, "dims": null},
      "tolerances": {"median_error": {"factor": 10.0, "floor": 1e-14}, ...},
      "constraints": {
        "distance": {
          "dims": {"2": {"status": "ok", "symbolic": true, "reference": "symbolic",
                         "gradient": {"central": {"median_error": 3.1e-11, ...}, ...},
                         "convergence": {"central": {"iterations": 3, ...}, ...},
                         "findings": {"kinks": [], "conditioning_growth": null, ...},
                         "snapshot": {"poses": [...], "params": {...}, "values": [...], ...}}},
          "tolerances": {"max_error": {"factor": 100}}          # optional override
        }
      }
    }

Metric names are the report's own (see :mod:`.tolerances` for which are kept and why);
``findings`` are the report's diagnostics as data, ``snapshot`` the function's values at a
few fixed poses (:mod:`.snapshot`).  ``settings`` are the sampling settings ``check`` re-runs
with; ``metadata`` says where the numbers came from and ``plugins`` what was loaded when the
baseline was written (the plugins folder, each plugin's source); neither is ever compared.

Version 1 baselines (no findings, snapshots or plugin record) still load, with a note that
they guard less until re-baselined (:data:`Baseline.notes`).
"""

from __future__ import annotations

import copy
import errno
import json
import math
import os
import platform
import re
import stat
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _dist_version
from pathlib import Path
from typing import Any

from ..errors import ConstraintLabError
from ..harness.run import MAX_SAMPLES, MAX_SEED
from ..harness.schema import Entry
from ..io import dumps_json, exclusive, write_text
from ..names import check_name, shown
from ..validation import is_integer
from . import tolerances as tol

SCHEMA = "constraint_lab.baseline"
SCHEMA_VERSION = 2
"""2 adds each entry's ``findings`` and ``snapshot`` and the top-level ``plugins`` record."""
READ_VERSIONS = (1, 2)
"""The versions this constraint_lab reads (1: without the keys version 2 adds)."""


class BaselineError(ConstraintLabError):
    """A baseline file is missing, unreadable or not a valid baseline; the message names it."""

    def __init__(self, message: str, *, path: str | os.PathLike | None = None):
        super().__init__(message)
        self.path = None if path is None else str(path)


@dataclass
class Baseline:
    """A baseline in memory.

    ``constraints`` maps name → ``{"dims": {"2": entry, ...}, "tolerances": {...}}`` where an
    entry holds ``status``, ``symbolic``, ``reference`` and the ``gradient``/``convergence``
    metrics.  Build one with :func:`from_report`, load with :func:`read`.
    """

    settings: dict[str, Any]
    metadata: dict[str, Any] = field(default_factory=dict)
    tolerances: dict[str, dict[str, Any]] = field(default_factory=tol.default_table)
    constraints: dict[str, dict[str, Any]] = field(default_factory=dict)
    path: str | None = None
    plugins: dict[str, Any] | None = None
    """What was loaded when it was written: ``{"folder": path or None, "loaded": [...]}``."""
    version: int = SCHEMA_VERSION
    """The file's schema version (an older one is upgraded when written again)."""

    def entry(self, name: str, dim: int) -> dict[str, Any] | None:
        """The entry of ``name`` in dimension ``dim``, or None."""
        return self.constraints.get(name, {}).get("dims", {}).get(str(dim))

    def entries(self) -> Iterator[tuple[str, int, dict[str, Any]]]:
        """``(name, dim, entry)`` for every entry, sorted."""
        for name in sorted(self.constraints):
            dims = self.constraints[name].get("dims", {})
            for d in sorted(dims, key=int):
                yield name, int(d), dims[d]

    def tolerance(self, name: str, path: str) -> tol.Tolerance:
        """The tolerance of metric ``path`` for constraint ``name`` (its override wins)."""
        own = self.constraints.get(name, {}).get("tolerances", {})
        return tol.resolve(path, [self.tolerances, own])

    def finding_tolerance(self, name: str, finding: str) -> tol.Tolerance:
        """The tolerance of diagnostic ``finding`` for constraint ``name`` (its override wins)."""
        own = self.constraints.get(name, {}).get("tolerances", {})
        return tol.resolve_finding(finding, [self.tolerances, own])

    @property
    def notes(self) -> list[str]:
        """What a reader of ``check`` should know about this file: an older version that
        guards less, entries written before the findings and snapshots existed."""
        where = self.path or "the baseline"
        if self.version < SCHEMA_VERSION:
            return [
                f"{where} is a version {self.version} baseline: it has no diagnostic findings, value "
                "snapshots or plugin record, so it guards accuracy only until it is re-baselined "
                f"('constraint-lab baseline {self.path or 'PATH'}')"
            ]
        old = [f"{n} (dim {d})" for n, d, e in self.entries() if e.get("status") == "ok" and "findings" not in e]
        if old:
            return [
                f"{where} has entries without diagnostic findings or a value snapshot ({', '.join(old[:5])}"
                f"{', ...' if len(old) > 5 else ''}): they guard accuracy only until re-baselined"
            ]
        return []

    def to_dict(self) -> dict[str, Any]:
        out = {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "metadata": self.metadata,
            "settings": self.settings,
            "tolerances": self.tolerances,
            "constraints": self.constraints,
        }
        if self.plugins is not None:
            out["plugins"] = self.plugins
        return out

    def dumps(self) -> str:
        """The file's text: sorted keys, round-trip floats, NaN/inf as null."""
        return dumps_json(self.to_dict())


# ----------------------------------------------------------------------------- from a report


def environment() -> dict[str, str]:
    """Versions and platform recorded in a baseline's metadata (informational only)."""

    def ver(dist: str) -> str:
        try:
            return _dist_version(dist)
        except PackageNotFoundError:
            return "unknown"

    return {
        "constraint_lab": ver("constraint-lab"),
        "numpy": ver("numpy"),
        "sympy": ver("sympy"),
        "mpmath": ver("mpmath"),
        "python": platform.python_version(),
        "platform": f"{platform.system()} {platform.machine()}".strip(),
    }


def entry_of(result: Entry) -> dict[str, Any]:
    """The baselined part of one report entry: state, deterministic metrics and the
    diagnostic findings (a coupled rate measured on rounding noise is no metric: left out)."""
    fields: Mapping[str, Any] = result  # read by section name below
    entry: dict[str, Any] = {
        "status": result.get("status", "ok"),
        "symbolic": bool((result.get("symbolic") or {}).get("available", False)),
        "reference": result.get("reference"),
    }
    if entry["status"] != "ok":
        entry["failure"] = result.get("failure")
    elif result.get("findings") is not None:
        entry["findings"] = _plain_tree(result["findings"])
    for section in tol.SECTIONS:
        methods = {}
        for method, metrics in sorted((fields.get(section) or {}).items()):
            if not isinstance(metrics, Mapping):
                continue
            kept = {
                name: None
                if name == "coupled_rate" and metrics.get("coupled_at_noise_floor")
                else _plain(metrics[name])
                for name in sorted(metrics)
                if tol.metric_of(f"{section}.{method}.{name}") is not None
            }
            if kept:
                methods[method] = kept
        if methods:
            entry[section] = methods
    return entry


def _plain(v: Any) -> Any:
    if hasattr(v, "item") and callable(v.item):  # numpy scalar
        v = v.item()
    return v


def _plain_tree(v: Any) -> Any:
    """Plain JSON data (dicts, lists, Python numbers) of a findings object."""
    if isinstance(v, Mapping):
        return {str(k): _plain_tree(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain_tree(x) for x in v]
    return _plain(v)


def plugins_record(registry, relative_to: str | os.PathLike | None = None) -> dict[str, Any]:
    """What ``registry`` loaded besides the built-in library (whose version is in the
    metadata), for the baseline's ``plugins``: the plugins folder and each plugin's name,
    kind, source (a path relative to ``relative_to``, default the current folder, when it
    lies inside) and constraints.  Informational: never compared."""
    base = Path(relative_to) if relative_to is not None else Path.cwd()

    def where(path: Any) -> str | None:
        if path is None:
            return None
        p = Path(str(path))
        try:
            return p.absolute().relative_to(base.absolute()).as_posix()
        except ValueError:
            return str(path)

    loaded = [
        {
            "name": info.name,
            "kind": info.kind,
            "source": info.source if info.kind == "entry point" else where(info.source),
            "constraints": sorted(info.constraints),
        }
        for info in sorted(registry.plugins, key=lambda i: (i.kind, i.name))
        if info.ok and info.kind != "builtin"
    ]
    return {"folder": where(registry.plugins_dir), "loaded": loaded}


def from_report(
    report: Mapping[str, Any],
    *,
    previous: Baseline | None = None,
    keep_unselected: bool = False,
    snapshots: Mapping[tuple[str, int], dict] | None = None,
    plugins: dict[str, Any] | None = None,
) -> Baseline:
    """A baseline holding ``report``'s metrics and findings.

    With ``previous`` its tolerance tables (the global one and each constraint's) carry over,
    so re-baselining never loses hand-tuned tolerances; with ``keep_unselected`` its entries
    for constraints the report does not cover are kept too (re-baselining a few constraints).
    ``snapshots`` maps ``(name, dim)`` to the entry's value snapshot (:func:`.snapshot.take`);
    ``plugins`` is the record of what was loaded (:func:`plugins_record`).
    """
    measured_with = report.get("settings") or {}
    settings = {k: measured_with.get(k) for k in ("samples", "seed", "dims")}
    metadata: dict[str, Any] = environment()
    metadata["report_schema_version"] = report.get("schema_version")
    constraints: dict[str, dict[str, Any]] = {}
    if previous is not None and keep_unselected:
        constraints = copy.deepcopy(previous.constraints)
    measured: dict[str, dict[str, Any]] = {}
    for result in report.get("constraints", []):
        entry = entry_of(result)
        snap = (snapshots or {}).get((result["name"], int(result["dim"])))
        if snap is not None and entry["status"] == "ok":
            entry["snapshot"] = snap
        measured.setdefault(result["name"], {})[str(int(result["dim"]))] = entry
    for name, dims in measured.items():
        constraints[name] = {"dims": dims}
    if plugins is None and previous is not None and keep_unselected:
        plugins = previous.plugins
    return _assembled(previous, settings, metadata, constraints, plugins)


def _assembled(
    previous: Baseline | None,
    settings: dict[str, Any],
    metadata: dict[str, Any],
    constraints: dict[str, dict[str, Any]],
    plugins: dict[str, Any] | None,
) -> Baseline:
    """A new baseline of ``constraints`` keeping ``previous``'s tolerance tables (the global
    one, gaining the findings' defaults an older table lacks, and each constraint's)."""
    if previous is not None:
        for name, spec in previous.constraints.items():
            if name in constraints and spec.get("tolerances"):
                constraints[name]["tolerances"] = spec["tolerances"]
    table = dict(previous.tolerances) if previous is not None else tol.default_table()
    for key, default in tol.default_table().items():
        table.setdefault(key, default)
    return Baseline(settings=settings, metadata=metadata, tolerances=table, constraints=constraints, plugins=plugins)


def updated(
    previous: Baseline | None,
    settings: dict[str, Any],
    entries: Mapping[tuple[str, int], dict[str, Any]],
    *,
    drop: Iterable[tuple[str, int]] = (),
    plugins: dict[str, Any] | None = None,
    report_schema_version: int | None = None,
) -> Baseline:
    """``previous`` with ``entries`` (``(name, dim) -> baseline entry``, as :func:`entry_of`
    makes them, snapshot included) written over its own, entry by entry, and the entries in
    ``drop`` removed (``--constraint-lab-update``: a full run drops the entries whose
    constraint is gone, a subset keeps every entry it did not measure).  Tolerances carry
    over as in :func:`from_report`."""
    constraints = copy.deepcopy(previous.constraints) if previous is not None else {}
    for name, dim in drop:
        dims = constraints.get(name, {}).get("dims", {})
        dims.pop(str(dim), None)
        if name in constraints and not dims:
            del constraints[name]
    for (name, dim), entry in sorted(entries.items()):
        constraints.setdefault(name, {"dims": {}})["dims"][str(int(dim))] = copy.deepcopy(entry)
    for spec in constraints.values():
        spec["dims"] = dict(sorted(spec["dims"].items(), key=lambda kv: int(kv[0])))
    metadata: dict[str, Any] = dict(environment())
    metadata["report_schema_version"] = report_schema_version
    return _assembled(previous, dict(settings), metadata, dict(sorted(constraints.items())), plugins)


def changes(previous: Baseline | None, new: Baseline) -> dict[str, list[tuple[str, int]]]:
    """``{"added", "changed", "dropped", "unchanged"}`` entries between two baselines (what an
    update says it did)."""
    old = {(n, d): e for n, d, e in previous.entries()} if previous is not None else {}
    now = {(n, d): e for n, d, e in new.entries()}
    return {
        "added": sorted(k for k in now if k not in old),
        "changed": sorted(k for k in now if k in old and now[k] != old[k]),
        "dropped": sorted(k for k in old if k not in now),
        "unchanged": sorted(k for k in now if k in old and now[k] == old[k]),
    }


# ----------------------------------------------------------------------------- files


def write(path: str | os.PathLike, baseline: Baseline) -> None:
    """Write ``baseline`` to ``path`` atomically (a reader sees the old file or the new one)."""
    write_text(path, baseline.dumps())


def update(
    path: str | os.PathLike,
    merge: Callable[[Baseline | None], Baseline],
    *,
    on_invalid: Callable[[BaselineError], None] | None = None,
) -> Baseline:
    """Read-merge-write ``path``: ``merge(current)`` -> the baseline written, where
    ``current`` is the file as it is now (None when there is none), read and written under
    :func:`constraint_lab.io.exclusive`.

    Every writer of a baseline that keeps entries it did not measure goes through here (the
    ``baseline`` command; the pytest plugin's updates): measure first, outside the lock, then
    merge into what the file holds *now*.  Two runs updating different constraints of one
    file at once (a CI matrix, two terminals) then both land; read-measure-write would keep
    only the last.  ``merge`` may raise to write nothing.  A file that is not a valid
    baseline raises its :class:`BaselineError` (``merge`` is not called), or with
    ``on_invalid`` is told to it and replaced (``merge(None)``)."""
    with exclusive(path):
        try:
            current = read(path) if Path(path).exists() else None
        except BaselineError as exc:
            if on_invalid is None:
                raise
            on_invalid(exc)
            current = None
        result = merge(current)
        write(path, result)
    return result


MAX_BYTES = 64 * 1024 * 1024
"""Largest baseline file read (64 MiB).  The standard library's baseline is ~150 kB (most of
it the value snapshots), one for a thousand constraints ~15 MB; a baseline is untrusted input
(a pull request can change it, or make it a link to ``/dev/zero``), so it is read only up to
this size."""

MAX_INT_DIGITS = 20
"""Longest integer literal accepted (2**63 has 19 digits); Python refuses to convert more
than 4300 digits at all, and no baselined count needs more than a few."""

TOP_KEYS = ("schema", "schema_version", "metadata", "plugins", "settings", "tolerances", "constraints")
SETTINGS_KEYS = ("samples", "seed", "dims")
SPEC_KEYS = ("dims", "tolerances")
DIM_KEY = re.compile(r"[1-9][0-9]{0,2}\Z")
"""A dimension key: a canonical ASCII decimal integer (a constraint only has dims 2 and 3;
another dimension is reported as an unused entry)."""
ENTRY_KEYS = ("status", "symbolic", "reference", "failure", *tol.SECTIONS, "findings", "snapshot")
MAX_FINDING_ITEMS = 64
"""Most elements of a set finding, or probe kinds of a count (untrusted input: bounded)."""
MAX_PLUGINS = 10000
"""Most plugins a baseline's plugin record may list."""


def read(path: str | os.PathLike) -> Baseline:
    """Load and validate a baseline; :class:`BaselineError` (one sentence naming the file)
    when it is missing, unreadable, not a regular file, larger than :data:`MAX_BYTES`, not
    JSON or not a valid baseline."""
    p = Path(path)
    try:
        text = _read_bounded(p)
    except FileNotFoundError:
        raise BaselineError(
            f"baseline {p} does not exist (write one with 'constraint-lab baseline {p}')", path=p
        ) from None
    except IsADirectoryError:
        raise BaselineError(f"baseline {p} is a directory, not a baseline file", path=p) from None
    except UnicodeDecodeError:
        raise BaselineError(f"baseline {p} is not a text file (not UTF-8)", path=p) from None
    except OSError as exc:
        raise BaselineError(f"cannot read baseline {p}: {exc.strerror or exc}", path=p) from None
    return loads(text, where=str(p))


def _read_bounded(p: Path) -> str:
    """The file's text, read only if it is a regular file (a FIFO would block, a device
    never end) and at most :data:`MAX_BYTES` long."""
    st = os.stat(p)  # follows links: the file that would be read
    if stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(errno.EISDIR, "is a directory", str(p))
    if not stat.S_ISREG(st.st_mode):
        raise BaselineError(f"baseline {p} is not a regular file (a device, FIFO or socket)", path=p)
    # O_NONBLOCK: if the file was swapped for a FIFO since the stat, opening does not hang
    fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
            raise BaselineError(f"baseline {p} is not a regular file (a device, FIFO or socket)", path=p)
        data = f.read(MAX_BYTES + 1)
    if len(data) > MAX_BYTES:
        raise BaselineError(
            f"baseline {p} is larger than {MAX_BYTES // (1024 * 1024)} MiB, too large to be a baseline", path=p
        )
    return data.decode("utf-8")


class _Refused(ValueError):
    """Raised by the JSON hooks: the text is JSON-like but not what a baseline may hold."""


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:  # json keeps the last silently: a second "constraints" would hide the first
            raise _Refused(f"the key {shown(key)} appears twice in one object")
        out[key] = value
    return out


def _constant(name: str) -> Any:
    raise _Refused(f"{name} is not valid JSON (the baseline writer stores missing values as null)")


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise _Refused(f"an integer of {len(text.lstrip('-'))} digits is too large for a baseline")
    return int(text)


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _Refused(f"the number {shown(text, 30)} is outside floating-point range")
    return value


def loads(text: str, where: str = "<baseline>") -> Baseline:
    """Parse and validate baseline text (``where`` names it in errors)."""
    try:
        data = json.loads(text, object_pairs_hook=_pairs, parse_constant=_constant, parse_int=_int, parse_float=_float)
    except _Refused as exc:
        raise BaselineError(f"baseline {where} is not a valid constraint_lab baseline: {exc}", path=where) from None
    except json.JSONDecodeError as exc:
        raise BaselineError(
            f"baseline {where} is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}", path=where
        ) from None
    except RecursionError:
        raise BaselineError(f"baseline {where} is nested too deeply to be a baseline", path=where) from None
    try:
        _check_text(data)
        baseline = _validate(data)
    except ValueError as exc:
        raise BaselineError(f"baseline {where} is not a valid constraint_lab baseline: {exc}", path=where) from None
    baseline.path = where
    return baseline


def _check_text(data: Any) -> None:
    """Every string (keys too) is text: a lone surrogate (``"\\ud800"`` is valid JSON) cannot
    be written to a terminal, a table or a file later.  Iterative: no recursion limit."""
    stack = [data]
    while stack:
        item = stack.pop()
        if isinstance(item, dict):
            stack.extend(item.keys())
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
        elif isinstance(item, str):
            try:
                item.encode("utf-8")
            except UnicodeEncodeError:
                raise ValueError(f"the string {shown(item)} holds a lone surrogate, not text") from None


def _unknown(obj: dict, known: tuple[str, ...] | list[str], where: str) -> None:
    """Unknown keys are an error naming the key (a misspelled metric is otherwise silently
    not compared), like misspelled tolerance keys."""
    extra = [k for k in obj if k not in known]
    if extra:
        raise ValueError(f"{where} has unknown key {shown(extra[0])} (known: {', '.join(known)})")


def _validate(data: Any) -> Baseline:
    if not isinstance(data, dict):
        raise ValueError(f"the top level is {_kind(data)}, not an object")
    if data.get("schema") != SCHEMA:
        raise ValueError(f"'schema' is {shown(data.get('schema'))}, expected {SCHEMA!r}")
    version = data.get("schema_version")
    if not is_integer(version) or version not in READ_VERSIONS:  # true == 1 and 1.0 == 1 in Python
        raise ValueError(
            f"schema_version {shown(version)} is not supported (this constraint_lab "
            f"reads versions {' and '.join(map(str, READ_VERSIONS))}, an integer)"
        )
    _unknown(data, TOP_KEYS if version >= 2 else tuple(k for k in TOP_KEYS if k != "plugins"), "the top level")
    plugins = data.get("plugins")
    if plugins is not None:
        _validate_plugins(plugins)
    settings = data.get("settings")
    if not isinstance(settings, dict):
        raise ValueError("'settings' is missing or not an object")
    _unknown(settings, SETTINGS_KEYS, "'settings'")
    samples, seed, dims = settings.get("samples"), settings.get("seed"), settings.get("dims")
    if not is_integer(samples) or not 1 <= samples <= MAX_SAMPLES:  # the bounds of --samples
        raise ValueError(
            f"settings.samples must be a positive integer up to {MAX_SAMPLES} (as --samples), got {shown(samples)}"
        )
    if not is_integer(seed) or not 0 <= seed <= MAX_SEED:
        raise ValueError(
            f"settings.seed must be a non-negative integer up to {MAX_SEED} (as --seed), got {shown(seed)}"
        )
    if dims is not None and (
        not isinstance(dims, list)
        or not dims
        or not all(is_integer(d) and d in (2, 3) for d in dims)
        or len(set(dims)) != len(dims)
    ):
        raise ValueError(f"settings.dims must be null or a list of dimensions 2 and 3, got {shown(dims)}")
    metadata = data.get("metadata", {})
    if not isinstance(metadata, dict):
        raise ValueError("'metadata' is not an object")
    for key, value in metadata.items():  # informational, never compared: flat scalars only
        if isinstance(value, (dict, list)):
            raise ValueError(f"metadata.{shown(key)} must be a string, number or null, got {_kind(value)}")
    table = tol.validate_table(data.get("tolerances", tol.default_table()), "tolerances")
    constraints = data.get("constraints")
    if not isinstance(constraints, dict):
        raise ValueError("'constraints' is missing or not an object")
    for name, spec in constraints.items():
        why = check_name(name)
        if why is not None:
            raise ValueError(f"constraint name {why}")
        where = f"constraint '{name}'"
        if not isinstance(spec, dict) or not isinstance(spec.get("dims"), dict):
            raise ValueError(f"{where} must be an object with a 'dims' object")
        _unknown(spec, SPEC_KEYS, where)
        if "tolerances" in spec:
            tol.validate_table(spec["tolerances"], f"{where} tolerances")
        for d, entry in spec["dims"].items():
            if not DIM_KEY.match(d):  # not "02", "²" or "٢", which int() or isdigit() accept
                raise ValueError(
                    f'{where}: dimension key {shown(d)} is not a positive integer written in ASCII digits ("2", "3")'
                )
            _validate_entry(entry, f"{where} dim {d}", version, int(d))
    return Baseline(
        settings={"samples": samples, "seed": seed, "dims": dims},
        metadata=metadata,
        tolerances=table,
        constraints=constraints,
        plugins=plugins,
        version=int(version),
    )


def _validate_plugins(plugins: Any) -> None:
    """The ``plugins`` record: ``{"folder": str or null, "loaded": [{name, kind, source,
    constraints}, ...]}``, plain strings, bounded."""
    if not isinstance(plugins, dict):
        raise ValueError("'plugins' is not an object")
    _unknown(plugins, ("folder", "loaded"), "'plugins'")
    if plugins.get("folder") is not None and not isinstance(plugins["folder"], str):
        raise ValueError(f"plugins.folder must be a string or null, got {_kind(plugins['folder'])}")
    loaded = plugins.get("loaded", [])
    if not isinstance(loaded, list) or len(loaded) > MAX_PLUGINS:
        raise ValueError(f"plugins.loaded must be a list of at most {MAX_PLUGINS} plugins")
    for i, item in enumerate(loaded):
        where = f"plugins.loaded[{i}]"
        if not isinstance(item, dict):
            raise ValueError(f"{where} is {_kind(item)}, not an object")
        _unknown(item, ("name", "kind", "source", "constraints"), where)
        for key in ("name", "kind"):
            if not isinstance(item.get(key), str):
                raise ValueError(f"{where}.{key} must be a string, got {_kind(item.get(key))}")
        if item.get("source") is not None and not isinstance(item["source"], str):
            raise ValueError(f"{where}.source must be a string or null, got {_kind(item['source'])}")
        names = item.get("constraints", [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ValueError(f"{where}.constraints must be a list of names")


def _validate_findings(found: Any, where: str) -> None:
    """An entry's ``findings`` (``tolerances.FINDINGS``): known keys only, a set finding a
    list of strings (the reference: a string or null), a count a number or an object of
    numbers per probe kind, the growth a number or null; bounded."""
    if not isinstance(found, dict):
        raise ValueError(f"{where}: 'findings' is {_kind(found)}, not an object")
    _unknown(found, [f.name for f in tol.FINDINGS], f"{where}: 'findings'")
    for name, value in found.items():
        spec = tol.FINDING_BY_NAME[name]
        at = f"{where}: findings.{name}"
        if spec.kind == tol.SET:
            items = value if isinstance(value, list) else [] if value is None else [value]
            if not all(isinstance(x, str) for x in items) or len(items) > MAX_FINDING_ITEMS:
                raise ValueError(f"{at} must be a list of at most {MAX_FINDING_ITEMS} strings (or one string)")
            continue
        counts = value.values() if spec.kind == tol.COUNT and isinstance(value, dict) else [value]
        if isinstance(value, dict) and (len(value) > MAX_FINDING_ITEMS or not all(isinstance(k, str) for k in value)):
            raise ValueError(f"{at} must map at most {MAX_FINDING_ITEMS} probe kinds to counts")
        for v in counts:
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0):
                raise ValueError(f"{at} must be a non-negative number or null, got {shown(v)}")


def _validate_entry(entry: Any, where: str, version: int = SCHEMA_VERSION, dim: int = 3) -> None:
    if not isinstance(entry, dict):
        raise ValueError(f"{where} is {_kind(entry)}, not an object")
    _unknown(entry, ENTRY_KEYS if version >= 2 else ENTRY_KEYS[:-2], where)
    if "findings" in entry:
        _validate_findings(entry["findings"], where)
    if "snapshot" in entry:
        from .snapshot import validate

        validate(entry["snapshot"], dim, where)
    compared = {}
    for section in tol.SECTIONS:
        methods = entry.get(section, {})
        if not isinstance(methods, dict):
            raise ValueError(f"{where}: '{section}' is not an object")
        known_methods = tol.section_methods(section)
        _unknown(methods, known_methods, f"{where}: '{section}'")
        compared[section] = 0
        for method, metrics in methods.items():
            if not isinstance(metrics, dict):
                raise ValueError(f"{where}: {section}.{method} is not an object")
            if not metrics:
                raise ValueError(f"{where}: {section}.{method} is empty, so it compares no metric")
            _unknown(metrics, tol.section_metrics(section), f"{where}: {section}.{method}")
            for name, value in metrics.items():
                if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                    raise ValueError(f"{where}: {section}.{method}.{name} must be a number or null, got {_kind(value)}")
                compared[section] += value is not None
    status = entry.get("status")
    if status not in ("ok", "failed"):
        raise ValueError(f'{where}: status must be "ok" or "failed", got {shown(status)}')
    if not isinstance(entry.get("symbolic", False), bool):
        raise ValueError(f"{where}: symbolic must be true or false")
    for key in ("reference", "failure"):
        if entry.get(key) is not None and not isinstance(entry[key], str):
            raise ValueError(f"{where}: {key} must be a string or null, got {_kind(entry[key])}")
    if status == "ok":  # an ok entry that compares nothing would pass whatever happens
        empty = [s for s in tol.SECTIONS if not compared[s]]
        if empty:
            raise ValueError(
                f'{where} has status "ok" but no {" or ".join(empty)} metric to '
                "compare (a corrupt or hand-emptied entry; re-baseline it)"
            )


def _kind(v: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}.get(
        type(v), "a number"
    )
