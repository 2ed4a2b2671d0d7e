"""Plugin discovery.

Order (earlier wins nothing: a name defined twice is an error naming both):

1. the built-in library (the repository's ``plugins/``, shipped in the wheel as
   ``constraint_lab.library``);
2. entry points of group ``constraint_lab``;
3. every ``*.py`` in the plugins dir (``--plugins-dir``; default: the nearest ``plugins/``
   folder holding a plugin file, in the current folder or above it up to the project root,
   as git and pytest find their root -- see :func:`find_plugins_dir`);
4. each explicit plugin (``--plugin PATH|MODULE``).

One broken plugin never stops the others: its error is recorded on its :class:`PluginInfo`
with its file or entry point; ``strict=True`` makes it fatal.  A plugins-dir file that is the
very file of the built-in library (or a byte-identical copy of it) is loaded once.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import os
import re
import sys
import types
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

import pluggy

from ..authoring.constraint import Constraint
from ..errors import DuplicateConstraintError, PluginError
from ..names import check_name
from . import hookspecs
from .registry import PluginInfo, Registry

ENTRY_POINT_GROUP = "constraint_lab"

PROJECT_ROOT_MARKERS = (".git", "pyproject.toml", "setup.py", "setup.cfg", "pytest.ini", "tox.ini")
"""A folder holding one of these is a project root: the search for ``plugins/`` stops there."""


def find_plugins_dir(start: str | os.PathLike | None = None) -> tuple[Path | None, list[Path]]:
    """The default plugins folder seen from ``start`` (default: the current folder), and the
    folders that were searched.

    The first of ``start``, its parent, its grandparent ... that has a ``plugins/`` folder with
    at least one plugin file wins, so ``constraint-lab report`` run from ``tests/`` finds the
    project's plugins as ``git`` finds its repository.  The search stops at a project root
    (a folder holding ``.git``, ``pyproject.toml``, ``setup.py``, ``setup.cfg``, ``pytest.ini``
    or ``tox.ini``), at the home folder and at the file-system root, so it never wanders into
    an unrelated project.

    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> (root / "plugins").mkdir(); (root / "plugins" / "mine.py").write_text("")
    0
    >>> (root / "tests").mkdir(); (root / "pyproject.toml").write_text("")
    0
    >>> found, searched = find_plugins_dir(root / "tests")
    >>> found == root / "plugins", searched == [root / "tests", root]
    (True, True)
    """
    here = Path.cwd() if start is None else Path(start)
    here = here.absolute()
    try:
        home: Path | None = Path.home().absolute()
    except RuntimeError:  # no home folder known
        home = None
    searched: list[Path] = []
    for folder in [here, *here.parents]:
        searched.append(folder)
        candidate = folder / "plugins"
        if candidate.is_dir() and plugin_files(candidate):
            # relative to the current folder when searching from it, so that plugin sources
            # read "plugins/mine.py" or "../plugins/mine.py" in every table and message
            return (Path(os.path.relpath(candidate)) if start is None else candidate), searched
        if any((folder / m).exists() for m in PROJECT_ROOT_MARKERS) or folder == home:
            break
    return None, searched


def builtin_library_dir() -> Path | None:
    """Where the standard library's plugin files are (installed or in a source checkout)."""
    try:
        spec = importlib.util.find_spec("constraint_lab.library")
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            if Path(loc).is_dir():
                return Path(loc)
    checkout = Path(__file__).resolve().parents[2] / "plugins"
    return checkout if checkout.is_dir() else None


def plugin_files(folder: Path) -> list[Path]:
    """The plugin files of a folder: ``*.py`` not starting with ``_``, sorted (a folder named
    ``x.py`` is not one; a dangling link is, so that it gets reported)."""
    return sorted(p for p in folder.glob("*.py") if not p.name.startswith("_") and not p.is_dir())


def _digest(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return ""


def _load_file(path: Path) -> types.ModuleType:
    """Execute a plugin file as a module of its own."""
    resolved = path.resolve()
    tag = hashlib.sha1(os.fsencode(resolved)).hexdigest()[:8]  # bytes: any file name
    stem = re.sub(r"\W", "_", resolved.stem.encode("ascii", "replace").decode("ascii"))
    modname = f"constraint_lab_plugin_{stem}_{tag}"
    spec = importlib.util.spec_from_file_location(modname, resolved)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[modname] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(modname, None)
        raise
    return module


def _describe_exception(exc: BaseException, where: str) -> str:
    if isinstance(exc, SyntaxError):
        return f"{where}: syntax error at line {exc.lineno}: {exc.msg}"
    if isinstance(exc, SystemExit):  # a plugin never ends the run
        return f"{where}: called sys.exit({exc.code!r})"
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{where}: {type(exc).__name__}{': ' + text if text else ''}"


def _describe_validation(exc: pluggy.PluginValidationError, source: str) -> str:
    """pluggy's message spans three lines; make it one sentence naming the hook."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    definition = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("hookimpl definition:")), None)
    reason = lines[-1] if lines else "invalid hook"
    if reason.startswith("Argument(s)"):
        reason += " (constraint_lab hooks take no arguments)"
    return f"plugin {source}: invalid hook{' ' + definition if definition else ''}: {reason}"


def _unmarked_hooks(plugin: Any, registered: set[str]) -> list[str]:
    """Functions named like a hook but not marked ``@cl.hookimpl``: pluggy would silently
    ignore them, and the plugin's constraints would just be missing."""
    names = []
    for name in dir(plugin):
        if name.startswith(f"{hookspecs.PROJECT}_") and name not in registered:
            with contextlib.suppress(Exception):
                if inspect.isroutine(getattr(plugin, name)):
                    names.append(name)
    return names


def _short(obj: Any) -> str:
    """A plugin's stray object, named briefly (no addresses, no megabyte reprs)."""
    name = getattr(obj, "__name__", None)
    if isinstance(name, str) and not isinstance(obj, str):
        return f"{type(obj).__name__} {name!r}"
    text = repr(obj)
    return text if len(text) <= 60 else text[:57] + "..."


def _twice(what: str, name: str, earlier: PluginInfo, info: PluginInfo) -> str:
    if earlier is info:
        return f"{what} '{name}' is defined twice by {info.source}"
    return f"{what} '{name}' is defined twice: by {earlier.source} and by {info.source}"


class _Loader:
    def __init__(self):
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self.registry = Registry()
        self.duplicates: list[str] = []
        self._files: set[Path] = set()
        self._digests: set[str] = set()

    # ----------------------------------------------------------------- one plugin

    def add(self, info: PluginInfo, obtain: Callable[[], Any]) -> None:
        """Load one plugin (``obtain()`` returns the plugin object) and call its hooks.

        Whatever a plugin prints goes to stderr: stdout may be carrying ``--json -``.
        """
        self.registry.plugins.append(info)
        with contextlib.redirect_stdout(sys.stderr):
            self._add(info, obtain)

    def _add(self, info: PluginInfo, obtain: Callable[[], Any]) -> None:
        try:
            plugin = obtain()
        except BaseException as exc:  # SystemExit/KeyboardInterrupt from an import, too
            if isinstance(exc, KeyboardInterrupt):
                raise
            info.error = _describe_exception(exc, f"plugin {info.source}")
            return
        try:
            self.pm.register(plugin, name=f"{info.kind}:{info.source}")
        except pluggy.PluginValidationError as exc:
            info.error = _describe_validation(exc, info.source)
            return
        except ValueError as exc:  # the same object registered twice
            info.error = f"plugin {info.source}: {exc}"
            return
        except Exception as exc:  # a module __getattr__ that raises while pluggy scans it
            info.error = _describe_exception(exc, f"plugin {info.source}: registering failed")
            return
        callers = self.pm.get_hookcallers(plugin) or []
        unmarked = _unmarked_hooks(plugin, {hc.name for hc in callers})
        if unmarked:
            self.pm.unregister(plugin)
            info.error = (
                f"plugin {info.source}: {', '.join(unmarked)} is not marked with "
                "@cl.hookimpl, so it would never be called"
            )
            return
        unknown = [hc.name for hc in callers if not hc.has_spec()]
        if unknown:
            self.pm.unregister(plugin)
            info.error = (
                f"plugin {info.source}: unknown hook(s) {', '.join(unknown)} (known: {', '.join(hookspecs.HOOK_NAMES)})"
            )
            return
        self._collect(plugin, info)

    def _impls(self, hook_name: str, plugin: Any):
        caller = getattr(self.pm.hook, hook_name)
        return [impl for impl in caller.get_hookimpls() if impl.plugin is plugin]

    def _call(
        self, hook_name: str, plugin: Any, info: PluginInfo, convert: Callable[[Any, PluginInfo], list]
    ) -> list[Any]:
        """Call the plugin's ``hook_name`` and ``convert`` each result.  Reading the result
        is inside the guard too: a generator hook raises while it is iterated."""
        out: list[Any] = []
        for impl in self._impls(hook_name, plugin):
            try:
                out.extend(convert(impl.function(), info))
            except (PluginError, KeyboardInterrupt):
                raise
            except BaseException as exc:  # SystemExit too: a plugin never ends the run
                raise PluginError(
                    _describe_exception(exc, f"plugin {info.source}: {hook_name}() raised"), source=info.source
                ) from exc
        return out

    def _collect(self, plugin: Any, info: PluginInfo) -> None:
        try:
            constraints: list[Constraint] = self._call(
                hookspecs.constraint_lab_constraints.__name__, plugin, info, self._constraints_of
            )
            scenes: list[tuple[str, Callable]] = self._call(
                hookspecs.constraint_lab_scenes.__name__, plugin, info, self._scenes_of
            )
        except PluginError as exc:
            self.pm.unregister(plugin)
            info.error = str(exc)
            return
        if not constraints and not scenes and not self._impls("constraint_lab_constraints", plugin):
            self._orphans(plugin, info)  # registers nothing at all: a forgotten hook
        for c in constraints:
            earlier = self.registry.add_constraint(c, info)
            if earlier is not None:
                self.duplicates.append(_twice("constraint", c.name, earlier, info))
        for name, builder in scenes:
            earlier = self.registry.add_scene(name, builder, info)
            if earlier is not None:
                self.duplicates.append(_twice("scene", name, earlier, info))

    @staticmethod
    def _orphans(plugin: Any, info: PluginInfo) -> None:
        """Constraints a plugin module defines while it registers nothing (no
        ``constraint_lab_constraints`` hook, no scenes): a forgotten hook, which would otherwise
        only show as "no constraint matches".  A scenes plugin may define constraints for its
        scenes alone."""
        module = getattr(plugin, "__name__", None)
        names = []
        with contextlib.suppress(Exception):
            for value in vars(plugin).values():
                if isinstance(value, Constraint) and getattr(value.fn, "__module__", None) == module:
                    names.append(value.name)
        if names:
            info.unregistered = sorted(set(names))
            listed = ", ".join(info.unregistered)
            info.warnings.append(
                f"plugin {info.source} defines constraint(s) {listed} but has no "
                f"constraint_lab_constraints hook, so none is registered (add: @cl.hookimpl "
                f"def constraint_lab_constraints(): return [{listed}])"
            )

    @staticmethod
    def _constraints_of(result: Any, info: PluginInfo) -> list[Constraint]:
        where = f"plugin {info.source}: {hookspecs.constraint_lab_constraints.__name__}()"
        if result is None:
            return []
        if isinstance(result, Constraint):
            result = [result]
        if isinstance(result, (str, bytes, Mapping)) or not isinstance(result, Iterable):
            raise PluginError(
                f"{where} must return an iterable of constraints, got {type(result).__name__}", source=info.source
            )
        out = []
        for item in result:
            if not isinstance(item, Constraint):
                raise PluginError(
                    f"{where} returned {_short(item)}, which is not a constraint (decorate the error "
                    "function with @cl.constraint)",
                    source=info.source,
                )
            why = check_name(item.name)  # checked again: .name may have been reassigned
            if why is not None:
                raise PluginError(f"{where}: constraint name {why}", source=info.source)
            out.append(item)
        return out

    @staticmethod
    def _scenes_of(result: Any, info: PluginInfo) -> list[tuple[str, Callable]]:
        where = f"plugin {info.source}: {hookspecs.constraint_lab_scenes.__name__}()"
        if result is None:
            return []
        if isinstance(result, Mapping):
            items = list(result.items())
        elif isinstance(result, Iterable) and not isinstance(result, (str, bytes)):
            items = [(getattr(b, "__name__", None), b) for b in result]
        else:
            raise PluginError(
                f"{where} must return a mapping name -> builder, got {type(result).__name__}", source=info.source
            )
        for name, builder in items:
            if not isinstance(name, str) or not name or not callable(builder):
                raise PluginError(
                    f"{where}: entry {_short(name)} -> {_short(builder)} is not a named callable scene builder",
                    source=info.source,
                )
            why = check_name(name)
            if why is not None:
                raise PluginError(f"{where}: scene name {why}", source=info.source)
        return items

    # ----------------------------------------------------------------- sources

    def add_file(self, path: Path, kind: str) -> None:
        resolved = path.resolve()
        digest = _digest(resolved)  # "" when unreadable: never a reason to skip a file
        if resolved in self._files or (kind == "directory" and digest and digest in self._digests):
            return  # the built-in library's own file, reached again through ./plugins
        self._files.add(resolved)
        self._digests.add(digest)
        if not resolved.is_file():
            self.registry.plugins.append(
                PluginInfo(
                    name=path.stem, kind=kind, source=str(path), error=f"plugin {path}: no such file (a dangling link?)"
                )
            )
            return
        self.add(PluginInfo(name=path.stem, kind=kind, source=str(path)), lambda: _load_file(path))

    def add_builtin(self) -> None:
        folder = builtin_library_dir()
        if folder is not None:
            for path in plugin_files(folder):
                self.add_file(path, "builtin")

    def add_entry_points(self) -> None:
        eps = sorted(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name)
        seen = set()
        for ep in eps:
            dist = getattr(ep, "dist", None)
            dist_name = getattr(dist, "name", None) or "unknown distribution"
            version = getattr(dist, "version", None)
            key = (ep.name, ep.value, dist_name)
            if key in seen:  # one distribution visible twice on sys.path
                continue
            seen.add(key)
            source = f"entry point '{ep.name}' ({dist_name} {version or '?'})"
            self.add(PluginInfo(name=ep.name, kind="entry point", source=source, version=version), ep.load)

    def add_directory(self, folder: Path) -> None:
        for path in plugin_files(folder):
            self.add_file(path, "directory")

    def add_explicit(self, spec: str) -> None:
        if not spec.strip():  # Path("") is the current folder: never load that by accident
            self.registry.plugins.append(
                PluginInfo(
                    name=spec,
                    kind="file",
                    source=repr(spec),
                    error="plugin '': an empty --plugin value (give a .py file, a folder or a module name)",
                )
            )
            return
        looks_like_path = spec.endswith(".py") or os.sep in spec or "/" in spec or Path(spec).exists()
        if looks_like_path:
            path = Path(spec)
            if path.is_dir():
                self.add_directory(path)
                return
            if not path.is_file():
                info = PluginInfo(name=path.stem, kind="file", source=spec, error=f"plugin {spec}: no such file")
                self.registry.plugins.append(info)
                return
            if path.suffix != ".py":
                info = PluginInfo(name=path.stem, kind="file", source=spec, error=f"plugin {spec}: not a .py file")
                self.registry.plugins.append(info)
                return
            self.add_file(path, "file")
            return
        if not all(part.isidentifier() for part in spec.split(".")):
            self.registry.plugins.append(
                PluginInfo(
                    name=spec,
                    kind="module",
                    source=spec,
                    error=f"plugin {spec!r}: neither an existing .py file nor a module name",
                )
            )
            return
        self.add(PluginInfo(name=spec, kind="module", source=f"module {spec}"), lambda: importlib.import_module(spec))


def load(
    plugins: Iterable[str | os.PathLike] = (),
    plugins_dir: str | os.PathLike | Literal[False] | None = None,
    entry_points: bool = True,
    *,
    strict: bool = False,
    builtin: bool = True,
) -> Registry:
    """Discover plugins and return the :class:`Registry`.

    ``plugins``: extra plugin files, folders or importable module names.  ``plugins_dir``:
    a folder of plugin files; ``None`` means the nearest ``plugins/`` folder of the current
    folder or its parents up to the project root (:func:`find_plugins_dir`), ``False`` none.
    The folder used is ``registry.plugins_dir`` (None: none), the folders searched for it
    ``registry.plugins_dir_searched``.
    ``strict``: raise :class:`PluginError` if any plugin failed.  Duplicate names always raise
    :class:`DuplicateConstraintError`.

    >>> import constraint_lab as cl
    >>> reg = cl.load(plugins_dir=False, entry_points=False)
    >>> {"angle", "distance"} <= set(reg)
    True
    """
    loader = _Loader()
    if builtin:
        loader.add_builtin()
    if entry_points:
        loader.add_entry_points()
    if plugins_dir is None:
        default, loader.registry.plugins_dir_searched = find_plugins_dir()
        if default is not None:
            loader.registry.plugins_dir = default
            loader.add_directory(default)
    elif plugins_dir is not False:
        folder = Path(plugins_dir)
        loader.registry.plugins_dir = folder
        if not folder.is_dir():
            loader.registry.plugins.append(
                PluginInfo(
                    name=str(folder),
                    kind="directory",
                    source=str(folder),
                    error=f"plugins dir {folder}: no such directory",
                )
            )
        else:
            loader.add_directory(folder)
    if isinstance(plugins, (str, os.PathLike)):  # load(plugins="mine.py"), not its letters
        plugins = [plugins]
    for spec in plugins:
        loader.add_explicit(os.fspath(spec))
    if loader.duplicates:
        raise DuplicateConstraintError("; ".join(loader.duplicates))
    failed = loader.registry.errors
    if strict and failed:
        more = f" (and {len(failed) - 1} more)" if len(failed) > 1 else ""
        raise PluginError(f"{failed[0].error}{more}", source=failed[0].source)
    return loader.registry
