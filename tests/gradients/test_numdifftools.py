"""``method="extrapolated"`` side by side with numdifftools' default ``nd.Gradient`` on the
same poses (skipped without numdifftools, which is in the ``test`` extra).

numdifftools is imported at collection: some tests of the suite re-import modules, after
which scipy (numdifftools' dependency) refuses to load a second time in the process."""

from __future__ import annotations

import numpy as np
import pytest
from analytic import OFFSETS, coordinate_reference, median_relative_error, translated

from constraint_lab.gradients import METHODS
from constraint_lab.harness.sampling import draw_samples

nd = pytest.importorskip("numdifftools")


def _poses(c, d, n, offset):
    s = draw_samples(c, d, n, 2026)
    return translated(s.X, offset), s.params


SIDE_BY_SIDE = [("distance", 3), ("angle", 3), ("volume", 3), ("dihedral", 3), ("triangle_collision", 3)]


@pytest.mark.parametrize("name,d", SIDE_BY_SIDE)
def test_side_by_side_with_numdifftools(stdlib, name, d):
    """On the same poses: within 2x numdifftools' default at the origin and no worse 1e4 and
    1e6 from it, with its evaluations counted (ours: under half)."""
    c = stdlib[name]
    k = c.arity * d
    for offset in OFFSETS:
        X, params = _poses(c, d, 8, offset)
        ref = coordinate_reference(c, d, X, params)
        calls = [0]
        theirs = np.empty((len(X), k))
        for i in range(len(X)):
            p = {key: np.asarray(v)[i : i + 1] if np.ndim(v) else v for key, v in params.items()}

            def f(x, p=p):
                calls[0] += 1
                return float(np.asarray(c.evaluate(x.reshape(1, c.arity, d), p)).reshape(-1)[0])

            theirs[i] = nd.Gradient(f)(X[i].reshape(-1))
        ours = c.gradient(X, "extrapolated", **params)
        e_ours = median_relative_error(ours, ref)
        e_nd = median_relative_error(theirs.reshape(ours.shape), ref)
        allowed = 2 * e_nd if offset == 0 else e_nd
        assert e_ours <= allowed, f"{name} at {offset:g}: ours {e_ours:.1e}, numdifftools {e_nd:.1e}"
        assert 2 * METHODS["extrapolated"].evaluations(c.arity, d) <= calls[0] / len(X)
