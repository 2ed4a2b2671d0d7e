"""Baseline files: the deterministic metrics of a report, kept as data for ``check``.

A baseline is JSON with sorted keys and floats written by ``repr`` (they read back bit for bit),
so regenerating it on an unchanged tree gives the same bytes and a review diff shows only
numbers that moved::

    {
      "schema": "constraint_lab.baseline", "schema_version": 1,
      "metadata": {"constraint_lab": "0.1.0", "numpy": ..., "sympy": ..., "python": ...,
                   "platform": ..., "report_schema_version": ...},
      "settings": {"samples": 64, "seed": 0, "dims": null},
      "tolerances": {"median_error": {"factor": 10.0, "floor": 1e-14}, ...},
      "constraints": {
        "distance": {
          "dims": {"2": {"status": "ok", "symbolic": true, "reference": "symbolic",
                         "gradient": {"central": {"median_error": 3.1e-11, ...}, ...},
                         "convergence": {"central": {"iterations": 3, ...}, ...}}},
          "tolerances": {"max_error": {"factor": 100}}          # optional override
        }
      }
    }

Metric names are the report's own (see :mod:`.tolerances` for which are kept and why).
``settings`` are the sampling settings ``check`` re-runs with; ``metadata`` says where the
numbers came from and is never compared.
"""

from __future__ import annotations

import copy
import json
import os
import platform
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version as _dist_version
from pathlib import Path
from typing import Any, Iterator, Mapping

from ..errors import ConstraintLabError
from ..harness.schema import Entry
from ..io import dumps_json, write_text
from ..validation import is_integer
from . import tolerances as tol

SCHEMA = "constraint_lab.baseline"
SCHEMA_VERSION = 1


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

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "metadata": self.metadata,
            "settings": self.settings,
            "tolerances": self.tolerances,
            "constraints": self.constraints,
        }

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
    """The baselined part of one report entry: state plus deterministic metrics only."""
    entry: dict[str, Any] = {
        "status": result.get("status", "ok"),
        "symbolic": bool((result.get("symbolic") or {}).get("available", False)),
        "reference": result.get("reference"),
    }
    if entry["status"] != "ok":
        entry["failure"] = result.get("failure")
    for section in tol.SECTIONS:
        methods = {}
        for method, metrics in sorted((result.get(section) or {}).items()):
            if not isinstance(metrics, Mapping):
                continue
            kept = {name: _plain(metrics[name]) for name in sorted(metrics)
                    if tol.metric_of(f"{section}.{method}.{name}") is not None}
            if kept:
                methods[method] = kept
        if methods:
            entry[section] = methods
    return entry


def _plain(v: Any) -> Any:
    if hasattr(v, "item") and callable(v.item):  # numpy scalar
        v = v.item()
    return v


def from_report(report: Mapping[str, Any], *, previous: Baseline | None = None,
                keep_unselected: bool = False) -> Baseline:
    """A baseline holding ``report``'s metrics.

    With ``previous`` its tolerance tables (the global one and each constraint's) carry over,
    so re-baselining never loses hand-tuned tolerances; with ``keep_unselected`` its entries
    for constraints the report does not cover are kept too (re-baselining a few constraints).
    """
    measured_with = report.get("settings") or {}
    settings = {k: measured_with.get(k) for k in ("samples", "seed", "dims")}
    metadata = environment()
    metadata["report_schema_version"] = report.get("schema_version")
    constraints: dict[str, dict[str, Any]] = {}
    if previous is not None and keep_unselected:
        constraints = copy.deepcopy(previous.constraints)
    measured: dict[str, dict[str, Any]] = {}
    for result in report.get("constraints", []):
        measured.setdefault(result["name"], {})[str(int(result["dim"]))] = entry_of(result)
    for name, dims in measured.items():
        constraints[name] = {"dims": dims}
    if previous is not None:
        for name, spec in previous.constraints.items():
            if name in constraints and spec.get("tolerances"):
                constraints[name]["tolerances"] = spec["tolerances"]
    table = dict(previous.tolerances) if previous is not None else tol.default_table()
    return Baseline(settings=settings, metadata=metadata, tolerances=table,
                    constraints=constraints)


# ----------------------------------------------------------------------------- files

def write(path: str | os.PathLike, baseline: Baseline) -> None:
    """Write ``baseline`` to ``path`` atomically (a reader sees the old file or the new one)."""
    write_text(path, baseline.dumps())


def read(path: str | os.PathLike) -> Baseline:
    """Load and validate a baseline; :class:`BaselineError` (one sentence naming the file)
    when it is missing, unreadable, not JSON or not a baseline."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BaselineError(f"baseline {p} does not exist (write one with "
                            f"'constraint-lab baseline {p}')", path=p) from None
    except IsADirectoryError:
        raise BaselineError(f"baseline {p} is a directory, not a baseline file", path=p) from None
    except UnicodeDecodeError:
        raise BaselineError(f"baseline {p} is not a text file (not UTF-8)", path=p) from None
    except OSError as exc:
        raise BaselineError(f"cannot read baseline {p}: {exc.strerror or exc}", path=p) from None
    return loads(text, where=str(p))


def loads(text: str, where: str = "<baseline>") -> Baseline:
    """Parse and validate baseline text (``where`` names it in errors)."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise BaselineError(f"baseline {where} is not valid JSON: {exc.msg} at line {exc.lineno} "
                            f"column {exc.colno}", path=where) from None
    except RecursionError:
        raise BaselineError(f"baseline {where} is nested too deeply to be a baseline",
                            path=where) from None
    try:
        baseline = _validate(data)
    except ValueError as exc:
        raise BaselineError(f"baseline {where} is not a valid constraint_lab baseline: {exc}",
                            path=where) from None
    baseline.path = where
    return baseline


def _validate(data: Any) -> Baseline:
    if not isinstance(data, dict):
        raise ValueError(f"the top level is {_kind(data)}, not an object")
    if data.get("schema") != SCHEMA:
        raise ValueError(f"'schema' is {data.get('schema')!r}, expected {SCHEMA!r}")
    version = data.get("schema_version")
    if version != SCHEMA_VERSION:
        raise ValueError(f"schema_version {version!r} is not supported (this constraint_lab "
                         f"reads version {SCHEMA_VERSION})")
    settings = data.get("settings")
    if not isinstance(settings, dict):
        raise ValueError("'settings' is missing or not an object")
    samples, seed, dims = settings.get("samples"), settings.get("seed"), settings.get("dims")
    if not is_integer(samples) or samples < 1:
        raise ValueError(f"settings.samples must be a positive integer, got {samples!r}")
    if not is_integer(seed) or seed < 0:
        raise ValueError(f"settings.seed must be a non-negative integer, got {seed!r}")
    if dims is not None and (not isinstance(dims, list) or not dims
                             or not all(is_integer(d) and d in (2, 3) for d in dims)):
        raise ValueError(f"settings.dims must be null or a list of dimensions 2 and 3, got {dims!r}")
    metadata = data.get("metadata", {})
    if not isinstance(metadata, dict):
        raise ValueError("'metadata' is not an object")
    table = tol.validate_table(data.get("tolerances", tol.default_table()), "tolerances")
    constraints = data.get("constraints")
    if not isinstance(constraints, dict):
        raise ValueError("'constraints' is missing or not an object")
    for name, spec in constraints.items():
        where = f"constraint '{name}'"
        if not isinstance(spec, dict) or not isinstance(spec.get("dims"), dict):
            raise ValueError(f"{where} must be an object with a 'dims' object")
        if "tolerances" in spec:
            tol.validate_table(spec["tolerances"], f"{where} tolerances")
        for d, entry in spec["dims"].items():
            if not (isinstance(d, str) and d.isdigit() and int(d) > 0):
                raise ValueError(f"{where}: dimension key {d!r} is not a positive integer")
            _validate_entry(entry, f"{where} dim {d}")
    return Baseline(settings={"samples": samples, "seed": seed, "dims": dims},
                    metadata=metadata, tolerances=table, constraints=constraints)


def _validate_entry(entry: Any, where: str) -> None:
    if not isinstance(entry, dict):
        raise ValueError(f"{where} is {_kind(entry)}, not an object")
    if entry.get("status", "ok") not in ("ok", "failed"):
        raise ValueError(f"{where}: status must be \"ok\" or \"failed\", got {entry.get('status')!r}")
    if not isinstance(entry.get("symbolic", False), bool):
        raise ValueError(f"{where}: symbolic must be true or false")
    for section in tol.SECTIONS:
        methods = entry.get(section, {})
        if not isinstance(methods, dict):
            raise ValueError(f"{where}: '{section}' is not an object")
        for method, metrics in methods.items():
            if not isinstance(metrics, dict):
                raise ValueError(f"{where}: {section}.{method} is not an object")
            for name, value in metrics.items():
                if value is not None and (isinstance(value, (str, list, dict))
                                          or not isinstance(value, (int, float))):
                    raise ValueError(f"{where}: {section}.{method}.{name} must be a number or "
                                     f"null, got {_kind(value)}")


def _kind(v: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
            type(None): "null"}.get(type(v), "a number")
