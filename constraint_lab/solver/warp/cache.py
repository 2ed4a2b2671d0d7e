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

:func:`ensure_loaded` loads (compiling where needed) the module of each kernel a solver
records, before anything moves, so that a failure is one sentence, not a traceback from the
middle of a launch: a cache that cannot be written, a damaged entry (an object file cut short,
a metadata file that is not JSON or is gone: removed and compiled again, once).
"""

from __future__ import annotations

import contextlib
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

from ...errors import BackendError, SceneError
from ...io import fcntl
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


def cache_error(wp, exc: OSError, *, starting: bool = False) -> BackendError:
    """One sentence for Warp's kernel cache (``$WARP_CACHE_PATH``, else ``~/.cache/warp``)
    failing on the file system: it cannot be made (``starting``: Warp's initialisation; a
    file in the way, a read-only home) or written (the first compile: a read-only disk, no
    permission, no space left)."""
    folder = getattr(wp.config, "kernel_cache_dir", None) or exc.filename or "(unknown)"
    doing, fails = ("start Warp", "made") if starting else ("compile its kernels", "written")
    return BackendError(
        f"the warp backend cannot {doing}: Warp's kernel cache {folder} cannot be {fails} "
        f"({exc.strerror or exc}); set WARP_CACHE_PATH to a writable folder and run again"
    )


def write_error(wp, exc: OSError) -> BackendError:
    """A file the first compile could not write: in Warp's kernel cache, :func:`cache_error`;
    elsewhere (a temporary folder of Warp's) one sentence naming that file."""
    cache = getattr(wp.config, "kernel_cache_dir", None)
    name = exc.filename
    if name is None or (cache and Path(os.path.abspath(name)).is_relative_to(os.path.abspath(cache))):
        return cache_error(wp, exc)
    return BackendError(
        f"the warp backend cannot compile its kernels: {name} cannot be written ({exc.strerror or exc})"
    )


UNWRITABLE = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.ENOTDIR}
"""The errors of a kernel cache that cannot be written (a read-only or full disk, a quota,
a file-size limit, no permission, a file in the way)."""

LABELS: dict[str, str] = {}
"""Kernel name -> what it is for, in words (what a compile says it compiles)."""


def kernel_label(kernel) -> str:
    return LABELS.get(kernel.key, kernel.key)


_LOADED: set[tuple[str, str]] = set()


def ensure_loaded(kernel, device: str, what: str) -> None:
    """The module of ``kernel`` loaded on ``device``, compiled first where Warp's kernel cache
    lacks it -- the compile reported to :mod:`..compile_log` as ``what`` (a notice or the
    command line's line per kernel, and the count of compiles).

    A kernel's module is named by the hash of its code, so its folders in the cache tell
    whether it was compiled before.  Loading holds a lock of that module (a file beside its
    folders), so another process compiling it at the same time is waited for, never taken
    for damage; a module that is there but does not load -- an object file cut short by a
    full disk or a killed process, a metadata file that is not JSON or is gone, a CUDA binary
    that is not one -- is a cache miss: its folders are removed and it is compiled again,
    once (:func:`mend`).  A cache that cannot be written is one sentence (exit 2)."""
    module = kernel.module
    key = (module.name, str(device))
    if key in _LOADED:
        return
    wp = warp_module()
    cache = str(getattr(wp.config, "kernel_cache_dir", "") or "")
    with _module_lock(cache, module.name):
        try:
            _load(wp, module, device, what, cache)
        except Exception as exc:  # Warp raises bare Exceptions (and JSON, OS errors) for a module it cannot load
            if isinstance(exc, OSError) and exc.errno in UNWRITABLE:
                raise write_error(wp, exc) from None
            folders = module_folders(cache, module.name)
            if not folders:
                raise
            mend(folders, exc)
            try:
                _load(wp, module, device, what, cache)
            except Exception as again:
                if isinstance(again, OSError) and again.errno in UNWRITABLE:
                    raise write_error(wp, again) from None
                raise BackendError(
                    f"{_damaged(folders[0])} and compiling it again did not mend it ({_reason(again)}); "
                    "delete that folder or set WARP_CACHE_PATH to another one"
                ) from None
    _LOADED.add(key)


def _load(wp, module, device: str, what: str, cache: str) -> None:
    cached = bool(module_folders(cache, module.name))
    timer = None if cached else compile_log.started(what, cache)
    start = time.perf_counter()
    try:
        if hasattr(module, "mark_modified") and getattr(module, "failed_builds", None):
            module.mark_modified()  # a failed build is remembered per module: forget it to build again
        wp.load_module(module, device=device)
    finally:
        if not cached:
            compile_log.finished(what, cache, time.perf_counter() - start, timer)


def module_folders(cache: str, name: str) -> list[Path]:
    """The folders of module ``name`` in Warp's kernel cache ``cache`` (``wp_<name>_<hash>``;
    not the build folders of a compile under way, ``..._p<pid>_t<tid>``, nor a link)."""
    if not cache:
        return []
    pattern = re.compile(rf"wp_{re.escape(name)}_[0-9a-f]+")
    try:
        found = [p for p in Path(cache).glob(f"wp_{name}_*") if pattern.fullmatch(p.name)]
        return sorted(p.resolve() for p in found if p.is_dir() and not p.is_symlink())
    except OSError:
        return []


def mend(folders: list[Path], exc: BaseException) -> None:
    """Remove a damaged module's folders (it is compiled again next), or one sentence saying
    they cannot be removed."""
    problems: list[str] = []

    def note(_function, path, info) -> None:
        problems.append(f"{path}: {info[1]}")

    for folder in folders:
        shutil.rmtree(folder, onerror=note)
        if folder.exists():
            raise BackendError(
                f"{_damaged(folder)} and cannot be removed ({problems[0] if problems else '?'}); "
                "delete that folder or set WARP_CACHE_PATH to a writable one"
            )


def _damaged(folder: Path) -> str:
    return f"the warp backend cannot load its compiled kernels: {folder} in Warp's kernel cache is damaged"


def _reason(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())[:300]


@contextlib.contextmanager
def _module_lock(cache: str, name: str):
    """An exclusive advisory lock of module ``name`` in the cache (``wp_<name>.lock``, a small
    file kept there); none where the platform or the file system has no locks."""
    if fcntl is None or not cache or not os.path.isdir(cache):
        yield
        return
    try:
        fd = os.open(os.path.join(cache, f"wp_{name}.lock"), os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        yield  # a read-only cache: the load says so
        return
    try:
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock
