"""The standard scenes: chain, pendulum, cloth and softbody (``constraint-lab simulate NAME``).

Each builder takes keyword parameters with defaults and returns ``(scene, solver_settings)``,
or ``(scene, solver_settings, cl.DrawingHints(...))`` when a picture needs more than the
constraints' edges (softbody's floor).
The constraints come from the registry the scene is built for: ``simulate`` passes its own as
``registry=``; called without one, a builder loads the standard library (``cl.load``).  Like
every file in ``plugins/`` this one uses only the public API.

Units are SI-like: metres, seconds, unit particle masses unless a scene says otherwise;
gravity is 9.81 down the y axis.
"""

import functools

import numpy as np

import constraint_lab as cl

GRAVITY = 9.81


@functools.lru_cache(maxsize=1)
def _standard_library():
    return cl.load(plugins_dir=False, entry_points=False)


def _constraints(registry, *names):
    """The named constraints of ``registry`` (the standard library when None)."""
    reg = _standard_library() if registry is None else registry
    missing = [n for n in names if n not in reg]
    if missing:
        raise ValueError(f"the scene needs the constraint(s) {', '.join(missing)}, which are not registered")
    return [reg[n] for n in names]


def _gravity(dim):
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    g = np.zeros(dim)
    g[1] = -GRAVITY
    return g


def _positive(name, value):
    if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return float(value)


def _count(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _settings(dim, substeps, iterations):
    return {
        "gravity": _gravity(dim),
        "substeps": _count("substeps", substeps, 1),
        "iterations": _count("iterations", iterations, 1),
    }


def _pinned_line(links, spacing, angle, compliance, dim, registry):
    """``links`` distance links in a straight line from a pinned particle at the origin,
    ``angle`` degrees from straight down; unit masses."""
    (distance,) = _constraints(registry, "distance")
    a = np.radians(angle)
    direction = np.zeros(dim)
    direction[:2] = [np.sin(a), -np.cos(a)]
    x = spacing * np.arange(links + 1)[:, None] * direction
    w = np.ones(links + 1)
    w[0] = 0.0
    scene = cl.Scene(x, inv_mass=w)
    scene.add(distance, np.c_[np.arange(links), np.arange(1, links + 1)], compliance=compliance)
    return scene


def chain(n=20, length=1.0, angle=90.0, compliance=0.0, dim=2, substeps=10, iterations=1, registry=None):
    """A hanging chain of n particles, the top one pinned, released at angle degrees.

    ``length`` is the chain's total length, split into n - 1 equal ``distance`` links;
    ``angle`` is measured from straight down (90: released horizontally, 0: hanging at
    rest).  The links' XPBD ``compliance`` is in m/N.
    """
    n = _count("n", n, 2)
    settings = _settings(dim, substeps, iterations)
    spacing = _positive("length", length) / (n - 1)
    return _pinned_line(n - 1, spacing, angle, compliance, dim, registry), settings


def pendulum(links=1, length=1.0, angle=60.0, compliance=0.0, dim=2, substeps=20, iterations=1, registry=None):
    """A pendulum of unit point masses on rigid rods (links=2: the chaotic double pendulum).

    Each of the ``links`` rods is ``length`` long; all start at ``angle`` degrees from
    straight down, at rest.  Small swings of the simple pendulum have the period
    2 pi sqrt(length / 9.81).
    """
    links = _count("links", links, 1)
    settings = _settings(dim, substeps, iterations)
    return _pinned_line(links, _positive("length", length), angle, compliance, dim, registry), settings


def _grid_triangles(size):
    """Triangles (a, b, c) of a size x size particle grid (id = i * size + j), each quad cut
    along its (i, j)-(i+1, j+1) diagonal, counter-clockwise seen from +y in (x = j, z = i)."""
    i, j = np.meshgrid(np.arange(size - 1), np.arange(size - 1), indexing="ij")
    p00 = (i * size + j).ravel()
    p01, p10, p11 = p00 + 1, p00 + size, p00 + size + 1
    return np.concatenate([np.c_[p00, p11, p01], np.c_[p00, p10, p11]])


def _hinges(triangles):
    """``(a, b, c, d)`` for every edge a-b shared by two triangles (a, b, c) and (., ., d)."""
    t = np.asarray(triangles)
    # every triangle edge with the corner opposite to it
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    opposite = np.concatenate([t[:, 2], t[:, 0], t[:, 1]])
    key = np.sort(edges, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, edges, opposite = key[order], edges[order], opposite[order]
    shared = np.flatnonzero(np.all(key[1:] == key[:-1], axis=1))  # pairs (s, s + 1)
    return np.c_[edges[shared], opposite[shared], opposite[shared + 1]]


def cloth(
    size=16,
    width=1.0,
    compliance=0.0,
    shear_compliance=None,
    bending_compliance=1.0,
    stretch="distance",
    hanging=False,
    substeps=10,
    iterations=1,
    registry=None,
):
    """A size x size cloth pinned at two corners, released flat and level (falls and swings).

    Stretch: ``distance`` constraints along the grid lines and, for shear, along both
    diagonals of every quad (``stretch="distance"``), or one ``strain_triangle`` (Green
    strain, FEM style) per triangle (``stretch="strain"``).  Bending: a ``dihedral``
    constraint across every interior triangle edge, rest angle 0 (flat), compliance
    ``bending_compliance`` in rad/(N m); ``None`` leaves bending out.  ``hanging=True``
    starts it hanging straight down from its two pinned corners instead.  Unit particle
    masses; ``width`` is the side length in metres.
    """
    distance, dihedral, strain_triangle = _constraints(registry, "distance", "dihedral", "strain_triangle")
    size = _count("size", size, 2)
    if stretch not in ("distance", "strain"):
        raise ValueError(f"stretch must be 'distance' or 'strain', got {stretch!r}")
    settings = _settings(3, substeps, iterations)
    spacing = _positive("width", width) / (size - 1)
    i, j = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    uv = np.c_[j.ravel(), i.ravel()] * spacing  # material coordinates
    if hanging:  # in the xy plane, row 0 on top at height `width`
        x = np.c_[uv[:, 0], width - uv[:, 1], np.zeros(size * size)]
    else:  # level, at height `width`
        x = np.c_[uv[:, 0], np.full(size * size, width), uv[:, 1]]
    w = np.ones(size * size)
    w[[0, size - 1]] = 0.0  # the two corners of row 0
    scene = cl.Scene(x, inv_mass=w)
    ids = np.arange(size * size).reshape(size, size)
    tris = _grid_triangles(size)
    if stretch == "distance":
        grid = np.concatenate(
            [np.c_[ids[:, :-1].ravel(), ids[:, 1:].ravel()], np.c_[ids[:-1, :].ravel(), ids[1:, :].ravel()]]
        )
        diagonals = np.concatenate(
            [np.c_[ids[:-1, :-1].ravel(), ids[1:, 1:].ravel()], np.c_[ids[:-1, 1:].ravel(), ids[1:, :-1].ravel()]]
        )
        scene.add(distance, grid, compliance=compliance)
        scene.add(distance, diagonals, compliance=compliance if shear_compliance is None else shear_compliance)
    else:
        e = uv[tris]
        Dm = np.stack([e[:, 1] - e[:, 0], e[:, 2] - e[:, 0]], axis=-1)  # rest edges as columns
        scene.add(strain_triangle, tris, compliance=compliance, rest_inverse=np.linalg.inv(Dm))
    if bending_compliance is not None:
        scene.add(dihedral, _hinges(tris), compliance=bending_compliance, rest=0.0)
    return scene, settings


# The six tetrahedra of a unit cube sharing its main diagonal 0-7 (Kuhn's subdivision);
# corner k of the cube is at offset (k & 1, (k >> 1) & 1, (k >> 2) & 1).
_CUBE_TETS = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]])


def _tet_block(cells):
    """Vertices and positively oriented tetrahedra of a ``cells``^3 block of unit cubes."""
    m = cells + 1
    grid = np.stack(np.meshgrid(np.arange(m), np.arange(m), np.arange(m), indexing="ij"), axis=-1)
    vertices = grid.reshape(-1, 3).astype(float)
    vid = lambda x, y, z: (x * m + y) * m + z  # noqa: E731
    cx, cy, cz = (c.ravel() for c in np.meshgrid(*(np.arange(cells),) * 3, indexing="ij"))
    corners = np.stack([vid(cx + (k & 1), cy + ((k >> 1) & 1), cz + ((k >> 2) & 1)) for k in range(8)], axis=-1)
    tets = corners[:, _CUBE_TETS].reshape(-1, 4)
    a, b, c, d = (vertices[tets[:, k]] for k in range(4))
    negative = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) < 0
    tets[negative] = tets[negative][:, [0, 2, 1, 3]]
    return vertices, tets


def softbody(
    cells=3,
    width=0.5,
    height=0.6,
    tilt=25.0,
    edge_compliance=1e-4,
    volume_compliance=0.0,
    substeps=5,
    iterations=1,
    registry=None,
):
    """A tetrahedral block dropped on a floor: edge and volume constraints, a plane below.

    A cube of ``cells``^3 cells (6 tetrahedra each), ``width`` wide, tilted by ``tilt``
    degrees and released with its lowest corner ``height`` above the floor y = 0.  Every
    tetrahedron edge is a ``distance`` constraint (``edge_compliance``), every tetrahedron a
    ``volume`` constraint (``volume_compliance``), every particle a ``plane`` inequality.
    """
    distance, volume, plane = _constraints(registry, "distance", "volume", "plane")
    cells = _count("cells", cells, 1)
    settings = _settings(3, substeps, iterations)
    vertices, tets = _tet_block(cells)
    x = (vertices / cells - 0.5) * _positive("width", width)
    a, b = np.radians(tilt), np.radians(0.6 * tilt)
    rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(b), -np.sin(b)], [0.0, np.sin(b), np.cos(b)]])
    x = x @ (rx @ rz).T
    x[:, 1] += height - x[:, 1].min()
    scene = cl.Scene(x)
    pairs = np.sort(tets[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2), axis=1)
    scene.add(distance, np.unique(pairs, axis=0), compliance=edge_compliance)
    scene.add(volume, tets, compliance=volume_compliance)
    floor_point, floor_normal = [0.0, 0.0, 0.0], [0.0, 1.0, 0.0]
    scene.add(plane, np.arange(len(x))[:, None], normal=floor_normal, offset=0.0)
    return scene, settings, cl.DrawingHints(planes=[(floor_point, floor_normal)])


@cl.hookimpl
def constraint_lab_scenes():
    return {"chain": chain, "pendulum": pendulum, "cloth": cloth, "softbody": softbody}
