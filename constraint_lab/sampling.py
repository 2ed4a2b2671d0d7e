"""Helpers for constraint samplers (``@cl.constraint(sampler=fn)``), public for plugins.

A sampler draws well-shaped rest poses in a canonical frame (a hinge along x, a triangle in
the xy plane) and then moves each configuration to a random place and orientation, so the
harness sees no preferred axis.  :func:`random_rotation` is that orientation.

>>> import numpy as np
>>> import constraint_lab as cl
>>> R = cl.sampling.random_rotation(np.random.default_rng(0), 4, 3)
>>> R.shape, bool(np.allclose(R @ R.transpose(0, 2, 1), np.eye(3))), bool(np.allclose(np.linalg.det(R), 1))
((4, 3, 3), True, True)
"""

from __future__ import annotations

import numpy as np

__all__ = ["random_rotation"]


def random_rotation(rng: np.random.Generator, n: int, d: int, *, proper: bool = True) -> np.ndarray:
    """``n`` random ``d x d`` rotation matrices ``(n, d, d)``, uniform (Haar) over SO(d).

    The QR decomposition of a Gaussian matrix, with the signs of ``R``'s diagonal moved into
    ``Q`` (without that step ``Q`` is not uniform: numpy's QR leaves the signs to the LAPACK
    routine).  ``proper=True`` flips the first column where ``det = -1`` so every matrix is a
    rotation, which keeps orientation-dependent quantities (a signed angle, "above" a
    triangle) as drawn; ``proper=False`` returns the uniform orthogonal matrices of O(d),
    reflections included.  Draws exactly ``rng.normal(size=(n, d, d))``.

    Apply it to points ``X`` ``(n, k, d)`` as ``X @ np.swapaxes(R, 1, 2)``.
    """
    q, r = np.linalg.qr(rng.normal(size=(n, d, d)))
    q *= np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    if proper:
        q[np.linalg.det(q) < 0, :, 0] *= -1
    return q
