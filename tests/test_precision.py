"""The precision table (constraint_lab/precision.py) and what the method table derives from it."""

import numpy as np
import pytest

from constraint_lab.gradients import METHODS
from constraint_lab.gradients.steps import EPS
from constraint_lab.precision import DEFAULT_PRECISION, PRECISIONS, precision_of


def test_each_precision_is_numpys_format():
    for name, p in PRECISIONS.items():
        info = np.finfo(p.dtype)
        assert p.name == name == str(p) and p.dtype(1.0).dtype.name == name
        assert (p.eps, p.tiny, p.huge) == (float(info.eps), float(info.tiny), float(info.max))
        assert np.dtype(p.complex_dtype).itemsize == 2 * np.dtype(p.dtype).itemsize
    assert DEFAULT_PRECISION == "float64" and precision_of(None) is PRECISIONS["float64"]


@pytest.mark.parametrize("name", list(PRECISIONS))
def test_digits_identify_every_value(name):
    """A literal printed with ``digits`` significant digits reads back as the same number, and
    one digit fewer does not always (random values across the range)."""
    p = PRECISIONS[name]
    rng = np.random.default_rng(0)
    values = (rng.uniform(1, 2, 2000) * 10.0 ** rng.integers(-30, 30, 2000)).astype(p.dtype)
    assert all(p.dtype(f"{v:.{p.digits - 1}e}") == v for v in values)  # .Ne: N+1 digits
    assert not all(p.dtype(f"{v:.{p.digits - 2}e}") == v for v in values)


def test_an_unknown_precision_names_the_choices():
    with pytest.raises(ValueError, match=r"unknown precision 'float16'; choose from float64, float32"):
        precision_of("float16")
    assert precision_of(PRECISIONS["float32"]) is PRECISIONS["float32"]


def test_steps_and_limits_follow_the_precision():
    """float64 keeps the table's numbers; float32's step balances truncation against float32's
    rounding (eps**(1/(order+1)) for the plain differences), and the limits scale with the
    attainable error, so float32 central is held to ~1e-2, not float64's 1e-8."""
    eps32 = PRECISIONS["float32"].eps
    for name in METHODS.fd:
        m = METHODS[name]
        assert m.step_for("float64") == m.default_step and m.error_limit_for("float64") == m.error_limit
    assert METHODS["forward"].default_step == EPS**0.5
    assert METHODS["central"].step_for("float32") == eps32 ** (1 / 3)
    assert METHODS["richardson"].step_for("float32") == eps32**0.2
    assert METHODS["complex"].step_for("float32") == 1e-20 and METHODS["extrapolated"].step_for("float32") == 0.125
    ratio = METHODS["central"].error_limit_for("float32") / METHODS["central"].error_limit
    assert ratio == pytest.approx((eps32 / EPS) ** (2 / 3))
