"""Greedy graph coloring of constraint instances.

Two instances *conflict* when they share a particle.  Inside one color no two instances
conflict, so a whole color can be projected at once -- gathered, differentiated, corrected and
scattered back with plain fancy-index assignment -- and the result is exactly what a serial
Gauss-Seidel pass over that color would give (its instances do not see each other).

The coloring is computed once per topology (it only depends on ``indices``).  Greedy needs a
good visiting order: in the order the instances were added it gives the optimal 2 colors for
a chain and 4 + 4 for the structural and shear springs of a grid cloth added row by row, but
11-12 colors (the last ones nearly empty) when the same springs arrive shuffled.  So greedy
also runs in *particle order* (instances sorted by their sorted particle indices, which
follow the mesh in any indexed geometry) and the coloring with fewer colors wins, the added
order on a tie.  A last pass visiting the color classes largest-first (Culberson's iterated
greedy) never uses more colors and sometimes fewer.
"""

from __future__ import annotations

import numpy as np

__all__ = ["color_classes", "greedy_colors"]


def _greedy(indices: np.ndarray, order: np.ndarray) -> np.ndarray:
    # used[p] is a bitmask of the colors already touching particle p; the instance takes the
    # lowest color absent from the union over its particles.  A Python int is an unbounded
    # bitmask, so there is no limit on the number of colors.
    used: dict[int, int] = {}
    colors = np.empty(indices.shape[0], dtype=np.intp)
    rows = indices.tolist()
    get = used.get
    for j in order.tolist():
        parts = rows[j]
        mask = 0
        for p in parts:
            mask |= get(p, 0)
        free = ~mask & (mask + 1)  # lowest zero bit
        colors[j] = free.bit_length() - 1
        for p in parts:
            used[p] = get(p, 0) | free
    return colors


def greedy_colors(indices: np.ndarray) -> np.ndarray:
    """Color of each instance ``(k,)`` for ``indices`` ``(k, arity)``: instances sharing a
    particle never share a color.

    >>> greedy_colors(np.array([[0, 1], [1, 2], [2, 3], [3, 4]])).tolist()
    [0, 1, 0, 1]
    """
    indices = np.asarray(indices)
    k = indices.shape[0]
    if k == 0:
        return np.zeros(0, dtype=np.intp)
    # the instances at the busiest particle need a color each: nothing can do better
    optimal = int(np.bincount(indices.reshape(-1)).max())
    colors = _greedy(indices, np.arange(k))
    if colors.max() + 1 == optimal:
        return colors
    by_particle = _greedy(indices, np.lexsort(np.sort(indices, axis=1).T[::-1]))
    if by_particle.max() < colors.max():
        colors = by_particle
    # Iterated greedy: revisit the instances color class by color class, largest class
    # first.  Each class is independent, so the new coloring uses at most as many colors.
    sizes = np.bincount(colors)
    rank = np.argsort(-sizes, kind="stable")
    position = np.empty_like(rank)
    position[rank] = np.arange(rank.size)
    again = _greedy(indices, np.argsort(position[colors], kind="stable"))
    return again if again.max() < colors.max() else colors


def color_classes(colors: np.ndarray) -> list[np.ndarray]:
    """Instance ids of each color, ascending within a color (keeps gathers cache-friendly)."""
    if colors.size == 0:
        return []
    order = np.argsort(colors, kind="stable")
    bounds = np.cumsum(np.bincount(colors))[:-1]
    return np.split(order, bounds)
