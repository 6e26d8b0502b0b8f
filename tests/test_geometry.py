"""Geometry against analytic oracles and independent computations."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from anchorcov import lloyd
from anchorcov.geometry import (
    SE2,
    ConvexPolygon,
    GaussianMixture,
    GridDensity,
    Square,
    Uniform,
    cell_moments,
    clip_halfplane,
    polygon_area,
    polygon_centroid,
    polygon_moments,
    voronoi_cell,
    voronoi_cells,
    wrap_angle,
)


@functools.cache
def unit() -> ConvexPolygon:
    """The unit square, made on first use: a region computes its area by a kernel, which would
    otherwise run while pytest collects this module."""
    return ConvexPolygon([[0, 0], [1, 0], [1, 1], [0, 1]])


finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
angles = st.floats(-10 * math.pi, 10 * math.pi, allow_nan=False)


# -- SE(2) --------------------------------------------------------------------------------
@given(finite, finite, angles, finite, finite, angles)
def test_se2_compose_inverse_round_trip(x, y, t, u, v, s):
    a, b = SE2(x, y, t), SE2(u, v, s)
    pts = np.array([[0.3, -1.2], [4.0, 2.5]])
    np.testing.assert_allclose(a.compose(b).apply(pts), a.apply(b.apply(pts)), atol=1e-9)
    np.testing.assert_allclose(a.inverse().apply(a.apply(pts)), pts, atol=1e-9)
    np.testing.assert_allclose(a.compose(a.inverse()).matrix(), np.eye(3), atol=1e-9)
    np.testing.assert_allclose(SE2.from_matrix(a.matrix()).matrix(), a.matrix(), atol=1e-12)


@given(angles)
def test_wrap_angle_range_and_equivalence(t):
    w = wrap_angle(t)
    assert -math.pi <= w < math.pi
    assert math.isclose(math.cos(w), math.cos(t), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(t), abs_tol=1e-9)


# -- polygon oracles --------------------------------------------------------------------------
@pytest.mark.parametrize(("a", "b"), [(1.0, 1.0), (2.0, 0.5), (3.0, 7.0)])
def test_rectangle_moments(a, b):
    rect = [[0, 0], [a, 0], [a, b], [0, b]]
    area, first, cost = polygon_moments(rect, about=(a / 2, b / 2))
    assert area == pytest.approx(a * b, rel=1e-15)
    np.testing.assert_allclose(first, 0.0, atol=1e-14 * a * b)
    # Polar moment about the centroid J = ab(a² + b²)/12; the cost carries the ½.
    assert cost == pytest.approx(0.5 * a * b * (a * a + b * b) / 12, rel=1e-14)


def test_right_isosceles_triangle_polar_moment():
    tri = [[0, 0], [1, 0], [0, 1]]
    c = polygon_centroid(tri)
    np.testing.assert_allclose(c, [1 / 3, 1 / 3], rtol=1e-15)
    _, _, cost = polygon_moments(tri, about=c)
    assert 2 * cost == pytest.approx(1 / 18, rel=1e-14)


def test_regular_hexagon():
    s = 1.7
    hexagon = [[s * math.cos(k * math.pi / 3), s * math.sin(k * math.pi / 3)] for k in range(6)]
    area, first, cost = polygon_moments(hexagon)
    assert area == pytest.approx(3 * math.sqrt(3) / 2 * s * s, rel=1e-14)
    np.testing.assert_allclose(first, 0.0, atol=1e-14)
    assert 2 * cost == pytest.approx(5 * math.sqrt(3) / 8 * s**4, rel=1e-14)


def test_moments_about_far_point_are_exact_shift():
    rect = [[0, 0], [1, 0], [1, 2], [0, 2]]
    p = np.array([1e4, -3e4])
    area, first, cost = polygon_moments(rect, about=p)
    c = np.array([0.5, 1.0])
    j_c = 2 * (1 + 4) / 12
    assert cost == pytest.approx(0.5 * (j_c + area * np.sum((c - p) ** 2)), rel=1e-14)
    np.testing.assert_allclose(first, area * (c - p), rtol=1e-14)


def test_clip_halfplane():
    out = clip_halfplane(unit().vertices, [1.0, 0.0], 0.25)
    assert polygon_area(out) == pytest.approx(0.25, rel=1e-15)
    assert clip_halfplane(unit().vertices, [1.0, 0.0], -1.0).shape == (0, 2)


def test_convex_polygon_validation():
    with pytest.raises(ValueError, match="convex"):
        ConvexPolygon([[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]])
    with pytest.raises(ValueError, match="zero area"):
        ConvexPolygon([[0, 0], [1, 1], [2, 2]])
    with pytest.raises(ValueError, match="half_width"):
        Square((0, 0), -1.0)
    clockwise = ConvexPolygon([[0, 0], [0, 1], [1, 1], [1, 0]])
    assert clockwise.area == pytest.approx(1.0)


def test_a_region_freezes_its_own_vertices_not_the_callers():
    """The region's vertices are read-only (its normals depend on them), but the caller's
    array stays writable, and the kernels get a writable copy with the same values (a read-only
    array would compile every kernel a second time)."""
    mine = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    region = ConvexPolygon(mine)
    assert mine.flags.writeable
    mine[0, 0] = 5.0  # the region does not alias the caller's array
    assert region.vertices[0, 0] == 0.0 and not region.vertices.flags.writeable
    for r in (region, Square((1.0, 2.0), 0.5, 0.3)):
        kernel = r.kernel_vertices
        assert kernel.flags.writeable and kernel.flags.c_contiguous
        np.testing.assert_array_equal(kernel, r.vertices)
        assert r.kernel_vertices is kernel  # made once per region


def test_square_is_eq_square():
    # Eq. (5): |u+v| + |u−v| ≤ 2r*  ⇔  max(|u|, |v|) ≤ r*, rotated by θ* about the anchor.
    rng = np.random.default_rng(3)
    sq = Square((0.4, -0.2), 1.3, 0.7)
    q = rng.uniform(-3, 3, (4000, 2))
    uv = (q - sq.center) @ np.array(
        [[math.cos(0.7), -math.sin(0.7)], [math.sin(0.7), math.cos(0.7)]]
    )
    inside = np.abs(uv[:, 0] + uv[:, 1]) + np.abs(uv[:, 0] - uv[:, 1]) <= 2 * 1.3
    np.testing.assert_array_equal(sq.contains(q), inside)
    assert sq.area == pytest.approx(4 * 1.3**2, rel=1e-14)


# -- Voronoi partition properties ---------------------------------------------------------
def _inside(cell: np.ndarray, q: np.ndarray, tol: float) -> np.ndarray:
    """Points within ``tol`` of the closed convex cell (left of every counter-clockwise edge)."""
    e = np.roll(cell, -1, axis=0) - cell
    length = np.hypot(e[:, 0], e[:, 1])
    keep = length > 0
    e, v, length = e[keep], cell[keep], length[keep]
    rel = q[:, None, :] - v[None, :, :]
    signed = (e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]) / length
    return np.all(signed >= -tol, axis=1)


def _check_partition(points: np.ndarray, region: ConvexPolygon, rng: np.random.Generator) -> None:
    cells = voronoi_cells(points, region)
    assert len(cells) == len(points)
    areas = np.array([polygon_area(c) if len(c) else 0.0 for c in cells])
    assert np.all(areas >= 0)
    assert areas.sum() == pytest.approx(region.area, rel=1e-12)
    for c in cells:
        assert np.isfinite(c).all()
        if len(c) >= 3:
            e = np.roll(c, -1, axis=0) - c
            cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
            assert np.all(cross >= -1e-9 * region.area)
    # Independent oracle: a random point of the region lies in the cell of its nearest
    # generator (brute force), and in no other cell's interior.
    q = region.sample(rng, 300)
    d = np.linalg.norm(q[:, None, :] - points[None, :, :], axis=2)
    # Generators closer than the snap lattice (2⁻⁴⁰ of the region's size) are one point.
    gaps = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    unique = bool(np.all(gaps[~np.eye(len(points), dtype=bool)] > 1e-10 * math.sqrt(region.area)))
    for c, cell in enumerate(cells):
        if len(cell) < 3:
            continue
        inside = _inside(cell, q, -1e-9 * math.sqrt(region.area))
        if unique:
            # Ties in floating point are allowed: the cell's generator is a nearest one.
            nearest = d[inside].min(axis=1)
            assert np.all(d[inside, c] <= nearest * (1 + 1e-12) + 1e-300)
    for i, p in enumerate(points):
        if region.contains(p) and len(cells[i]) >= 3:
            assert _inside(cells[i], p[None, :], 1e-9).all()


point_sets = st.integers(1, 40).flatmap(
    lambda n: st.lists(
        st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), min_size=n, max_size=n
    )
)


@given(point_sets, st.floats(-math.pi, math.pi), st.integers(0, 2**31))
def test_voronoi_partition_random(pts, angle, seed):
    region = Square((0.1, -0.2), 1.0, angle)
    _check_partition(np.array(pts, dtype=float), region, np.random.default_rng(seed))


def test_voronoi_matches_scipy_hull_region_general_polygon():
    rng = np.random.default_rng(11)
    hull = ConvexHull(rng.normal(size=(30, 2)))
    region = ConvexPolygon(hull.points[hull.vertices])
    _check_partition(rng.normal(scale=0.7, size=(25, 2)), region, rng)


def test_single_cell_equals_all_cells():
    rng = np.random.default_rng(5)
    pts = rng.uniform(-1, 1, (60, 2))
    region = Square((0, 0), 1.0, 0.2)
    cells = voronoi_cells(pts, region)
    for i in range(0, 60, 7):
        np.testing.assert_array_equal(voronoi_cell(pts, i, region), cells[i])


@pytest.mark.parametrize(
    "points",
    [
        np.array([[0.2, 0.3]]),  # N = 1
        np.array([[0.5, 0.5], [0.5, 0.5]]),  # two coincident
        np.array([[0.5, 0.5]] * 5 + [[0.1, 0.9]]),  # a coincident group and another point
        np.array([[0.1, 0.5], [0.3, 0.5], [0.6, 0.5], [0.9, 0.5]]),  # collinear
        np.array([[2.0, 2.0], [3.0, -1.0], [0.5, 0.5]]),  # outside the region
        np.array([[5.0, 5.0], [6.0, 5.0]]),  # all outside
        np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]),  # on the corners
    ],
)
def test_degenerate_configurations(points):
    _check_partition(points, unit(), np.random.default_rng(0))
    m = cell_moments(voronoi_cells(points, unit()), Uniform(), about=points)
    assert np.isfinite(m.mass).all() and np.isfinite(m.centroid).all() and np.isfinite(m.cost).all()


def test_coincident_rule_is_equal_sectors():
    # Two coincident points at the centre split the square into the lower and upper halves
    # (sectors [0, π) and [π, 2π) from the +x axis), lower index first.
    cells = voronoi_cells(np.array([[0.5, 0.5], [0.5, 0.5]]), unit())
    np.testing.assert_allclose(polygon_centroid(cells[0]), [0.5, 0.75], atol=1e-15)
    np.testing.assert_allclose(polygon_centroid(cells[1]), [0.5, 0.25], atol=1e-15)


# -- densities and moments -------------------------------------------------------------------
def test_zero_mass_cell_has_geometric_centroid():
    grid = GridDensity(np.array([[1.0, 0.0]]), (0.0, 1.0, 0.0, 1.0))  # zero on x > 0.5
    cell = np.array([[0.6, 0.1], [0.9, 0.1], [0.9, 0.4], [0.6, 0.4]])
    m = cell_moments([cell], grid, about=[[0.7, 0.2]])
    assert m.mass[0] == 0.0
    np.testing.assert_allclose(m.centroid[0], [0.75, 0.25], atol=1e-15)


def test_grid_density_exact_against_subcell_sum():
    rng = np.random.default_rng(2)
    values = rng.uniform(0, 3, (4, 5))
    grid = GridDensity(values, (-1.0, 1.5, -1.0, 1.0))
    tri = np.array([[-0.8, -0.7], [1.3, -0.2], [-0.1, 0.9]])
    m = cell_moments([tri], grid, about=[[0.2, 0.1]])
    # Independent: clip the triangle to each pixel with the half-plane clipper, one by one.
    dx, dy = 2.5 / 5, 2.0 / 4
    mass = 0.0
    first = np.zeros(2)
    cost = 0.0
    for r in range(4):
        for c in range(5):
            x0, y0 = -1.0 + c * dx, -1.0 + r * dy
            piece = tri
            for n, h in (((-1, 0), -x0), ((1, 0), x0 + dx), ((0, -1), -y0), ((0, 1), y0 + dy)):
                piece = clip_halfplane(piece, n, h) if len(piece) else piece
            if len(piece):
                a, f, j = polygon_moments(piece, about=(0.2, 0.1))
                mass += values[r, c] * a
                first += values[r, c] * f
                cost += values[r, c] * j
    assert m.mass[0] == pytest.approx(mass, rel=1e-13)
    np.testing.assert_allclose(m.centroid[0], np.array([0.2, 0.1]) + first / mass, rtol=1e-13)
    assert m.cost[0] == pytest.approx(cost, rel=1e-13)


@given(finite, finite, angles)
def test_densities_in_any_frame(x, y, t):
    """Moments of a cell in frame B equal the moments in frame A mapped by the transform."""
    transform = SE2(x, y, t)
    rng = np.random.default_rng(0)
    grid = GridDensity(rng.uniform(0, 1, (3, 3)), (-1.0, 1.0, -1.0, 1.0))
    cell = np.array([[-0.5, -0.4], [0.7, -0.3], [0.4, 0.6], [-0.6, 0.5]])
    about = np.array([[0.1, 0.05]])
    a = cell_moments([cell], grid, about)
    b = cell_moments([transform.apply(cell)], grid.transformed(transform), transform.apply(about))
    assert b.mass[0] == pytest.approx(a.mass[0], rel=1e-10)
    assert b.cost[0] == pytest.approx(a.cost[0], rel=1e-10)
    np.testing.assert_allclose(b.centroid[0], transform.apply(a.centroid[0]), atol=1e-9)


# -- Lloyd ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("start", "optimum"),
    [
        ([[0.3, 0.6]], 1 / 12),
        ([[0.3, 0.45], [0.6, 0.55]], 5 / 96),
        ([[0.2, 0.3], [0.7, 0.2], [0.3, 0.8], [0.8, 0.7]], 1 / 48),
        (
            [[0.15 + 0.33 * i + 0.01 * j, 0.18 + 0.32 * j] for i in range(3) for j in range(3)],
            1 / 108,
        ),
    ],
)
def test_cvt_unit_square_oracles(start, optimum):
    result = lloyd(start, unit(), Uniform(), tol=1e-10, max_iter=50_000)
    assert result.converged
    assert result.costs[-1] == pytest.approx(optimum, rel=1e-9)


@given(st.integers(1, 25), st.integers(0, 2**31))
def test_lloyd_monotone_descent(n, seed):
    rng = np.random.default_rng(seed)
    result = lloyd(rng.uniform(-1.5, 1.5, (n, 2)), Square((0, 0), 1.0, 0.3), Uniform(), max_iter=40)
    assert np.all(np.diff(result.costs) <= 1e-12 * result.costs[0])
    assert result.positions.shape == (n, 2)


@given(finite, finite, angles)
def test_gaussian_mixture_in_any_frame(x, y, t):
    transform = SE2(x, y, t)
    phi = GaussianMixture(
        [[0.2, -0.1], [-0.6, 0.5]],
        [[[0.3, 0.1], [0.1, 0.2]], [[0.05, 0.0], [0.0, 0.4]]],
        [0.6, 0.4],
    )
    cell = np.array([[-0.5, -0.4], [0.7, -0.3], [0.4, 0.6], [-0.6, 0.5]])
    about = np.array([[0.1, 0.05]])
    a = cell_moments([cell], phi, about)
    b = cell_moments([transform.apply(cell)], phi.transformed(transform), transform.apply(about))
    assert b.mass[0] == pytest.approx(a.mass[0], rel=1e-10)
    assert b.cost[0] == pytest.approx(a.cost[0], rel=1e-10)
    np.testing.assert_allclose(b.centroid[0], transform.apply(a.centroid[0]), atol=1e-9)


@given(st.integers(1, 12), st.integers(0, 2**31))
def test_lloyd_monotone_descent_gaussian_mixture(n, seed):
    rng = np.random.default_rng(seed)
    phi = GaussianMixture(
        rng.uniform(-1.5, 1.5, (3, 2)),
        [np.diag(rng.uniform(0.05, 0.5, 2)) for _ in range(3)],
        rng.uniform(0.1, 1.0, 3),
    )
    result = lloyd(rng.uniform(-1, 1, (n, 2)), Square((0, 0), 1.0, 0.5), phi, max_iter=30)
    assert np.all(np.diff(result.costs) <= 1e-12 * result.costs[0])
    assert np.isfinite(result.positions).all()


def test_star_is_not_a_convex_polygon():
    star = [[math.cos(4 * math.pi * k / 5), math.sin(4 * math.pi * k / 5)] for k in range(5)]
    with pytest.raises(ValueError, match="self-intersecting"):
        ConvexPolygon(star)


def test_closest_point():
    np.testing.assert_allclose(unit().closest_point([2.0, 0.5]), [1.0, 0.5])
    np.testing.assert_allclose(unit().closest_point([-1.0, -2.0]), [0.0, 0.0])
    np.testing.assert_allclose(unit().closest_point([0.3, 0.4]), [0.3, 0.4])


@pytest.mark.parametrize("n", [1, 2, 7, 30, 80])
def test_compiled_uniform_lloyd_equals_the_python_loop(n: int) -> None:
    """``record_costs=False`` with φ ≡ 1 runs one compiled loop; it must take the same steps
    (positions bit for bit, iterations, convergence) and end at the same cost."""
    region = Square((0.3, -0.2), 2.0, 0.4)
    rng = np.random.default_rng(n)
    start = region.sample(rng, n)
    if n >= 7:
        start[1] = start[0]  # a coincident pair: the sector rule must agree too
    for tol, max_iter in [(1e-9, 10_000), (1e-3, 5)]:
        a = lloyd(start, region, Uniform(), tol=tol, max_iter=max_iter)
        b = lloyd(start, region, Uniform(), tol=tol, max_iter=max_iter, record_costs=False)
        np.testing.assert_array_equal(a.positions, b.positions)
        assert (a.iterations, a.converged) == (b.iterations, b.converged)
        assert b.costs.shape == (1,) and b.costs[0] == pytest.approx(a.costs[-1], rel=1e-14)
