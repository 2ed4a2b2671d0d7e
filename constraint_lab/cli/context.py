"""What every command gets: parsed arguments, streams, and the registry loaded once."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from ..errors import DuplicateConstraintError, PluginError
from ..io import atomic_path, dumps_json, write_text
from ..registry import Registry, load
from ..registry.loader import find_plugins_dir
from ..text import printable
from .exitcodes import CLIError, ExitCode

STDOUT = "-"
"""The path that means standard output, for every text output."""


@dataclass
class Context:
    args: argparse.Namespace
    stdout: TextIO = field(default_factory=lambda: sys.stdout)
    stderr: TextIO = field(default_factory=lambda: sys.stderr)
    _registry: Registry | None = None

    def registry(self, *, warn: bool = True) -> Registry:
        """Load plugins as the global options say; failures become warnings or exit 3."""
        if self._registry is None:
            a = self.args
            try:
                self._registry = load(
                    plugins=a.plugin or (),
                    plugins_dir=a.plugins_dir,
                    entry_points=not a.no_entry_points,
                    strict=a.strict_plugins,
                )
            except DuplicateConstraintError as exc:
                raise CLIError(ExitCode.PLUGIN, str(exc)) from None
            except PluginError as exc:
                raise CLIError(ExitCode.PLUGIN, f"{exc} (--strict-plugins)") from None
            if warn:
                for info in self._registry.errors:
                    self.warn(f"{info.error}; skipped")
                for message in self._registry.warnings:
                    self.warn(message)
                found = self._registry.plugins_dir
                if a.plugins_dir is None and found is not None and found != Path("plugins"):
                    print(
                        f"constraint-lab: using the plugins folder {found} (the nearest one above the current folder)",
                        file=self.stderr,
                    )
        return self._registry

    def warn(self, message: str) -> None:
        print(f"constraint-lab: warning: {printable(message)}", file=self.stderr)

    def select(self, names: list[str] | tuple[str, ...], dims: list[int] | None = None):
        """The constraints named (globs allowed; none: all), only those declared for one of
        ``dims`` when given; exit 5 when a name matches nothing or nothing is left."""
        reg = self.registry()
        chosen, unmatched = reg.select(tuple(names or ()))
        if unmatched:
            raise CLIError(ExitCode.NO_MATCH, reg.no_match_message(unmatched))
        if not chosen:
            raise CLIError(ExitCode.NO_MATCH, "no constraint is registered")
        if dims is not None:
            chosen = [c for c in chosen if set(c.dims) & set(dims)]
            if not chosen:
                raise CLIError(
                    ExitCode.NO_MATCH,
                    f"none of the selected constraints is declared for dim {'/'.join(map(str, dims))}",
                )
        return chosen

    def emit_json(self, obj: Any, dest: str) -> None:
        """Write JSON to ``dest`` (``-`` is stdout), atomically for files."""
        self.write_file(dest, dumps_json(obj))

    def write_file(self, dest: str, text: str) -> None:
        """Write ``text`` to ``dest`` atomically; ``-`` is stdout (every text output)."""
        if dest == STDOUT:
            self.stdout.write(text)
            return
        try:
            write_text(dest, text)
        except OSError as exc:
            raise _cannot_write(dest, exc) from None

    def write_outputs(self, outputs: Sequence[tuple[str, str]]) -> None:
        """Write every ``(dest, text)`` of one run, all or none: each file is written to its
        hidden temporary first and the temporaries are renamed only once every one of them
        is complete (a full disk, a text that cannot be encoded leaves every target as it
        was); ``-`` (stdout, at most one) is written after the files are in place.  The
        texts are rendered by the caller before this is called, so a renderer that fails
        writes nothing either."""
        files = [(dest, text.encode("utf-8")) for dest, text in outputs if dest != STDOUT]
        current = None
        try:
            with contextlib.ExitStack() as stack:
                for dest, data in files:
                    current = dest
                    tmp = stack.enter_context(atomic_path(dest))
                    tmp.write_bytes(data)
                current = None  # the renames, on leaving the stack
        except OSError as exc:
            raise _cannot_write(current or files[-1][0], exc) from None
        for dest, text in outputs:
            if dest == STDOUT:
                self.stdout.write(text)

    def check_destination(self, dest: str, what: str | None = None) -> None:
        """Fail now (exit 2) when ``dest`` cannot be written -- its folder is missing or it is
        a folder itself -- rather than after a long measurement.  ``what`` names it in the
        message (``--json``, ``the baseline``).  ``-`` (stdout) can always be written."""
        if dest == STDOUT:
            return
        target = Path(dest)
        if target.is_symlink():  # the link is kept; its target's folder must exist
            target = Path(os.path.realpath(target))
        folder = target.parent if str(target.parent) else Path(".")
        named = f"{what} {dest}" if what else dest
        if target.is_dir():
            raise CLIError(ExitCode.USAGE, f"cannot write {named}: it is a folder")
        if not folder.is_dir():
            raise CLIError(ExitCode.USAGE, f"cannot write {named}: the folder {folder} does not exist")

    def check_outputs(self, outputs: Mapping[str, str | None], inputs: Mapping[str, str | None] | None = None) -> bool:
        """Check every output a command was given before it measures anything (exit 2):
        each must be writable, no two may be one file (or both stdout), and none may be one
        of the command's inputs (``check`` never writes its baseline; no output replaces a
        plugin file).  ``outputs`` maps option (``--json``) to path; ``inputs`` maps a label
        (``--baseline``) to path.  Returns whether an output claims stdout (``-``)."""
        given = [(opt, dest) for opt, dest in outputs.items() if dest is not None]
        for opt, dest in given:
            self.check_destination(dest, opt)
        to_stdout = [opt for opt, dest in given if dest == STDOUT]
        if len(to_stdout) > 1:
            raise CLIError(
                ExitCode.USAGE, f"{' and '.join(to_stdout)} both write to stdout ('-'); give all but one of them a file"
            )
        files = [(opt, dest) for opt, dest in given if dest != STDOUT]
        for i, (opt, dest) in enumerate(files):
            for other, other_dest in files[:i]:
                if same_file(dest, other_dest):
                    raise CLIError(
                        ExitCode.USAGE,
                        f"{other} {other_dest} and {opt} {dest} are one file; each output needs a path of its own",
                    )
        read = dict(inputs or {})
        read.update(self._plugin_inputs())
        for opt, dest in files:
            for label, source in read.items():
                if source is not None and same_file(dest, source):
                    raise CLIError(
                        ExitCode.USAGE,
                        f"{opt} {dest} is {label}, an input of this "
                        "command; outputs never overwrite inputs: "
                        "choose another path",
                    )
        return bool(to_stdout)

    def _plugin_inputs(self) -> dict[str, str]:
        """The plugin files the global options name (an output must not replace one)."""
        a = self.args
        out: dict[str, str] = {}
        for spec in getattr(a, "plugin", None) or ():
            if Path(spec).is_file():
                out[f"the plugin file {spec}"] = spec
        folder = getattr(a, "plugins_dir", None)
        folder = Path(folder) if folder else find_plugins_dir()[0]  # the folder load() uses
        with contextlib.suppress(OSError):
            if folder is not None and folder.is_dir():
                for p in folder.glob("*.py"):
                    out[f"the plugin file {p}"] = str(p)
        return out

    def append_step_summary(self, markdown: str) -> None:
        """Append ``markdown`` to ``$GITHUB_STEP_SUMMARY`` when it is set; a failure is only a
        warning (the command's outcome does not depend on the CI summary)."""
        from ..reports.markdown import append_step_summary

        try:
            append_step_summary(markdown, warn=self.warn)
        except OSError as exc:
            self.warn(f"cannot append to $GITHUB_STEP_SUMMARY: {exc.strerror or exc}")

    @contextlib.contextmanager
    def writing(self, dest: str) -> Iterator[None]:
        """Turn a write error inside the block (a writer that is atomic itself, such as
        :meth:`Trajectory.to_gif`) into the one-sentence exit-2 failure naming ``dest``."""
        try:
            yield
        except OSError as exc:
            raise _cannot_write(dest, exc) from None

    @contextlib.contextmanager
    def output_path(self, dest: str) -> Iterator[Path]:
        """``atomic_path`` with write errors turned into one-sentence exit-2 failures.

        ``atomic_path`` is a generator context manager: a missing folder only shows when the
        ``with`` is entered, and a full disk while the body writes, so both are caught here.
        """
        try:
            with atomic_path(dest) as tmp:
                yield tmp
        except OSError as exc:
            raise _cannot_write(dest, exc) from None


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Do two paths name one file (through symlinks, ``./``, hard links)?"""
    try:
        return os.path.samefile(a, b)
    except OSError:  # one does not exist yet: compare where each would be
        return os.path.realpath(a) == os.path.realpath(b)


def _cannot_write(dest, exc: OSError) -> CLIError:
    return CLIError(ExitCode.USAGE, f"cannot write {dest}: {exc.strerror or exc}")
