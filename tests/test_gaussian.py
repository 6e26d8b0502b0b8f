"""Accuracy of :mod:`anchorcov.geometry.gaussian`, proved against independent references.

None of the references shares code or method with the module (whitening, trapezoids, closed-form
chords, adaptive Gauss–Kronrod):

* **Closed form (mpmath, 50 digits).** Over an axis-aligned rectangle a diagonal normal
  factorises into 1-D truncated-normal moments. The normal family is affine invariant, so the
  image of that rectangle under an affine map T (a parallelogram) with 𝒩(Tμ + t, TΣTᵀ) has the
  same mass, first moment T·F and second moment T·S·Tᵀ: exact references for full (correlated,
  anisotropic) covariances. T, the vertices and the means are dyadic, so the float64 inputs
  are exactly the transformed problem.
* **mpmath 2-D Gauss–Legendre (30 digits)** on a triangle fan from the cell's point nearest the
  mean, with the density evaluated directly in the original coordinates (48² nodes a triangle,
  agreeing with 24² to 10⁻¹⁴, so converged far below that).
* **Adaptive cubature in long double**: Duffy-collapsed 12×12 Gauss–Legendre on triangles,
  refined by midpoint subdivision until children and parent agree to 10⁻¹⁷ of the total, with
  the density evaluated directly from Σ⁻¹. It is itself checked against the closed form.

The contract is 10⁻⁹ relative on mass, cost and centroid (centroid error relative to the cell's
diameter); the general-polygon tests assert 10⁻¹⁰ (errors measured are ~10⁻¹³ or smaller).
"""

import itertools
import math

import mpmath as mp
import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from mpmath.calculus.quadrature import GaussLegendre
from scipy.spatial import ConvexHull
from scipy.special import erfc

from anchorcov.geometry.gaussian import (
    MODE_ACCURATE,
    MODE_AUTO,
    gaussian_mixture_moments,
    gaussian_polygon_moments,
    mixture_centroid_moments_into,
    mixture_moments_into,
    mixture_moments_table,
    owens_t,
    prepare_mixture,
)
from anchorcov.geometry.gaussian.accurate import _GK15_WG, _GK15_WK, _GK15_X, _tail_moments
from anchorcov.geometry.gaussian.cubature import _small_component
from anchorcov.geometry.gaussian.whiten import _whiten_nearest

RTOL = 1e-10  # general polygons (the contract is 1e-9)
RTOL_EXACT = 1e-12  # well-conditioned closed-form cases

Moments = tuple[float, np.ndarray, float]


# ---------------------------------------------------------------------------------------------
# References
# ---------------------------------------------------------------------------------------------


def _interval_mp(a: float, b: float, mu: float, s: float, p: float) -> tuple[mp.mpf, ...]:
    """Mass, ∫(x − p) and ∫(x − p)² of 𝒩(mu, s²) over [a, b], 50 digits."""
    with mp.workdps(50):
        a, b, mu, s, p = (mp.mpf(x) for x in (a, b, mu, s, p))
        al, be = (a - mu) / s, (b - mu) / s
        r2 = mp.sqrt(2)
        if al >= 0:
            m = (mp.erfc(al / r2) - mp.erfc(be / r2)) / 2
        elif be <= 0:
            m = (mp.erfc(-be / r2) - mp.erfc(-al / r2)) / 2
        else:
            m = 1 - (mp.erfc(-al / r2) + mp.erfc(be / r2)) / 2
        pa, pb = mp.npdf(al), mp.npdf(be)
        c = mu - p
        f = s * (pa - pb) + c * m
        sec = s * s * (m + al * pa - be * pb) + 2 * s * c * (pa - pb) + c * c * m
        return m, f, sec


def rect_reference(
    box: tuple[float, float, float, float],
    mean: tuple[float, float],
    sig: tuple[float, float],
    about: tuple[float, float],
    t: np.ndarray | None = None,
) -> Moments:
    """Exact moments of 𝒩(mean, diag(sig²)) over the box, or of its image under q ↦ T q + t."""
    x0, x1, y0, y1 = box
    mx, fx, sxx = _interval_mp(x0, x1, mean[0], sig[0], about[0])
    my, fy, syy = _interval_mp(y0, y1, mean[1], sig[1], about[1])
    with mp.workdps(50):
        first = mp.matrix([fx * my, mx * fy])
        second = mp.matrix([[sxx * my, fx * fy], [fx * fy, mx * syy]])
        if t is not None:
            tm = mp.matrix(t.tolist())
            first = tm * first
            second = tm * second * tm.T
        return (
            float(mx * my),
            np.array([float(first[0]), float(first[1])]),
            float((second[0, 0] + second[1, 1]) / 2),
        )


def _truncated_scipy(a: float, b: float, mu: float, s: float, p: float) -> tuple[float, ...]:
    """The same 1-D moments in float64 with scipy.special.erfc (well-conditioned inputs)."""
    al, be = (a - mu) / s, (b - mu) / s
    m = 0.5 * (erfc(-be / math.sqrt(2)) - erfc(-al / math.sqrt(2)))
    pa = math.exp(-0.5 * al * al) / math.sqrt(2 * math.pi)
    pb = math.exp(-0.5 * be * be) / math.sqrt(2 * math.pi)
    c = mu - p
    return (
        m,
        s * (pa - pb) + c * m,
        s * s * (m + al * pa - be * pb) + 2 * s * c * (pa - pb) + c * c * m,
    )


def nearest_point(poly: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Point of the convex polygon nearest ``mean`` in the Mahalanobis metric (mean if inside)."""
    prec = np.linalg.inv(cov)
    n = len(poly)
    area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    inside = True
    best, point = np.inf, poly[0]
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        e, r = b - a, mean - a
        if np.sign(area) * (e[0] * r[1] - e[1] * r[0]) < 0:
            inside = False
        den = e @ prec @ e
        t = 0.0 if den == 0 else float(np.clip((r @ prec @ e) / den, 0.0, 1.0))
        q = a + t * e
        dist = (q - mean) @ prec @ (q - mean)
        if dist < best:
            best, point = dist, q
    return mean.copy() if inside else point


def _fan(poly: np.ndarray, apex: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    n = len(poly)
    out = []
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        if (a[0] - apex[0]) * (b[1] - apex[1]) - (a[1] - apex[1]) * (b[0] - apex[0]) != 0:
            out.append((apex, a, b))
    return out


def cubature_ld(
    poly: np.ndarray, about: np.ndarray, mean: np.ndarray, cov: np.ndarray, n: int = 12
) -> Moments:
    """Adaptive Duffy/Gauss–Legendre cubature on triangles in long double (see module doc)."""
    ld = np.longdouble
    q0 = poly.mean(axis=0)
    rel = poly.astype(ld) - q0.astype(ld)
    apex = nearest_point(poly, mean, cov).astype(ld) - q0.astype(ld)
    c = cov.astype(ld)
    det = c[0, 0] * c[1, 1] - c[0, 1] * c[1, 0]
    i00, i01, i11 = c[1, 1] / det, -c[0, 1] / det, c[0, 0] / det
    norm = 1 / (2 * ld(np.pi) * np.sqrt(det))
    m_rel = mean.astype(ld) - q0.astype(ld)
    orient = ld(
        np.sign(np.sum(rel[:, 0] * np.roll(rel[:, 1], -1) - np.roll(rel[:, 0], -1) * rel[:, 1]))
    )
    x, w = np.polynomial.legendre.leggauss(n)
    x, w = ((x + 1) / 2).astype(ld), (w / 2).astype(ld)
    s_, e_ = np.meshgrid(x, x, indexing="ij")
    wt = (np.outer(w, w) * s_).ravel()
    s_, e_ = s_.ravel(), e_.ravel()

    def rule(tri: np.ndarray) -> np.ndarray:
        a, b, cc = tri[:, 0], tri[:, 1], tri[:, 2]
        pts = a[:, None, :] + s_[None, :, None] * (
            (1 - e_)[None, :, None] * (b - a)[:, None, :] + e_[None, :, None] * (cc - a)[:, None, :]
        )
        # signed: an apex a rounding off the boundary then still tiles the cell exactly
        jac = orient * (
            (b[:, 0] - a[:, 0]) * (cc[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (cc[:, 0] - a[:, 0])
        )
        d = pts - m_rel
        qf = i00 * d[..., 0] ** 2 + 2 * i01 * d[..., 0] * d[..., 1] + i11 * d[..., 1] ** 2
        f = np.exp(-qf / 2) * wt[None, :] * jac[:, None] * norm
        px, py = pts[..., 0], pts[..., 1]
        return np.stack(
            [
                f.sum(1),
                (f * px).sum(1),
                (f * py).sum(1),
                (f * px * px).sum(1),
                (f * px * py).sum(1),
                (f * py * py).sum(1),
            ],
            axis=1,
        )

    def split(tri: np.ndarray) -> np.ndarray:
        a, b, cc = tri[:, 0], tri[:, 1], tri[:, 2]
        ab, bc, ca = (a + b) / 2, (b + cc) / 2, (cc + a) / 2
        return np.concatenate(
            [np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, cc), (ab, bc, ca))]
        )

    diam = float(np.max(np.linalg.norm(poly[:, None] - poly[None], axis=-1)))
    scale = np.array([1, diam, diam, diam**2, diam**2, diam**2], dtype=ld)
    active = np.array([np.stack(t) for t in _fan(rel, apex)], dtype=ld)
    parent = rule(active)
    acc = np.zeros(6, dtype=ld)
    for _ in range(40):
        children = split(active)
        vals = rule(children).reshape(4, len(active), 6)
        total = acc + vals.sum(axis=(0, 1))
        ok = np.all(np.abs(vals.sum(0) - parent) <= 1e-17 * abs(total[0]) * scale, axis=1)
        acc += vals.sum(0)[ok].sum(0)
        active = children.reshape(4, len(active), 3, 2)[:, ~ok].reshape(-1, 3, 2)
        parent = vals[:, ~ok].reshape(-1, 6)
        if len(active) == 0:
            break
    else:
        raise RuntimeError("cubature_ld did not converge")
    m0, mx, my, mxx, _, myy = acc
    dx, dy = ld(q0[0]) - ld(about[0]), ld(q0[1]) - ld(about[1])
    cost = (mxx + myy + 2 * (dx * mx + dy * my) + (dx * dx + dy * dy) * m0) / 2
    return float(m0), np.array([float(mx + dx * m0), float(my + dy * m0)]), float(cost)


_GL = GaussLegendre(mp.mp)


def mp_fan(
    poly: np.ndarray, about: np.ndarray, mean: np.ndarray, cov: np.ndarray, degree: int
) -> Moments:
    """30-digit product Gauss–Legendre (3·2^(degree−1) points a side) on a Duffy-mapped fan."""
    with mp.workdps(30):
        nodes = [((x + 1) / 2, w / 2) for x, w in _GL.calc_nodes(degree, mp.mp.prec)]
        pts = [[mp.mpf(float(c)) for c in v] for v in poly]
        mu = [mp.mpf(float(c)) for c in mean]
        c00, c01, c11 = (mp.mpf(float(c)) for c in (cov[0, 0], cov[0, 1], cov[1, 1]))
        det = c00 * c11 - c01 * c01
        i00, i01, i11 = c11 / det, -c01 / det, c00 / det
        norm = 1 / (2 * mp.pi * mp.sqrt(det))
        apex = [mp.mpf(float(c)) for c in nearest_point(poly, mean, cov)]

        def expo(x: mp.mpf, y: mp.mpf) -> mp.mpf:
            dx, dy = x - mu[0], y - mu[1]
            return -(i00 * dx * dx + 2 * i01 * dx * dy + i11 * dy * dy) / 2

        e_apex = expo(*apex)  # factor the peak out so that tiny masses keep all digits
        px, py = mp.mpf(float(about[0])), mp.mpf(float(about[1]))
        acc = [mp.mpf(0)] * 4
        n = len(pts)
        # signed Jacobians: an apex a rounding off the boundary still tiles the cell exactly
        orient = mp.sign(
            sum(pts[i][0] * pts[(i + 1) % n][1] - pts[(i + 1) % n][0] * pts[i][1] for i in range(n))
        )
        for i in range(n):
            a, b = pts[i], pts[(i + 1) % n]
            jac = (a[0] - apex[0]) * (b[1] - apex[1]) - (a[1] - apex[1]) * (b[0] - apex[0])
            if jac == 0:
                continue
            for s, ws in nodes:
                for e, we in nodes:
                    x = apex[0] + s * ((1 - e) * (a[0] - apex[0]) + e * (b[0] - apex[0]))
                    y = apex[1] + s * ((1 - e) * (a[1] - apex[1]) + e * (b[1] - apex[1]))
                    f = mp.exp(expo(x, y) - e_apex) * ws * we * s * jac * orient
                    acc[0] += f
                    acc[1] += f * (x - px)
                    acc[2] += f * (y - py)
                    acc[3] += f * ((x - px) ** 2 + (y - py) ** 2) / 2
        k = norm * mp.exp(e_apex)
        return (
            float(acc[0] * k),
            np.array([float(acc[1] * k), float(acc[2] * k)]),
            float(acc[3] * k),
        )


def errors(res: Moments, ref: Moments, poly: np.ndarray) -> tuple[float, float, float]:
    """Relative errors of mass and cost, and centroid error relative to the cell's diameter."""
    m, f, c = res
    mr, fr, cr = ref
    diam = float(np.max(np.linalg.norm(poly[:, None] - poly[None], axis=-1)))
    centroid = float(np.linalg.norm(f / m - fr / mr)) / diam
    return abs(m / mr - 1), abs(c / cr - 1), centroid


def box(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def rot(theta: float) -> np.ndarray:
    return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])


# ---------------------------------------------------------------------------------------------
# Closed-form references: rectangles and their dyadic affine images
# ---------------------------------------------------------------------------------------------

# name: (box, mean, sigma, about); every number dyadic.
RECTS = {
    "unit": ((0.0, 1.0, 0.0, 1.0), (0.25, 0.5), (1.0, 1.0), (0.5, 0.5)),
    "large_100sigma": ((-50.0, 50.0, -50.0, 50.0), (3.0, -7.0), (1.0, 1.0), (1.0, 2.0)),
    "tiny_1e-4": ((0.25, 0.25 + 2**-13, 0.75, 0.75 + 2**-13), (0.0, 0.0), (1.0, 1.0), (0.25, 0.75)),
    "tail_8": ((8.0, 9.0, -0.5, 0.5), (0.0, 0.0), (1.0, 1.0), (8.5, 0.0)),
    "tail_12": ((12.0, 13.0, 0.0, 1.0), (0.0, 0.0), (1.0, 1.0), (12.5, 0.5)),
    "tail_corner": ((10.0, 12.0, 10.0, 12.0), (0.0, 0.0), (1.0, 1.0), (11.0, 11.0)),
    "tail_12_tiny": ((12.0, 12.0 + 2**-13, 3.0, 3.0 + 2**-13), (0.0, 0.0), (1.0, 1.0), (12.0, 3.0)),
    "thin": ((-5.0, 5.0, 0.25, 0.25 + 2**-10), (0.0, 0.0), (1.0, 1.0), (0.0, 0.25)),
    "thin_tail": ((10.0, 10.0 + 2**-10, -30.0, 30.0), (0.0, 0.0), (1.0, 1.0), (10.0, 0.0)),
    "aniso_100": ((-1.0, 1.0, -1.0, 1.0), (0.5, 0.5), (100.0, 1.0), (0.0, 0.0)),
    "aniso_tail": ((0.0, 1000.0, 10.0, 11.0), (0.0, 0.0), (100.0, 1.0), (500.0, 10.0)),
    "mean_outside": ((1.0, 3.0, -1.0, 1.0), (0.0, 0.25), (0.5, 2.0), (-4.0, 3.0)),
}

# Dyadic affine maps (T, t): identity, a shear giving correlation 0.949, a scaled rotation,
# and a strong shear (correlation 0.9997, singular-value ratio 76).
AFFINE = {
    "identity": (np.eye(2), np.zeros(2)),
    "corr_0.95": (np.array([[1.0, 0.0], [0.75, 0.25]]), np.array([1.0, -2.0])),
    "rotation": (np.array([[0.75, -1.0], [1.0, 0.75]]), np.array([0.5, 0.0])),
    "strong_shear": (np.array([[2.0, 1.0], [1.875, 1.0]]), np.array([3.0, 3.0])),
}


def _affine_case(
    rect: str, affine: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Moments]:
    bx, mean, sig, about = RECTS[rect]
    t, shift = AFFINE[affine]
    poly = box(*bx) @ t.T + shift
    mu = t @ np.array(mean) + shift
    cov = t @ np.diag(np.square(sig)) @ t.T
    p = t @ np.array(about) + shift
    ref = rect_reference(bx, mean, sig, about, None if affine == "identity" else t)
    return poly, p, mu, cov, ref


@pytest.mark.parametrize("rect", list(RECTS))
def test_rectangles_diagonal_closed_form(rect: str) -> None:
    poly, p, mu, cov, ref = _affine_case(rect, "identity")
    res = gaussian_polygon_moments(poly, p, mu, cov)
    assert res[0] > 0.0
    em, ec, ecen = errors(res, ref, poly)
    assert max(em, ec, ecen) <= RTOL_EXACT, (em, ec, ecen)
    # first moment componentwise, relative to mass · diameter
    diam = float(np.max(np.linalg.norm(poly[:, None] - poly[None], axis=-1)))
    assert np.max(np.abs(res[1] - ref[1])) <= RTOL_EXACT * ref[0] * diam


def test_rectangle_matches_scipy_formula() -> None:
    bx, mean, sig, about = (-0.7, 1.3, -0.2, 2.1), (0.1, 0.3), (0.8, 1.7), (0.4, 0.6)
    mx, fx, sxx = _truncated_scipy(bx[0], bx[1], mean[0], sig[0], about[0])
    my, fy, syy = _truncated_scipy(bx[2], bx[3], mean[1], sig[1], about[1])
    m, f, c = gaussian_polygon_moments(
        box(*bx), np.array(about), np.array(mean), np.diag(np.square(sig))
    )
    assert m == pytest.approx(mx * my, rel=RTOL_EXACT)
    np.testing.assert_allclose(f, [fx * my, mx * fy], rtol=RTOL_EXACT)
    assert c == pytest.approx(0.5 * (sxx * my + mx * syy), rel=RTOL_EXACT)


@pytest.mark.parametrize("affine", [a for a in AFFINE if a != "identity"])
@pytest.mark.parametrize("rect", list(RECTS))
def test_parallelograms_full_covariance_exact(rect: str, affine: str) -> None:
    poly, p, mu, cov, ref = _affine_case(rect, affine)
    res = gaussian_polygon_moments(poly, p, mu, cov)
    em, ec, ecen = errors(res, ref, poly)
    # a thin cell at an angle loses ~eps·(aspect ratio) to the doubles holding its shape
    tol = RTOL if rect.startswith("thin") or affine == "strong_shear" else RTOL_EXACT
    assert max(em, ec, ecen) <= tol, (em, ec, ecen)


def test_tail_masses_are_tiny_but_exact() -> None:
    """The far-tail cases really are in the regime where decompositions from the mean fail."""
    for rect, (lo, hi) in {"tail_12": (1e-34, 1e-33), "tail_12_tiny": (1e-43, 1e-41)}.items():
        poly, p, mu, cov, ref = _affine_case(rect, "corr_0.95")
        m = gaussian_polygon_moments(poly, p, mu, cov)[0]
        assert lo < m < hi
        assert m == pytest.approx(ref[0], rel=RTOL_EXACT)


# ---------------------------------------------------------------------------------------------
# General convex polygons, full covariance: independent numerical references
# ---------------------------------------------------------------------------------------------


def _cov(s1: float, s2: float, theta: float) -> np.ndarray:
    r = rot(theta)
    return r @ np.diag([s1 * s1, s2 * s2]) @ r.T


def _corr(sx: float, sy: float, rho: float) -> np.ndarray:
    return np.array([[sx * sx, rho * sx * sy], [rho * sx * sy, sy * sy]])


def _place(shape: np.ndarray, cov: np.ndarray, mean: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """A polygon given in the whitened frame of 𝒩(mean, cov), mapped to the plane."""
    return (shape + offset) @ np.linalg.cholesky(cov).T + mean


HEX = np.array([[math.cos(k * math.pi / 3), math.sin(k * math.pi / 3)] for k in range(6)])
TRI = np.array([[0.0, 0.0], [1.0, 0.0], [0.3, 0.8]])

# name: (polygon, mean, cov); the reference point is _about(polygon)
_M0 = np.array([0.3, -0.2])
HARD = {
    "triangle_tail_11sigma_corr": (
        _place(TRI, _corr(1.0, 2.0, 0.95), _M0, np.array([7.0, 8.0])),
        _M0,
        _corr(1.0, 2.0, 0.95),
    ),
    "hexagon_tail_9sigma_aniso": (
        _place(0.6 * HEX, _cov(10.0, 0.1, 0.4), _M0, np.array([-9.0, 1.5])),
        _M0,
        _cov(10.0, 0.1, 0.4),
    ),
    "tiny_triangle_8sigma": (
        _place(1e-4 * TRI, _corr(2.0, 0.5, -0.9), _M0, np.array([5.0, -6.3])),
        _M0,
        _corr(2.0, 0.5, -0.9),
    ),
    "sliver_across_mean": (
        _place(
            np.array([[-6.0, -0.001], [6.0, 0.0], [-6.0, 0.0015]]),
            _cov(1.0, 0.01, 1.0),
            _M0,
            np.array([0.0, 0.3]),
        ),
        _M0,
        _cov(1.0, 0.01, 1.0),
    ),
    "large_hexagon_mean_inside": (
        _place(60.0 * HEX, _corr(1.5, 0.5, 0.95), _M0, np.array([20.0, -10.0])),
        _M0,
        _corr(1.5, 0.5, 0.95),
    ),
    "hexagon_mean_just_outside": (
        _place(HEX, _cov(3.0, 0.3, -0.7), _M0, np.array([1.2, 0.0])),
        _M0,
        _cov(3.0, 0.3, -0.7),
    ),
}


def _about(poly: np.ndarray) -> np.ndarray:
    """A reference point inside the cell, off its centre (like a robot position)."""
    return 0.7 * poly.mean(axis=0) + 0.3 * poly[0]


@pytest.mark.parametrize("name", list(HARD))
def test_hard_polygons_vs_long_double_cubature(name: str) -> None:
    poly, mean, cov = HARD[name]
    p = _about(poly)
    res = gaussian_polygon_moments(poly, p, mean, cov)
    ref = cubature_ld(poly, p, mean, cov)
    assert max(errors(res, ref, poly)) <= RTOL, errors(res, ref, poly)


@pytest.mark.parametrize(
    "name", ["triangle_tail_11sigma_corr", "tiny_triangle_8sigma", "hexagon_mean_just_outside"]
)
def test_hard_polygons_vs_mpmath(name: str) -> None:
    poly, mean, cov = HARD[name]
    p = _about(poly)
    ref = mp_fan(poly, p, mean, cov, degree=5)  # 48 × 48 nodes per triangle
    coarse = mp_fan(poly, p, mean, cov, degree=4)  # 24 × 24: the reference has converged
    assert max(errors(coarse, ref, poly)) <= 1e-14
    res = gaussian_polygon_moments(poly, p, mean, cov)
    assert max(errors(res, ref, poly)) <= RTOL, errors(res, ref, poly)


def test_tail_case_really_is_tiny() -> None:
    poly, mean, cov = HARD["triangle_tail_11sigma_corr"]
    assert 1e-32 < gaussian_polygon_moments(poly, _about(poly), mean, cov)[0] < 1e-20


def test_cubature_oracle_matches_closed_form() -> None:
    """The long-double oracle itself reaches ~1e-15 on the exact cases it is used like."""
    for rect, affine in [
        ("tail_12", "corr_0.95"),
        ("large_100sigma", "rotation"),
        ("unit", "corr_0.95"),
    ]:
        poly, p, mu, cov, ref = _affine_case(rect, affine)
        assert max(errors(cubature_ld(poly, p, mu, cov), ref, poly)) <= 1e-13


@st.composite
def convex_cases(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A random convex polygon placed anywhere from inside to ~12σ out of a random Gaussian."""
    k = draw(st.integers(3, 9))
    raw = np.array(
        draw(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=k, max_size=k))
    )
    size = 10 ** draw(st.floats(-3.0, 1.5))
    squash = 10 ** draw(st.floats(-2.0, 0.0))
    shape = raw * [1.0, squash] @ rot(draw(st.floats(0, 2 * math.pi))).T * size
    try:
        hull = ConvexHull(shape)
    except Exception:  # degenerate draws (collinear points) are rejected
        assume(False)
    shape = shape[hull.vertices]
    assume(hull.volume > 1e-6 * size * size * squash)
    if draw(st.booleans()):
        cov = _cov(1.0, 10 ** draw(st.floats(-2.0, 0.0)), draw(st.floats(0, math.pi)))
    else:
        cov = _corr(
            10 ** draw(st.floats(-1, 1)), 10 ** draw(st.floats(-1, 1)), draw(st.floats(-0.95, 0.95))
        )
    mean = np.array([draw(st.floats(-3, 3)), draw(st.floats(-3, 3))])
    direction = rot(draw(st.floats(0, 2 * math.pi)))[:, 0]
    dist = draw(st.floats(0.0, 12.0))
    # move the whitened cell so that its nearest point is ~dist away (or it covers the mean)
    nearest = np.min(shape @ direction)
    offset = direction * (dist - nearest) if dist > 1.0 else direction * dist * size
    poly = _place(shape, cov, mean, offset)
    p = (
        poly.mean(axis=0)
        + (np.array(draw(st.tuples(st.floats(-1, 1), st.floats(-1, 1)))) * size)
        @ np.linalg.cholesky(cov).T
    )
    return poly, p, mean, cov


@settings(max_examples=25, deadline=None)
@given(convex_cases())
def test_random_convex_polygons_vs_cubature(case: tuple[np.ndarray, ...]) -> None:
    poly, p, mean, cov = case
    ref = cubature_ld(poly, p, mean, cov)
    assume(ref[0] > 1e-250 and ref[2] > 0.0)
    res = gaussian_polygon_moments(poly, p, mean, cov)
    assert max(errors(res, ref, poly)) <= RTOL, errors(res, ref, poly)


# ---------------------------------------------------------------------------------------------
# Structure: whole plane, mixtures, symmetry, empty cells, robustness
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cov", [np.eye(2), _corr(2.0, 0.5, 0.95), _cov(100.0, 1.0, 0.3)])
def test_whole_plane_limit(cov: np.ndarray) -> None:
    mean = np.array([1.5, -2.0])
    p = np.array([-3.0, 4.0])
    half = 40.0 * math.sqrt(max(np.linalg.eigvalsh(cov)))
    poly = box(mean[0] - half, mean[0] + half, mean[1] - half, mean[1] + half)
    m, f, c = gaussian_polygon_moments(poly, p, mean, cov)
    assert abs(m - 1.0) <= 1e-14
    np.testing.assert_allclose(f, mean - p, rtol=1e-13)
    assert c == pytest.approx(0.5 * (np.trace(cov) + np.sum((mean - p) ** 2)), rel=1e-13)


def _batch() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cells = [
        HEX * 0.8 + [0.5, 0.2],
        box(2.0, 3.5, -1.0, 0.5),
        TRI * 3 + [-4.0, 1.0],
        HEX * 0.01 + [6.0, 6.0],
        box(-30.0, 30.0, -30.0, 30.0),
    ]
    flat = np.concatenate(cells)
    offsets = np.cumsum([0] + [len(c) for c in cells])
    about = np.array([c.mean(axis=0) + 0.1 for c in cells])
    return flat, offsets, about


MEANS = np.array([[0.0, 0.0], [3.0, 1.0], [-2.0, 4.0]])
COVS = np.array([_corr(1.0, 0.5, 0.95), _cov(2.0, 0.2, 1.1), np.eye(2) * 0.3])


def test_mixture_is_weighted_sum_of_components() -> None:
    flat, offsets, about = _batch()
    weights = np.array([0.5, 2.0, 1.25])
    mass, first, cost = gaussian_mixture_moments(flat, offsets, about, MEANS, COVS, weights)
    for c in range(len(offsets) - 1):
        cell = flat[offsets[c] : offsets[c + 1]]
        parts = [gaussian_polygon_moments(cell, about[c], MEANS[k], COVS[k]) for k in range(3)]
        assert mass[c] == pytest.approx(
            sum(w * q[0] for w, q in zip(weights, parts, strict=True)), rel=1e-14
        )
        np.testing.assert_allclose(
            first[c],
            sum(w * q[1] for w, q in zip(weights, parts, strict=True)),
            rtol=1e-13,
            atol=1e-300,
        )
        assert cost[c] == pytest.approx(
            sum(w * q[2] for w, q in zip(weights, parts, strict=True)), rel=1e-14
        )


def test_zero_weights_give_zero() -> None:
    flat, offsets, about = _batch()
    mass, first, cost = gaussian_mixture_moments(flat, offsets, about, MEANS, COVS, np.zeros(3))
    assert not mass.any() and not first.any() and not cost.any()
    w = np.array([0.0, 1.0, 0.0])
    mixed = gaussian_mixture_moments(flat, offsets, about, MEANS, COVS, w)
    alone = gaussian_mixture_moments(flat, offsets, about, MEANS[1:2], COVS[1:2], np.ones(1))
    for a, b in zip(mixed, alone, strict=True):
        np.testing.assert_array_equal(a, b)


def test_batched_equals_single_cell_calls() -> None:
    flat, offsets, about = _batch()
    mass, first, cost = gaussian_mixture_moments(
        flat, offsets, about, MEANS[:1], COVS[:1], np.ones(1)
    )
    for c in range(len(offsets) - 1):
        m, f, h = gaussian_polygon_moments(
            flat[offsets[c] : offsets[c + 1]], about[c], MEANS[0], COVS[0]
        )
        assert (m, h) == (mass[c], cost[c])
        np.testing.assert_array_equal(f, first[c])


def test_parallel_spans_equal_single_cell_calls() -> None:
    """Many cells split into spans run by parallel threads: each cell's moments are the same
    bits as computing that cell alone, as the serial loop computes them all (``spans`` None,
    what teams below the thread threshold run) and as one thread runs the spans."""
    import numba

    from anchorcov.geometry import Square
    from anchorcov.geometry._parallel import MAX_SPANS
    from anchorcov.geometry.voronoi import voronoi_cells_packed

    rng = np.random.default_rng(5)
    points = rng.uniform(-4.0, 4.0, (70, 2))
    flat, offsets = voronoi_cells_packed(
        points, Square((0.0, 0.0), 5.0, 0.3).kernel_vertices, np.arange(70, dtype=np.int64), None
    )
    weights = np.array([0.5, 2.0, 1.25])
    table = prepare_mixture(MEANS, COVS, weights)

    def moments(spans: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        mass, first, cost = np.empty(70), np.empty((70, 2)), np.empty(70)
        mixture_moments_into(flat, offsets, points, table, mass, first, cost, True, spans)
        return mass, first, cost

    got = moments(MAX_SPANS)
    for c in range(70):
        one = gaussian_mixture_moments(
            flat[offsets[c] : offsets[c + 1]],
            np.array([0, offsets[c + 1] - offsets[c]]),
            points[c : c + 1],
            MEANS,
            COVS,
            weights,
        )
        assert (one[0][0], one[2][0]) == (got[0][c], got[2][c])
        np.testing.assert_array_equal(one[1][0], got[1][c])
    for a, b in zip(moments(None), got, strict=True):
        np.testing.assert_array_equal(a, b)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        serial = moments(MAX_SPANS)
    finally:
        numba.set_num_threads(threads)
    for a, b in zip(serial, got, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "name", ["hexagon_mean_just_outside", "triangle_tail_11sigma_corr", "sliver_across_mean"]
)
def test_mirror_and_rotation_invariance(name: str) -> None:
    poly, mean, cov = HARD[name]
    p = _about(poly)
    ref = gaussian_polygon_moments(poly, p, mean, cov)
    mirror = np.diag([-1.0, 1.0])
    m, f, c = gaussian_polygon_moments(
        (poly @ mirror)[::-1], mirror @ p, mirror @ mean, mirror @ cov @ mirror
    )
    assert max(errors((m, mirror @ f, c), ref, poly)) <= RTOL
    shift = np.array([5.0, -1.0])
    for theta in (0.7, 2.0, -2.9):
        r = rot(theta)
        m, f, c = gaussian_polygon_moments(
            poly @ r.T + shift, r @ p + shift, r @ mean + shift, r @ cov @ r.T
        )
        assert max(errors((m, r.T @ f, c), ref, poly)) <= RTOL


def test_clockwise_cell_gives_the_same_moments() -> None:
    poly, mean, cov = HARD["hexagon_tail_9sigma_aniso"]
    p = _about(poly)
    ccw = gaussian_polygon_moments(poly, p, mean, cov)
    cw = gaussian_polygon_moments(poly[::-1], p, mean, cov)
    assert cw[0] == pytest.approx(ccw[0], rel=1e-13) and cw[2] == pytest.approx(ccw[2], rel=1e-13)


def test_empty_and_degenerate_cells_are_exactly_zero() -> None:
    cells = [
        np.zeros((0, 2)),
        np.array([[0.0, 0.0]]),
        np.array([[0.0, 0.0], [1.0, 0.0]]),
        np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]),
        box(-1, 1, -1, 1),
    ]
    flat = np.concatenate(cells)
    offsets = np.cumsum([0] + [len(c) for c in cells])
    about = np.zeros((len(cells), 2))
    mass, first, cost = gaussian_mixture_moments(flat, offsets, about, MEANS, COVS, np.ones(3))
    assert not mass[:4].any() and not first[:4].any() and not cost[:4].any()
    assert mass[4] > 0.0
    empty = gaussian_mixture_moments(
        np.zeros((0, 2)), np.zeros(1, dtype=np.int64), np.zeros((0, 2)), MEANS, COVS, np.ones(3)
    )
    assert all(a.size == 0 for a in empty)
    none = gaussian_mixture_moments(
        flat, offsets, about, np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0)
    )
    assert not any(a.any() for a in none)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.integers(0, 8), min_size=1, max_size=6),
    st.integers(0, 2**32 - 1),
    st.floats(-4.0, 4.0),
    st.floats(-3.0, 3.0),
)
# A raw 7-point sequence (no hull) next to a mean: its signed mass is −0.034 (found by a fresh
# clone's run).
@example(sizes=[3, 7, 1, 0], seed=129, log_scale=0.0, log_sigma=0.0)
def test_never_nan_or_inf(sizes: list[int], seed: int, log_scale: float, log_sigma: float) -> None:
    rng = np.random.default_rng(seed)
    scale = 10**log_scale
    cells = []
    # Cells that meet the kernels' contract (convex, counter-clockwise, or fewer than 3
    # vertices); the others are raw point sequences, often clockwise or self-intersecting, whose
    # signed moments may be negative but must still be finite.
    convex = []
    for k in sizes:
        pts = (
            rng.normal(size=(k, 2)) * scale * rng.uniform(0.001, 1.0)
            + rng.normal(size=2) * scale * 3
        )
        valid = k < 3
        if k >= 3 and rng.random() < 0.8:
            try:
                pts = pts[ConvexHull(pts).vertices]
                valid = True
            except Exception:  # keep the degenerate (collinear) cell as it is
                pass
        cells.append(pts)
        convex.append(valid)
    flat = np.concatenate(cells) if cells else np.zeros((0, 2))
    offsets = np.cumsum([0] + [len(c) for c in cells])
    about = rng.normal(size=(len(cells), 2)) * scale
    kc = int(rng.integers(1, 5))
    sig = 10**log_sigma
    means = rng.normal(size=(kc, 2)) * scale
    covs = np.array(
        [
            _corr(
                sig * rng.uniform(0.01, 1), sig * rng.uniform(0.01, 1), rng.uniform(-0.999, 0.999)
            )
            for _ in range(kc)
        ]
    )
    weights = rng.uniform(0, 1, kc) * (rng.random(kc) < 0.8)
    mass, first, cost = gaussian_mixture_moments(flat, offsets, about, means, covs, weights)
    for a in (mass, first, cost):
        assert np.all(np.isfinite(a))
    ok = np.array(convex, dtype=bool)
    assert np.all(mass[ok] >= 0.0) and np.all(cost[ok] >= 0.0)
    assert np.all(mass[ok] <= weights.sum() * (1 + 1e-12))
    small = np.diff(offsets) < 3
    assert not mass[small].any() and not first[small].any() and not cost[small].any()


def test_invalid_input_is_rejected() -> None:
    poly = box(0, 1, 0, 1)
    with pytest.raises(ValueError, match="positive definite"):
        gaussian_polygon_moments(poly, np.zeros(2), np.zeros(2), np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(ValueError, match="non-negative"):
        gaussian_mixture_moments(
            poly, np.array([0, 4]), np.zeros((1, 2)), np.zeros((1, 2)), np.eye(2)[None], -np.ones(1)
        )


# ---------------------------------------------------------------------------------------------
# Building blocks
# ---------------------------------------------------------------------------------------------


def test_gauss_kronrod_constants_are_exact() -> None:
    xk = np.concatenate([_GK15_X, -_GK15_X[:-1]])
    wk = np.concatenate([_GK15_WK, _GK15_WK[:-1]])
    xg = np.concatenate([_GK15_X[1::2], -_GK15_X[1:-1:2]])
    wg = np.concatenate([_GK15_WG, _GK15_WG[:-1]])
    for power in range(23):
        exact = (1 - (-1) ** (power + 1)) / (power + 1)
        assert np.sum(wk * xk**power) == pytest.approx(exact, abs=1e-15)
        if power <= 13:
            assert np.sum(wg * xg**power) == pytest.approx(exact, abs=1e-15)


@pytest.mark.parametrize("x", [3.0, 3.7, 5.0, 8.0, 12.0, 20.0, 37.0])
def test_tail_recurrence_against_mpmath(x: float) -> None:
    """∫_x^∞ (u − d)^i φ(u) du, i = 0, 1, 2: the cancellation-free tail integrals."""
    for xm in (0.0, 0.01, 1.5):
        got = _tail_moments(x, xm)
        with mp.workdps(40):
            # u = x + t; the factor φ(x) is kept out of the quadrature (absolute tolerance)
            ref = [
                mp.npdf(x)
                * mp.quad(
                    lambda t, i=i, xm=xm: (t + xm) ** i * mp.exp(-x * t - t * t / 2),
                    [0, 1 / x, 1, mp.inf],
                )
                for i in range(3)
            ]
        for g, r in zip(got, ref, strict=True):
            assert g == pytest.approx(float(r), rel=1e-14)


# ---------------------------------------------------------------------------------------------
# The fast path (boundary integrals) and its fallback
# ---------------------------------------------------------------------------------------------


def _single(
    poly: np.ndarray, p: np.ndarray, mean: np.ndarray, cov: np.ndarray, mode: int = MODE_AUTO
) -> tuple[Moments, np.ndarray]:
    """Moments of one cell for one component, and the kernel's path counters."""
    table = prepare_mixture(mean[None], cov[None], np.ones(1))
    m, f, c, stats = mixture_moments_table(
        poly, np.array([0, len(poly)]), p[None], table, mode=mode
    )
    return (float(m[0]), f[0], float(c[0])), stats


@pytest.mark.parametrize("affine", list(AFFINE))
@pytest.mark.parametrize("rect", ["unit", "mean_outside", "large_100sigma"])
def test_fast_path_is_taken_and_exact(rect: str, affine: str) -> None:
    poly, p, mu, cov, ref = _affine_case(rect, affine)
    res, stats = _single(poly, p, mu, cov)
    assert stats[0] == 1 and stats[1] == 0  # accepted on the fast path
    assert max(errors(res, ref, poly)) <= RTOL_EXACT


@pytest.mark.parametrize("name", ["hexagon_mean_just_outside", "large_hexagon_mean_inside"])
def test_fast_path_hard_polygons_vs_cubature(name: str) -> None:
    poly, mean, cov = HARD[name]
    p = _about(poly)
    res, stats = _single(poly, p, mean, cov)
    assert stats[0] == 1
    assert max(errors(res, cubature_ld(poly, p, mean, cov), poly)) <= RTOL_EXACT


def test_fast_path_random_cells_vs_cubature() -> None:
    """Random convex cells of 0.3–2σ within 0–4σ, anisotropic and correlated Σ."""
    rng = np.random.default_rng(7)
    accepted = 0
    for i in range(14):
        cov = _cov(1.0, rng.uniform(0.3, 1.0), rng.uniform(0, math.pi)) * rng.uniform(0.5, 2.0)
        if i % 2:
            cov = _corr(rng.uniform(0.5, 2.0), rng.uniform(0.5, 2.0), rng.uniform(-0.9, 0.9))
        pts = rng.normal(size=(7, 2))
        shape = pts[ConvexHull(pts).vertices] * rng.uniform(0.3, 1.0)
        poly = _place(shape, cov, _M0, rng.uniform(-2.8, 2.8, 2))
        p = _about(poly)
        res, stats = _single(poly, p, _M0, cov)
        if stats[0] == 1:
            accepted += 1
            assert max(errors(res, cubature_ld(poly, p, _M0, cov), poly)) <= RTOL_EXACT
    assert accepted >= 6


@pytest.mark.parametrize(
    ("rect", "small"), [("tail_12", False), ("tail_corner", False), ("tiny_1e-4", True)]
)
def test_fast_path_falls_back_where_it_cannot_certify(rect: str, small: bool) -> None:
    """Far tails and tiny cells cancel in the boundary sums: the cell is redone, by the
    small-cell cubature where it certifies (the tiny cell), else by the accurate kernel."""
    poly, p, mu, cov, ref = _affine_case(rect, "corr_0.95")
    res, stats = _single(poly, p, mu, cov)
    assert stats[0] == 0 and stats[1] == 1 and stats[6] == int(small)
    assert max(errors(res, ref, poly)) <= RTOL_EXACT
    acc = _single(poly, p, mu, cov, MODE_ACCURATE)[0]
    assert max(errors(acc, ref, poly)) <= RTOL_EXACT
    if not small:
        assert res[0] == acc[0] and res[2] == acc[2] and np.array_equal(res[1], acc[1])


def test_fast_path_mixture_tail_component_is_not_redone() -> None:
    """A component far in its tail is judged against the cell's mixture mass."""
    poly = HEX * 0.6 + [1.0, 0.5]
    means = np.array([[0.0, 0.0], [5.0, 0.0]])
    covs = np.array([np.eye(2), np.eye(2)])
    table = prepare_mixture(means, covs, np.ones(2))
    about = poly.mean(axis=0)[None]
    mixed = mixture_moments_table(poly, np.array([0, 6]), about, table)
    assert mixed[3][0] == 2 and mixed[3][1] == 0
    # On its own a tail component is redone accurately once its boundary sums cancel beyond
    # the budget (6.5σ out; at 5σ the closed-form edge integrals now certify it as it is).
    far = prepare_mixture(np.array([[6.5, 0.0]]), np.eye(2)[None], np.ones(1))
    alone = mixture_moments_table(poly, np.array([0, 6]), about, far)
    assert alone[3][1] == 1
    ref = mixture_moments_table(poly, np.array([0, 6]), about, table, mode=MODE_ACCURATE)
    assert mixed[0][0] == pytest.approx(ref[0][0], rel=1e-13)
    assert mixed[2][0] == pytest.approx(ref[2][0], rel=1e-13)


def test_prepare_mixture_matches_40_digit_cholesky() -> None:
    covs = np.array([_corr(1.0, 2.0, 0.9997), _cov(100.0, 0.01, 0.3), np.eye(2) * 3.0])
    table = prepare_mixture(np.zeros((3, 2)), covs, np.ones(3))
    with mp.workdps(40):
        for k in range(3):
            s11, s21, s22 = (
                mp.mpf(float(x)) for x in (covs[k, 0, 0], covs[k, 1, 0], covs[k, 1, 1])
            )
            l11 = mp.sqrt(s11)
            l21 = s21 / l11
            l22 = mp.sqrt(s22 - l21 * l21)
            for col, exact in zip((3, 4, 5), (l11, l21, l22), strict=True):
                assert abs(table[k, col] - exact) <= 1.2e-16 * abs(exact)
            for col, exact in zip((6, 8, 10), (1 / l11, -l21 / (l11 * l22), 1 / l22), strict=True):
                pair = mp.mpf(float(table[k, col])) + mp.mpf(float(table[k, col + 1]))
                assert abs(pair - exact) <= 1e-24 * abs(exact)  # ≫ double precision


def test_mixture_moments_into_from_njit_code() -> None:
    from numba import njit

    @njit
    def run(flat, offsets, about, table, mass, first, cost):  # type: ignore[no-untyped-def]
        mixture_moments_into(flat, offsets, about, table, mass, first, cost)

    flat, offsets, about = _batch()
    weights = np.array([0.5, 2.0, 1.25])
    n = len(offsets) - 1
    mass, first, cost = np.empty(n), np.empty((n, 2)), np.empty(n)
    run(
        flat,
        offsets.astype(np.int64),
        about,
        prepare_mixture(MEANS, COVS, weights),
        mass,
        first,
        cost,
    )
    ref = gaussian_mixture_moments(flat, offsets, about, MEANS, COVS, weights)
    for a, b in zip((mass, first, cost), ref, strict=True):
        np.testing.assert_array_equal(a, b)


def test_gaussian_mixture_density_uses_its_cached_table() -> None:
    from anchorcov.geometry import GaussianMixture

    flat, offsets, about = _batch()
    weights = np.array([0.5, 2.0, 1.25])
    phi = GaussianMixture(MEANS, COVS, weights)
    got = phi.moments_packed(flat, offsets, about)
    ref = gaussian_mixture_moments(flat, offsets, about, phi.means, phi.covs, weights)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------------------------
# Owen's T and the centroid-only mode
# ---------------------------------------------------------------------------------------------


def _owens_t_mp(h: float, a: float) -> mp.mpf:
    """T(h, a) = (1/2π) e^{−h²/2} ∫₀^{atan a} e^{−h² tan²θ / 2} dθ (x = tan θ), 40 digits.

    The factor e^{−h²/2} is taken out so that mpmath's absolute tolerance stays relative, and
    the θ range is split every 1/h where the integrand decays.
    """
    with mp.workdps(40):
        h, a = mp.mpf(h), mp.mpf(a)
        th = mp.atan(a)
        pts = [mp.mpf(0)]
        k = 1
        while h > 1 and k / h < th and k < 60:
            pts.append(k / h)
            k += 1
        pts.append(th)
        val = mp.quad(lambda t: mp.exp(-h * h * mp.tan(t) ** 2 / 2), pts)
        return val * mp.exp(-h * h / 2) / (2 * mp.pi)


_OT_H = [0.0, 1e-10, 1e-5, 0.02, 0.05, 0.3, 0.67, 0.7, 1.0, 1.65, 2.35, 3.38, 4.0, 7.0, 15.0, 38.0]
_OT_A = [1e-8, 1e-3, 0.05, 0.3, 0.8, 0.99999, 1.0, 1.000001, 1.1, 2.0, 20.0, 1e8]


@pytest.mark.parametrize("h", _OT_H)
def test_owens_t_against_mpmath(h: float) -> None:
    for a in _OT_A:
        ref = _owens_t_mp(h, a)
        if ref < mp.mpf(1e-300):
            continue
        got = owens_t(h, a)
        assert abs(got - float(ref)) <= 1e-15 * float(ref), (h, a, got, float(ref))
        # Even in h, odd in a.
        assert owens_t(-h, -a) == -got


@pytest.mark.parametrize("h", [h for h in _OT_H if h > 0.0])
def test_edge_owens_t_against_mpmath(h: float) -> None:
    """The fast path's per-edge T(h, x/h), with Q(|x|), Q(h) and Φ(h) − ½ shared across an
    edge's two ends: within the bound the fast path assumes for it (16 + 2(h² + x²) ulp)."""
    from anchorcov.geometry.gaussian.owen import _edge_t

    qh = float(mp.ncdf(-h))
    nh = float(mp.ncdf(h) - mp.mpf(0.5))
    for a in _OT_A:
        for x in (a * h, -a * h):
            if not math.isfinite(x) or abs(x) > 40.0:
                continue
            ref = _owens_t_mp(h, abs(x) / h)
            if ref < mp.mpf(1e-300):
                continue
            got = _edge_t(h, x, float(mp.ncdf(-abs(x))), qh, nh)
            tol = (16.0 + 2.0 * (h * h + x * x)) * 2.0**-53
            assert abs(abs(got) - float(ref)) <= tol * float(ref), (h, x, got, float(ref))
            assert math.copysign(1.0, got) == math.copysign(1.0, x)


def test_owens_t_special_values() -> None:
    assert owens_t(0.0, 1.0) == pytest.approx(0.125, rel=1e-16)
    assert owens_t(1.3, 0.0) == 0.0
    q = 0.5 * erfc(2.0 / math.sqrt(2.0))
    assert owens_t(2.0, math.inf) == pytest.approx(0.5 * q, rel=1e-15)


def _centroid_batch() -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(3)
    cells = []
    for i in range(60):
        r = rng.uniform(0.1, 2.0)
        pts = rng.normal(size=(7, 2)) * r + rng.uniform(-3.5, 3.5, 2)
        cells.append(pts[ConvexHull(pts).vertices])
        if i % 10 == 0:  # hexagons around a mean too
            cells.append(HEX * r + MEANS[i % 3])
    flat = np.concatenate(cells)
    offsets = np.cumsum([0] + [len(c) for c in cells])
    about = np.array([c.mean(axis=0) + 0.1 * (c[0] - c.mean(axis=0)) for c in cells])
    return flat, offsets, about


def test_centroid_only_mode_matches_full_mode() -> None:
    flat, offsets, about = _centroid_batch()
    table = prepare_mixture(MEANS, COVS, np.array([1.0, 0.7, 0.5]))
    full = mixture_moments_table(flat, offsets, about, table)
    ref = mixture_moments_table(flat, offsets, about, table, mode=MODE_ACCURATE)
    cen = mixture_moments_table(flat, offsets, about, table, need_cost=False)
    assert np.all(np.isnan(cen[2]))
    np.testing.assert_allclose(cen[0], full[0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(cen[0], ref[0], rtol=1e-12, atol=0)
    diam = np.array([np.ptp(flat[a:b], axis=0).max() for a, b in itertools.pairwise(offsets)])
    for r in (full, ref):
        cen_err = np.linalg.norm(cen[1] / cen[0][:, None] - r[1] / r[0][:, None], axis=1)
        assert np.all(cen_err <= 1e-12 * diam)
    # Without the cost most (cell, component) pairs stay on the fast path (this batch mixes
    # big cells over several means with small ones next to them: ≈ 25% are redone).
    fast, redone = cen[3][0], cen[3][1]
    assert fast >= 0.6 * (fast + redone) and redone <= full[3][1]
    # The njit sibling without a cost array gives the same numbers.
    n = len(offsets) - 1
    mass, first = np.empty(n), np.empty((n, 2))
    mixture_centroid_moments_into(flat, offsets.astype(np.int64), about, table, mass, first)
    np.testing.assert_array_equal(mass, cen[0])
    np.testing.assert_array_equal(first, cen[1])


@pytest.mark.parametrize("rect", ["tail_12", "tiny_1e-4"])
def test_centroid_only_mode_still_falls_back(rect: str) -> None:
    poly, p, mu, cov, ref = _affine_case(rect, "corr_0.95")
    table = prepare_mixture(mu[None], cov[None], np.ones(1))
    m, f, c, stats = mixture_moments_table(
        poly, np.array([0, len(poly)]), p[None], table, need_cost=False
    )
    assert stats[0] == 0 and stats[1] == 1
    assert math.isnan(c[0])
    e = errors((float(m[0]), f[0], float(ref[2])), ref, poly)
    assert e[0] <= RTOL_EXACT and e[2] <= RTOL_EXACT


def test_sliver_with_the_mean_on_a_vertex_falls_back() -> None:
    """An edge ending at the mean has no certifiable fan angle: the accurate kernel is used."""
    cell = np.array([[-0.5, -0.4], [0.7, -0.3], [0.4, 0.6], [-0.6, 0.5]])
    table = prepare_mixture(np.array([[-0.6, 0.5]]), np.array([[[0.05, 0.0], [0.0, 0.4]]]), [1.0])
    got = mixture_moments_table(cell, np.array([0, 4]), cell.mean(axis=0)[None], table)
    acc = mixture_moments_table(
        cell, np.array([0, 4]), cell.mean(axis=0)[None], table, MODE_ACCURATE
    )
    assert got[3][1] == 1
    assert got[0][0] == acc[0][0]


def test_gaussian_mixture_moments_packed_need_cost() -> None:
    from anchorcov.geometry import GaussianMixture, MovingGaussian, Uniform

    flat, offsets, about = _batch()
    phi = GaussianMixture(MEANS, COVS, np.array([0.5, 2.0, 1.25]))
    full = phi.moments_packed(flat, offsets, about)
    cen = phi.moments_packed(flat, offsets, about, need_cost=False)
    assert np.all(np.isnan(cen[2])) and not np.any(np.isnan(full[2]))
    np.testing.assert_allclose(cen[0], full[0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(cen[1] / cen[0][:, None], full[1] / full[0][:, None], atol=1e-12)
    uni = Uniform().moments_packed(flat, offsets, about, need_cost=False)
    assert not np.any(np.isnan(uni[2]))
    # MovingGaussian.at reuses the base table with moved means, bit for bit.
    moving = MovingGaussian(phi, velocity=np.array([0.3, -0.2]))
    now = moving.at(1.5)
    fresh = GaussianMixture(phi.means + np.array([0.3, -0.2]) * 1.5, phi.covs, phi.weights)
    np.testing.assert_array_equal(now._table, fresh._table)
    np.testing.assert_array_equal(now.means, fresh.means)
    for a, b in zip(
        now.moments_packed(flat, offsets, about),
        fresh.moments_packed(flat, offsets, about),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)


def _report() -> None:
    """Print the measured error per hard case: ``PYTHONPATH=src python tests/test_gaussian.py``."""
    print(f"{'case':44s} {'mass':>8s} {'cost':>8s} {'centroid':>8s}  reference")
    for rect in RECTS:
        for affine in AFFINE:
            poly, p, mu, cov, ref = _affine_case(rect, affine)
            e = errors(gaussian_polygon_moments(poly, p, mu, cov), ref, poly)
            print(f"{rect + ' / ' + affine:44s} {e[0]:8.1e} {e[1]:8.1e} {e[2]:8.1e}  closed form")
    for name, (poly, mean, cov) in HARD.items():
        p = _about(poly)
        res = gaussian_polygon_moments(poly, p, mean, cov)
        e = errors(res, cubature_ld(poly, p, mean, cov), poly)
        print(f"{name:44s} {e[0]:8.1e} {e[1]:8.1e} {e[2]:8.1e}  long-double cubature")
        if name in (
            "triangle_tail_11sigma_corr",
            "tiny_triangle_8sigma",
            "hexagon_mean_just_outside",
        ):
            e = errors(res, mp_fan(poly, p, mean, cov, degree=5), poly)
            print(f"{name:44s} {e[0]:8.1e} {e[1]:8.1e} {e[2]:8.1e}  mpmath 30 digits")


if __name__ == "__main__":
    _report()


# ---------------------------------------------------------------------------------------------
# The small-cell cubature (the first redo of a rejected fast result)
# ---------------------------------------------------------------------------------------------


def _small(
    poly: np.ndarray, p: np.ndarray, mean: np.ndarray, cov: np.ndarray, tol: float = math.inf
) -> tuple[bool, np.ndarray]:
    """``_small_component`` on one cell (whitened as the batched kernel does); with the default
    infinite tolerance it always runs and returns its bounds."""
    table = prepare_mixture(mean[None], cov[None], np.ones(1))
    q0 = poly.mean(axis=0)
    z = np.empty((2, len(poly)))
    geo = np.empty(6)
    _whiten_nearest(poly, q0[0], q0[1], mean[0], mean[1], table[0, 3:], z, geo)
    res = np.empty(9)
    dq = q0 - p
    ok = _small_component(
        z, len(poly), geo[2], geo[3], table[0, 3:], dq[0], dq[1], tol, tol, tol, res
    )
    return bool(ok), res


def test_small_cell_cubature_bounds_hold_at_every_size() -> None:
    """Against the long-double cubature: the error of mass, first moment and cost is within
    the kernel's own bounds for cells of 10⁻³ to 3σ at 0–5σ, where the rule is exact to
    rounding (small cells) and where it is far off (large ones, which it must not certify)."""
    rng = np.random.default_rng(11)
    tight = loose = visible = 0
    for i in range(12):
        cov = _corr(rng.uniform(0.5, 2.0), rng.uniform(0.5, 2.0), rng.uniform(-0.9, 0.9))
        pts = rng.normal(size=(7, 2))
        size = 10.0 ** (-3.0 + 3.5 * i / 11)
        shape = pts[ConvexHull(pts).vertices] * size
        poly = _place(shape, cov, _M0, rng.uniform(-3.5, 3.5, 2))
        p = _about(poly)
        ok, res = _small(poly, p, _M0, cov)
        assert ok
        mr, fr, hr = cubature_ld(poly, p, _M0, cov)
        diam = float(np.max(np.linalg.norm(poly[:, None] - poly[None], axis=-1)))
        slack = 1e-15  # the reference's own error, relative
        assert abs(res[0] - mr) <= res[4] + slack * mr
        assert max(abs(res[1] - fr[0]), abs(res[2] - fr[1])) <= res[5] + slack * mr * diam
        assert abs(res[3] - hr) <= res[6] + slack * hr
        if max(res[4] / res[0], res[6] / res[3], res[5] / (res[0] * diam)) <= 1e-12:
            tight += 1
            assert max(errors((res[0], res[1:3], res[3]), (mr, fr, hr), poly)) <= RTOL_EXACT
        elif res[6] / res[3] > 1e-6:
            loose += 1
            visible += abs(res[3] / hr - 1) > 1e-12  # the rule's own error shows
    assert tight >= 5 and loose >= 2 and visible >= 1


def test_small_cell_cubature_bounds_hold_far_out() -> None:
    """Small cells 15–36σ out, where the rule's truncation error is largest for what it still
    certifies, against the 30-digit fan cubature: every error within the kernel's bounds (an
    exponent off by one in the Bernstein-ellipse bound, ρ^(−2N) for N points instead of
    ρ^(−2(N−1)), failed here by up to 1.7× the whole bound)."""
    cov = _corr(1.3, 0.8, -0.4)
    octagon = np.array([[math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)] for k in range(8)])
    certified = visible = 0
    for dist, size in ((15.0, 0.1), (25.0, 0.08), (30.0, 0.08), (36.0, 0.06), (36.0, 0.03)):
        poly = _place(octagon * size, cov, _M0, np.array([dist * 0.8, dist * 0.6]))
        p = _about(poly)
        ok, res = _small(poly, p, _M0, cov)
        assert ok
        mr, fr, hr = mp_fan(poly, p, _M0, cov, 4)
        assert abs(res[0] - mr) <= res[4]
        assert max(abs(res[1] - fr[0]), abs(res[2] - fr[1])) <= res[5]
        assert abs(res[3] - hr) <= res[6]
        certified += res[4] <= 1e-10 * res[0] and res[6] <= 1e-10 * res[3]
        visible += abs(res[3] / hr - 1) > 1e-11  # the rule's own error, which the bound covers
    assert certified >= 1 and visible >= 2


def test_small_cell_cubature_refuses_what_it_cannot_certify() -> None:
    """A 2σ cell 3σ out: the truncation bound alone exceeds a 10⁻¹¹ tolerance, so the kernel
    says no before integrating; a 10⁻²σ cell there is certified and exact."""
    cov = _corr(1.0, 0.7, 0.5)
    big = _place(HEX * 2.0, cov, _M0, np.array([3.0, 1.0]))
    small = _place(HEX * 0.01, cov, _M0, np.array([3.0, 1.0]))
    ok, _ = _small(big, _about(big), _M0, cov, tol=1e-11 * 1e-3)
    assert not ok
    p = _about(small)
    mass = cubature_ld(small, p, _M0, cov)[0]
    ok, res = _small(small, p, _M0, cov, tol=1e-11 * mass)
    assert ok
    ref = cubature_ld(small, p, _M0, cov)
    assert max(errors((res[0], res[1:3], res[3]), ref, small)) <= RTOL_EXACT


def test_tail_cells_redone_by_the_small_cell_cubature_match_the_accurate_kernel() -> None:
    """The bench's 1000 random cells in [−1, 1]² under a 3-component mixture: the cells whose
    fast cost is rejected are redone by the cubature (all but a few certify), and every
    mass, centroid and cost agrees with the accurate kernel within the 10⁻¹⁰ budget."""
    from anchorcov.geometry import Square
    from anchorcov.geometry.voronoi import voronoi_cells_packed

    pts = np.random.default_rng(0).uniform(-1.0, 1.0, size=(1000, 2))
    region = Square((0.0, 0.0), 1.0, 0.0)
    flat, off = voronoi_cells_packed(
        pts, region.kernel_vertices, np.arange(1000, dtype=np.int64), None
    )
    means = np.array([[0.4, 0.3], [-0.5, -0.2], [0.1, -0.6]])
    covs = np.array(
        [[[0.16, 0.03], [0.03, 0.09]], [[0.09, 0.0], [0.0, 0.25]], [[0.2, -0.05], [-0.05, 0.1]]]
    )
    table = prepare_mixture(means, covs, np.array([0.5, 0.3, 0.2]))
    m, f, c, stats = mixture_moments_table(flat, off, pts, table)
    ma, fa, ca, _ = mixture_moments_table(flat, off, pts, table, mode=MODE_ACCURATE)
    assert stats[1] > 100 and stats[6] >= 0.95 * stats[1]
    diam = np.array([np.ptp(flat[off[i] : off[i + 1]], axis=0).max() for i in range(1000)])
    assert np.max(np.abs(m / ma - 1)) <= RTOL
    assert np.max(np.abs(c / ca - 1)) <= RTOL
    assert np.max(np.linalg.norm(f / m[:, None] - fa / ma[:, None], axis=1) / diam) <= RTOL
