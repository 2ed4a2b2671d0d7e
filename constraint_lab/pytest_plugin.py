"""pytest plugin (entry point ``pytest11``): accuracy tests for every registered constraint.

Inert unless asked: this module loads in every pytest run of everyone who has constraint_lab
installed, so it imports nothing but pytest at import time and does no work at all without
``--constraint-lab`` (or ``--constraint-lab-baseline``) -- it only registers its options, its
markers and the ``constraint_lab`` fixture.

``pytest --constraint-lab`` adds one test per registered constraint and dimension,
``constraint_lab::test_constraint[<name>-<dim>]``, with plugins loaded as the CLI loads them:
the built-in library, entry points, the plugins folder, and each
``--constraint-lab-plugin PATH|MODULE``.  The plugins folder is the ini option
``constraint_lab_plugins_dir`` (relative to the ini file) when set, else the one the CLI would
use from the folder pytest was started in (the nearest ``plugins/`` there or above, up to the
project root) -- never derived from the rootdir, which pytest moves to the common ancestor
of the arguments (a baseline outside the project would lose the user's plugins).  The run
header says which folder was used.  Each test measures its constraint with the harness and
asserts

* each finite-difference method's median gradient error within its theoretical limit
  (:mod:`constraint_lab.regression.theory`);
* FD projection within two iterations of projection with the exact gradient;
* with ``--constraint-lab-baseline PATH``: no regression against the baseline (the same
  comparison as ``constraint-lab check``, at the baseline's own sampling settings).

``--constraint-lab-update`` (with ``--constraint-lab-baseline PATH``; the ``--snapshot-update``
convention) rewrites the baseline entries of the tests that ran instead of failing on their
regressions (theory still fails), and says what changed in the summary.  A full run drops the
entries whose constraint is gone; a subset (``-k``, node ids) keeps them, and every run keeps
the entries it did not measure.  Under ``pytest -n`` (xdist) each worker sends its entries with the
test's report (``user_properties``) and the controller writes the file once, merged.

A failure prints the CLI's diff table (constraint, dim, metric, baseline, now, allowed), not a
traceback.  Generated tests carry the ``constraint_lab`` marker (``-m "not constraint_lab"``
leaves them out; ``-k distance`` picks one constraint).

For your own tests, the ``constraint_lab`` fixture gives the registry and the harness::

    def test_my_spring_is_exact_enough(constraint_lab):
        entry = constraint_lab.entry("spring", dim=3)
        assert entry["gradient"]["central"]["median_error"] < 1e-9

    @pytest.mark.constraint_lab_settings(samples=16, seed=3)
    def test_against_baseline(constraint_lab):
        result = constraint_lab.check("tests/baseline.json")
        assert result.ok(), constraint_lab.explain(result)
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from .harness.schema import Document, Entry
    from .registry import Registry

DEFAULT_SAMPLES = 32
"""Configurations per generated test (without a baseline): medians of 32 seeded samples are
stable, and the whole standard library stays a few seconds."""

_STATE = pytest.StashKey["_State"]()


# ----------------------------------------------------------------------------- options


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("constraint_lab", "constraint_lab accuracy tests")
    group.addoption(
        "--constraint-lab",
        action="store_true",
        default=False,
        dest="constraint_lab",
        help="add a test per registered constraint and dimension "
        "(test_constraint[<name>-<dim>]): FD errors within theory, FD "
        "convergence close to exact",
    )
    group.addoption(
        "--constraint-lab-baseline",
        metavar="PATH",
        default=None,
        dest="constraint_lab_baseline",
        help="also fail generated tests on a regression against this baseline (implies --constraint-lab)",
    )
    group.addoption(
        "--constraint-lab-update",
        action="store_true",
        default=False,
        dest="constraint_lab_update",
        help="rewrite the --constraint-lab-baseline entries of the tests that run (a new file "
        "if there is none) instead of failing on their regressions, and report what changed",
    )
    group.addoption(
        "--constraint-lab-plugin",
        metavar="PATH|MODULE",
        action="append",
        default=[],
        dest="constraint_lab_plugin",
        help="load this constraint_lab plugin too (repeatable)",
    )
    group.addoption(
        "--constraint-lab-samples",
        metavar="N",
        type=int,
        default=None,
        dest="constraint_lab_samples",
        help=f"random configurations per constraint (default {DEFAULT_SAMPLES}; a baseline brings its own)",
    )
    group.addoption(
        "--constraint-lab-seed",
        metavar="S",
        type=int,
        default=None,
        dest="constraint_lab_seed",
        help="random seed (default 0)",
    )

    parser.addini(
        "constraint_lab_plugins_dir",
        "folder of constraint_lab plugin files for --constraint-lab (relative to the ini "
        "file; default: ./plugins or the nearest plugins/ above, as the CLI finds it)",
        default=None,
    )


def pytest_configure(config: pytest.Config) -> None:
    if config.getoption("constraint_lab_update", False):
        config.pluginmanager.register(_UpdateCollector(config), "constraint_lab_update")
    config.addinivalue_line(
        "markers", "constraint_lab: a test generated by --constraint-lab (one per constraint and dimension)"
    )
    config.addinivalue_line(
        "markers",
        "constraint_lab_settings(samples=None, seed=None): sampling settings for the "
        "constraint_lab fixture in this test",
    )


def _enabled(config: pytest.Config) -> bool:
    return bool(
        config.getoption("constraint_lab", False)
        or config.getoption("constraint_lab_baseline", None)
        or config.getoption("constraint_lab_update", False)
    )


# ----------------------------------------------------------------------------- shared state


UPDATE_PROPERTY = "constraint_lab_baseline_entry"
"""The ``user_properties`` key a generated test's report carries its new baseline entry under
(``--constraint-lab-update``): how xdist workers hand entries to the controller."""


class _State:
    """What one pytest run loads once: the registry, the settings, the baseline."""

    def __init__(self, config: pytest.Config):
        self.config = config
        self._registry: Registry | None = None
        self.baseline = None
        self.missing: list[tuple[str, int]] = []
        self.unused: list[tuple[str, int]] = []
        self.update = bool(config.getoption("constraint_lab_update", False))
        self.updates: dict[tuple[str, int], dict] = {}  # the controller's: entries the tests sent
        self.update_lines: list[str] = []
        samples = config.getoption("constraint_lab_samples", None)
        seed = config.getoption("constraint_lab_seed", None)
        path = config.getoption("constraint_lab_baseline", None)
        self.baseline_path = path
        if self.update and not path:
            raise pytest.UsageError(
                "--constraint-lab-update needs --constraint-lab-baseline PATH (the file to rewrite)"
            )
        if path and self.update and not self._full(path).exists():
            path = None  # a new baseline: the options' settings
        if path:
            self.baseline = self._read_baseline(path)
            kept = self.baseline.settings
            for opt, given in (("samples", samples), ("seed", seed)):
                if given is not None and given != kept[opt]:
                    raise pytest.UsageError(
                        f"--constraint-lab-{opt} {given} contradicts the baseline {path}, which "
                        f"was measured with {opt}={kept[opt]} (drop the option)"
                    )
            self.settings = dict(kept)
        else:
            self.settings = {
                "samples": DEFAULT_SAMPLES if samples is None else samples,
                "seed": 0 if seed is None else seed,
                "dims": None,
            }
        if self.settings["samples"] < 1 or self.settings["seed"] < 0:
            raise pytest.UsageError("--constraint-lab-samples must be positive and --constraint-lab-seed non-negative")

    def _full(self, path: str) -> Path:
        return Path(path) if Path(path).is_absolute() else self.config.invocation_params.dir / path

    def _read_baseline(self, path: str):
        from .regression import baseline as bl

        full = self._full(path)
        try:
            baseline = bl.read(full)
        except bl.BaselineError as exc:
            raise pytest.UsageError(str(exc).replace(str(full), path)) from None
        baseline.path = path  # as the user wrote it, in every message
        return baseline

    @property
    def registry(self):
        if self._registry is None:
            import constraint_lab as cl

            from .errors import DuplicateConstraintError

            here = self.config.invocation_params.dir
            extra = [
                str(here / p) if not os.path.isabs(p) and (here / p).exists() else p
                for p in self.config.getoption("constraint_lab_plugin", [])
            ]
            folder = self.plugins_dir()
            try:
                self._registry = cl.load(
                    plugins=extra, plugins_dir=False if folder is None else folder, entry_points=True
                )
            except DuplicateConstraintError as exc:
                raise pytest.UsageError(str(exc)) from None
            if folder is None:  # where this plugin looked, for the messages that say so
                self._registry.plugins_dir_searched = list(self.searched)
        return self._registry

    def plugins_dir(self) -> Path | None:
        """The plugins folder: the ini option, else the CLI's default seen from the folder
        pytest was started in; records the folders searched for the run header."""
        from .registry.loader import find_plugins_dir

        configured = self.config.getini("constraint_lab_plugins_dir")
        if configured:
            base = self.config.inipath.parent if self.config.inipath else self.config.rootpath
            folder = Path(configured) if Path(configured).is_absolute() else base / configured
            if not folder.is_dir():
                raise pytest.UsageError(
                    f"constraint_lab_plugins_dir = {configured} (in {self.config.inipath}): no such folder {folder}"
                )
            self.searched: list[Path] = []
            return folder
        folder, self.searched = find_plugins_dir(self.config.invocation_params.dir)
        return folder

    def header(self) -> str:
        """The run-header line: which plugins folder the generated tests use."""
        from .registry.registry import describe_search

        reg = self.registry
        if reg.plugins_dir is not None:
            where = f"plugins folder {reg.plugins_dir}"
        else:
            where = (
                f"no plugins folder (searched {describe_search(self.searched)} for plugins/*.py; "
                "set constraint_lab_plugins_dir in the ini file)"
            )
        base = f"; baseline {self.baseline.path}" if self.baseline is not None else ""
        return f"constraint_lab: {len(reg)} constraints, {where}{base}"

    def entry(self, name: str, dim: int, samples: int | None = None, seed: int | None = None) -> Entry:
        """The harness report entry of constraint ``name`` in ``dim``."""
        from .harness import run_report

        report = run_report(
            [self.registry[name]],
            registry=self.registry,
            dims=[dim],
            samples=self.settings["samples"] if samples is None else samples,
            seed=self.settings["seed"] if seed is None else seed,
        )
        return report["constraints"][0]


def _state(config: pytest.Config) -> _State:
    if _STATE not in config.stash:
        config.stash[_STATE] = _State(config)
    return config.stash[_STATE]


def pytest_report_header(config: pytest.Config) -> list[str] | None:
    if not _enabled(config):
        return None
    try:
        state = _state(config)
    except pytest.UsageError:
        return None  # raised again, as a usage error, when the tests are collected
    lines = [state.header()]
    lines += [f"constraint_lab: warning: {w}" for w in state.registry.warnings]
    return lines


# ----------------------------------------------------------------------------- generated tests


class AccuracyFailure(Exception):
    """Raised by a generated test; ``str()`` is the diff table pytest prints."""


class ConstraintItem(pytest.Item):
    """``test_constraint[<name>-<dim>]``: one constraint in one dimension."""

    def __init__(self, *, constraint: str, dim: int, source: str | None, **kw):
        super().__init__(**kw)
        self.constraint, self.dim, self.source = constraint, dim, source
        self.add_marker("constraint_lab")

    def runtest(self) -> None:
        from .regression.baseline import entry_of
        from .regression.compare import compare_entry
        from .regression.render import findings_table
        from .regression.theory import theory_findings

        state = _state(self.config)
        entry = state.entry(self.constraint, self.dim)
        base = state.baseline
        b = base.entry(self.constraint, self.dim) if base is not None else None
        if base is not None and b is None and not state.update:
            state.missing.append((self.constraint, self.dim))
        if state.update:
            self.user_properties.append((UPDATE_PROPERTY, self._new_entry(state, entry)))
        if entry.get("status", "ok") != "ok":
            raise AccuracyFailure(crash_message(self.constraint, self.dim, entry, base, b))
        theory = [f for f in theory_findings(entry) if f.regressed]
        regressed = []
        if base is not None and b is not None and not state.update:  # updating: the new entry replaces it
            from .regression import snapshot

            found = compare_entry(
                self.constraint,
                self.dim,
                b,
                entry_of(entry),
                functools.partial(base.tolerance, self.constraint),
                functools.partial(base.finding_tolerance, self.constraint),
            )
            if "snapshot" in b:
                found += snapshot.compare(state.registry[self.constraint], self.dim, b["snapshot"])
            regressed = [f for f in found if f.regressed]
        if theory or regressed:
            why = (["is less accurate than theory allows"] if theory else []) + (
                [f"regressed against the baseline {base.path}"] if base is not None and regressed else []
            )
            raise AccuracyFailure(
                f"constraint '{self.constraint}' ({self.dim}D) {' and '.join(why)}:\n"
                + findings_table(theory + regressed)
            )

    def _new_entry(self, state: "_State", entry: "Entry") -> str:
        """The baseline entry of this test's measurement (its snapshot included) as JSON text,
        for the controller to merge (:func:`pytest_runtest_logreport`)."""
        from .errors import ConstraintLabError
        from .io import dumps_json
        from .regression import snapshot
        from .regression.baseline import entry_of

        new = entry_of(entry)
        if new["status"] == "ok":
            try:
                new["snapshot"] = snapshot.take(
                    state.registry[self.constraint], self.dim, state.settings["samples"], state.settings["seed"]
                )
            except ConstraintLabError:
                pass  # measured, but not at its own poses: no snapshot
        return dumps_json({"name": self.constraint, "dim": self.dim, "entry": new, "schema": entry_version()})

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, AccuracyFailure):
            return str(excinfo.value)
        from .errors import ConstraintLabError

        if isinstance(excinfo.value, ConstraintLabError):
            return f"constraint '{self.constraint}' ({self.dim}D): {excinfo.value}"
        return super().repr_failure(excinfo)

    def reportinfo(self):
        where = Path(self.source) if self.source and os.path.isfile(self.source) else self.path
        return where, None, f"constraint_lab {self.constraint} ({self.dim}D)"


def crash_message(name: str, dim: int, entry: "Entry", base, b) -> str:
    """A constraint that could not be measured at all: what happened, not a metrics table
    (there are no metrics, and no baseline may be involved)."""
    reason = str(entry.get("failure") or "no reason recorded")
    prefix = f"constraint '{name}': "
    if reason.startswith(prefix):  # the harness's sentence names the constraint already
        reason = reason[len(prefix) :]
    text = f"constraint '{name}' ({dim}D) could not be measured: {reason}"
    if b is not None and b.get("status", "ok") == "ok":
        text += f" (it was measured fine when the baseline {base.path} was written)"
    return text


class BaselineEntryItem(pytest.Item):
    """``test_baseline_entry[<name>-<dim>]``: a baseline entry whose constraint is gone fails,
    like an unused snapshot (made only when ``-k`` did not select a subset)."""

    def __init__(self, *, constraint: str, dim: int, baseline: str, **kw):
        super().__init__(**kw)
        self.constraint, self.dim, self.baseline = constraint, dim, baseline
        self.add_marker("constraint_lab")

    def runtest(self) -> None:
        from .regression.check import discovery_note

        state = _state(self.config)
        if state.update:
            return  # a full update run drops the entry (pytest_sessionfinish)
        assert state.baseline is not None  # stale items come from the baseline
        note = discovery_note(state.registry, state.baseline)
        raise AccuracyFailure(
            f"the baseline {self.baseline} has an entry for constraint '{self.constraint}' "
            f"({self.dim}D), but no such constraint is registered in {self.dim}D: it was removed "
            "or renamed, lost that dimension, or its plugin no longer loads (see the plugin "
            f"tests); if that is on purpose, re-baseline with 'constraint-lab baseline {self.baseline}'"
            + (f"\n{note}" if note else "")
        )

    def repr_failure(self, excinfo, style=None):
        return str(excinfo.value) if isinstance(excinfo.value, AccuracyFailure) else super().repr_failure(excinfo)

    def reportinfo(self):
        return self.path, None, self.name


class PluginItem(pytest.Item):
    """``test_plugin[<name>]``: fails with the reason a plugin did not load."""

    def __init__(self, *, error: str, **kw):
        super().__init__(**kw)
        self.error = error
        self.add_marker("constraint_lab")

    def runtest(self) -> None:
        raise AccuracyFailure(self.error)

    def repr_failure(self, excinfo, style=None):
        return str(excinfo.value) if isinstance(excinfo.value, AccuracyFailure) else super().repr_failure(excinfo)

    def reportinfo(self):
        return self.path, None, self.name


class ConstraintLabCollector(pytest.Collector):
    """The parent of the generated tests (node id ``constraint_lab``)."""

    def collect(self):
        state = _state(self.config)
        reg = state.registry
        dims = state.settings.get("dims")
        for info in reg.errors:
            yield PluginItem.from_parent(self, name=f"test_plugin[{info.name}]", error=info.error)
        for name, c in reg.items():
            source = reg.plugin_of(name).source
            for d in c.dims:
                if dims is None or d in dims:
                    yield ConstraintItem.from_parent(
                        self, name=f"test_constraint[{name}-{d}]", constraint=name, dim=d, source=source
                    )


@pytest.hookimpl(tryfirst=True)  # before -k/-m deselection, so it applies to these tests too
def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list) -> None:
    if not _enabled(config):
        return
    state = _state(config)
    collector = ConstraintLabCollector.from_parent(session, name="constraint_lab", nodeid="constraint_lab")
    generated = list(collector.collect())
    if state.baseline is not None:
        made = {(i.constraint, i.dim) for i in generated if isinstance(i, ConstraintItem)}
        state.unused = sorted((n, d) for n, d, _ in state.baseline.entries() if (n, d) not in made)
        if not _subset(config):  # -k or node ids: an unused entry may be outside the selection
            generated += [
                BaselineEntryItem.from_parent(
                    collector, name=f"test_baseline_entry[{n}-{d}]", constraint=n, dim=d, baseline=state.baseline.path
                )
                for n, d in state.unused
            ]
    items.extend(generated)
    # so that "collected N items" and the -k/-m deselection counts include them
    session.ihook.pytest_collectreport(report=pytest.CollectReport(collector.nodeid, "passed", None, generated))


def entry_version() -> int:
    """The report schema version the entries sent by the tests were measured with."""
    from .harness.schema import SCHEMA_VERSION

    return SCHEMA_VERSION


class _UpdateCollector:
    """Registered for ``--constraint-lab-update``: gathers the new baseline entries the
    generated tests' reports carry -- in process, or on the xdist controller from every
    worker's reports -- into the run's state (the one place they are gathered)."""

    def __init__(self, config: pytest.Config):
        self.config = config

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        import json

        for key, value in getattr(report, "user_properties", ()):
            if key == UPDATE_PROPERTY:
                item = json.loads(value)
                _state(self.config).updates[(item["name"], int(item["dim"]))] = item["entry"]


def pytest_sessionfinish(session: pytest.Session, exitstatus) -> None:
    """``--constraint-lab-update``: write the baseline once, on the controller (not in an
    xdist worker), merged from every entry the tests sent."""
    config = session.config
    if hasattr(config, "workerinput") or _STATE not in config.stash:
        return
    state = config.stash[_STATE]
    if not state.update:
        return
    from .regression import baseline as bl

    subset = _subset(config)
    registered = {(n, d) for n, c in state.registry.items() for d in c.dims}
    dims = state.settings.get("dims")
    registered = {(n, d) for n, d in registered if dims is None or d in dims}
    before: list[bl.Baseline | None] = [state.baseline]

    def merge(current: bl.Baseline | None) -> bl.Baseline:
        # the file as it is now: another run may have updated it while the tests measured
        if subset and current is not None and current.settings != state.settings:
            raise bl.BaselineError(
                f"{path} was rewritten with other sampling settings while the tests measured; run them again"
            )
        before[0] = current
        gone = (
            [] if subset or current is None else [(n, d) for n, d, _ in current.entries() if (n, d) not in registered]
        )
        return bl.updated(
            current,
            state.settings,
            state.updates,
            drop=gone,
            plugins=bl.plugins_record(state.registry, config.invocation_params.dir),
            report_schema_version=entry_version(),
        )

    path = state.baseline_path
    full = state._full(path)
    try:
        # a full update replaces a file damaged meanwhile; a subset would lose its other entries
        new = bl.update(full, merge, on_invalid=None if subset else (lambda exc: None))
    except OSError as exc:
        state.update_lines = [f"could not write {path}: {exc.strerror or exc} (nothing updated)"]
        return
    except bl.BaselineError as exc:
        state.update_lines = [f"could not update {path}: {exc} (nothing updated)"]
        return
    done = bl.changes(before[0], new)
    from .regression.render import entry_list

    parts = [f"{len(v)} {k}" + (f" ({entry_list(v)})" if v and k != "unchanged" else "") for k, v in done.items() if v]
    state.update_lines = [
        f"updated {path}: {sum(1 for _ in new.entries())} entries"
        + (f" -- {'; '.join(parts)}" if parts else "")
        + (f" ({subset} selected a subset: the entries it did not measure are kept)" if subset else "")
    ]


def _subset(config: pytest.Config) -> str | None:
    """How the run selected part of the generated tests, or None: ``-k``, or node ids named on
    the command line.  Then a baseline entry with no test may simply be outside the selection.
    (``-m`` and ``--deselect`` apply to the gone entries' tests as to any other.)"""
    if config.getoption("keyword", ""):
        return "-k"
    if any("::" in str(a) for a in getattr(config, "args", ())):
        return "node ids"
    return None


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:
    if not _enabled(config) or _STATE not in config.stash:
        return
    state = config.stash[_STATE]
    if state.update_lines:
        terminalreporter.section("constraint_lab baseline update")
        for line in state.update_lines:
            terminalreporter.write_line(line)
    if state.baseline is None or not (state.missing or state.unused or state.baseline.notes):
        return
    from .regression.render import entry_list

    tr = terminalreporter
    tr.section("constraint_lab baseline")
    for note in state.baseline.notes:
        tr.write_line(note)
    if state.missing:
        tr.write_line(
            f"no entry in {state.baseline.path} (not checked for regressions): {entry_list(sorted(state.missing))}"
        )
    if state.unused:
        from .regression.check import discovery_note

        how = _subset(config)
        subset = f" (not failed: {how} selected a subset)" if how else ""
        tr.write_line(f"entries in {state.baseline.path} with no constraint: {entry_list(state.unused)}{subset}")
        note = discovery_note(state.registry, state.baseline)
        if note:
            tr.write_line(note)


# ----------------------------------------------------------------------------- fixture


class ConstraintLab:
    """The ``constraint_lab`` fixture: the registry loaded from the rootdir, and the harness.

    Sampling settings come from ``@pytest.mark.constraint_lab_settings(samples=, seed=)``,
    else ``--constraint-lab-samples/--constraint-lab-seed``, else 32 samples and seed 0.
    """

    def __init__(self, state: _State, samples: int, seed: int):
        self._state = state
        self.samples, self.seed = samples, seed

    @property
    def registry(self):
        """The :class:`~constraint_lab.Registry` (built-in library, entry points, plugins/)."""
        return self._state.registry

    def _select(self, names) -> list:
        """The constraints matching ``names`` (globs; none: all); LookupError for a name that
        matches nothing."""
        chosen, unmatched = self.registry.select(tuple(names))
        if unmatched:
            raise LookupError(self.registry.no_match_message(unmatched))
        return chosen

    def report(self, names=(), *, dims=None) -> Document:
        """The harness report (JSON document) of the constraints matching ``names``."""
        from .harness import run_report

        return run_report(self._select(names), registry=self.registry, dims=dims, samples=self.samples, seed=self.seed)

    def entry(self, name: str, dim: int) -> Entry:
        """The report entry of one constraint in one dimension."""
        return self._state.entry(name, dim, samples=self.samples, seed=self.seed)

    def check(self, baseline_path, names=()):
        """Compare with a baseline file, as ``constraint-lab check`` does (at the baseline's
        settings); returns a :class:`~constraint_lab.regression.Comparison`."""
        from .regression import baseline as bl
        from .regression.check import run_check

        return run_check(bl.read(baseline_path), self._select(names), registry=self.registry, patterns=tuple(names))

    @staticmethod
    def explain(result) -> str:
        """The ``check`` text of a comparison (diff table and verdict), for assert messages."""
        from .regression.render import text

        return text(result)


@pytest.fixture
def constraint_lab(request: pytest.FixtureRequest) -> ConstraintLab:
    """The constraint_lab registry and harness (see :class:`ConstraintLab`)."""
    state = _state(request.config)
    marker = request.node.get_closest_marker("constraint_lab_settings")
    kw: dict[str, Any] = dict(marker.kwargs) if marker else {}
    samples = kw.get("samples") or state.settings["samples"]
    seed = kw.get("seed", None)
    return ConstraintLab(state, samples=int(samples), seed=int(state.settings["seed"] if seed is None else seed))
