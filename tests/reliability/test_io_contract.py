"""The contract of ``constraint_lab.io`` (its docstrings, docs/errors.md "Files"), function by
function and in-process: where the temporary goes and what it is called, the mode a file
gets, symlink chains, special files, the tail ``append_once`` reads and the lock it holds,
and ``dumps_json``'s exact format.  Every file and FIFO is made in a temporary folder."""

from __future__ import annotations

import errno
import fcntl
import json
import math
import os
import stat
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from reliability_helpers import read_fifo

from constraint_lab import io as cio
from constraint_lab.io import append_once, atomic_path, dumps_json, write_bytes, write_text

needs_fifo = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def umasked(mode: int = 0o666) -> int:
    umask = os.umask(0)
    os.umask(umask)
    return mode & ~umask


# -- atomic_path: the hidden temporary beside the target --------------------------------------


def test_the_temporary_is_hidden_beside_the_target_and_named_after_it(tmp_path):
    with atomic_path(tmp_path / "report.json") as tmp:
        assert tmp.parent == tmp_path
        assert tmp.name.startswith(".report.json.") and tmp.name.endswith(".json")
        assert tmp.exists()  # made by mkstemp, empty, for writers that want a path
        tmp.write_text("new")
    assert listing(tmp_path) == ["report.json"]
    assert (tmp_path / "report.json").read_text() == "new"


def test_an_explicit_suffix_is_the_temporary_s(tmp_path):
    with atomic_path(tmp_path / "film", suffix=".mp4") as tmp:
        assert tmp.suffix == ".mp4" and tmp.name.startswith(".film.")
        tmp.write_bytes(b"x")
    with atomic_path(tmp_path / "film.gif", suffix="") as tmp:
        assert not tmp.name.endswith(".gif")
        tmp.write_bytes(b"y")
    assert listing(tmp_path) == ["film", "film.gif"]


def test_a_relative_path_in_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with atomic_path("out.txt") as tmp:
        assert tmp.resolve().parent == tmp_path.resolve()
        tmp.write_text("here")
    write_text("other.txt", "too")
    assert (tmp_path / "out.txt").read_text() == "here" and (tmp_path / "other.txt").read_text() == "too"


def test_an_unwritten_temporary_still_replaces_the_target(tmp_path):
    """The temporary exists from the start: a writer that writes nothing leaves an empty file."""
    target = tmp_path / "t.txt"
    target.write_text("old")
    with atomic_path(target):
        pass
    assert target.read_text() == "" and listing(tmp_path) == ["t.txt"]


@pytest.mark.parametrize("mode", [0o600, 0o640, 0o444, 0o755])
def test_the_replaced_file_keeps_its_mode_through_atomic_path(tmp_path, mode):
    target = tmp_path / "old.bin"
    target.write_bytes(b"old")
    target.chmod(mode)
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"new")
    assert stat.S_IMODE(os.stat(target).st_mode) == mode and target.read_bytes() == b"new"


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_a_new_file_gets_0666_less_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        write_bytes(tmp_path / "new.bin", b"1")
        with atomic_path(tmp_path / "new2.bin") as tmp:
            tmp.write_bytes(b"2")
        assert os.umask(umask) == umask  # the umask itself is left as it was
    finally:
        os.umask(old)
    for name in ("new.bin", "new2.bin"):
        assert stat.S_IMODE(os.stat(tmp_path / name).st_mode) == 0o666 & ~umask


@pytest.mark.parametrize(
    "where, error, code",
    [
        ("missing/out.json", FileNotFoundError, errno.ENOENT),
        ("afile/out.json", NotADirectoryError, errno.ENOTDIR),
        ("adir", IsADirectoryError, errno.EISDIR),
    ],
)
def test_a_bad_destination_is_an_oserror_naming_the_path(tmp_path, where, error, code):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    dest = tmp_path / where
    with pytest.raises(error) as info:
        with atomic_path(dest):
            pytest.fail("never yields")
    assert info.value.errno == code and info.value.filename == str(dest)
    assert listing(tmp_path) == ["adir", "afile"]


def test_a_symlink_to_a_folder_is_a_folder(tmp_path):
    (tmp_path / "adir").mkdir()
    (tmp_path / "link").symlink_to("adir")
    with pytest.raises(IsADirectoryError):
        write_text(tmp_path / "link", "x")
    assert (tmp_path / "link").is_symlink() and listing(tmp_path / "adir") == []


# -- symbolic links ---------------------------------------------------------------------------


def test_a_symlink_chain_replaces_the_last_target_beside_it(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    real = tmp_path / "b" / "real.json"
    real.write_text("old")
    real.chmod(0o640)
    (tmp_path / "a" / "hop.json").symlink_to(real)
    link = tmp_path / "link.json"
    link.symlink_to(Path("a") / "hop.json")
    with atomic_path(link) as tmp:
        assert tmp.parent == real.parent  # the temporary is beside the file replaced
        assert tmp.name.startswith(".real.json.")
        tmp.write_text("new")
    assert real.read_text() == "new" and stat.S_IMODE(os.stat(real).st_mode) == 0o640
    assert link.is_symlink() and (tmp_path / "a" / "hop.json").is_symlink()
    assert listing(tmp_path / "a") == ["hop.json"] and listing(tmp_path / "b") == ["real.json"]
    assert listing(tmp_path) == ["a", "b", "link.json"]


def test_a_dangling_link_into_another_folder_creates_its_target_there(tmp_path):
    (tmp_path / "out").mkdir()
    link = tmp_path / "latest.json"
    link.symlink_to(tmp_path / "out" / "made.json")
    write_bytes(link, b"made")
    assert link.is_symlink() and (tmp_path / "out" / "made.json").read_bytes() == b"made"
    assert stat.S_IMODE(os.stat(tmp_path / "out" / "made.json").st_mode) == umasked()


def test_a_dangling_link_into_a_missing_folder_is_refused(tmp_path):
    link = tmp_path / "latest.json"
    link.symlink_to(tmp_path / "nowhere" / "made.json")
    with pytest.raises(FileNotFoundError):
        write_text(link, "x")
    assert link.is_symlink() and listing(tmp_path) == ["latest.json"]


# -- special files ----------------------------------------------------------------------------


def _system_temporaries(name: str) -> set[str]:
    return {p for p in os.listdir(tempfile.gettempdir()) if p.startswith(f".{name}.")}


@needs_fifo
def test_a_special_file_s_temporary_is_in_the_system_folder_and_removed(tmp_path):
    fifo = tmp_path / "pipe-x1.bin"
    os.mkfifo(fifo)
    before = _system_temporaries(fifo.name)
    got: list[bytes] = []
    r = read_fifo(fifo, got)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing on stderr (no buffering warning either)
        with atomic_path(fifo) as tmp:
            assert Path(tempfile.gettempdir()).resolve() == tmp.resolve().parent
            assert tmp.name.startswith(".pipe-x1.bin.") and tmp.suffix == ".bin"
            tmp.write_bytes(b"through")
    r.join(10)
    assert got == [b"through"] and stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert _system_temporaries(fifo.name) == before and listing(tmp_path) == [fifo.name]


@needs_fifo
def test_a_failed_write_to_a_special_file_removes_its_temporary(tmp_path):
    fifo = tmp_path / "pipe-x2"
    os.mkfifo(fifo)
    before = _system_temporaries(fifo.name)
    with pytest.raises(RuntimeError):
        with atomic_path(fifo) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError
    assert not tmp.exists() and _system_temporaries(fifo.name) == before
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


@needs_fifo
def test_a_link_to_a_fifo_is_written_through(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    (tmp_path / "link").symlink_to("pipe")
    got: list[bytes] = []
    r = read_fifo(fifo, got)
    write_text(tmp_path / "link", "via the link")
    r.join(10)
    assert got == [b"via the link"]
    assert (tmp_path / "link").is_symlink() and stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert listing(tmp_path) == ["link", "pipe"]


@needs_fifo
def test_write_bytes_writes_a_special_file_once_and_directly(tmp_path, monkeypatch):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    monkeypatch.setattr(cio, "atomic_path", lambda *a, **k: pytest.fail("no temporary for a FIFO"))
    got: list[bytes] = []
    r = read_fifo(fifo, got)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing on stderr (no buffering warning either)
        write_bytes(fifo, b"x" * 200_000)  # larger than a pipe's buffer
    r.join(10)
    assert got == [b"x" * 200_000]


def test_what_counts_as_special(tmp_path):
    (tmp_path / "f").write_text("x")
    (tmp_path / "d").mkdir()
    assert not cio._is_special(tmp_path / "f")
    assert not cio._is_special(tmp_path / "d")
    assert not cio._is_special(tmp_path / "missing")
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "p")
        assert cio._is_special(tmp_path / "p")


# -- append_once ------------------------------------------------------------------------------


def test_append_once_creates_a_new_file_with_the_usual_mode(tmp_path):
    seen = []
    append_once(tmp_path / "new.md", lambda tail: seen.append(tail) or b"first\n", tail_bytes=10)
    append_once(tmp_path / "new.md", b"second\n")
    assert seen == [b""]
    assert (tmp_path / "new.md").read_bytes() == b"first\nsecond\n"
    assert stat.S_IMODE(os.stat(tmp_path / "new.md").st_mode) == umasked()


@pytest.mark.parametrize(
    "tail_bytes, expected",
    [
        (1, b"f"),
        (3, b"def"),
        (6, b"abcdef"),
        (7, b"abcdef"),
        (1000, b"abcdef"),
        (0, b""),
        (-3, b""),
    ],
)
def test_append_once_passes_the_last_tail_bytes(tmp_path, tail_bytes, expected):
    path = tmp_path / "summary.md"
    path.write_bytes(b"abcdef")
    seen = []
    append_once(path, lambda tail: seen.append(tail) or b"+", tail_bytes=tail_bytes)
    assert seen == [expected]
    assert path.read_bytes() == b"abcdef+"


def test_append_once_reads_no_tail_unless_asked(tmp_path):
    path = tmp_path / "summary.md"
    path.write_bytes(b"no newline at the end")
    seen = []
    append_once(path, lambda tail: seen.append(tail) or b"!")
    assert seen == [b""] and path.read_bytes() == b"no newline at the end!"


def test_append_once_keeps_what_was_there(tmp_path):
    path = tmp_path / "s.md"
    path.write_bytes(b"# one\n")
    append_once(path, b"# two\n")
    append_once(path, lambda tail: (b"" if tail.endswith(b"\n") else b"\n") + b"# three", tail_bytes=1)
    append_once(path, lambda tail: (b"" if tail.endswith(b"\n") else b"\n") + b"# four\n", tail_bytes=1)
    assert path.read_bytes() == b"# one\n# two\n# three\n# four\n"


def test_append_once_holds_an_exclusive_lock_while_it_reads_the_tail(tmp_path):
    path = tmp_path / "s.md"
    path.write_bytes(b"x")
    held = []

    def probe(tail: bytes) -> bytes:
        fd = os.open(path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            held.append(False)
        except BlockingIOError:
            held.append(True)
        finally:
            os.close(fd)
        return b"y"

    append_once(path, probe, tail_bytes=1)
    assert held == [True]
    fd = os.open(path, os.O_RDONLY)  # released once done
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        os.close(fd)
    assert path.read_bytes() == b"xy"


def test_append_once_to_a_write_only_file_does_not_read_it(tmp_path, monkeypatch):
    """Opening for reading is refused (a write-only file): append without looking at its end."""
    path = tmp_path / "s.md"
    path.write_bytes(b"old end")
    real_open = os.open

    def refuse_reading(p, flags, *args):
        if flags & os.O_RDWR:
            raise PermissionError(errno.EACCES, "Permission denied", str(p))
        return real_open(p, flags, *args)

    monkeypatch.setattr(os, "open", refuse_reading)
    seen = []
    append_once(path, lambda tail: seen.append(tail) or b"+new", tail_bytes=100)
    monkeypatch.undo()
    assert seen == [b""] and path.read_bytes() == b"old end+new"


@needs_fifo
def test_append_once_to_a_fifo_sees_no_tail_and_writes_everything(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    r = read_fifo(fifo, got)
    seen = []
    payload = bytes(range(256)) * 1000  # 256 kB: a pipe takes it in several writes
    append_once(fifo, lambda tail: seen.append(tail) or payload, tail_bytes=100)
    r.join(10)
    assert seen == [b""] and got == [payload]


def test_append_once_writes_until_everything_is_written(tmp_path, monkeypatch):
    path = tmp_path / "s.md"
    real_write = os.write
    calls = []

    def short_write(fd, data):
        calls.append(len(data))
        return real_write(fd, bytes(data[:3]))

    monkeypatch.setattr(os, "write", short_write)
    append_once(path, b"0123456789")
    monkeypatch.undo()
    assert path.read_bytes() == b"0123456789" and calls == [10, 7, 4, 1]


# -- dumps_json -------------------------------------------------------------------------------


def test_dumps_json_exact_format():
    text = dumps_json({"b": 1, "a": [1.5, (2, 3)], "c": {"y": None, "x": True}})
    assert text == (
        '{\n  "a": [\n    1.5,\n    [\n      2,\n      3\n    ]\n  ],\n  "b": 1,\n'
        '  "c": {\n    "x": true,\n    "y": null\n  }\n}\n'
    )


def test_dumps_json_non_finite_anywhere_is_null():
    obj = {
        "neg": -math.inf,
        "pos": math.inf,
        "nan": math.nan,
        "deep": [{"t": (np.float64(-np.inf), np.float32(np.nan))}],
        "ok": -0.0,
        "big": 1.7976931348623157e308,
    }
    data = json.loads(dumps_json(obj))
    assert data == {
        "neg": None,
        "pos": None,
        "nan": None,
        "deep": [{"t": [None, None]}],
        "ok": -0.0,
        "big": 1.7976931348623157e308,
    }


def test_dumps_json_keys_become_strings_and_numpy_scalars_python_values():
    data = json.loads(dumps_json({1: np.int64(7), (2.5): np.bool_(True), "s": np.str_("x"), "arr": [np.float16(0.5)]}))
    assert data == {"1": 7, "2.5": True, "s": "x", "arr": [0.5]}
    with pytest.raises(TypeError):  # not silently stringified: an array is not a scalar
        dumps_json({"a": object()})


def test_short_writes_to_a_special_file_lose_nothing(tmp_path, monkeypatch):
    """An unbuffered write to a pipe or device may take only part of the data: every write
    path into a special file keeps writing until all of it is there."""
    import constraint_lab.io as cio

    taken: list[bytes] = []

    class Trickle:  # a device that takes at most 7 bytes a call
        def __init__(self, *a, **k):
            pass

        def write(self, view):
            chunk = bytes(view[:7])
            taken.append(chunk)
            return len(chunk)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    data = bytes(range(256)) * 3
    target = tmp_path / "dev"
    target.write_bytes(b"")
    monkeypatch.setattr(cio, "_is_special", lambda p: True)
    real_open = open

    def fake_open(path, mode="r", *args, **kwargs):
        return Trickle() if "w" in mode else real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr("builtins.open", fake_open)
    cio.write_bytes(target, data)
    assert b"".join(taken) == data and max(map(len, taken)) == 7
    taken.clear()
    source = tmp_path / "src"
    monkeypatch.setattr("builtins.open", real_open)
    source.write_bytes(data)
    monkeypatch.setattr("builtins.open", fake_open)
    cio._write_through(source, target)
    assert b"".join(taken) == data


# -- exclusive: the read-merge-write lock -----------------------------------------------------

_INCREMENT = """
import json, sys
from pathlib import Path
from constraint_lab.io import exclusive, write_text

path = Path(sys.argv[1])
for _ in range(int(sys.argv[2])):
    with exclusive(path):
        count = json.loads(path.read_text())["count"] if path.exists() else 0
        write_text(path, json.dumps({"count": count + 1}))
"""


def test_exclusive_serializes_read_merge_writes_of_real_processes(tmp_path):
    """Four processes each read-increment-write one file 40 times under the lock: no update is
    lost (without it most are), and no sidecar or temporary is left in the folder."""
    import subprocess
    import sys

    path = tmp_path / "counter.json"
    procs = [
        subprocess.Popen([sys.executable, "-c", _INCREMENT, str(path), "40"], stderr=subprocess.PIPE, text=True)
        for _ in range(4)
    ]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0, 0], errors
    assert json.loads(path.read_text()) == {"count": 160}
    assert listing(tmp_path) == ["counter.json"]


def test_exclusive_holds_the_sidecar_and_removes_it_when_done(tmp_path):
    path = tmp_path / "b.json"
    sidecar = cio.lock_path(path)
    assert sidecar == tmp_path / ".b.json.lock"
    with cio.exclusive(path):
        fd = os.open(sidecar, os.O_RDONLY)
        try:
            with pytest.raises(BlockingIOError):
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        finally:
            os.close(fd)
    assert listing(tmp_path) == []


def test_exclusive_takes_and_removes_a_sidecar_left_by_a_killed_process(tmp_path):
    path = tmp_path / "b.json"
    cio.lock_path(path).write_text("")  # SIGKILL while holding it: the lock went, the file stayed
    with cio.exclusive(path):
        write_text(path, "{}")
    assert listing(tmp_path) == ["b.json"]


def test_exclusive_locks_beside_a_symlink_s_target(tmp_path):
    (tmp_path / "real").mkdir()
    link = tmp_path / "b.json"
    link.symlink_to(tmp_path / "real" / "b.json")
    assert cio.lock_path(link) == tmp_path / "real" / ".b.json.lock"


@needs_fifo
def test_exclusive_takes_no_lock_on_a_special_file(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with cio.exclusive(fifo):
        assert listing(tmp_path) == ["pipe"]


def test_exclusive_goes_ahead_where_the_file_system_has_no_locks(tmp_path, monkeypatch):
    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(cio.fcntl, "flock", no_locks)
    with cio.exclusive(tmp_path / "b.json"):
        write_text(tmp_path / "b.json", "{}")
    assert listing(tmp_path) == ["b.json"]
