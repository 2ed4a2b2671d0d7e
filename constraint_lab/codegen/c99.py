"""C99 source: ``void NAME(const double *x, const double *p, double *c, double *grad)``.

Only ``<math.h>``; no globals, no allocation, no macros beyond C99's own (``M_PI`` is POSIX,
not C99, so constants are written as literals).  sympy's :class:`C99CodePrinter` does the
arithmetic; this printer overrides what it gets wrong or verbose for straight-line code:

* ``Piecewise`` (from ``ops.where``) becomes a nested ternary on one line;
* ``sign`` and ``Heaviside`` (the derivatives of ``abs`` and ``min``/``max``) have no C
  function: they are comparisons, written so that a NaN argument stays NaN;
* small integer and half-integer powers are multiplications and ``sqrt`` -- exact where
  ``pow`` may not be inlined, and much faster;
* integers are written as doubles (``2.0``), floats with all 17 significant digits.
"""

from __future__ import annotations

from sympy.printing.c import C99CodePrinter

from .check import checked, run_c
from .printing import ExpandedPowers, KernelPrinting
from .program import Kernel, default_function, header_lines, make_kernel

LANGUAGE = "C99"

C99_KEYWORDS = frozenset(
    """
auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef
union unsigned void volatile while _Bool _Complex _Imaginary bool true false complex
""".split()
)

_MATH_FUNCTIONS = """
acos acosh asin asinh atan atan2 atanh cbrt ceil copysign cos cosh erf erfc exp exp2 expm1
fabs fdim floor fma fmax fmin fmod frexp hypot ilogb ldexp lgamma llrint llround log log10
log1p log2 logb lrint lround modf nan nearbyint nextafter nexttoward pow remainder remquo
rint round scalbln scalbn sin sinh sqrt tan tanh tgamma trunc
""".split()

# Everything <math.h> may declare: C99's functions in their double, float and long double
# forms, its macros, and the POSIX/BSD extras many libcs add (j0, y0, gamma, M_PI, ...).
MATH_H_NAMES = frozenset(
    _MATH_FUNCTIONS
    + [f + s for f in _MATH_FUNCTIONS for s in "fl"]
    + """
    NAN INFINITY HUGE_VAL HUGE_VALF HUGE_VALL FP_NAN FP_INFINITE FP_ZERO FP_SUBNORMAL
    FP_NORMAL FP_FAST_FMA FP_FAST_FMAF FP_FAST_FMAL FP_ILOGB0 FP_ILOGBNAN MATH_ERRNO
    MATH_ERREXCEPT math_errhandling float_t double_t fpclassify isfinite isinf isnan
    isnormal signbit isgreater isgreaterequal isless islessequal islessgreater isunordered
    j0 j1 jn y0 y1 yn gamma signgam drem finite scalb significand lgamma_r
    M_E M_LOG2E M_LOG10E M_LN2 M_LN10 M_PI M_PI_2 M_PI_4 M_1_PI M_2_PI M_2_SQRTPI M_SQRT2
    M_SQRT1_2 NULL errno
    """.split()
)

# Functions of the C library that GCC and Clang know as builtins: a function of ours with one
# of these names draws "conflicting types for built-in function" even without the header.
C_LIBRARY_BUILTINS = frozenset(
    """
abs labs llabs imaxabs div ldiv exit _Exit abort atexit malloc calloc realloc free alloca
memcpy memmove memset memcmp memchr strlen strnlen strcpy strncpy strcat strncat strcmp
strncmp strchr strrchr strstr strpbrk strspn strcspn strdup strndup stpcpy stpncpy bzero
bcopy bcmp index rindex ffs printf fprintf sprintf snprintf vprintf vfprintf vsprintf
vsnprintf puts putchar putc fputs fputc fwrite scanf fscanf sscanf isalnum isalpha isascii
isblank iscntrl isdigit isgraph islower isprint ispunct isspace isupper isxdigit toascii
tolower toupper
""".split()
)

# the generated function's own names, and main (a shared library must not define it)
LAYOUT_NAMES = frozenset({"x", "p", "c", "grad", "main"})

RESERVED = C99_KEYWORDS | MATH_H_NAMES | C_LIBRARY_BUILTINS | LAYOUT_NAMES


class _Printer(ExpandedPowers, KernelPrinting, C99CodePrinter):
    """C99CodePrinter with kernel identifiers and one-line, NaN-preserving control flow."""

    LANGUAGE = LANGUAGE
    NO_BRANCH = "NAN"

    def select(self, cond, value, otherwise):
        return f"({cond} ? {value} : {otherwise})"

    def _print_Integer(self, expr):
        return f"{int(expr)}.0"

    def _print_NumberSymbol(self, expr):  # pi, E, ...: M_PI is not C99
        return repr(float(expr))

    _print_Pi = _print_Exp1 = _print_GoldenRatio = _print_EulerGamma = _print_NumberSymbol
    _print_Catalan = _print_TribonacciConstant = _print_NumberSymbol

    def _print_BooleanTrue(self, expr):
        return "1"

    def _print_BooleanFalse(self, expr):
        return "0"

    def _print_sign(self, expr):
        # sign(0) = 0 and sign(NaN) = NaN: both are the argument itself
        u = self._print(expr.args[0])
        return f"({u} > 0.0 ? 1.0 : ({u} < 0.0 ? -1.0 : {u}))"

    def _print_Heaviside(self, expr):
        # H(0) = H0 (sympy's default 1/2, the mean of the one-sided derivatives of min/max);
        # H0 + u is H0 at u = +-0 and NaN at u = NaN
        u = self._print(expr.args[0])
        h0 = self._print(expr.args[1]) if len(expr.args) > 1 else "0.5"
        return f"({u} > 0.0 ? 1.0 : ({u} < 0.0 ? 0.0 : {h0} + {u}))"


def strip_parentheses(text: str) -> str:
    """``(a*b)`` -> ``a*b``: the outermost pair is noise on the right of an assignment."""
    while text.startswith("(") and text.endswith(")"):
        depth = 0
        for i, ch in enumerate(text):
            depth += ch == "("
            depth -= ch == ")"
            if depth == 0 and i < len(text) - 1:
                return text  # "(a) + (b)": the first pair closes early
        text = text[1:-1]
    return text


def _comment(lines: list[str]) -> str:
    body = [(" * " + line.replace("*/", "* /")).rstrip() for line in lines]
    return "\n".join(["/*"] + body + [" */"])


def render(k: Kernel) -> str:
    """C99 source of a kernel."""
    pr = _Printer(k.names, k.constraint.name)

    def span(array, start, stop):
        return f"{array}[{start}]" if stop is None else f"{array}[{start}..{stop - 1}]"

    def code(expr) -> str:
        return strip_parentheses(pr.code(expr))

    inputs = k.inputs
    body = []
    for array in ("x", "p"):
        if not any(i.array == array for i in inputs):
            body.append(f"    (void){array};")
    for inp in inputs:
        body.append(f"    const double {k.names[inp.symbol]} = {inp.array}[{inp.index}];")
    body += k.statements(
        code,
        lambda name, text, is_condition: f"    const {'int' if is_condition else 'double'} {name} = {text};",
        lambda array, j, text: f"    {array}[{j}] = {text};",
    )
    return "\n".join(
        [
            _comment(header_lines(k, span)),
            "",
            "#include <math.h>",
            "",
            f"void {k.function}(const double *x, const double *p, double *c, double *grad)",
            "{",
            *body,
            "}",
            "",
        ]
    )


def generate(c, d: int | None = None, function: str | None = None) -> str:
    """C99 source of ``c`` in ``d`` dims (see :func:`constraint_lab.codegen.generate`)."""
    k = make_kernel(c, d, function, LANGUAGE, RESERVED, ascii_only=True)
    return checked(k, render(k), LANGUAGE, run_c)


def function_name(name: str) -> str:
    """The function a constraint named ``name`` generates by default."""
    return default_function(name, RESERVED, ascii_only=True)
