"""The registry: name -> constraint, plus where each one came from."""

from __future__ import annotations

import fnmatch
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..authoring.constraint import Constraint


def describe_search(searched: list[Path]) -> str:
    """``/p/tests and the folders above it up to /p`` (or the one folder)."""
    if len(searched) <= 1:
        return str(searched[0]) if searched else "."
    return f"{searched[0]} and the folders above it up to {searched[-1]}"


@dataclass
class PluginInfo:
    """One plugin that discovery found, loaded or not.

    ``kind`` is ``builtin | entry point | directory | file | module``; ``source`` the file path
    or ``entry point NAME (DIST VERSION)``; ``error`` why it failed, or None; ``warnings``
    what loaded but looks like a mistake (constraints defined but never registered);
    ``unregistered`` the names of those constraints.
    """

    name: str
    kind: str
    source: str
    version: str | None = None
    constraints: list[str] = field(default_factory=list)
    scenes: list[str] = field(default_factory=list)
    error: str | None = None
    warnings: list[str] = field(default_factory=list)
    unregistered: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.error is None

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "source": self.source,
            "version": self.version,
            "constraints": list(self.constraints),
            "scenes": list(self.scenes),
            "ok": self.ok,
            "error": self.error,
            "warnings": list(self.warnings),
        }


class Registry(Mapping):
    """Mapping ``name -> Constraint``; ``.plugins`` lists every plugin found,
    ``.scenes`` maps scene names to builders, ``.errors`` holds plugin failures.

    As a mapping it is read-only; discovery (:func:`~constraint_lab.load`) fills it through
    :meth:`add_constraint` and :meth:`add_scene`.

    >>> import constraint_lab as cl
    >>> reg = cl.load(plugins_dir=False, entry_points=False)
    >>> "distance" in reg
    True
    >>> reg.plugin_of("distance").kind
    'builtin'
    """

    def __init__(self) -> None:
        self._constraints: dict[str, Constraint] = {}
        self._owner: dict[str, PluginInfo] = {}
        self.scenes: dict[str, Callable] = {}
        self._scene_owner: dict[str, PluginInfo] = {}
        self.plugins: list[PluginInfo] = []
        self.plugins_dir: Path | None = None
        """The plugins folder that was loaded (given or found); None when there was none."""
        self.plugins_dir_searched: list[Path] = []
        """The folders searched for the default ``plugins/`` (empty when one was given)."""

    # Mapping protocol
    def __getitem__(self, name: str) -> Constraint:
        return self._constraints[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._constraints)

    def __len__(self) -> int:
        return len(self._constraints)

    def __repr__(self) -> str:
        return f"<Registry {len(self)} constraints, {len(self.scenes)} scenes, {len(self.plugins)} plugins>"

    @property
    def errors(self) -> list[PluginInfo]:
        """The plugins that failed to load."""
        return [p for p in self.plugins if not p.ok]

    @property
    def warnings(self) -> list[str]:
        """Every plugin's load-time warnings."""
        return [w for p in self.plugins for w in p.warnings]

    def unregistered(self, pattern: str) -> list[PluginInfo]:
        """The plugins defining a constraint matching ``pattern`` without registering it."""
        return [p for p in self.plugins if any(fnmatch.fnmatchcase(n, pattern) for n in p.unregistered)]

    def plugins_dir_note(self) -> str:
        """Where the plugins folder came from, for a "no constraint matches" message."""
        if self.plugins_dir is not None:
            return f"plugins folder: {self.plugins_dir}"
        if self.plugins_dir_searched:
            return (
                f"no plugins folder found: searched {describe_search(self.plugins_dir_searched)} "
                "for plugins/*.py (give --plugins-dir DIR)"
            )
        return "no plugins folder loaded"

    def no_match_message(self, unmatched: list[str]) -> str:
        """``no constraint matches 'x' (registered: ...)``, with what a user most likely got
        wrong: a plugin that defines the constraint but never registers it, or else the
        plugins folder that was (or was not) found."""
        known = ", ".join(sorted(self)) or "none"
        text = f"no constraint matches {', '.join(map(repr, unmatched))} (registered: {known})"
        near = {id(i): i for pat in unmatched for i in self.unregistered(pat)}.values()
        hints = [
            f"{info.source} defines {', '.join(info.unregistered)} but has no constraint_lab_constraints hook"
            for info in near
        ]
        return text + "; " + "; ".join(hints or [self.plugins_dir_note()])

    def plugin_of(self, name: str) -> PluginInfo:
        """The plugin that registered constraint ``name``."""
        return self._owner[name]

    def scene_plugin_of(self, name: str) -> PluginInfo:
        """The plugin that registered scene ``name``."""
        return self._scene_owner[name]

    def select(self, patterns: list[str] | tuple[str, ...] = ()) -> tuple[list[Constraint], list[str]]:
        """Constraints matching any of ``patterns`` (names or shell globs), in registry order,
        and the patterns that matched nothing.  No patterns selects everything."""
        if not patterns:
            return list(self._constraints.values()), []
        chosen: dict[str, Constraint] = {}
        unmatched = []
        for pat in patterns:
            hits = [n for n in self._constraints if fnmatch.fnmatchcase(n, pat)]
            if not hits:
                unmatched.append(pat)
            for n in hits:
                chosen.setdefault(n, self._constraints[n])
        order = list(self._constraints)
        return sorted(chosen.values(), key=lambda c: order.index(c.name)), unmatched

    # how discovery (registry/loader.py) fills the registry; to everyone else it is read-only
    def add_constraint(self, c: Constraint, plugin: PluginInfo) -> PluginInfo | None:
        """Register ``c`` as ``plugin``'s; returns the earlier owner instead when the name is
        taken (the loader turns that into a ``DuplicateConstraintError`` naming both)."""
        if c.name in self._constraints:
            return self._owner[c.name]
        self._constraints[c.name] = c
        self._owner[c.name] = plugin
        plugin.constraints.append(c.name)
        return None

    def add_scene(self, name: str, builder: Callable, plugin: PluginInfo) -> PluginInfo | None:
        """Register scene ``name`` as ``plugin``'s; returns the earlier owner instead when the
        name is taken."""
        if name in self.scenes:
            return self._scene_owner[name]
        self.scenes[name] = builder
        self._scene_owner[name] = plugin
        plugin.scenes.append(name)
        return None
