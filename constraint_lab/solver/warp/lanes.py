"""SIMD lanes for the CPU walks: ``LANES`` instances of one block at a time.

The instances of a block are independent -- a color's and a Gauss-Seidel run's share no
particle; Jacobi's read the start-of-sweep positions and write only their own corrections --
so a thread may project several at once.  One Warp thread per instance keeps every instance in
scalar registers: on the CPU, LLVM then packs the operations of one instance (at most two
wide, docs/performance.md), and the square roots and divisions of a finite difference run one
at a time.  Here ``LANES`` consecutive instances of a span go through the same code in the
lanes of clang vectors (``ext_vector_type``), like Box2D's wide solver: one ``vsqrtpd`` serves
eight instances.

The code is the scalar kernel's own: the ``@wp.func`` s of :mod:`.device` (the projection, the
violation) and everything they call, the user's trace included, are translated statement by
statement (:mod:`.translate`) into a ``wp.func_native`` snippet, framed by the loops of
``native/lanes.h``.  The scalar code stays beside it and takes the rest of a span (fewer than
``LANES`` instances), a group whose instances share a particle (serial Gauss-Seidel walks a
batch as one span across its runs), every multi-row constraint, whatever the translation has
no form for, and everything on CUDA (where the snippet is a no-op: a GPU thread is one
instance already).  ``tests/solver/warp/test_lanes.py`` holds the two to the same bits,
instance by instance (the A/B check); ``CONSTRAINT_LAB_WARP_LANES=0`` runs the scalar kernels
alone.
"""

import functools
import os
from pathlib import Path

from ...codegen.program import CodegenError
from ...errors import SceneError
from .device import projection, violation
from .kinds import Kind, solve_struct
from .runtime import warp_module
from .translate import INT, PY, LaneTranslation, LaneType, Value

wp = warp_module()

LANES = 8
"""Instances per lane vector: eight doubles fill an AVX-512 register (two AVX2 ones)."""

LANES_ENV = "CONSTRAINT_LAB_WARP_LANES"

FRAME = Path(__file__).with_name("native") / "lanes.h"


def lanes_enabled() -> bool:
    """``$CONSTRAINT_LAB_WARP_LANES``: ``0`` runs the scalar kernel alone (the A/B check of a
    suspected lane bug: the positions must not change, bit for bit), ``1`` or unset the lanes;
    anything else is a :class:`SceneError` naming the variable."""
    text = os.environ.get(LANES_ENV, "").strip()
    if text not in ("", "0", "1"):
        raise SceneError(
            f"{LANES_ENV} must be 0 (the scalar kernels alone) or 1 (SIMD lanes, the default), got {text!r}"
        )
    return text != "0"


@functools.cache
def frame() -> dict[str, str]:
    """The sections of ``native/lanes.h`` by name."""
    sections: dict[str, list[str]] = {}
    name = None
    for line in FRAME.read_text().splitlines():
        if line.startswith("//@@ "):
            name = line[5:].strip()
            sections[name] = []
        elif name is not None:
            sections[name].append(line)
    return {k: "\n".join(v) for k, v in sections.items()}


def _snippet(translation: LaneTranslation, section: str, math: str, fields: dict[str, str], on_cuda: str) -> str:
    """The whole ``wp.func_native`` snippet of the frame's ``section`` around ``math``: a no-op
    on CUDA, the prelude, the types and helpers the translation needs, its lambdas."""
    parts = [
        _fill("guard", ON_CUDA=on_cuda),
        _fill("prelude"),
        *_types(translation),
        *(_fill("lanewise", NAME=name, PARAMS=", ".join(f"V a{k}" for k in range(n)),
                ARGS=", ".join(f"a{k}[l]" for k in range(n))) for name, n in _lanewise(translation.helpers)),
        *translation.lambdas,
        _fill(section, MATH=math, **fields),
        _fill("end"),
    ]  # fmt: skip
    return "\n".join(parts) + "\n"


def _fill(section: str, **values: str) -> str:
    """A section of ``native/lanes.h`` with its ``@NAME@`` s filled in."""
    text = frame()[section]
    for key, value in {"LANES": str(LANES), **values}.items():
        text = text.replace(f"@{key}@", value)
    return text


def _types(translation: LaneTranslation) -> list[str]:
    """The vector structs (``LV<n>`` of floats, ``LI<n>`` of ints), then the tuples of results."""
    vectors = sorted(k for k in translation.vectors if k[0] != "tuple")
    tuples = sorted((k for k in translation.vectors if k[0] == "tuple"), key=str)
    out = [
        _fill("vector", TYPE=LaneType("vec", True, n, elem).cpp, LANE="V" if elem == "float" else "VI", N=str(n))
        for elem, n in vectors
    ]
    for _, items in tuples:
        members = " ".join(f"{item.cpp} m{k};" for k, item in enumerate(items))
        out.append(_fill("tuple", TYPE=LaneType("tuple", True, items=items).cpp, MEMBERS=members))
    return out


def _lanewise(used: set[str]) -> list[tuple[str, int]]:
    """The Warp functions taken lane by lane, ``(name, arity)``, from the helpers used."""
    return [(key.split("/")[0], int(key.split("/")[1])) for key in sorted(used - {"where"})]


def _arguments(kind: Kind) -> tuple[Value, Value]:
    """The translated arguments every top-level function takes: the batch and solve structs,
    by name (the snippet's own arguments)."""
    return (
        Value("b", LaneType(PY), kind.Batch),
        Value("s", LaneType(PY), solve_struct(kind.d, kind.F)),
    )


@functools.cache
def lane_projection(kind: Kind, method: str):
    """``lanes_project(simultaneous, span, b, s) -> int`` of ``kind`` and ``method``, or
    ``None`` where the lanes cannot say it (its scalar code then projects every instance)."""
    if kind.rows != 1:
        return None  # vector-valued rows are solved per instance
    translation = LaneTranslation(kind.name)
    b, s = _arguments(kind)
    try:
        math = translation.call(
            projection(kind, method, False),
            [Value("i", LaneType(INT, True)), Value("simultaneous", LaneType(INT, False)), b, s],
        )
    except CodegenError:
        return None
    rotate = ", ".join(str((lane + 1) % LANES) for lane in range(LANES))
    snippet = _snippet(translation, "projection", math.code, {"ARITY": str(kind.arity), "ROTATE": rotate}, "span[0]")
    Solve = solve_struct(kind.d, kind.F)

    @wp.func_native(snippet)
    def lanes_project(simultaneous: int, span: wp.vec2i, b: kind.Batch, s: Solve) -> int: ...  # type: ignore[empty-body, name-defined, valid-type]

    return lanes_project


@functools.cache
def lane_violation(kind: Kind):
    """``lanes_residual(b, s, out, slot) -> int``: the largest violation of a thread's share
    ``LANES`` instances at a time into ``out[slot]``, returning the first instance left for the
    scalar loop; ``None`` where the lanes cannot say it."""
    if kind.rows != 1:
        return None
    translation = LaneTranslation(kind.name)
    b, s = _arguments(kind)
    try:
        math = translation.call(violation(kind), [Value("i", LaneType(INT, True)), b, s])
    except CodegenError:
        return None
    translation.helpers.add("max/2")
    snippet = _snippet(translation, "residual", math.code, {}, "b.share[0]")
    Solve = solve_struct(kind.d, kind.F)

    @wp.func_native(snippet)
    def lanes_residual(b: kind.Batch, s: Solve, out: wp.array(dtype=kind.F), slot: int) -> int: ...  # type: ignore[empty-body, name-defined, valid-type]

    return lanes_residual
