"""The coloring does what solver/coloring.py's docstring says: greedy in the added order,
greedy in particle order, the one with fewer colors (the added order on a tie), then one
pass of iterated greedy over the color classes, largest first, kept only when it saves a
color; empty inputs give empty answers."""

from __future__ import annotations

import numpy as np
import pytest

from constraint_lab.solver.coloring import color_classes, greedy_colors


def _greedy(indices, order):
    colors = [0] * len(indices)
    for j in order:
        taken = {colors[i] for i in order[: order.index(j)] if set(indices[i]) & set(indices[j])}
        colors[j] = min(set(range(len(taken) + 1)) - taken)
    return colors


def documented_coloring(indices):
    """The module docstring's algorithm, written out plainly."""
    indices = [list(map(int, row)) for row in indices]
    k = len(indices)
    optimal = max(np.bincount(np.ravel(indices)))
    colors = _greedy(indices, list(range(k)))
    if max(colors) + 1 == optimal:
        return colors
    by_particle = _greedy(indices, sorted(range(k), key=lambda j: (sorted(indices[j]), j)))
    if max(by_particle) < max(colors):
        colors = by_particle
    sizes = np.bincount(colors)
    largest_first = sorted(range(len(sizes)), key=lambda c: (-sizes[c], c))
    again = _greedy(indices, sorted(range(k), key=lambda j: (largest_first.index(colors[j]), j)))
    return again if max(again) < max(colors) else colors


def test_no_instances_no_colors_and_no_classes():
    colors = greedy_colors(np.zeros((0, 2), dtype=np.intp))
    assert colors.shape == (0,) and colors.dtype == np.intp
    assert color_classes(colors) == []


def test_a_shuffled_chain_gets_its_two_colors():
    # added order: 0-1 and 3-4 take color 0, 1-2 color 1, and 2-3 then needs a third;
    # particle order visits the chain along its length
    links = np.array([[0, 1], [3, 4], [1, 2], [2, 3]])
    assert greedy_colors(links).tolist() == [0, 1, 1, 0]


def test_iterated_greedy_saves_the_color_both_orders_need():
    # a path 4-6-2-9-0-5-8-7-3-1 whose added order and particle order both give 3 colors
    path = np.array([[2, 6], [0, 5], [3, 7], [2, 9], [0, 9], [4, 6], [8, 7], [1, 3], [8, 5]])
    colors = greedy_colors(path)
    assert colors.max() + 1 == 2
    assert colors.tolist() == documented_coloring(path)


def test_on_a_tie_the_added_order_wins():
    # three triangles pairwise sharing a particle: every order needs 3 colors
    tri = np.array([[4, 2, 3], [1, 3, 0], [2, 1, 0]])
    assert greedy_colors(tri).tolist() == [0, 1, 2]
    # iterated greedy saves nothing here: the coloring it finds is not taken either
    five = np.array([[6, 3, 2], [2, 0, 5], [5, 4, 0], [2, 1, 3], [0, 1, 4]])
    assert greedy_colors(five).tolist() == [0, 1, 2, 2, 0]


def test_particle_order_sorts_instances_by_their_smallest_particle_first():
    # added order needs 3 colors; particle order (by smallest particle: 0-6-9, 2-3-5, 3-7-9,
    # 4-6-8) needs 2; sorted by the largest particle first it would need 3
    idx = np.array([[4, 6, 8], [2, 3, 5], [7, 3, 9], [9, 0, 6]])
    assert greedy_colors(idx).tolist() == [1, 0, 1, 0] == documented_coloring(idx)


def test_iterated_greedy_visits_the_largest_class_first():
    # the path 4-3-6-2-1 in this order takes 3 colors, and so does particle order; the
    # iterated pass, largest class first, visits it in the same order and keeps 3 (visiting
    # the smallest classes first would happen to find 2: greedy promises no optimum)
    path = np.array([[4, 3], [1, 2], [6, 2], [6, 3]])
    assert greedy_colors(path).tolist() == [0, 0, 1, 2] == documented_coloring(path)


@pytest.mark.parametrize("seed", range(6))
def test_greedy_colors_is_the_documented_algorithm(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        n = int(rng.integers(4, 14))
        arity = int(rng.integers(2, 4))
        k = int(rng.integers(1, 16))
        idx = np.stack([rng.choice(n, size=arity, replace=False) for _ in range(k)])
        assert greedy_colors(idx).tolist() == documented_coloring(idx), idx.tolist()


def test_color_classes_list_each_colors_instances_in_ascending_order():
    classes = color_classes(np.array([2, 0, 2, 1, 0, 2]))
    assert [c.tolist() for c in classes] == [[1, 4], [3], [0, 2, 5]]
