"""The geometry layer's public edge: cells right at every scale it accepts, and a TypeError or
ValueError naming the argument (and the limit) for everything else.

Cells are checked against independent facts, never against the code's earlier output: the
cells' areas sum to the region's (shoelace of the region's own vertices), every cell holds its
generator, a sample point lies in the cell of its brute-force nearest generator, and the cells
of a similar copy of a configuration are the similar copies of its cells.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from anchorcov.geometry import (
    ConvexPolygon,
    GaussianMixture,
    GridDensity,
    MovingGaussian,
    Square,
    Uniform,
    cell_moments,
    clip_halfplane,
    lloyd,
    partition_cost,
    polygon_area,
    polygon_centroid,
    polygon_moments,
    voronoi_cell,
    voronoi_cells,
)

SETTINGS = settings(max_examples=60, deadline=None)
U = 2.0**-52

scales = st.floats(-6, 12).map(lambda e: 10.0**e)
unit_points = st.lists(
    st.tuples(st.floats(-0.98, 0.98), st.floats(-0.98, 0.98)), min_size=1, max_size=16
).map(np.array)
angles = st.floats(-math.pi, math.pi)


def _translation(scale: float, exponent: float, direction: float) -> np.ndarray:
    """Up to 1e9, and at most 1e6 square sizes: the square's corners and the generators are
    rounded to about 2⁻⁵²·|t|, and these tests compare to 1e-7 of the square's size."""
    size = min(10.0**exponent, 1e6 * scale)
    return size * np.array([math.cos(direction), math.sin(direction)])


def _separated(u: np.ndarray, gap: float = 0.05) -> bool:
    d = np.hypot(*(u[:, None, :] - u[None, :, :]).transpose(2, 0, 1))
    return bool(np.all(d[np.triu_indices(len(u), 1)] > gap))


def _collinear(u: np.ndarray, rel: float = 1e-3) -> bool:
    """Whether the points lie within ``rel`` of their spread of one line (the smaller singular
    value of the centred points against the larger)."""
    s = np.linalg.svd(u - u.mean(axis=0), compute_uv=False)
    return bool(s[-1] <= rel * s[0])


def _rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def _areas(cells: list[np.ndarray]) -> np.ndarray:
    return np.array([polygon_area(c) if len(c) else 0.0 for c in cells])


def _inside(cell: np.ndarray, q: np.ndarray, tol: float) -> np.ndarray:
    """Whether points ``q (M, 2)`` lie in the convex counter-clockwise ``cell`` within ``tol``,
    each edge's test taken relative to its own start vertex."""
    a = cell
    e = np.roll(a, -1, axis=0) - a
    length = np.hypot(e[:, 0], e[:, 1])
    rel = q[:, None, :] - a[None, :, :]
    outward = (rel[..., 0] * e[None, :, 1] - rel[..., 1] * e[None, :, 0]) / length
    return np.all(outward <= tol, axis=1)


# -- scale and translation: cells tile the region and are the similar copies -----------------
@SETTINGS
@given(unit_points, scales, st.floats(-3, 9), angles, angles)
def test_cells_tile_a_scaled_translated_square(u, scale, t_exp, t_dir, angle):
    assume(_separated(u))
    t = _translation(scale, t_exp, t_dir)
    rot = _rot(angle)
    region = Square(center=t, half_width=scale, angle=angle)
    points = u @ rot.T * scale + t
    cells = voronoi_cells(points, region)
    tol = 1e-9 * scale + 64 * U * float(np.max(np.abs(t)))
    # The cells partition the region: the areas add up (relative to the region's own shoelace).
    areas = _areas(cells)
    assert np.all(areas >= 0)
    assert math.isclose(areas.sum(), polygon_area(region.vertices), rel_tol=1e-7)
    for i, cell in enumerate(cells):
        assert len(cell) >= 3  # generators inside the region and apart: no cell is empty
        assert _inside(cell, points[i : i + 1], tol)[0]
    # A sample point lies in the cell of its brute-force nearest generator (clear winners only).
    rng = np.random.default_rng(len(u))
    q = rng.uniform(-1, 1, (200, 2)) @ rot.T * scale + t
    d = np.hypot(*(q[:, None, :] - points[None, :, :]).transpose(2, 0, 1))
    order = np.sort(d, axis=1)
    clear = order[:, 1] - order[:, 0] > 1e-6 * scale if len(u) > 1 else np.ones(len(q), bool)
    nearest = np.argmin(d, axis=1)
    for i, cell in enumerate(cells):
        mine = clear & (nearest == i)
        assert np.all(_inside(cell, q[mine], tol))
    # Similarity: the same configuration at unit scale (mapped back from what was computed
    # here) has these cells' areas / scale² and centroids mapped back.
    back_points = (points - t) @ rot / scale
    back_region = ConvexPolygon((region.vertices - t) @ rot / scale)
    unit = voronoi_cells(back_points, back_region)
    np.testing.assert_allclose(areas / scale**2, _areas(unit), rtol=0, atol=4e-7)
    for cell, ref in zip(cells, unit, strict=True):
        c = (polygon_centroid(cell) - t) @ rot / scale
        np.testing.assert_allclose(c, polygon_centroid(ref), rtol=0, atol=1e-6)


@SETTINGS
@given(unit_points, scales, st.floats(-3, 9), angles)
def test_lloyd_is_similarity_equivariant(u, scale, t_exp, t_dir):
    # Not all on one line: collinear generators are an unstable equilibrium of Lloyd's map
    # (symmetric across their line, which each step keeps only in exact arithmetic), so one
    # frame's rounding grows off the line over 15 steps and the other's does not. Found by
    # hypothesis: u = (0, 0), (½, 0), (¼, 0), (0.68, 0) at scale 1e-3 drifted 0.04 off y = 0.
    assume(len(u) >= 3 and _separated(u) and not _collinear(u))
    t = _translation(scale, t_exp, t_dir)
    region = Square(center=t, half_width=scale)
    # tol far below anything reachable but an exact fixed point: both runs make max_iter steps.
    scaled = lloyd(u * scale + t, region, tol=1e-300 * scale, max_iter=15)
    unit = lloyd(u, Square(), tol=1e-300, max_iter=15)
    # A symmetric start can land exactly on a fixed point (u = (0, ½), (½, 0) does after one
    # step: a later step moves nothing, 0 ≤ tol), which one frame's rounding may reach and the
    # other's not; this property compares whole 15-step runs (fixed points: the CVT oracles).
    assume(not unit.converged and not scaled.converged)
    assert scaled.iterations == unit.iterations == 15
    np.testing.assert_allclose((scaled.positions - t) / scale, unit.positions, rtol=0, atol=1e-6)
    # H_V scales like scale⁴ (a mass scale² times a squared distance scale²) and descends.
    np.testing.assert_allclose(scaled.costs / scale**4, unit.costs, rtol=1e-6)
    assert np.all(np.diff(scaled.costs) <= 1e-9 * scaled.costs[0])


@pytest.mark.parametrize("exponent", [-490, -300, -201, -150, 150, 201, 300, 490])
def test_power_of_two_scales_give_the_same_bits(exponent):
    """A power-of-two scale is exact in float64, and so is the cells' internal rescale: at
    ~1e±147 (2^±490) the cells are the unit cells times the scale, bit for bit, though the
    squared distances there would be out of range without the rescale."""
    scale = 2.0**exponent
    u = np.random.default_rng(3).uniform(-0.9, 0.9, (40, 2))
    cells = voronoi_cells(u * scale, Square(half_width=scale))
    unit = voronoi_cells(u, Square())
    for cell, ref in zip(cells, unit, strict=True):
        np.testing.assert_array_equal(cell / scale, ref)
    assert math.isclose(_areas(cells).sum() / scale**2, 4.0, rel_tol=1e-12)


# -- generators far outside the region ------------------------------------------------------------
def test_far_generators_from_the_issue_get_the_whole_square():
    p = np.random.default_rng(0).uniform(-1, 1, (6, 2)) * 1e10
    cells = voronoi_cells(p, Square())
    areas = _areas(cells)
    # The square is small beside the generators' spacing: one generator, the nearest to every
    # point of it, owns all of it.
    corners = Square().vertices
    owner = np.argmin(np.hypot(*(corners[:, None, :] - p[None]).transpose(2, 0, 1)), axis=1)
    assert len(set(owner)) == 1
    assert math.isclose(areas[owner[0]], 4.0, rel_tol=1e-9)
    assert math.isclose(areas.sum(), 4.0, rel_tol=1e-9)
    result = lloyd(p, Square())
    assert result.iterations >= 1 and result.costs[0] > 0
    np.testing.assert_allclose(result.positions[owner[0]], [0.0, 0.0], atol=1e-9)


@SETTINGS
@given(st.floats(2, 10), st.integers(2, 10), st.integers(0, 2**32 - 1))
def test_far_generators_around_the_region_tile_it(exponent, n, seed):
    """Generators on a circle of radius D about the region: every bisector crosses it, so every
    cell is a wedge of it. The error grows like 2⁻⁵²·D/L (cells are computed relative to their
    generator) and is bounded here with a wide margin."""
    rng = np.random.default_rng(seed)
    ratio = 10.0**exponent
    theta = np.sort(rng.uniform(0, 2 * math.pi, n))
    p = rng.uniform(-0.5, 0.5, 2) + ratio * np.column_stack([np.cos(theta), np.sin(theta)])
    areas = _areas(voronoi_cells(p, Square()))
    assert abs(areas.sum() - 4.0) <= 4.0 * (1e-13 + 64 * U * ratio)


def test_generators_beyond_the_reach_limit_are_refused():
    p = np.array([[0.0, 0.0], [3e10, 0.0]])
    for call in (
        lambda: voronoi_cells(p, Square()),
        lambda: voronoi_cell(p, 0, Square()),
        lambda: lloyd(p, Square()),
        lambda: partition_cost(p, Square(), Uniform()),
    ):
        with pytest.raises(ValueError, match=r"points: every point must lie within 1e\+10 region"):
            call()


# -- non-finite input ---------------------------------------------------------------------------
P = np.array([[0.1, 0.2], [-0.5, 0.3], [0.4, -0.6]])


@functools.cache
def cells() -> list[np.ndarray]:
    """The cells of ``P``, computed on first use: not while pytest collects this module (which
    runs before any test, and in the Makefile's set-up beside the kernels' warm)."""
    return voronoi_cells(P, Square())


NAN_P = np.array([[0.1, np.nan], [0.2, 0.3]])
INF_P = np.array([[0.1, np.inf], [0.2, 0.3]])
EYE = np.eye(2)
INF_COV = np.array([[np.inf, 0.0], [0.0, 1.0]])

NON_FINITE = [
    (lambda: voronoi_cells(NAN_P, Square()), "voronoi_cells.points: must be finite"),
    (lambda: voronoi_cells(INF_P, Square()), "voronoi_cells.points: must be finite"),
    (lambda: voronoi_cell(NAN_P, 0, Square()), "voronoi_cell.points: must be finite"),
    (lambda: lloyd(NAN_P, Square()), "lloyd.points: must be finite"),
    (lambda: partition_cost(INF_P, Square(), Uniform()), "partition_cost.points: must be finite"),
    (lambda: cell_moments(cells(), Uniform(), P * np.nan), "cell_moments.about: must be finite"),
    (
        lambda: cell_moments([cells()[0] * np.inf, *cells()[1:]], Uniform(), P),
        r"cell_moments.cells\[0\]: must be finite",
    ),
    (lambda: ConvexPolygon([[0, 0], [np.nan, 0], [0, 1]]), "ConvexPolygon.vertices: must be fin"),
    (lambda: ConvexPolygon([[0, 0], [np.inf, 0], [0, 1]]), "ConvexPolygon.vertices: must be fin"),
    (lambda: Square(center=(np.nan, 0)), "Square.center: must be finite"),
    (lambda: Square(half_width=np.inf), "Square.half_width: must be finite"),
    (lambda: Square(angle=np.nan), "Square.angle: must be finite"),
    (lambda: Uniform(level=np.nan), "Uniform.level: must be finite"),
    (lambda: GaussianMixture([[np.nan, 0]], [EYE], [1.0]), "GaussianMixture.means: must be fin"),
    (lambda: GaussianMixture([[0, 0]], [INF_COV], [1.0]), "GaussianMixture.covs: must be fin"),
    (lambda: GaussianMixture([[0, 0]], [EYE], [np.nan]), "GaussianMixture.weights: must be fin"),
    (
        lambda: MovingGaussian(GaussianMixture([[0, 0]], [EYE], [1.0]), velocity=(np.nan, 0)),
        "MovingGaussian.velocity: must be finite",
    ),
    (lambda: GridDensity(np.full((2, 2), np.nan), (0, 1, 0, 1)), "GridDensity.values: must be fin"),
    (lambda: GridDensity(np.ones((2, 2)), (0, np.inf, 0, 1)), "GridDensity.extent: must be fin"),
    (lambda: lloyd(P, Square(), tol=np.nan), "lloyd.tol: must be finite"),
    (lambda: lloyd(P, Square(), tol=np.inf), "lloyd.tol: must be finite"),
    (lambda: polygon_area([[0, 0], [1, np.nan], [0, 1]]), "polygon: must be finite"),
    (lambda: polygon_moments(cells()[0], about=(np.nan, 0)), "polygon_moments.about: must be fin"),
    (lambda: clip_halfplane(cells()[0], (1.0, 0.0), np.nan), "clip_halfplane.offset: must be fin"),
    (lambda: Square().contains(P, tol=np.nan), "ConvexPolygon.contains.tol: must be finite"),
]


@pytest.mark.parametrize(("call", "message"), NON_FINITE)
def test_non_finite_input_is_a_value_error_naming_the_argument(call, message):
    with pytest.raises(ValueError, match=message):
        call()


# -- wrong types -----------------------------------------------------------------------------
WRONG_TYPES = [
    (lambda: voronoi_cells("abc", Square()), "voronoi_cells.points: must be an array of real"),
    (lambda: voronoi_cells(P, region=5), "voronoi_cells.region: must be a ConvexPolygon"),
    (lambda: voronoi_cells(P.astype(complex), Square()), "voronoi_cells.points: .* real numbers"),
    (lambda: voronoi_cells([[True, False]], Square()), "voronoi_cells.points: .* real numbers"),
    (lambda: voronoi_cells([[None, 1]], Square()), "voronoi_cells.points: .* real numbers"),
    (lambda: voronoi_cell(P, 1.5, Square()), "voronoi_cell.index: must be an integer"),
    (lambda: voronoi_cell(P, 0, "square"), "voronoi_cell.region: must be a ConvexPolygon"),
    (lambda: cell_moments(cells(), density=None, about=P), "cell_moments.density: must be a Densi"),
    (lambda: cell_moments(cells(), Uniform(), about="P"), "cell_moments.about: must be an array"),
    (lambda: cell_moments(5, Uniform(), about=P), "cell_moments.cells: must be a sequence"),
    (lambda: cell_moments(["ab"], Uniform(), about=P[:1]), r"cell_moments.cells\[0\]: must be"),
    (lambda: Square(half_width="1"), "Square.half_width: must be a real number"),
    (lambda: Square(half_width=True), "Square.half_width: must be a real number"),
    (lambda: Square(center="ab"), "Square.center: must be an array of real numbers"),
    (lambda: Square(angle=None), "Square.angle: must be a real number"),
    (lambda: ConvexPolygon("abc"), "ConvexPolygon.vertices: must be an array of real numbers"),
    (lambda: Uniform(level="2"), "Uniform.level: must be a real number"),
    (lambda: GaussianMixture("x", [EYE], [1.0]), "GaussianMixture.means: must be an array"),
    (lambda: GaussianMixture([[0, 0]], [EYE], ["1"]), "GaussianMixture.weights: must be an arr"),
    (lambda: MovingGaussian(Uniform()), "MovingGaussian.base: must be a GaussianMixture"),
    (lambda: GridDensity(np.ones((2, 2)), (0, 1, 0, 1), pose=3), "GridDensity.pose: must be an"),
    (lambda: lloyd(P, Square(), density="uniform"), "lloyd.density: must be a Density"),
    (lambda: lloyd(P, 5), "lloyd.region: must be a ConvexPolygon"),
    (lambda: lloyd(P, Square(), tol="1e-9"), "lloyd.tol: must be a real number"),
    (lambda: lloyd(P, Square(), max_iter=2.5), "lloyd.max_iter: must be an integer"),
    (lambda: lloyd(P, Square(), record_costs="no"), "lloyd.record_costs: must be a bool"),
    (lambda: partition_cost(P, Square(), None), "partition_cost.density: must be a Density"),
    (lambda: polygon_area("abc"), "polygon: must be an array of real numbers"),
    (lambda: clip_halfplane(cells()[0], "n", 0.0), "clip_halfplane.normal: must be an array"),
]


@pytest.mark.parametrize(("call", "message"), WRONG_TYPES)
def test_wrong_types_are_a_type_error_naming_the_argument(call, message):
    with pytest.raises(TypeError, match=message):
        call()


# -- overflow and magnitude limits ------------------------------------------------------------
LIMITS = [
    (lambda: Square(half_width=1e300), r"Square.half_width: must lie in \[1e-150, 1e\+149\]"),
    (lambda: Square(half_width=1e-300), r"Square.half_width: must lie in \[1e-150, 1e\+149\]"),
    (lambda: Square(center=(1e300, 0)), r"Square.center: .* at most 1e\+10·half_width"),
    (lambda: Square(angle=1e300), r"Square.angle: must lie within ±2\^52"),
    (
        lambda: ConvexPolygon([[0, 0], [1e300, 0], [0, 1e300]]),
        r"ConvexPolygon.vertices: the region's extent must lie in \[1e-150, 1e\+150\]",
    ),
    (
        lambda: ConvexPolygon([[0, 0], [1e-300, 0], [0, 1e-300]]),
        r"ConvexPolygon.vertices: the region's extent must lie in \[1e-150, 1e\+150\]",
    ),
    (
        lambda: GaussianMixture([[0, 0]], [EYE], [1e308]),
        r"GaussianMixture.weights: their sum must be at most 1e\+300",
    ),
    (
        lambda: GaussianMixture([[0, 0], [1, 1]], [EYE, EYE], [1e308, 1e308]),
        r"GaussianMixture.weights: their sum must be at most 1e\+300",
    ),
    (lambda: polygon_area([[0, 0], [1e200, 0], [0, 1e200]]), "polygon_area: the area overflows"),
    (
        lambda: polygon_moments([[0, 0], [1e100, 0], [0, 1e100]]),
        "polygon_moments: the cost overflows",
    ),
    # Areas ≈ (1e100)², costs ≈ (1e100)⁴: the cost overflows, the cells do not.
    (
        lambda: partition_cost(P * 1e100, Square(half_width=1e100), Uniform()),
        "partition_cost: the cost overflows float64",
    ),
    (lambda: lloyd(P * 1e100, Square(half_width=1e100)), "lloyd: the cost overflows float64"),
    (
        lambda: cell_moments(voronoi_cells(P * 1e100, Square(half_width=1e100)), Uniform(), P),
        "cell_moments: the cost overflows float64",
    ),
    (
        lambda: cell_moments(cells(), Uniform(level=1e308), P * 1e10),
        "cell_moments: the (mass|centroid|cost) overflows float64",
    ),
]


@pytest.mark.parametrize(("call", "message"), LIMITS)
def test_overflow_and_magnitude_limits_are_a_value_error_naming_the_limit(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_the_largest_accepted_square_still_has_finite_cells_and_area():
    region = Square(half_width=1e149)
    cells = voronoi_cells(P * 1e149, region)
    assert math.isclose(_areas(cells).sum(), region.area, rel_tol=1e-12)
    assert math.isfinite(region.area)
    masses = cell_moments(voronoi_cells(P * 1e70, Square(half_width=1e70)), Uniform(), P * 1e70)
    assert np.isfinite(masses.cost).all()
    assert math.isclose(masses.mass.sum(), 4e140, rel_tol=1e-12)


@pytest.mark.parametrize("scale", [1e-150, 1e-120, 1e-80])
def test_moments_below_their_extent_limit_are_refused_not_wrong(scale):
    """Cells are exact down to 1e-150, but a first moment (∝ L³) and a cost (∝ L⁴) underflow
    below about 1e-77: centroids came out off by half the cell and costs 0.0. Refused, naming
    the limit; at the limit the centroids match the unit-scale ones."""
    rng = np.random.default_rng(5)
    p = rng.uniform(-0.9, 0.9, (5, 2))
    small = Square(half_width=scale)
    cells = voronoi_cells(p * scale, small)  # cells themselves are fine
    assert sum(polygon_area(c) for c in cells if len(c)) == pytest.approx(4 * scale**2)
    for call in (
        lambda: cell_moments(cells, Uniform(), p * scale),
        lambda: lloyd(p * scale, small, Uniform(), max_iter=2, tol=1e-12 * scale),
        lambda: partition_cost(p * scale, small, Uniform()),
        lambda: polygon_centroid(small.vertices),
        lambda: polygon_moments(small.vertices),
    ):
        with pytest.raises(ValueError, match="at least 1e-70"):
            call()


def test_moments_at_their_extent_limit_are_right():
    p = np.random.default_rng(5).uniform(-0.9, 0.9, (5, 2))
    s = 2.0**-230  # ≈ 5.8e-70, just above the limit; a power of two scales exactly
    unit = cell_moments(voronoi_cells(p, Square()), Uniform(), p)
    small = cell_moments(voronoi_cells(p * s, Square(half_width=s)), Uniform(), p * s)
    np.testing.assert_allclose(small.centroid / s, unit.centroid, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(small.cost / s**4, unit.cost, rtol=1e-12)
