"""File output that never destroys: a reader sees the old file or the whole new one.

* A regular file (or a new one) is written to a hidden temporary beside it and renamed over
  it, keeping the old file's permission bits.
* A symbolic link is kept: the file it points to is replaced that way (the link stays a link).
* A special file -- a FIFO, a character or block device, a socket -- is written *through*
  (opened and written in place): renaming over ``/dev/null`` or a pipe would replace it with
  a regular file, and there is no atomic rename for those anyway.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> write_text(d / "out.json", "{}")
>>> (d / "out.json").read_text()
'{}'
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import stat
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

if sys.platform == "win32":  # pragma: no cover -- no advisory locks for concurrent appends there
    fcntl = None
else:
    import fcntl


def _real_target(path: str | os.PathLike) -> Path:
    """Where the bytes end up: ``path`` itself, or the file its symlink chain points to
    (a dangling link's target is created)."""
    target = Path(path)
    if target.is_symlink():
        return Path(os.path.realpath(target))
    return target


def _is_special(target: Path) -> bool:
    """An existing file that is neither regular nor a folder (FIFO, device, socket)."""
    try:
        mode = os.stat(target).st_mode
    except OSError:
        return False
    return not stat.S_ISREG(mode) and not stat.S_ISDIR(mode)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``.

    On any exception (Ctrl-C included) the temporary file is removed and ``path`` is left as
    it was.  ``suffix`` defaults to the target's, so writers that pick a format by extension
    (matplotlib, numpy) still work.  A symlink's target is replaced and the link kept; a
    special file (FIFO, device) is written through; a replaced file keeps its mode.
    """
    target = _real_target(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():  # (errno, strerror): the CLI prints strerror after the path
        if folder.exists():
            raise NotADirectoryError(errno.ENOTDIR, f"{folder} is not a folder", str(path))
        raise FileNotFoundError(errno.ENOENT, f"the folder {folder} does not exist", str(path))
    if target.is_dir():  # os.replace would fail only after the whole file was written
        raise IsADirectoryError(errno.EISDIR, f"{path} is a folder", str(path))
    special = _is_special(target)
    # a special file's folder may be unwritable (/dev): its temporary goes to the system's
    tmp_dir = None if special else folder
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=suffix if suffix is not None else target.suffix, dir=tmp_dir
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if special:
            _write_through(tmp_path, target)
            tmp_path.unlink()
        else:
            os.chmod(tmp_path, _mode_for(target))
            os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise


def _mode_for(target: Path) -> int:
    """The permission bits of the file being replaced; for a new file the usual ``0666``
    less the umask (mkstemp makes its files ``0600``)."""
    try:
        return stat.S_IMODE(os.stat(target).st_mode)
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _write_all(write: Callable[[memoryview], int | None], data: bytes) -> None:
    """Call ``write`` until all of ``data`` is written: an unbuffered write to a pipe,
    socket or device may take only part of it (and says how much)."""
    view = memoryview(data)
    while view:
        written = write(view)
        view = view[written or 0 :]


def _write_through(source: Path, target: Path) -> None:
    """Copy ``source`` into the special file ``target`` (no truncation, no rename)."""
    with open(source, "rb") as src, open(target, "wb", buffering=0) as dst:
        for block in iter(lambda: src.read(1 << 16), b""):
            _write_all(dst.write, block)


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`)."""
    target = _real_target(path)
    if _is_special(target):  # no temporary needed to write into a pipe or device
        with open(target, "wb", buffering=0) as f:
            _write_all(f.write, data)
        return
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes(path, text.encode("utf-8"))


def append_once(path: str | os.PathLike, data: bytes | Callable[[bytes], bytes], tail_bytes: int = 0) -> None:
    """Append ``data`` to ``path`` in one ``O_APPEND`` write, so concurrent writers (several
    CI steps sharing ``$GITHUB_STEP_SUMMARY``) never lose each other's entries: a
    read-then-rewrite would keep only the last.

    ``data`` may be a function of the file's last ``tail_bytes`` bytes (``b""`` for a new or
    special file), e.g. to start with a newline when the file does not end in one.  Reading
    the tail and appending happen under an exclusive ``flock`` where the platform has one:
    without it another writer's half-finished write could be read as the end of the file.
    """
    try:
        fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o666)
        readable = True
    except PermissionError:  # a write-only file: append without looking at its end
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        readable = False
    try:
        if fcntl is not None:
            with contextlib.suppress(OSError):  # a file system without locks: append anyway
                fcntl.flock(fd, fcntl.LOCK_EX)
        if callable(data):
            data = data(_tail(fd, tail_bytes) if readable else b"")
        # a regular file takes it in one write; a pipe may need more
        _write_all(lambda view: os.write(fd, view), data)
    finally:
        os.close(fd)  # closing releases the lock


def lock_path(path: str | os.PathLike) -> Path:
    """The sidecar :func:`exclusive` locks for ``path``: ``.NAME.lock`` beside the file the
    bytes end up in (through a symlink), hidden, and there only while it is held."""
    target = _real_target(path)
    return target.with_name(f".{target.name}.lock")


@contextlib.contextmanager
def exclusive(path: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` for a read-merge-write: two processes updating one
    file (two ``baseline FILE NAME`` runs in a CI matrix) each see the other's result.

    The lock cannot be taken on the file itself: :func:`atomic_path` renames a new file over
    it, and a waiter would then hold a lock on the old, unlinked one.  It is an advisory
    ``flock`` on a sidecar (:func:`lock_path`) that does not linger in the user's tree: the
    holder removes it before letting go, and a waiter that then wakes up on the removed
    sidecar sees that its path names another file (or none) and locks again.  A sidecar left
    by a killed process (``SIGKILL``) is not held by anyone and is taken and removed by the
    next writer.  Special files (a FIFO, a device) are written through, never merged: no lock.
    Without ``fcntl`` (Windows) there is no lock.
    """
    target = _real_target(path)
    if fcntl is None or _is_special(target):
        yield
        return
    sidecar = lock_path(path)
    fd = _lock(sidecar)
    try:
        yield
    finally:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(sidecar)  # before the release: a waiter then finds its file gone
            os.close(fd)


def _lock(sidecar: Path) -> int | None:
    """The descriptor of ``sidecar``, created if need be and exclusively locked, once it is
    the file the path names; None on a file system without locks (the update goes ahead
    unguarded, as a write did before)."""
    while True:
        fd = os.open(sidecar, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)  # interruptible: Ctrl-C unwinds out of the wait
        except OSError:  # ENOLCK, EOPNOTSUPP: no locks here
            os.close(fd)
            with contextlib.suppress(OSError):
                os.unlink(sidecar)
            return None
        except BaseException:
            os.close(fd)
            raise
        held = os.fstat(fd)
        try:
            now = os.stat(sidecar)
        except FileNotFoundError:
            now = None
        if now is not None and (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino):
            return fd
        os.close(fd)  # the previous holder removed it while this one waited: lock anew


def _tail(fd: int, size: int) -> bytes:
    info = os.fstat(fd)
    if size <= 0 or not stat.S_ISREG(info.st_mode):
        return b""
    start = max(0, info.st_size - size)
    return os.pread(fd, info.st_size - start, start)


def dumps_json(obj: Any) -> str:
    """Deterministic JSON: sorted keys, floats that round-trip exactly, non-finite as null."""
    return json.dumps(_finite(obj), indent=2, sort_keys=True, allow_nan=False) + "\n"


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if obj == obj and obj not in (float("inf"), float("-inf")) else None
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return _finite(obj.item())
    return obj
