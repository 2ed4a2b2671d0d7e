"""What every command gets: parsed arguments, streams, and the registry loaded once."""

from __future__ import annotations

import argparse
import contextlib
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, TextIO

from ..errors import DuplicateConstraintError, PluginError
from ..io import atomic_path, dumps_json, write_text
from ..registry import Registry, load
from .exitcodes import CLIError, ExitCode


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
                    print(f"constraint-lab: using the plugins folder {found} (the nearest one "
                          "above the current folder)", file=self.stderr)
        return self._registry

    def warn(self, message: str) -> None:
        print(f"constraint-lab: warning: {message}", file=self.stderr)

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
                raise CLIError(ExitCode.NO_MATCH, f"none of the selected constraints is declared for "
                                                  f"dim {'/'.join(map(str, dims))}")
        return chosen

    def emit_json(self, obj: Any, dest: str) -> None:
        """Write JSON to ``dest`` (``-`` is stdout), atomically for files."""
        text = dumps_json(obj)
        if dest == "-":
            self.stdout.write(text)
        else:
            self.write_file(dest, text)

    def write_file(self, dest: str, text: str) -> None:
        try:
            write_text(dest, text)
        except OSError as exc:
            raise _cannot_write(dest, exc) from None

    def check_destination(self, dest: str, what: str | None = None) -> None:
        """Fail now (exit 2) when ``dest`` cannot be written -- its folder is missing or it is
        a folder itself -- rather than after a long measurement.  ``what`` names it in the
        message (``--json``, ``the baseline``)."""
        target = Path(dest)
        folder = target.parent if str(target.parent) else Path(".")
        named = f"{what} {dest}" if what else dest
        if target.is_dir():
            raise CLIError(ExitCode.USAGE, f"cannot write {named}: it is a folder")
        if not folder.is_dir():
            raise CLIError(ExitCode.USAGE, f"cannot write {named}: the folder {folder} does not exist")

    def append_step_summary(self, markdown: str) -> None:
        """Append ``markdown`` to ``$GITHUB_STEP_SUMMARY`` when it is set; a failure is only a
        warning (the command's outcome does not depend on the CI summary)."""
        from ..reports.markdown import append_step_summary

        try:
            append_step_summary(markdown)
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


def _cannot_write(dest, exc: OSError) -> CLIError:
    return CLIError(ExitCode.USAGE, f"cannot write {dest}: {exc.strerror or exc}")
