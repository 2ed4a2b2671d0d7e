"""A constraint type in one dimension as the device sees it: its trace and its types.

A :class:`Kind` holds what every kernel of one constraint type and dimension shares: the
user's traced error function as Warp ``@wp.func`` s (``value``, ``value_and_gradient``: the
only generated text of the backend, printed by :mod:`constraint_lab.codegen.warp_module` and
loaded from its file by :mod:`.cache`), the shapes (``arity``, ``d``, ``rows``, ``N = arity *
d`` coordinates) and the vector types of the flat layout, and :attr:`Kind.Batch`, the struct
of one batch's device arrays.  Every array is 1D, of one vector per point (positions) or per
instance (indices, params, multipliers): Warp's CPU code generator then specialises a kernel
to unit strides (its "linear contiguous" path), which LLVM optimises far better than the
strided loop a 2D array forces, and one access per vector carries one index computation, not
one per component (docs/performance.md).
"""

from __future__ import annotations

import functools
import weakref
from dataclasses import dataclass
from typing import Any

from ...errors import NotTraceable
from .cache import load_source, stem_of
from .runtime import warp_module


def make_struct(name: str, fields: dict[str, Any]):
    """A Warp struct type of ``fields`` (name -> Warp type), in a module of its own."""
    wp = warp_module()
    cls = type(name, (), {"__annotations__": dict(fields), "__module__": __name__, "__qualname__": name})
    return wp.struct(cls, module="unique")


@functools.cache
def vector(length: int, dtype) -> Any:
    return warp_module().types.vector(length=length, dtype=dtype)


@functools.cache
def batch_struct(arity: int, d: int, rows: int, n_params: int, F) -> Any:
    """The device arrays of one batch (see :class:`Kind`), shared by every kind of this
    layout.  ``spans`` and ``share`` are one thread's: its ``(start, stop)`` of every block,
    and of the batch's instances (the residual's share); ``serial`` says the batch is walked
    as one span across runs (serial Gauss-Seidel), so neighbours in it may share a particle."""
    wp = warp_module()
    return make_struct(
        f"Batch_{arity}x{d}_r{rows}_p{n_params}_{F.__name__}",
        {
            "spans": wp.array(dtype=wp.vec2i),
            "share": wp.vec2i,
            "serial": int,  # 1: one span across runs of instances that may share particles
            "idx": wp.array(dtype=vector(arity, wp.int32)),
            "prm": wp.array(dtype=vector(max(n_params, 1), F)),
            "comp": wp.array(dtype=F),
            "lam": wp.array(dtype=vector(rows, F)),
            "scale": wp.array(dtype=F),
            "own": wp.array(dtype=F),  # Jacobi on the CPU: the instances' own corrections
        },
    )


@dataclass(frozen=True, eq=False)
class Kind:
    """One constraint type in ``d`` dimensions (see the module docstring)."""

    name: str
    arity: int
    d: int
    rows: int
    n_params: int
    inequality: bool
    trace: Any  # the loaded module of the trace: cl_value, cl_value_and_gradient, cl_x ...
    F: Any  # the float type of the engine (wp.float64)

    @property
    def N(self) -> int:
        return self.arity * self.d

    @property
    def stem(self) -> str:
        """The kind in a kernel's name (``distance_3d``): what Warp's cache folders and our
        compile messages show."""
        return f"{stem_of(self.name)}_{self.d}d"

    @property
    def key(self) -> tuple:
        """What kernels built for this kind depend on (the trace's module is named by the hash
        of its source)."""
        return (self.trace.__name__, self.arity, self.d, self.rows, self.n_params, self.inequality, self.F)

    @property
    def value(self):
        return self.trace.cl_value

    @property
    def value_and_gradient(self):
        return self.trace.cl_value_and_gradient

    @property
    def Vx(self):
        return self.trace.cl_x

    @property
    def Vp(self):
        return self.trace.cl_p

    @property
    def Vc(self):
        return self.trace.cl_c

    @property
    def Vgrad(self):
        return self.trace.cl_grad

    @property
    def Vw(self):
        return vector(self.arity, self.F)

    @property
    def Vq(self):
        return vector(self.arity, warp_module().int32)

    @property
    def Vpt(self):
        return vector(self.d, self.F)

    @property
    def Batch(self):
        return batch_struct(self.arity, self.d, self.rows, self.n_params, self.F)


_KINDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""Per constraint object and dimension, its :class:`Kind`: printing the trace is the slow part
of building a solver once the kernels are in Warp's cache."""


def kind_of(constraint, d: int) -> Kind:
    """The :class:`Kind` of ``constraint`` in ``d`` dims; raises :class:`NotTraceable` naming
    the constraint, the reason, and that numpy runs it."""
    from ...codegen.warp_module import make, trace_module

    known = _KINDS.setdefault(constraint, {})
    if d in known:
        return known[d]
    try:
        kernel = make(constraint, d, "cl")
        source = trace_module(kernel)
    except NotTraceable as exc:
        reason = getattr(exc, "reason", str(exc))
        raise NotTraceable(
            constraint.name,
            f"{reason}. The warp backend compiles the traced error function; the numpy backend "
            "(backend='numpy') runs this constraint as it is",
        ) from None
    wp = warp_module()
    known[d] = Kind(
        name=constraint.name,
        arity=constraint.arity,
        d=d,
        rows=constraint.rows_for(d),
        n_params=kernel.n_params,
        inequality=constraint.kind == "inequality",
        trace=load_source(source, f"{stem_of(constraint.name)}_{d}d"),
        F=wp.float64,
    )
    return known[d]


@functools.cache
def solve_struct(d: int, F) -> Any:
    """What every projection of a plan reads besides its batch: the positions (one vector per
    point: the same memory as the flat state the steps work on), inverse masses, ``1/h^2``,
    the relative FD step, whether the scheme's per-instance factors apply (``scaled``:
    Jacobi's relaxation) and Jacobi's CUDA accumulator (one value per coordinate, summed into
    with atomic adds)."""
    wp = warp_module()
    return make_struct(
        f"Solve_{d}d_{F.__name__}",
        {
            "pos": wp.array(dtype=vector(d, F)),
            "inv_mass": wp.array(dtype=F),
            "inv_dt2": F,
            "rel": F,
            "scaled": int,
            "acc": wp.array(dtype=F),
        },
    )
