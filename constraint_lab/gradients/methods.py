"""The gradient methods: one table, everything else derives from it.

Each method is one frozen :class:`Method` in :data:`METHODS` -- its stencil, default step,
order, cost, theoretical error limit and plot style.  The finite differences
(:mod:`.finite`), the harness (reference choice, cost, diagnostics), the theory checks of
:mod:`constraint_lab.regression.theory`, the report renderers and plots, and the CLI's
choices all read it.  **Adding a method** is one entry here plus its combine function in
:mod:`.quotients` (or :func:`register` from outside, as the tests do).

The default steps balance truncation against rounding (see ``docs/gradients.md``):

============  ==========================  ===============  ======================
method        default relative step       truncation       best attainable error
============  ==========================  ===============  ======================
forward       ``sqrt(eps)``   ~ 1.5e-8     O(h)             ~ sqrt(eps)   ~ 1e-8
central       ``eps**(1/3)``  ~ 6.1e-6     O(h^2)           ~ eps**(2/3)  ~ 4e-11
richardson    ``eps**(1/5)``  ~ 7.4e-4     O(h^4)           ~ eps**(4/5)  ~ 3e-13
extrapolated  ``1/8`` (a power of two)     up to O(h^10)    ~ 1e-14 (chosen per
                                                            coordinate, see quotients)
complex       ``1e-20``                    O(h^2), no cancellation        ~ eps
============  ==========================  ===============  ======================

``error_limit`` is the largest acceptable median relative error at the default step: about
300 times the attainable error above, for conditioning (an error function that loses two or
three digits on its own is still a good constraint).

Both are float64's; in another :class:`~constraint_lab.precision.Precision` the step is
``eps**step_exponent`` of that precision (:meth:`Method.step_for`) and the limit scales as
the attainable error does, ``eps**error_exponent`` (:meth:`Method.error_limit_for`) -- in
float32 central differences attain ~``eps**(2/3)`` ~ 2.4e-5, not 4e-11.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..precision import Precision, precision_of
from . import quotients
from .steps import EPS

Combine = Callable[..., tuple[Any, np.ndarray]]
"""``combine(f0, fv, taken, h) -> (value or None, D)``, see :mod:`.quotients`."""


@dataclass(frozen=True)
class Method:
    """One gradient method.

    ``offsets`` are the multiples of the step ``h`` stacked after the (optional) unperturbed
    configuration; ``weights`` the coefficients of the quotient they stand for,
    ``D = (sum_i weights[i] * f(x + offsets[i] h) [+ base_weight * f(x)]) / h``, checked
    against ``combine`` by the tests (the combine function is what runs: it divides by the
    step actually taken and zeroes rounding noise).  ``base`` says whether the quotient needs
    ``f(x)``.  ``dtype`` is the arithmetic of the perturbed stack (``complex`` for complex
    step).  ``analytic_only``: the method's theory assumes an analytic error function (it is
    judged, and trusted as a reference, only where the function behaves so).  ``exact``
    marks the symbolic method, which has no stencil.
    """

    name: str
    label: str
    """How the method is named in prose and in a reference label (``complex step``)."""
    color: str
    marker: str
    linestyle: str = "-"
    plot_label: str = ""
    """Legend label; the name when empty."""
    exact: bool = False
    offsets: tuple[complex, ...] = ()
    weights: tuple[complex, ...] = ()  # real but for complex step's -i
    base_weight: float = 0.0
    base: bool = False
    dtype: type = float
    default_step: float = float("nan")
    """The default relative step in float64 (with ``step_exponent``: ``EPS**step_exponent``,
    filled in)."""
    step_exponent: float | None = None
    """The default step is ``eps**step_exponent`` of the precision solved in (the balance of
    truncation against rounding); None: ``default_step`` in every precision (complex step's
    ``1e-20``, which has no rounding to balance, and extrapolated's power of two)."""
    error_exponent: float = 0.0
    """The attainable error scales as ``eps**error_exponent`` (``order / (order + 1)`` for a
    plain difference at its balanced step): ``error_limit`` in float64 scales by it to
    another precision."""
    order: int = 0
    """Truncation order ``p``: the error is ``O(h^p)``."""
    error_limit: float = float("nan")
    analytic_only: bool = False
    adaptive_order: bool = False
    """The method picks its order per coordinate (extrapolation levels): ``order`` is its
    highest, and an observed order over a step sweep is not held to it."""
    binary_step: bool = False
    """Round the absolute step to a power of two: ``x + o*h`` is then exact in floating point
    for every offset ``o`` that is itself a power of two, so the steps keep their exact
    ratios wherever the configuration is (extrapolation over several steps needs that)."""
    combine: Combine | None = field(default=None, compare=False)
    device_combine: Callable[..., Any] | None = field(default=None, compare=False)
    """The combine for one coordinate and row on a device: a factory ``(wp, F, quotient,
    eps) -> @wp.func combine(f0, v, t)`` the Warp backend compiles (see the end of
    :mod:`.quotients`); ``None``: the method runs on the numpy backend only."""

    def __post_init__(self) -> None:
        if self.exact:
            return
        if self.step_exponent is not None and not np.isfinite(self.default_step):
            object.__setattr__(self, "default_step", EPS**self.step_exponent)
        # An FD method lacking one of these would be skipped silently downstream (no theory
        # limit, no default step); refuse it here instead.
        problems = [
            name
            for name, ok in (
                ("offsets", bool(self.offsets)),
                ("weights matching the offsets", len(self.weights) == len(self.offsets)),
                ("a positive finite default_step", np.isfinite(self.default_step) and self.default_step > 0),
                ("a positive order", self.order > 0),
                ("a positive finite error_limit", np.isfinite(self.error_limit) and self.error_limit > 0),
                ("a combine function", callable(self.combine)),
            )
            if not ok
        ]
        if problems:
            raise ValueError(f"gradient method {self.name!r} needs {', '.join(problems)}")

    @property
    def legend(self) -> str:
        return self.plot_label or self.name

    @property
    def style(self) -> dict[str, str]:
        """matplotlib keyword arguments of the method's lines."""
        return {"color": self.color, "marker": self.marker, "linestyle": self.linestyle}

    def step_for(self, precision: str | Precision | None = None) -> float:
        """The default relative step in ``precision`` (None: float64, :attr:`default_step`).

        >>> f"{METHODS['central'].step_for('float32'):.3g}"  # (2**-23)**(1/3)
        '0.00492'
        >>> METHODS["central"].step_for() == METHODS["central"].default_step
        True
        """
        p = precision_of(precision)
        if self.step_exponent is None or p.eps == EPS:
            return self.default_step
        return p.eps**self.step_exponent

    def error_limit_for(self, precision: str | Precision | None = None) -> float:
        """The largest acceptable median relative error at the default step in ``precision``:
        :attr:`error_limit` scaled as the attainable error, ``(eps / EPS)**error_exponent``."""
        p = precision_of(precision)
        return self.error_limit * (p.eps / EPS) ** self.error_exponent

    def evaluations(self, arity: int, d: int) -> int:
        """Error-function evaluations per gradient of ``arity`` points in ``d`` dimensions."""
        return len(self.offsets) * arity * d + (1 if self.base else 0)


class MethodTable(Mapping[str, Method]):
    """Name -> :class:`Method`, in table order; ``.fd`` the finite-difference names."""

    def __init__(self, methods: tuple[Method, ...]) -> None:
        self._methods: dict[str, Method] = {}
        self.fd: tuple[str, ...] = ()
        for m in methods:
            self.register(m)

    def __getitem__(self, name: str) -> Method:
        return self._methods[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._methods)

    def __len__(self) -> int:
        return len(self._methods)

    def __repr__(self) -> str:
        return f"MethodTable({', '.join(self._methods)})"

    def register(self, method: Method) -> Method:
        """Add ``method`` (a name already taken is an error)."""
        if not isinstance(method, Method):
            raise TypeError(f"a gradient method must be a Method, got {method!r}")
        if method.name in self._methods:
            raise ValueError(f"gradient method {method.name!r} is already registered")
        self._methods[method.name] = method
        self._refresh()
        return method

    def unregister(self, name: str) -> None:
        """Remove a method added with :meth:`register` (tests)."""
        del self._methods[name]
        self._refresh()

    def _refresh(self) -> None:
        # FD methods first, in table order, the exact one last: the report's column order
        exact = [n for n, m in self._methods.items() if m.exact]
        self.fd = tuple(n for n, m in self._methods.items() if not m.exact)
        self._methods = {n: self._methods[n] for n in self.fd + tuple(exact)}

    def style(self, name: str) -> dict[str, str]:
        """Plot style of ``name``; a neutral grey for a method this version does not know
        (a report written by another version)."""
        m = self._methods.get(name)
        return m.style if m is not None else {"color": "grey", "marker": "x", "linestyle": "-"}

    def legend(self, name: str) -> str:
        m = self._methods.get(name)
        return m.legend if m is not None else name

    def unknown(self, name: str) -> str:
        """The one-sentence error for a method name that is not in the table."""
        return f"unknown gradient method {name!r}; choose from {', '.join(self._methods)}"


_EXTRAPOLATION_OFFSETS = tuple(
    o * 2.0**-i
    for i in (*range(quotients.EXTRAPOLATION_STEPS), quotients.FALLBACK_SHIFT, quotients.FALLBACK_SHIFT + 1)
    for o in (1.0, -1.0)
)
"""``+-h, +-h/2, ..., +-h/16``: the central pairs the ``extrapolated`` method combines, and
``+-h/2^14``, its fallback where they disagree."""


def _extrapolation_weights() -> tuple[float, ...]:
    """The weights of the full Richardson table on :data:`_EXTRAPOLATION_OFFSETS` (the entry of
    highest order; the method picks a lower level per coordinate when its error estimate says
    so, see :func:`.quotients.extrapolated`)."""
    m = quotients.EXTRAPOLATION_STEPS
    T = [np.eye(m)[i] for i in range(m)]  # T[i] = weights of central quotient D_i over the D's
    for level in range(1, m):
        r = 4.0**level
        T = [(r * T[i] - T[i - 1]) / (r - 1.0) for i in range(1, len(T))]
    w = []
    for i in range(m):  # D_i = (f(x + h_i) - f(x - h_i)) / (2 h_i), h_i = h / 2^i
        half = T[0][i] * 2.0**i / 2.0
        w += [half, -half]
    return (*w, 0.0, 0.0, 0.0, 0.0)  # the fallback pairs are not part of the table


METHODS = MethodTable(
    (
        Method(
            "forward",
            "forward",
            color="#d62728",
            marker="o",
            base=True,
            offsets=(1.0,),
            weights=(1.0,),
            base_weight=-1.0,
            step_exponent=0.5,
            error_exponent=0.5,
            order=1,
            error_limit=1e-5,
            combine=quotients.forward,
            device_combine=quotients.forward_on_device,
        ),
        Method(
            "central",
            "central",
            color="#1f77b4",
            marker="s",
            offsets=(1.0, -1.0),
            weights=(0.5, -0.5),
            step_exponent=1.0 / 3.0,
            error_exponent=2.0 / 3.0,
            order=2,
            error_limit=1e-8,
            combine=quotients.central,
            device_combine=quotients.central_on_device,
        ),
        Method(
            "complex",
            "complex step",
            color="#2ca02c",
            marker="^",
            dtype=complex,
            offsets=(1j,),
            weights=(-1j,),  # Im f(x + ih) / h = Re(-i f(x + ih)) / h
            default_step=1e-20,
            error_exponent=1.0,  # no cancellation: the rounding of C itself
            order=2,
            error_limit=1e-12,
            analytic_only=True,
            combine=quotients.complex_step,
        ),
        Method(
            "richardson",
            "richardson",
            color="#9467bd",
            marker="D",
            offsets=(1.0, -1.0, 0.5, -0.5),
            weights=(-1.0 / 6.0, 1.0 / 6.0, 4.0 / 3.0, -4.0 / 3.0),
            step_exponent=0.2,
            error_exponent=0.8,
            order=4,
            error_limit=1e-10,
            combine=quotients.richardson,
            device_combine=quotients.richardson_on_device,
        ),
        Method(
            "extrapolated",
            "extrapolated",
            color="#ff7f0e",
            marker="*",
            offsets=_EXTRAPOLATION_OFFSETS,
            weights=_extrapolation_weights(),
            default_step=0.125,
            error_exponent=1.0,  # the table removes truncation: what is left is rounding
            order=2 * quotients.EXTRAPOLATION_STEPS,
            error_limit=1e-11,
            adaptive_order=True,
            binary_step=True,
            combine=quotients.extrapolated,
            device_combine=quotients.extrapolated_on_device,
        ),
        Method(
            "symbolic", "symbolic", color="black", marker="", linestyle="--", plot_label="exact (symbolic)", exact=True
        ),
    )
)
"""Every gradient method, FD ones in report order, then the exact one."""

DEFAULT_METHOD = "central"
"""``c.gradient``'s and the solver's default, and the method the summary, the reference check
and the diagnostics measure others against."""

EXACT_METHOD = "symbolic"
"""The exact method: its name is also the convergence key of the exact gradient."""

REFERENCE_CANDIDATES = ("complex", "extrapolated")
"""The reference of an untraceable constraint: the first candidate that is valid (it runs,
its analytic assumption holds, it agrees with the default method), else the last one."""
