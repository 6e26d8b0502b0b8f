"""The batched team's act step, compiled: every robot's cell, centroid and command at once.

Robot *i*'s reconstruction of the team in its own frame, ``ⁱp_j = ⁱp_AP + R(δ_i)ᵀ o_j`` (eq.
(8)), is the rigid image of the anchor-relative offsets ``o_j``,
and its workspace ``ⁱQ`` (eq. (5)) the image of the square of half-width ``r_i``
rotated by ``θ_i`` about the origin. Voronoi cells commute with rigid motions, so every cell is
computed once in that anchor-relative frame against one spatial index, each robot clipping with
its own ``(r_i, θ_i)`` and seeing only what it has heard; moments are invariant under rigid
motions, so a robot's cell mapped to the world frame is integrated against φ there. The command
is the law's (:func:`~anchorcov.agent.law.lloyd_command`), robot by robot.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..geometry.gaussian import mixture_centroid_moments_into
from ..geometry.moments import centroids_packed
from ..geometry.polygon import FloatArray, IntArray, _copy_rows, _moments_about
from ..geometry.se2 import wrap_scalar
from ..geometry.voronoi import cells_with_views, snap_points
from .law import lloyd_command

__all__ = [
    "centroids_and_commands",
    "observe_offsets",
    "own_to_world",
    "team_cells",
    "team_commands",
    "to_own_frames",
    "world_to_own",
]


@njit(cache=True)
def observe_offsets(
    heading: FloatArray,
    odometry: FloatArray,
    anchor: FloatArray,
    delta: FloatArray,
    offset: FloatArray,
) -> None:
    """``δ_i = wrap(β_i − θ_i)`` and ``o_i = R(δ_i)(ⁱp_i − ⁱp_AP)`` for every robot
    (``agent.partition.heading_offset`` / ``anchor_offset``, the same arithmetic)."""
    for i in range(heading.shape[0]):
        d = wrap_scalar(heading[i] - odometry[i, 2])
        delta[i] = d
        c, s = math.cos(d), math.sin(d)
        dx = odometry[i, 0] - anchor[i, 0]
        dy = odometry[i, 1] - anchor[i, 1]
        offset[i, 0] = c * dx - s * dy
        offset[i, 1] = s * dx + c * dy


@njit(cache=True)
def team_cells(
    boundary: FloatArray,
    radius_min: float,
    points: FloatArray,
    key: IntArray,
    stamp: IntArray,
    sites: IntArray,
    view: np.ndarray,
    spans: int | None,
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Every robot's cell in the anchor-relative frame: its square ``ⁱQ`` of half-width
    ``max(r_i, radius_min)`` rotated by ``θ_i`` about the origin (``Square``'s corners),
    clipped against the team it sees (``view``, ``spans``: as
    :func:`~anchorcov.geometry.voronoi.cells_with_views` reads them). Returns ``(flat,
    offsets, half_widths)``."""
    n = boundary.shape[0]
    regions = np.empty((4 * n, 2))
    half = np.empty(n)
    top = 0.0
    for i in range(n):
        r = max(boundary[i, 0], radius_min)
        half[i] = r
        top = max(top, r)
        c, s = math.cos(boundary[i, 1]), math.sin(boundary[i, 1])
        for v in range(4):
            bx = -r if v == 0 or v == 3 else r
            by = -r if v < 2 else r
            regions[4 * i + v, 0] = c * bx - s * by
            regions[4 * i + v, 1] = s * bx + c * by
    region_offsets = np.arange(0, 4 * n + 1, 4)
    # One lattice for the team: the largest square's extent (2√2 r at 45°, an upper bound).
    snapped = snap_points(points, 2.0 * math.sqrt(2.0) * top)
    flat, offsets = cells_with_views(
        snapped, key, stamp, sites, view, regions, region_offsets, spans
    )
    return flat, offsets, half


@njit(cache=True)
def to_own_frames(
    flat: FloatArray, offsets: IntArray, anchor: FloatArray, delta: FloatArray
) -> FloatArray:
    """Cells from the anchor-relative frame into each robot's own: ``x = ⁱp_AP + R(δ_i)ᵀ c``."""
    out = np.empty_like(flat)
    for i in range(offsets.shape[0] - 1):
        c, s = math.cos(delta[i]), math.sin(delta[i])
        for v in range(offsets[i], offsets[i + 1]):
            x, y = flat[v, 0], flat[v, 1]
            out[v, 0] = anchor[i, 0] + c * x + s * y
            out[v, 1] = anchor[i, 1] - s * x + c * y
    return out


@njit(cache=True)
def own_to_world(
    flat: FloatArray, offsets: IntArray, own_from_world: FloatArray, points: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Each robot's cell (and one point per robot) from its own frame to the world frame:
    ``x_w = R(θ)ᵀ(x − t)`` for ``own_from_world = (t, θ)``."""
    out = np.empty_like(flat)
    about = np.empty_like(points)
    for i in range(offsets.shape[0] - 1):
        tx, ty = own_from_world[i, 0], own_from_world[i, 1]
        c, s = math.cos(own_from_world[i, 2]), math.sin(own_from_world[i, 2])
        for v in range(offsets[i], offsets[i + 1]):
            x, y = flat[v, 0] - tx, flat[v, 1] - ty
            out[v, 0] = c * x + s * y
            out[v, 1] = -s * x + c * y
        x, y = points[i, 0] - tx, points[i, 1] - ty
        about[i, 0] = c * x + s * y
        about[i, 1] = -s * x + c * y
    return out, about


@njit(cache=True)
def world_to_own(points: FloatArray, own_from_world: FloatArray) -> FloatArray:
    """Points, one per robot, from the world frame into each robot's own: ``x = R(θ)x_w + t``."""
    out = np.empty_like(points)
    for i in range(points.shape[0]):
        c, s = math.cos(own_from_world[i, 2]), math.sin(own_from_world[i, 2])
        x, y = points[i, 0], points[i, 1]
        out[i, 0] = c * x - s * y + own_from_world[i, 0]
        out[i, 1] = s * x + c * y + own_from_world[i, 1]
    return out


@njit(cache=True)
def team_commands(
    law: FloatArray,
    centroid: FloatArray,
    offsets: IntArray,
    half: FloatArray,
    boundary: FloatArray,
    anchor: FloatArray,
    delta: FloatArray,
    odometry: FloatArray,
    converged: np.ndarray,
    out: FloatArray,
) -> None:
    """Every robot's command from its centroid (:func:`~anchorcov.agent.law.lloyd_command`):
    ``centroid`` becomes the point it heads for (the nearest point of ``ⁱQ`` for an empty cell:
    the square about ``ⁱp_AP`` rotated by ``θ_i − δ_i``), ``converged`` its ε test, ``out`` its
    ``(vx, vy, ω)``."""
    for i in range(centroid.shape[0]):
        tx, ty, ok, vx, vy, omega = lloyd_command(
            law, odometry[i, 0], odometry[i, 1], odometry[i, 2], centroid[i, 0], centroid[i, 1],
            offsets[i + 1] == offsets[i], anchor[i, 0], anchor[i, 1], half[i],
            boundary[i, 1] - delta[i],
        )  # fmt: skip
        centroid[i, 0] = tx
        centroid[i, 1] = ty
        converged[i] = ok
        out[i, 0] = vx
        out[i, 1] = vy
        out[i, 2] = omega


@njit(cache=True)
def centroids_and_commands(
    flat: FloatArray,
    offsets: IntArray,
    half: FloatArray,
    boundary: FloatArray,
    offset: FloatArray,
    anchor: FloatArray,
    delta: FloatArray,
    odometry: FloatArray,
    own_from_world: FloatArray,
    table: FloatArray | None,
    spans: int | None,
    law: FloatArray,
    centroid: FloatArray,
    converged: np.ndarray,
    commands: FloatArray,
) -> None:
    """The rest of the act step for the cells of :func:`team_cells`, in one compiled call, for
    φ uniform (``table`` None; moments in the anchor-relative frame) or a Gaussian mixture (its
    table; moments in the world frame, ``spans`` their threads): every robot's centroid in its
    own frame, then its command. The density is told by the table's *type*, so a uniform run
    never compiles the mixture kernels (numba prunes ``table is None`` by type)."""
    n = boundary.shape[0]
    mass = np.empty(n)
    first = np.empty((n, 2))
    if table is not None:
        own_flat = to_own_frames(flat, offsets, anchor, delta)
        world_flat, about = own_to_world(own_flat, offsets, own_from_world, odometry[:, :2])
        mixture_centroid_moments_into(world_flat, offsets, about, table, mass, first, spans)
        world_c = centroids_packed(world_flat, offsets, about, mass, first)
        _copy_rows(centroid, 0, world_to_own(world_c, own_from_world), 0, centroid.shape[0])
    else:
        for i in range(n):
            a, fx, fy, _ = _moments_about(
                flat[offsets[i] : offsets[i + 1]], offset[i, 0], offset[i, 1]
            )
            mass[i] = a
            first[i, 0] = fx
            first[i, 1] = fy
        rel = centroids_packed(flat, offsets, offset, mass, first)
        # Back to each robot's own frame, one point per robot.
        own = to_own_frames(rel, np.arange(n + 1), anchor, delta)
        _copy_rows(centroid, 0, own, 0, centroid.shape[0])
    team_commands(
        law, centroid, offsets, half, boundary, anchor, delta, odometry, converged, commands
    )
