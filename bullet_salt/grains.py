"""Grains that are not spheres: their geometry, mass properties and support (issue 24).

A grain is one rigid body made of :class:`Part` primitives (sphere, box, ellipsoid, capsule,
convex hull) in the *grain frame*: origin at the centre of mass, axes along the principal axes
of inertia; x_g along the plate and y_g its normal at angle 0, z_g the plate's cross axis (the
axis of the planar spin). Box, ellipsoid and capsule are given in that frame directly
(``size`` along x_g, y_g, z_g; a capsule's axis along x_g); a clump's or a mesh's own
coordinates are moved to their centre of mass and turned onto their principal axes, ordered
so that the moments grow from x_g to z_g (z_g, the cross axis, carries the largest moment:
the stable axis of a free rigid body; a planar clump keeps its plane).

Mass properties per unit density (SI): :class:`Grain` ``volume`` [m³] and ``gyration``
(I_x, I_y, I_z)/m [m²]. Closed forms for box, ellipsoid, capsule and a clump whose spheres
do not overlap; a clump's overlaps are counted once (the union): the spheres' exact sums minus
the double-counted lenses, which are integrated on a grid of lines (exact along x_g, midpoint
rule across on :data:`OVERLAP_LINES`² lines; tests/test_grains.py checks it against the
two-sphere lens in closed form); a mesh is its convex hull, decomposed into tetrahedra (exact).
The volume-equivalent diameter D_v = (6V/π)^(1/3) is the grain's ``Particle.diameter``.

Planar orientation: ``angle`` θ [rad], clockwise positive about the cross axis (the rotating
sphere's convention, docs/rotation.md): a grain-frame point p sits at the world offset
(p_x cos θ + p_y sin θ, -p_x sin θ + p_y cos θ) from the centre of mass.

Ground floor: imports only :mod:`bullet_salt.errors` (and numpy; scipy for a mesh's hull,
imported when a mesh is read).
"""
from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any, NamedTuple, Sequence

import numpy as np

from .errors import InputError

__all__ = ["ELLIPSOID_HULL_POINTS", "GENERATED_CLUMP_MAX", "OVERLAP_LINES", "SHAPES", "Grain", "Part",
           "PlanarImpact", "ellipsoid_hull", "generated_clump", "geometry", "planar_impact",
           "lowest_point", "planar_offset", "read_vertices", "support_depth"]

#: grain shapes (``Particle.shape``); "sphere" is the paper's mass point / rotating sphere
SHAPES = ("sphere", "box", "ellipsoid", "capsule", "clump", "mesh")
#: lines per axis of the overlap quadrature of a clump (module docstring)
OVERLAP_LINES = 400
#: most spheres a generated clump may have
GENERATED_CLUMP_MAX = 500
#: points on the unit sphere used for an ellipsoid's hull in engines without an ellipsoid
#: primitive, and for the bounding radius (a geodesic-like Fibonacci set)
ELLIPSOID_HULL_POINTS = 642


class Part(NamedTuple):
    """One primitive of a grain, in the grain frame [m].

    kind: "sphere" (size (r,)), "box" (half extents (hx, hy, hz)), "ellipsoid" (semi-axes),
    "capsule" (radius r, half length of the cylinder h along x_g) or "hull" (``vertices``);
    pos: its centre."""
    kind: str
    pos: tuple[float, float, float]
    size: tuple[float, ...]
    vertices: tuple[tuple[float, float, float], ...] = ()


class Grain(NamedTuple):
    """A grain's geometry (module docstring): its parts, volume [m³], principal gyration
    (I_x, I_y, I_z)/m [m²], volume-equivalent diameter [m], bounding radius (an upper bound of
    the farthest surface point from the centre of mass) [m] and a lower bound of the support
    depth over all orientations (the lowest point's least depth below the centre of mass) [m]."""
    shape: str
    parts: tuple[Part, ...]
    volume: float
    gyration: tuple[float, float, float]
    d_v: float
    bounding_radius: float
    min_depth: float

    @property
    def planar_gyration(self) -> float:
        """I_z / m [m²]: the planar spin's moment per unit mass."""
        return self.gyration[2]


# --- support --------------------------------------------------------------------------------

def _part_support(part: Part, d: np.ndarray) -> np.ndarray:
    """max over the part of p·d for unit directions d [k, 3] (grain frame)."""
    c = np.asarray(part.pos, dtype=float)
    if part.kind == "sphere":
        return d @ c + part.size[0]
    if part.kind == "box":
        return d @ c + np.abs(d) @ np.asarray(part.size, dtype=float)
    if part.kind == "ellipsoid":
        s = np.asarray(part.size, dtype=float)
        return d @ c + np.sqrt(((d * s) ** 2).sum(axis=1))
    if part.kind == "capsule":
        r, h = part.size
        return d @ c + h * np.abs(d[:, 0]) + r
    v = np.asarray(part.vertices, dtype=float)
    return (d @ v.T).max(axis=1) + d @ c


def support_depth(grain: Grain, d: Any) -> np.ndarray:
    """h(d) = max over the grain of p·d for directions d [..., 3] (unit vectors, grain frame)."""
    d = np.atleast_2d(np.asarray(d, dtype=float))
    return np.max([_part_support(p, d) for p in grain.parts], axis=0)


def planar_offset(px: Any, py: Any, angle: Any) -> tuple[Any, Any]:
    """World offset (x, y) from the centre of mass of grain-frame point (px, py) at planar
    ``angle`` θ (clockwise positive)."""
    c, s = np.cos(angle), np.sin(angle)
    return px * c + py * s, -px * s + py * c


def lowest_point(grain: Grain, angle: float) -> tuple[float, float, float]:
    """(depth of the lowest point below the centre of mass, its grain-frame x, y) at planar
    ``angle`` [rad] (the support in the world's -y direction; for a flat face the face's
    centre is not singled out: any point of it may be returned, the depth is exact)."""
    c, s = math.cos(angle), math.sin(angle)
    d = np.array([[s, -c, 0.0]])           # world -y in the grain frame (R^T (0, -1))
    best, bp = -math.inf, (0.0, 0.0)
    for p in grain.parts:
        h = float(_part_support(p, d)[0])
        if h > best:
            best, bp = h, _support_point(p, d[0])
    return best, bp[0], bp[1]


def _support_point(part: Part, d: np.ndarray) -> tuple[float, float]:
    """The (x, y) of the part's point farthest along the planar unit direction d."""
    c = np.asarray(part.pos, dtype=float)
    if part.kind == "sphere":
        p = c + part.size[0] * d
    elif part.kind == "box":
        p = c + np.sign(d) * np.asarray(part.size, dtype=float)
    elif part.kind == "ellipsoid":
        s = np.asarray(part.size, dtype=float)
        p = c + s * s * d / math.sqrt(float(((d * s) ** 2).sum()))
    elif part.kind == "capsule":
        r, h = part.size
        p = c + np.array([h * math.copysign(1.0, d[0]) if d[0] else 0.0, 0.0, 0.0]) + r * d
    else:
        v = np.asarray(part.vertices, dtype=float)
        p = c + v[int(np.argmax(v @ d))]
    return float(p[0]), float(p[1])


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def ellipsoid_hull(semi: Sequence[float], n: int = ELLIPSOID_HULL_POINTS) -> np.ndarray:
    """Points on the ellipsoid of semi-axes ``semi`` [m] (n of them, a Fibonacci set mapped
    through the axes): its convex hull, for engines without an ellipsoid primitive."""
    return _fibonacci_sphere(n) * np.asarray(semi, dtype=float)


# --- mass properties ------------------------------------------------------------------------

def _sphere_moments(c: np.ndarray, r: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Exact (volume, first moment, second-moment matrix ∫ p pᵀ) of disjoint spheres."""
    v = 4.0 / 3.0 * math.pi * r ** 3
    first = (v[:, None] * c).sum(axis=0)
    second = np.einsum("i,ij,ik->jk", v, c, c) + np.eye(3) * float((v * r * r).sum()) / 5.0
    return float(v.sum()), first, second


def _union_line_moments(c: np.ndarray, r: np.ndarray, lines: int) -> tuple[float, np.ndarray, np.ndarray]:
    """(volume, first moment, ∫ p pᵀ) of the union of spheres, and of each sphere on its own
    summed, on the same grid of x-lines (exact along x, midpoint in y, z): returns the
    *overlap* (sum of singles minus the union), whose grid error is that of the lens edges only."""
    lo = (c - r[:, None]).min(axis=0)
    hi = (c + r[:, None]).max(axis=0)
    hy, hz = (hi[1] - lo[1]) / lines, (hi[2] - lo[2]) / lines
    ys = lo[1] + hy * (np.arange(lines) + 0.5)
    zs = lo[2] + hz * (np.arange(lines) + 0.5)
    Y, Z = np.meshgrid(ys, zs, indexing="ij")
    Y, Z = Y.ravel(), Z.ravel()
    rho2 = (Y[:, None] - c[None, :, 1]) ** 2 + (Z[:, None] - c[None, :, 2]) ** 2
    half = np.sqrt(np.clip(r[None, :] ** 2 - rho2, 0.0, None))
    hit = half > 0.0
    a = np.where(hit, c[None, :, 0] - half, 0.0)
    b = np.where(hit, c[None, :, 0] + half, 0.0)

    def integrals(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """∫ x^p dx over [a, b] for p = 0, 1, 2 (arrays of intervals) -> [3, ...]."""
        return np.stack([b - a, (b * b - a * a) / 2.0, (b ** 3 - a ** 3) / 3.0])

    single = integrals(a, b).sum(axis=2)                 # [3, lines²]: spheres counted separately
    order = np.argsort(a, axis=1)
    a_s = np.take_along_axis(a, order, axis=1)
    b_s = np.take_along_axis(b, order, axis=1)
    run = np.maximum.accumulate(b_s, axis=1)
    first = np.ones_like(a_s, dtype=bool)
    first[:, 1:] = a_s[:, 1:] > run[:, :-1]
    last = np.ones_like(first)
    last[:, :-1] = first[:, 1:]
    f_end = integrals(np.zeros_like(run), run)
    f_start = integrals(np.zeros_like(a_s), a_s)
    union = (np.where(last, f_end, 0.0) - np.where(first, f_start, 0.0)).sum(axis=2)
    over = (single - union) * hy * hz                    # [3, lines²] overlap per line
    vol = float(over[0].sum())
    mx, my, mz = float(over[1].sum()), float((over[0] * Y).sum()), float((over[0] * Z).sum())
    sxx = float(over[2].sum())
    syy, szz = float((over[0] * Y * Y).sum()), float((over[0] * Z * Z).sum())
    sxy, sxz, syz = float((over[1] * Y).sum()), float((over[1] * Z).sum()), float((over[0] * Y * Z).sum())
    second = np.array([[sxx, sxy, sxz], [sxy, syy, syz], [sxz, syz, szz]])
    # the midpoint rule across lines misses each sphere's own y-z extent by O(h²) per line: the
    # correction ∫ (h²/12) d²/dy² ... is left out; tests bound the total error against the lens
    return vol, np.array([mx, my, mz]), second


def _overlaps(c: np.ndarray, r: np.ndarray) -> bool:
    d = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=2)
    s = r[:, None] + r[None, :]
    np.fill_diagonal(d, np.inf)
    return bool((d < s * (1.0 - 1e-12)).any())


def _clump_moments(c: np.ndarray, r: np.ndarray, lines: int = OVERLAP_LINES) -> tuple[float, np.ndarray, np.ndarray]:
    vol, first, second = _sphere_moments(c, r)
    if len(r) > 1 and _overlaps(c, r):
        ov, of, os_ = _union_line_moments(c, r, lines)
        vol, first, second = vol - ov, first - of, second - os_
    return vol, first, second


def _hull_moments(v: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(volume, first moment, ∫ p pᵀ, hull vertices) of the convex hull of points ``v``."""
    try:
        from scipy.spatial import ConvexHull, QhullError  # only a mesh needs scipy
    except ImportError:  # pragma: no cover - scipy is a dependency
        raise
    try:
        hull = ConvexHull(v)
    except (QhullError, ValueError) as exc:
        raise InputError(f"Particle.mesh: the vertices span no volume (a convex hull needs 4 points "
                         f"not in one plane): {str(exc).splitlines()[0]}") from None
    o = v[hull.vertices].mean(axis=0)
    vol, first, second = 0.0, np.zeros(3), np.zeros((3, 3))
    for tri in hull.simplices:
        a, b, cc = v[tri[0]] - o, v[tri[1]] - o, v[tri[2]] - o
        dv = abs(float(np.dot(a, np.cross(b, cc)))) / 6.0
        vol += dv
        first += dv * (a + b + cc) / 4.0
        # ∫ p pᵀ over the tetrahedron (0, a, b, c): V/20 (Σ q qᵀ + (Σ q)(Σ q)ᵀ)
        s = a + b + cc
        second += dv / 20.0 * (np.outer(a, a) + np.outer(b, b) + np.outer(cc, cc) + np.outer(s, s))
    # back to the file's origin
    second = second + np.outer(first, o) + np.outer(o, first) + vol * np.outer(o, o)
    first = first + vol * o
    return vol, first, second, v[hull.vertices]


def _principal(vol: float, first: np.ndarray, second: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre of mass, rotation R whose columns are the principal axes ordered by growing
    moment, right-handed with deterministic signs, principal gyration (I/m)) from moments."""
    com = first / vol
    cov = second / vol - np.outer(com, com)              # ∫ q qᵀ / V about the centre
    inertia = np.trace(cov) * np.eye(3) - cov            # I / m
    w, R = np.linalg.eigh(inertia)
    for j in range(3):                                   # largest component of each axis positive
        k = int(np.argmax(np.abs(R[:, j])))
        if R[k, j] < 0:
            R[:, j] = -R[:, j]
    if np.linalg.det(R) < 0:
        R[:, 2] = -R[:, 2]
    return com, R, w


# --- building grains ------------------------------------------------------------------------

def _part_reach(part: Part) -> float:
    """Largest distance of the part's points from the grain's origin [m] (exact for a part at
    the origin, an upper bound otherwise)."""
    c = math.sqrt(sum(x * x for x in part.pos))
    if part.kind == "sphere":
        return c + part.size[0]
    if part.kind == "box":
        return c + math.sqrt(sum(x * x for x in part.size))
    if part.kind == "ellipsoid":
        return c + max(part.size)
    if part.kind == "capsule":
        return c + part.size[0] + part.size[1]
    return float(np.linalg.norm(np.asarray(part.vertices) + np.asarray(part.pos), axis=1).max())


def _finish(shape: str, parts: tuple[Part, ...], vol: float, gyr: Sequence[float]) -> Grain:
    """The Grain with its bounding radius and least support depth (over 721 planar angles and
    2000 directions in 3-D, less 1e-3 of the bounding radius: a lower bound for the watch)."""
    g = Grain(shape, parts, float(vol), tuple(float(x) for x in gyr), (6.0 * vol / math.pi) ** (1.0 / 3.0),
              0.0, 0.0)
    bound = max(_part_reach(p) for p in parts)
    th = np.linspace(0.0, 2.0 * math.pi, 721)
    planar = np.column_stack([np.sin(th), -np.cos(th), np.zeros_like(th)])
    least = min(float(support_depth(g, planar).min()), float(support_depth(g, _fibonacci_sphere(2000)).min()))
    return g._replace(bounding_radius=bound, min_depth=max(0.0, least - 1e-3 * bound))


def _box(size: Sequence[float]) -> Grain:
    a, b, c = size
    gyr = ((b * b + c * c) / 12.0, (a * a + c * c) / 12.0, (a * a + b * b) / 12.0)
    return _finish("box", (Part("box", (0.0, 0.0, 0.0), (a / 2, b / 2, c / 2)),), a * b * c, gyr)


def _ellipsoid(size: Sequence[float]) -> Grain:
    a, b, c = (x / 2.0 for x in size)
    gyr = ((b * b + c * c) / 5.0, (a * a + c * c) / 5.0, (a * a + b * b) / 5.0)
    return _finish("ellipsoid", (Part("ellipsoid", (0.0, 0.0, 0.0), (a, b, c)),),
                   4.0 / 3.0 * math.pi * a * b * c, gyr)


def _capsule(size: Sequence[float]) -> Grain:
    length, diameter = size
    r = diameter / 2.0
    h = length - diameter                                # cylinder length
    vc, vs = math.pi * r * r * h, 4.0 / 3.0 * math.pi * r ** 3
    v = vc + vs
    i_axis = (vc * r * r / 2.0 + vs * 2.0 / 5.0 * r * r) / v
    i_perp = (vc * (r * r / 4.0 + h * h / 12.0) + vs * (2.0 / 5.0 * r * r + h * h / 4.0 + 3.0 * h * r / 8.0)) / v
    return _finish("capsule", (Part("capsule", (0.0, 0.0, 0.0), (r, h / 2.0)),), v, (i_axis, i_perp, i_perp))


def _clump(centres: np.ndarray, radii: np.ndarray) -> Grain:
    vol, first, second = _clump_moments(centres, radii)
    com, R, w = _principal(vol, first, second)
    c = (centres - com) @ R
    parts = tuple(Part("sphere", tuple(float(x) for x in ci), (float(ri),)) for ci, ri in zip(c, radii))
    return _finish("clump", parts, vol, w)


def generated_clump(count: int, diameter: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(centres [count, 3], radii) of an agglomerate of ``count`` touching primaries of
    ``diameter`` [m]: random sequential attachment from ``numpy.random.SeedSequence(seed)``
    (each new primary touches a randomly chosen one, in a uniformly random direction, and may
    not overlap any other; primaries touch at points, so the union's volume is their sum)."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
    c = np.zeros((1, 3))
    while len(c) < count:
        j = int(rng.integers(len(c)))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        p = c[j] + diameter * u
        if (np.linalg.norm(c - p, axis=1) >= diameter * (1.0 - 1e-9)).all():
            c = np.vstack([c, p])
    return c, np.full(count, diameter / 2.0)


def read_vertices(path: str | Path) -> np.ndarray:
    """Vertices [n, 3] of a mesh file, in metres: Wavefront OBJ (its ``v x y z`` lines) or a
    plain text file of ``x y z`` rows (whitespace or comma separated, ``#`` comments)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"Particle.mesh: cannot read {path} ({exc.strerror or exc})") from None
    rows = []
    obj = path.suffix.lower() == ".obj"
    for k, line in enumerate(text.splitlines(), start=1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        if obj:
            if not s.startswith("v "):
                continue
            s = s[2:]
        parts = s.replace(",", " ").split()
        try:
            vals = [float(x) for x in parts[:3]]
        except ValueError:
            raise InputError(f"Particle.mesh: {path} line {k}: not a vertex ({line.strip()!r})") from None
        if len(vals) != 3 or not all(map(math.isfinite, vals)):
            raise InputError(f"Particle.mesh: {path} line {k}: a vertex needs 3 finite numbers")
        rows.append(vals)
    if len(rows) < 4:
        raise InputError(f"Particle.mesh: {path} has {len(rows)} vertices, a convex hull needs >= 4")
    return np.array(rows)


def _mesh(vertices: np.ndarray, size: Sequence[float] | None) -> Grain:
    v = np.asarray(vertices, dtype=float)
    if size is not None:
        ext = v.max(axis=0) - v.min(axis=0)
        if (ext <= 0).any():
            raise InputError("Particle.mesh: the vertices are flat along an axis; size cannot scale them")
        v = (v - v.min(axis=0)) * (np.asarray(size, dtype=float) / ext)
    vol, first, second, hv = _hull_moments(v)
    com, R, w = _principal(vol, first, second)
    hv = (hv - com) @ R
    part = Part("hull", (0.0, 0.0, 0.0), (), tuple(tuple(float(x) for x in p) for p in hv))
    return _finish("mesh", (part,), vol, w)


@functools.lru_cache(maxsize=64)
def geometry(shape: str, size: tuple[float, ...] | None = None,
             spheres: tuple[tuple[float, float, float, float], ...] | None = None,
             clump_count: int = 0, clump_seed: int = 0, mesh: str | None = None) -> Grain:
    """The :class:`Grain` of a validated shape specification (the ``Particle`` fields of the
    same names; cached). Raises InputError for a mesh file that cannot be read or spans no
    volume."""
    if shape == "box":
        return _box(size)
    if shape == "ellipsoid":
        return _ellipsoid(size)
    if shape == "capsule":
        return _capsule(size)
    if shape == "clump":
        if spheres is not None:
            a = np.asarray(spheres, dtype=float)
            return _clump(a[:, :3], a[:, 3])
        return _clump(*generated_clump(clump_count, size[0], clump_seed))
    if shape == "mesh":
        return _mesh(read_vertices(mesh), size)
    raise InputError(f"no grain geometry for shape {shape!r} (one of {', '.join(SHAPES[1:])})")


# --- the rigid-body impact law (the physics checks' closed form; docs/grains.md) ------------

class PlanarImpact(NamedTuple):
    """Outcome of :func:`planar_impact`: the centre's velocity (vx, vy) [m/s] and spin ω
    [rad/s] after the impact (plate frame), the impulse (jt, jn) per mass [m/s] and the
    branch ("stick" or "slide")."""
    vx: float
    vy: float
    spin: float
    jt: float
    jn: float
    branch: str


def planar_impact(vx: float, vy: float, spin: float, rx: float, ry: float, gyration: float,
                  e: float, mu: float) -> PlanarImpact:
    """A rigid body's impact at one contact point on a plate (normal +y), in the plate frame.

    Centre velocity (vx, vy) [m/s], spin ω [rad/s] clockwise positive, contact point at the
    world offset (rx, ry) [m] from the centre, κ² = I/m = ``gyration`` [m²]. The contact
    point moves at u = (vx + ω ry, vy - ω rx); an impulse J = m (jt, jn) there changes v by
    (jt, jn) and ω by (ry jt - rx jn)/κ², so Δu = K (jt, jn) with
    K = [[1 + ry²/κ², -rx ry/κ²], [-rx ry/κ², 1 + rx²/κ²]].
    Newton's restitution at the point: u_n' = -e u_n. Coulomb friction at velocity level (the
    law a time-stepping rigid-body engine solves): sticking (u_t' = 0) if that impulse has
    |jt| <= μ jn (branch "stick"); else sliding with jt = -σ μ jn opposing the slip *after*
    the impact, σ = sign(u_t'), and jn = -(1 + e) u_n / (K_nn - σ μ K_nt): with σ the initial
    slip's sign when that is consistent (the slip slows but does not reverse: "slide", the
    paper's Eqs. 10-12 at the contact point), else σ = -sign(u_t) ("reverse": the coupling
    K_nt of the normal impulse reverses the slip; the friction then opposes the final slip).
    Returns the "slide" solution with branch "inconsistent" if neither is consistent.
    """
    k2 = gyration
    ut, un = vx + spin * ry, vy - spin * rx
    ktt, knn, ktn = 1.0 + ry * ry / k2, 1.0 + rx * rx / k2, -rx * ry / k2
    if un >= 0.0:
        return PlanarImpact(vx, vy, spin, 0.0, 0.0, "none")

    def out(jt: float, jn: float, branch: str) -> PlanarImpact:
        return PlanarImpact(vx + jt, vy + jn, spin + (ry * jt - rx * jn) / k2, jt, jn, branch)

    det = ktt * knn - ktn * ktn
    bt, bn = -ut, -(1.0 + e) * un                      # stick: K (jt, jn) = (-ut, -(1 + e) un)
    jt = (knn * bt - ktn * bn) / det
    jn = (ktt * bn - ktn * bt) / det
    if abs(jt) <= mu * jn and jn >= 0.0:
        return out(jt, jn, "stick")
    s0 = math.copysign(1.0, ut)
    first = None
    for sg, branch in ((s0, "slide"), (-s0, "reverse")):
        jn = -(1.0 + e) * un / (knn - sg * mu * ktn)
        jt = -sg * mu * jn
        ut2 = ut + ktt * jt + ktn * jn
        if jn >= 0.0 and ut2 * sg >= 0.0:
            return out(jt, jn, branch)
        first = first or (jt, jn)
    return out(first[0], first[1], "inconsistent")
