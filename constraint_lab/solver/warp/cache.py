"""Where the Warp backend's code lives on disk: generated sources and Warp's kernel cache.

Two folders:

* the **generated sources**, ``$CONSTRAINT_LAB_WARP_CACHE`` (else
  ``$XDG_CACHE_HOME/constraint_lab/warp``): the user's traced error function printed as a
  Warp module (:mod:`constraint_lab.codegen.warp_module`).  Warp reads a function's source
  from its file, so each is written once, atomically, under a name made of its hash;
* **Warp's kernel cache**, ``$WARP_CACHE_PATH`` (else ``~/.cache/warp/<version>``): one folder
  per compiled module.  Every kernel of the backend is a module of its own (``@wp.kernel(
  module="unique")``, named by the hash of its code), so a process compiles only the kernels
  its solvers launch, and a second process loads them without compiling.

:func:`load_kernels` loads (compiling where needed) the modules of a solver's kernels before
anything moves, so that a failure is one sentence, not a traceback from the middle of a
launch: a cache that cannot be written, a damaged entry (an object file cut short, a
metadata file that is not JSON or is gone: removed and compiled again, once).
"""

from __future__ import annotations

import errno
import hashlib
import importlib.util
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

from ...errors import SceneError
from .. import compile_log
from .runtime import warp_module

SLP_DEPTH_FLAG = "-mllvm=-slp-recursion-max-depth="
"""The LLVM option that bounds how deep the SLP vectorizer follows one tree of operations."""


def source_folder() -> Path:
    """Where generated modules are written: ``$CONSTRAINT_LAB_WARP_CACHE``, else
    ``$XDG_CACHE_HOME/constraint_lab/warp`` (``~/.cache/constraint_lab/warp``)."""
    env = os.environ.get("CONSTRAINT_LAB_WARP_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "constraint_lab" / "warp"


def cpu_compiler_flags(configured: str | None) -> str | None:
    """The CPU compiler flags of our modules, from Warp's configured ones
    (``wp.config.cpu_compiler_flags``), or ``None`` to inherit them unchanged.

    Warp's default caps the SLP vectorizer's depth at 4 (LLVM's default is 12).  That cap
    keeps the finite differences of a kernel apart: each perturbed evaluation of ``C`` is a
    tree deeper than 4, so LLVM packs them two by two (``vsqrtpd xmm``) instead of across all
    of them.  Lifting it makes colored central 7 % faster on the 3D cloth, does not change
    the compile time, and cannot change a bit: SLP packs operations, it never reorders them
    (docs/performance.md).  The rule: wherever the flags hold that cap,
    ``-mllvm=-slp-recursion-max-depth=4`` (Warp's default string does), it becomes 12 and
    every other flag is kept; flags without it (a user's own, ``""`` for the generic target,
    ``None``) are inherited as they are.

    >>> cpu_compiler_flags("-march=native -mllvm=-slp-recursion-max-depth=4 -ffp-contract=off")
    '-march=native -mllvm=-slp-recursion-max-depth=12 -ffp-contract=off'
    >>> cpu_compiler_flags("-march=native") is None
    True
    """
    capped = f"{SLP_DEPTH_FLAG}4"
    flags = configured.split() if isinstance(configured, str) else []
    if capped not in flags:
        return None
    return " ".join(f"{SLP_DEPTH_FLAG}12" if flag == capped else flag for flag in flags)


def module_options() -> dict:
    """The Warp module options of every kernel of the backend: no adjoints (nothing here is
    differentiated: half the compile time), loops of constant trip count unrolled (vector
    indices become constants and the vectors live in registers), :func:`cpu_compiler_flags`."""
    wp = warp_module()
    options: dict[str, object] = {"enable_backward": False, "max_unroll": 256}
    flags = cpu_compiler_flags(getattr(wp.config, "cpu_compiler_flags", None))
    if flags is not None:
        options["cpu_compiler_flags"] = flags
    return options


_SOURCES: dict[str, object] = {}


def stem_of(name: str) -> str:
    """A name as a module-name fragment (ASCII letters, digits, ``_``; at most 40)."""
    return "".join(ch if ch.isascii() and (ch.isalnum() or ch == "_") else "_" for ch in name)[:40]


def load_source(source: str, stem: str):
    """Import generated source as a module of its own, written once, atomically, to a file
    named after its hash (Warp reads a function's source from its file)."""
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    name = f"cl_warp_{stem}_{digest}"
    if name in _SOURCES:
        return _SOURCES[name]
    folder = source_folder()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{name}.py"
        if not path.is_file() or path.read_text() != source:
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=".tmp")
            with os.fdopen(fd, "w") as fh:
                fh.write(source)
            os.replace(tmp, path)
    except OSError as exc:
        raise SceneError(
            f"the warp backend cannot write its generated kernels to {folder} ({exc}); "
            "set CONSTRAINT_LAB_WARP_CACHE to a writable folder"
        ) from None
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None  # a .py file: the source loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # Warp looks a function's module up by name
    spec.loader.exec_module(module)
    _SOURCES[name] = module
    return module


# --------------------------------------------------------------------------- Warp's cache


def cache_error(wp, exc: OSError, *, starting: bool = False) -> SceneError:
    """One sentence for Warp's kernel cache (``$WARP_CACHE_PATH``, else ``~/.cache/warp``)
    failing on the file system: it cannot be made (``starting``: Warp's initialisation; a
    file in the way, a read-only home) or written (the first compile: a read-only disk, no
    permission, no space left)."""
    folder = getattr(wp.config, "kernel_cache_dir", None) or exc.filename or "(unknown)"
    doing, fails = ("start Warp", "made") if starting else ("compile its kernels", "written")
    return SceneError(
        f"the warp backend cannot {doing}: Warp's kernel cache {folder} cannot be {fails} "
        f"({exc.strerror or exc}); set WARP_CACHE_PATH to a writable folder and run again"
    )


def write_error(wp, exc: OSError) -> SceneError:
    """A file the first compile could not write: in Warp's kernel cache, :func:`cache_error`;
    elsewhere (a temporary folder of Warp's) one sentence naming that file."""
    cache = getattr(wp.config, "kernel_cache_dir", None)
    name = exc.filename
    if name is None or (cache and Path(os.path.abspath(name)).is_relative_to(os.path.abspath(cache))):
        return cache_error(wp, exc)
    return SceneError(f"the warp backend cannot compile its kernels: {name} cannot be written ({exc.strerror or exc})")


UNWRITABLE = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.ENOTDIR}
"""The errors of a kernel cache that cannot be written (a read-only or full disk, no
permission, a file in the way)."""

_LOAD_FAILURE = re.compile(r"Failed to load CPU module '([^']+)' \(.*module_hash=([0-9a-f]+)\)")


def damaged_cache_entry(wp, exc: BaseException) -> Path | None:
    """The folder in Warp's kernel cache of a CPU module Warp failed to load, if that is what
    ``exc`` says (Warp 1.x: "Failed to load CPU module 'NAME' (..., module_hash=H)" when the
    object file is not one), and it is a folder of the cache (``wp_NAME_H``, exactly: the
    build folders of processes compiling it beside, ``wp_NAME_H_p<pid>_t<tid>``, are not);
    else ``None``.  (A module whose metadata file is gone Warp compiles again by itself.)"""
    cache = getattr(wp.config, "kernel_cache_dir", None)
    m = _LOAD_FAILURE.search(str(exc))
    if not cache or not m:
        return None
    folder = Path(cache).resolve() / f"wp_{m.group(1)}_{m.group(2)}"
    return folder if folder.is_dir() and not folder.is_symlink() else None


LABELS: dict[str, str] = {}
"""Kernel name -> what it is for, in words (what a compile says it compiles)."""


def kernel_label(kernel) -> str:
    return LABELS.get(kernel.key, kernel.key)


_LOADED: set[tuple[str, str]] = set()


def ensure_loaded(kernel, device: str, what: str) -> None:
    """The module of ``kernel`` loaded on ``device``, compiled first where Warp's kernel cache
    lacks it -- the compile reported to :mod:`..compile_log` as ``what`` (a notice or the
    command line's line per kernel, and the count of compiles).  A kernel's module is named by
    the hash of its code, so its cache folder tells whether it was compiled before."""
    module = kernel.module
    key = (module.name, str(device))
    if key in _LOADED:
        return
    wp = warp_module()
    cache = str(getattr(wp.config, "kernel_cache_dir", "") or "")
    try:
        cached = any(p.is_dir() for p in Path(cache).glob(f"wp_{module.name}_*")) if cache else False
    except OSError:
        cached = False
    timer = None if cached else compile_log.started(what, cache)
    start = time.perf_counter()
    try:
        wp.load_module(module, device=device)
    finally:
        if not cached:
            compile_log.finished(what, cache, time.perf_counter() - start, timer)
    _LOADED.add(key)


def load_with_mending(load) -> None:
    """``load()`` (whose first launches or loads compile a module or take it from Warp's
    kernel cache), where a damaged entry of the cache (an object file cut short by a full
    disk or a killed process) is only a cache miss: its folder is removed and the module
    compiled again, each folder once (Warp's native linker has printed a line about the file
    by then).  A cache Warp cannot write is one sentence."""
    wp = warp_module()
    removed: set[Path] = set()
    while True:
        try:
            return load()
        except Exception as exc:  # Warp raises bare Exceptions for a module it cannot load
            damaged = damaged_cache_entry(wp, exc)
            said = f"the warp backend cannot load its compiled kernels: {damaged} in Warp's kernel cache is damaged"
            if damaged is None or damaged in removed:
                if isinstance(exc, OSError) and exc.errno in UNWRITABLE:
                    raise write_error(wp, exc) from None
                if damaged is not None:
                    raise SceneError(
                        f"{said} and compiling it again did not mend it ({exc}); "
                        "delete that folder or set WARP_CACHE_PATH to another one"
                    ) from None
                raise
        problems: list[str] = []

        def note(_function, path, info, problems=problems) -> None:
            problems.append(f"{path}: {info[1]}")

        shutil.rmtree(damaged, onerror=note)
        if damaged.exists():
            raise SceneError(
                f"{said} and cannot be removed ({problems[0] if problems else '?'}); "
                "delete that folder or set WARP_CACHE_PATH to a writable one"
            )
        removed.add(damaged)  # a cache miss now: compiled again
