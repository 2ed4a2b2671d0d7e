"""NVIDIA Warp itself: importing it quietly, choosing a device, and what it prints.

Warp is an optional dependency (``pip install 'constraint-lab[warp]'``): nothing here is
imported until a solver asks for ``backend="warp"``.  Warp's own greeting and per-module load
lines are for Warp's users; ours get one line per module they wait for
(:mod:`.cache`), and a CPU-only machine gets no "Warp CUDA warning" about the driver it does
not have.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from typing import Any

from ...errors import SceneError


def warp_module():
    """``import warp`` (quiet), or :class:`SceneError` saying how to install it."""
    try:
        import warp as wp
    except ImportError as exc:
        raise SceneError(
            f"solver backend 'warp' needs NVIDIA Warp, which is not importable ({exc}); "
            "pip install 'constraint-lab[warp]' (or warp-lang)"
        ) from None
    if not getattr(wp, "_constraint_lab_quiet", False):
        if hasattr(wp, "LOG_WARNING") and hasattr(wp.config, "log_level"):
            wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
        else:  # older Warp
            setattr(wp.config, "quiet", True)  # noqa: B010 (an attribute of older Warps only)
        setattr(wp, "_constraint_lab_quiet", True)  # noqa: B010 (once per process)
    return wp


_NATIVE_STDERR = threading.Lock()


class HeldLines:
    """What :func:`native_stderr` yields: ``no_cuda``, true once Warp found no CUDA device;
    set ``init_failed`` when Warp's initialisation raised, so that our one-line error is not
    followed by Warp's CUDA lines and Warp is not asked again."""

    def __init__(self) -> None:
        self.no_cuda = False
        self.init_failed = False


@contextlib.contextmanager
def native_stderr(wp):
    """Hold back what Warp's native library writes to file descriptor 2 while it looks for a
    CUDA driver, and drop its "Warp CUDA ..." lines when it finds no CUDA device: every
    CPU-only machine would otherwise print "Warp CUDA warning: Could not find or load the
    NVIDIA CUDA driver" (and, asked for ``cuda``, two more "Warp CUDA error" lines beside our
    own one-line error).  Anything else, and everything on a machine with a CUDA device, is
    passed on to stderr as written.  Yields a :class:`HeldLines`."""
    held_lines = HeldLines()
    stream = sys.stderr
    with _NATIVE_STDERR:  # fd 2 is the process's: two threads swapping it would lose it
        try:
            if stream is None:  # pythonw, or a service: nowhere to pass lines on to
                raise OSError
            stream.flush()
            saved = os.dup(2)
        except (OSError, ValueError):  # no stderr at all (or a closed one): nothing to hold back
            yield held_lines
            return
        with tempfile.TemporaryFile() as held:
            os.dup2(held.fileno(), 2)
            try:
                yield held_lines
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                held.seek(0)
                text = held.read().decode("utf-8", "replace")
                if not held_lines.init_failed:
                    try:
                        held_lines.no_cuda = wp.get_cuda_device_count() == 0
                    except Exception:  # Warp's initialisation itself failed: pass everything on
                        pass
                if held_lines.no_cuda or held_lines.init_failed:
                    text = "".join(line for line in text.splitlines(keepends=True) if not line.startswith("Warp CUDA "))
                if text:
                    stream.write(text)
                    stream.flush()


def check_device(device: Any, cache_error) -> str:
    """``device`` as Warp names it (``"cpu"``, ``"cuda:0"``), Warp initialised first, or one
    :class:`SceneError` sentence: the device is not there (with the devices that are), or
    Warp's kernel cache cannot be made (``cache_error(wp, exc, starting=True)``)."""
    wp = warp_module()
    with native_stderr(wp) as held:
        try:
            wp.init()
        except OSError as exc:  # its kernel cache cannot be made (read-only home, a file in the way)
            held.init_failed = True
            raise cache_error(wp, exc, starting=True) from None
        try:
            return str(wp.get_device(device))
        except Exception:  # Warp raises ValueError / RuntimeError for an unknown device
            available = ", ".join(str(x) for x in wp.get_devices())
    asked_cuda = str(device).startswith("cuda")
    why = "; Warp found no CUDA device or driver on this machine" if asked_cuda and held.no_cuda else ""
    raise SceneError(f"solver device {device!r} is not a Warp device here (available: {available}{why})")
