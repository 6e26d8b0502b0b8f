"""The whole team's AOC step as arrays: what N :class:`CoverageAgent` objects compute, batched.

:class:`~anchorcov.agent.agent.CoverageAgent` is the reference: one robot, one object, messages
through the byte encoding, exactly what a robot process runs. Simulating N of them costs Python
work per robot per round. This module computes the same step for the whole team at once, with a
few compiled calls per step (one, world included, through :mod:`anchorcov.sim.fused`), for the
configurations it supports (:func:`batch_problem`):

- **One shared frame.** Robot *i*'s reconstruction of the team in its own frame,
  ``ⁱp_j = ⁱp_AP + R(δ_i)ᵀ o_j`` (eq. ``eq: anchor_oriented_voronoi``), is the rigid image of the
  anchor-relative offsets ``o_j`` that every receiver gets as the same bytes; its workspace
  ``ⁱQ`` (eq. ``eq:square``) is the image of the square of half-width ``r_i`` rotated by ``θ_i``
  about the origin. Voronoi cells commute with rigid motions, so every robot's cell is computed
  once, in that anchor-relative frame, against one spatial index shared by the team, each robot
  clipping its own cell with its own ``(r_i, θ_i)`` and seeing only what it has heard
  (:func:`~anchorcov.geometry.voronoi.cells_with_views`).
- **Each robot's own density.** A robot senses ``φ_i = φ ∘ T_i⁻¹`` in its own frame
  (``T_i = O_i ← world``). Moments are invariant under rigid motions, so its cell, mapped to the
  world frame, is integrated against φ there: the same integral, one call for the whole team.
- **Consensus and gossip as arrays.** The linear boundary consensus (NOTES §1) runs the update
  of :class:`~anchorcov.agent.consensus.BoundaryConsensus` for every robot in one compiled
  round, in the same order of operations (neighbours by id, the same step sizes, the same local
  stopping rule). The relayed positions (multi-hop gossip) are one matrix of ages: robot *i*
  knows robot *j* as measured ``age[i, j]`` steps ago; a position is identified by its (robot,
  step), so the offsets themselves come from a short history shared by all.

Results equal the per-agent path to rounding (``tests/test_team.py`` compares them on random
teams, frames, graphs and densities); the two paths are each deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit, prange

from ..agent.agent import AgentConfig, anchor_weight
from ..agent.consensus import ConsensusMethod
from ..geometry import GaussianMixture, Square, Uniform, cell_moments_packed, wrap_angle
from ..geometry.gaussian import mixture_centroid_moments_into
from ..geometry.moments import centroids_packed
from ..geometry.polygon import FloatArray, IntArray, _moments_about
from ..geometry.se2 import wrap_scalar
from ..geometry.voronoi import cells_with_views, snap_points
from .world import TeamObservation

__all__ = ["BatchedTeam", "RobotView", "batch_problem"]

#: Consensus methods the batched path runs (the others go through the agents).
BATCHED_CONSENSUS = (None, ConsensusMethod.LINEAR)

#: AgentConfig fields that must be equal across the team for the batched path.
_SHARED = (
    "consensus",
    "alpha",
    "tolerance",
    "gain",
    "max_speed",
    "dynamics",
    "max_turn_rate",
    "lookahead",
    "epsilon",
    "radius_min",
    "max_age",
)


def batch_problem(configs: Sequence[AgentConfig], drop: float) -> str | None:
    """Why this team cannot take the batched path (``None``: it can).

    Supported: robot ids ``0 … N−1`` in order, one configuration shared by all but the
    proposals, consensus ``linear`` or none, and a lossless network (a lost message is a draw
    of the bus's random stream, which only the per-agent path makes).
    """
    if not configs:
        return "no robots"
    if [c.robot_id for c in configs] != list(range(len(configs))):
        return "robot ids are not 0 … N−1 in order"
    first = configs[0]
    for name in _SHARED:
        if any(getattr(c, name) != getattr(first, name) for c in configs):
            return f"robots differ in {name}"
    if first.consensus not in BATCHED_CONSENSUS:
        return f"consensus {first.consensus} is per-agent only"
    if drop > 0:
        return "lossy network"
    return None


# -- compiled kernels --------------------------------------------------------------------------


@njit(cache=True)
def _fsum(values: FloatArray, index: IntArray) -> float:
    """``math.fsum`` of ``values[index]``: Shewchuk's exact partials with CPython's final
    half-even correction, so the weight sums equal the agents' bit for bit."""
    partials = np.empty(64)
    count = 0
    for idx in index:
        x = values[idx]
        i = 0
        for k in range(count):
            y = partials[k]
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            lo = y - (hi - x)
            if lo != 0.0:
                partials[i] = lo
                i += 1
            x = hi
        partials[i] = x
        count = i + 1
    if count == 0:
        return 0.0
    n = count - 1
    hi = partials[n]
    lo = 0.0
    while n > 0:
        x = hi
        n -= 1
        y = partials[n]
        hi = x + y
        yr = hi - x
        lo = y - yr
        if lo != 0.0:
            break
    if n > 0 and ((lo < 0.0 and partials[n - 1] < 0.0) or (lo > 0.0 and partials[n - 1] > 0.0)):
        y = lo * 2.0
        x = hi + y
        yr = x - hi
        if y == yr:
            hi = x
    return hi


@njit(cache=True)
def _angular_distance(a: float, b: float) -> float:
    """``|wrap_angle(a − b)|`` (``consensus._angular_distance``)."""
    return abs(wrap_scalar(a - b))


@njit(cache=True)
def _linear_round(
    state: FloatArray,
    weight: FloatArray,
    previous: np.ndarray,
    previous_count: IntArray,
    weight_sum: FloatArray,
    indptr: IntArray,
    indices: IntArray,
    alpha: float,
    tol: float,
    converged: np.ndarray,
) -> None:
    """One synchronous round of the linear consensus for every robot, in place.

    Mirrors ``BoundaryConsensus.update`` with ``_linear`` and ``_settled``: robot *j*'s message
    carries ``(r_j, atan2(s_j, c_j), min(‖(c_j, s_j)‖, 1), S_j)`` of its pre-round state;
    robot *i* hears its neighbours ``indices[indptr[i]:indptr[i+1]]`` in id order, admits those
    it heard in the previous round (``previous[i, j]``; ``previous_count[i]`` of them), steps
    by ``α w_j / max(S_i, S_j)``, and is settled when its estimate and every neighbour's sent
    estimate are within ``tol`` of its pre-round one.
    """
    n = state.shape[0]
    radius = np.empty(n)
    angle = np.empty(n)
    # What a receiver computes from j's message, the same for every receiver: computed once.
    sent_c = np.empty(n)
    sent_s = np.empty(n)
    sent_sum = weight_sum.copy()
    for j in range(n):
        radius[j] = state[j, 0]
        angle[j] = math.atan2(state[j, 2], state[j, 1])
        resultant = min(math.hypot(state[j, 1], state[j, 2]), 1.0)
        sent_c[j] = resultant * math.cos(angle[j])
        sent_s[j] = resultant * math.sin(angle[j])
    for i in range(n):
        r = state[i, 0]
        c = state[i, 1]
        s = state[i, 2]
        a0 = angle[i]
        dr = 0.0
        dc = 0.0
        ds = 0.0
        lo = indptr[i]
        hi = indptr[i + 1]
        admitted = 0
        for m in range(lo, hi):
            j = indices[m]
            if not previous[i, j]:
                continue
            admitted += 1
            a = alpha * weight[j] / max(sent_sum[i], sent_sum[j])
            dr += a * (radius[j] - r)
            dc += a * (sent_c[j] - c)
            ds += a * (sent_s[j] - s)
        r1 = r + dr
        c1 = c + dc
        s1 = s + ds
        state[i, 0] = r1
        state[i, 1] = c1
        state[i, 2] = s1
        a1 = math.atan2(s1, c1)
        if hi == lo:
            converged[i] = r1 == r and a1 == a0 and math.hypot(c1, s1) == math.hypot(c, s)
        else:
            ok = abs(r1 - r) <= tol and _angular_distance(a1, a0) <= tol
            if ok:
                for m in range(lo, hi):
                    j = indices[m]
                    if abs(radius[j] - r) > tol or _angular_distance(angle[j], a0) > tol:
                        ok = False
                        break
            converged[i] = ok
        if admitted != hi - lo or previous_count[i] != hi - lo:
            # The neighbourhood changed: remember it and its Σ of weights (what robot i
            # advertises next round), correctly rounded like the agent's math.fsum.
            previous[i, :] = False
            for m in range(lo, hi):
                previous[i, indices[m]] = True
            previous_count[i] = hi - lo
            weight_sum[i] = _fsum(weight, indices[lo:hi])


@njit(cache=True)
def _boundary_from_state(state: FloatArray, boundary: FloatArray) -> None:
    """``(r, θ)`` each robot reports from its consensus state ``(r, c, s)``: θ = atan2(s, c)."""
    for i in range(state.shape[0]):
        boundary[i, 0] = state[i, 0]
        boundary[i, 1] = math.atan2(state[i, 2], state[i, 1])


@njit(cache=True)
def _consensus_rounds(
    state: FloatArray,
    weight: FloatArray,
    previous: np.ndarray,
    previous_count: IntArray,
    weight_sum: FloatArray,
    indptr: IntArray,
    indices: IntArray,
    alpha: float,
    tol: float,
    settled: np.ndarray,
    rounds: IntArray,
    boundary: FloatArray,
    max_rounds: int,
) -> int:
    """This step's rounds of :func:`_linear_round`, until every robot is settled or
    ``max_rounds`` (at least one); counts each robot's rounds and refreshes ``boundary``.
    Returns the rounds used (the engine's loop of ``CoverageAgent.exchange`` calls)."""
    used = 0
    while True:
        _linear_round(
            state,
            weight,
            previous,
            previous_count,
            weight_sum,
            indptr,
            indices,
            alpha,
            tol,
            settled,
        )
        for i in range(rounds.shape[0]):
            rounds[i] += 1
        _boundary_from_state(state, boundary)
        used += 1
        if used >= max_rounds or settled.all():
            return used


@njit(cache=True, parallel=True)
def _gossip(
    age: np.ndarray, indptr: IntArray, indices: IntArray, cap: int, out: np.ndarray
) -> None:
    """One step of the relayed-position gossip as ages: ``age[i, j]`` is how many steps old
    the freshest position of robot *j* that robot *i* holds is (``cap = max_age + 1``: unknown,
    or too old to be used). A robot hears itself and its neighbours now (age 0); any other
    entry is the freshest of its own and of its neighbours' previous entries, one step older:
    ``1 + min(age[i, j], min_k age[k, j])``, exactly ``CoverageAgent.receive``'s rule (keep a
    relayed stamp only when newer) in the age domain; neighbours as CSR rows."""
    n = age.shape[0]
    # Rows are independent: one thread per block of rows, each writing only its own rows,
    # so the result does not depend on the threads.
    for i in prange(n):
        # The running minimum is kept in the output row itself (same narrow dtype as the ages,
        # cap + 1 still fits), so the min loops vectorise and nothing is allocated per row.
        row = age[i]
        dst = out[i]
        for j in range(n):
            dst[j] = row[j]
        for m in range(indptr[i], indptr[i + 1]):
            src = age[indices[m]]
            for j in range(n):
                dst[j] = min(dst[j], src[j])
        for j in range(n):
            dst[j] = min(dst[j] + 1, cap)
        for m in range(indptr[i], indptr[i + 1]):
            dst[indices[m]] = 0
        dst[i] = 0


# Blocks of columns that _used_ages scans in parallel (fixed, so that the code caches).
_AGE_BLOCKS = 16


@njit(cache=True, parallel=True)
def _used_ages(age: np.ndarray, span: int) -> np.ndarray:
    """``used[a, j]`` (``a ≤ span``): some robot holds robot *j* at age *a* (ages above
    ``span − 1`` all land in row ``span``). Blocks of columns *j* are independent, each thread
    reading its own slice of every row of ``age``: no reduction, same result for any thread
    count.

    Up to 63 rows (``max_age`` ≤ 61, the default is 50) the ages a column holds are gathered as
    bits of one integer per column, ``mask |= 1 << age``: the scan over the N × N ages is then
    branch-free and vectorises, where setting ``used[age, j]`` scatters one byte per entry
    (1.25 ms against 0.29 ms for the bench team of N = 1000)."""
    n = age.shape[1]
    used = np.zeros((span + 1, n), dtype=np.bool_)
    blocks = min(max(n // 64, 1), _AGE_BLOCKS)
    if span > 62:
        for b in prange(blocks):
            j0 = b * n // blocks
            j1 = (b + 1) * n // blocks
            for i in range(age.shape[0]):
                row = age[i]
                for j in range(j0, j1):
                    used[min(row[j], span), j] = True
        return used
    for b in prange(blocks):
        j0 = b * n // blocks
        j1 = (b + 1) * n // blocks
        mask = np.zeros(j1 - j0, dtype=np.int64)
        for i in range(age.shape[0]):
            # A slice from 0, so that the loop is a plain stride-1 one that LLVM vectorises.
            row = age[i, j0:j1]
            for j in range(j1 - j0):
                a = np.int64(row[j])
                mask[j] |= np.int64(1) << (a if a < span else span)
        for j in range(j0, j1):
            bits = mask[j - j0]
            for a in range(span + 1):
                used[a, j] = (bits >> a) & 1 != 0
    return used


@njit(cache=True)
def _fresh_points(
    age: np.ndarray, history: FloatArray, step: int, max_age: int
) -> tuple[FloatArray, IntArray, IntArray]:
    """The distinct positions some robot still uses: every (robot *j*, age *a*) with
    ``a ≤ max_age`` in ``age``, by robot then age, its offset from the history (measured at
    step ``step − a``)."""
    n = age.shape[0]
    depth = history.shape[0]
    span = min(max_age, step) + 1
    used = _used_ages(age, span)
    total = 0
    for j in range(n):
        for a in range(span):
            total += used[a, j]
    points = np.empty((total, 2))
    key = np.empty(total, dtype=np.int64)
    stamp = np.empty(total, dtype=np.int64)
    m = 0
    for j in range(n):
        for a in range(span):
            if used[a, j]:
                t = (step - a) % depth
                points[m, 0] = history[t, j, 0]
                points[m, 1] = history[t, j, 1]
                key[m] = j
                stamp[m] = a
                m += 1
    return points, key, stamp


@njit(cache=True)
def _observe_offsets(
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
def _team_cells(
    boundary: FloatArray,
    radius_min: float,
    points: FloatArray,
    key: IntArray,
    stamp: IntArray,
    sites: IntArray,
    view: IntArray,
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Every robot's cell in the anchor-relative frame: its square ``ⁱQ`` of half-width
    ``max(r_i, radius_min)`` rotated by ``θ_i`` about the origin (``Square``'s corners),
    clipped against the team it sees. Returns ``(flat, offsets, half_widths)``."""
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
    flat, offsets = cells_with_views(snapped, key, stamp, sites, view, regions, region_offsets)
    return flat, offsets, half


@njit(cache=True)
def _to_own(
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
def _own_to_world(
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
def _world_to_own(points: FloatArray, own_from_world: FloatArray) -> FloatArray:
    out = np.empty_like(points)
    for i in range(points.shape[0]):
        c, s = math.cos(own_from_world[i, 2]), math.sin(own_from_world[i, 2])
        x, y = points[i, 0], points[i, 1]
        out[i, 0] = c * x - s * y + own_from_world[i, 0]
        out[i, 1] = s * x + c * y + own_from_world[i, 1]
    return out


@njit(cache=True)
def _commands(
    centroid: FloatArray,
    offsets: IntArray,
    half: FloatArray,
    boundary: FloatArray,
    anchor: FloatArray,
    delta: FloatArray,
    odometry: FloatArray,
    gain: float,
    max_speed: float,
    epsilon: float,
    unicycle: bool,
    max_turn_rate: float,
    lookahead: float,
    converged: np.ndarray,
    out: FloatArray,
) -> None:
    """Lloyd's law ``v = k(C − p)`` speed-limited, as a body-frame command, per robot
    (``agent.controller``); a robot with an empty cell heads for the nearest point of ``ⁱQ``
    (the square about ``ⁱp_AP`` rotated by ``θ_i − δ_i``: clamp in its own axes)."""
    for i in range(centroid.shape[0]):
        px, py = odometry[i, 0], odometry[i, 1]
        if offsets[i + 1] == offsets[i]:
            phi = boundary[i, 1] - delta[i]
            c, s = math.cos(phi), math.sin(phi)
            dx, dy = px - anchor[i, 0], py - anchor[i, 1]
            u = min(max(c * dx + s * dy, -half[i]), half[i])
            w = min(max(-s * dx + c * dy, -half[i]), half[i])
            centroid[i, 0] = anchor[i, 0] + c * u - s * w
            centroid[i, 1] = anchor[i, 1] + s * u + c * w
        vx = gain * (centroid[i, 0] - px)
        vy = gain * (centroid[i, 1] - py)
        converged[i] = math.hypot(centroid[i, 0] - px, centroid[i, 1] - py) <= epsilon
        speed = math.hypot(vx, vy)
        if speed > max_speed:
            vx = vx * (max_speed / speed)
            vy = vy * (max_speed / speed)
        ch, sh = math.cos(odometry[i, 2]), math.sin(odometry[i, 2])
        forward = ch * vx + sh * vy
        lateral = -sh * vx + ch * vy
        if unicycle:
            out[i, 0] = max(-max_speed, min(max_speed, forward))
            out[i, 1] = 0.0
            out[i, 2] = max(-max_turn_rate, min(max_turn_rate, lateral / lookahead))
        else:
            out[i, 0] = forward
            out[i, 1] = lateral
            out[i, 2] = 0.0


@njit(cache=True)
def _act_fused(
    boundary: FloatArray,
    radius_min: float,
    points: FloatArray,
    key: IntArray,
    stamp: IntArray,
    sites: IntArray,
    view: IntArray,
    offset: FloatArray,
    anchor: FloatArray,
    delta: FloatArray,
    odometry: FloatArray,
    own_from_world: FloatArray,
    gaussian: bool,
    table: FloatArray,
    gain: float,
    max_speed: float,
    epsilon: float,
    unicycle: bool,
    max_turn_rate: float,
    lookahead: float,
    centroid: FloatArray,
    converged: np.ndarray,
    commands: FloatArray,
) -> tuple[FloatArray, IntArray]:
    """The whole act step in one compiled call for φ uniform (moments in the anchor-relative
    frame) or a Gaussian mixture (its table; moments in the world frame): cells, centroids,
    commands. Returns the cells in the anchor-relative frame."""
    flat, offsets, half = _team_cells(boundary, radius_min, points, key, stamp, sites, view)
    n = boundary.shape[0]
    mass = np.empty(n)
    first = np.empty((n, 2))
    if gaussian:
        own_flat = _to_own(flat, offsets, anchor, delta)
        world_flat, about = _own_to_world(own_flat, offsets, own_from_world, odometry[:, :2])
        mixture_centroid_moments_into(world_flat, offsets, about, table, mass, first)
        world_c = centroids_packed(world_flat, offsets, about, mass, first)
        centroid[:] = _world_to_own(world_c, own_from_world)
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
        centroid[:] = _to_own(rel, np.arange(n + 1), anchor, delta)
    _commands(
        centroid,
        offsets,
        half,
        boundary,
        anchor,
        delta,
        odometry,
        gain,
        max_speed,
        epsilon,
        unicycle,
        max_turn_rate,
        lookahead,
        converged,
        commands,
    )
    return flat, offsets


# -- the team ------------------------------------------------------------------------------------


class BatchedTeam:
    """N robots running :class:`~anchorcov.agent.agent.CoverageAgent`'s step as arrays.

    Same protocol as the agents, for the whole team: :meth:`observe`, :meth:`exchange` (the
    rounds of one step), :meth:`act`. Built from the agents' configurations; raises
    ``ValueError`` where :func:`batch_problem` finds the team unsupported.
    """

    def __init__(self, configs: Sequence[AgentConfig], complete_graph: bool = True) -> None:
        problem = batch_problem(configs, 0.0)
        if problem is not None:
            raise ValueError(f"BatchedTeam: {problem}")
        c = configs[0]
        self.config = c
        self.n = n = len(configs)
        self._radius = np.array([cfg.radius for cfg in configs], dtype=np.float64)
        self._angle = np.array([cfg.angle for cfg in configs], dtype=np.float64)
        self._linear = c.consensus is ConsensusMethod.LINEAR
        wrapped = np.asarray(wrap_angle(self._angle), dtype=np.float64).reshape(n)
        self._state = np.column_stack([self._radius, np.cos(wrapped), np.sin(wrapped)])
        # (r, θ) as the agents report it: the proposal without consensus (θ as configured),
        # else the consensus state's (r, atan2(s, c)).
        self._boundary = np.column_stack([self._radius, self._angle])
        if self._linear:
            self._update_boundary()
        self._weight: FloatArray | None = None
        self._previous = np.zeros((n, n), dtype=np.bool_)
        self._previous_count = np.zeros(n, dtype=np.int64)
        self._weight_sum = np.zeros(n)
        self._settled = np.zeros(n, dtype=np.bool_)
        self.rounds = np.zeros(n, dtype=np.int64)
        # Gossip state: only a graph that may be incomplete needs it (on a complete graph
        # every robot hears every current position directly, every step).
        self._cap = c.max_age + 1
        # Ages up to cap, and cap + 1 while merging, must fit the dtype.
        dtype = (
            np.uint8 if self._cap < 2**8 - 1 else np.uint16 if self._cap < 2**16 - 1 else np.int64
        )
        self._known: np.ndarray | None = (
            None if complete_graph else np.full((n, n), self._cap, dtype=dtype)
        )
        self._known_next: np.ndarray | None = None
        self._history = np.zeros((c.max_age + 1, n, 2))
        self._obs: TeamObservation | None = None
        self._delta = np.zeros(n)
        self._offset = np.zeros((n, 2))
        # A complete graph shows every robot every current position: one constant view.
        self._all_visible = np.zeros((n, n), dtype=np.int64)
        self._ids = np.arange(n, dtype=np.int64)
        self._zeros = np.zeros(n, dtype=np.int64)
        self._no_table = np.zeros((0, 12))
        self.centroid = np.zeros((n, 2))
        self.converged = np.zeros(n, dtype=np.bool_)

    # -- observe ---------------------------------------------------------------------------
    def observe(self, obs: TeamObservation) -> None:
        """This step's observations: heading offsets ``δ_i`` and the offsets ``o_i`` each robot
        will send (``agent.partition.anchor_offset``, row-wise)."""
        if obs.odometry.shape[0] != self.n:
            raise ValueError(f"BatchedTeam.observe: {obs.odometry.shape[0]} rows for {self.n}")
        self._obs = obs
        _observe_offsets(obs.heading, obs.odometry, obs.anchor, self._delta, self._offset)
        self._history[obs.step % self._history.shape[0]] = self._offset
        if self._weight is None:
            self._weight = np.array([anchor_weight(float(x)) for x in obs.anchor_sigma])

    # -- exchange --------------------------------------------------------------------------
    def exchange(self, graph: tuple[IntArray, IntArray], max_rounds: int) -> int:
        """Run this step's message rounds over the undirected ``graph`` (CSR rows
        ``(indptr, indices)``, :func:`~anchorcov.sim.network.neighbours`) until every robot's
        consensus is settled or ``max_rounds``; returns the rounds used."""
        self._require_obs()
        indptr, indices = graph
        if self._known is not None:
            # Double-buffered: the merge reads last step's ages and writes the other buffer.
            if self._known_next is None:
                self._known_next = np.empty_like(self._known)
            _gossip(self._known, indptr, indices, self._cap, self._known_next)
            self._known, self._known_next = self._known_next, self._known
        if not self._linear:
            return 1
        assert self._weight is not None
        return _consensus_rounds(
            self._state,
            self._weight,
            self._previous,
            self._previous_count,
            self._weight_sum,
            indptr,
            indices,
            self.config.alpha,
            self.config.tolerance,
            self._settled,
            self.rounds,
            self._boundary,
            max_rounds,
        )

    @property
    def boundary(self) -> FloatArray:
        """(N, 2) every robot's current ``(r, θ)`` (θ in the common heading reference); a
        fresh array."""
        return self._boundary.copy()

    def _update_boundary(self) -> None:
        _boundary_from_state(self._state, self._boundary)

    @property
    def consensus_converged(self) -> bool:
        return not self._linear or bool(self._settled.all())

    # -- act ---------------------------------------------------------------------------------
    def act(self) -> FloatArray:
        """Every robot's cell and centroid; returns the body-frame commands ``(N, 3)``."""
        obs = self._require_obs()
        c = self.config
        n = self.n
        points, key, stamp, sites, view = self._cell_inputs(obs)
        boundary = self._boundary
        density = obs.density
        unicycle = c.dynamics == "unicycle"
        commands = np.empty((n, 3))
        if isinstance(density, Uniform | GaussianMixture):
            gaussian = isinstance(density, GaussianMixture)
            table = density.table if isinstance(density, GaussianMixture) else self._no_table
            flat, offsets = _act_fused(
                boundary,
                c.radius_min,
                points,
                key,
                stamp,
                sites,
                view,
                self._offset,
                obs.anchor,
                self._delta,
                obs.odometry,
                obs.own_from_world,
                gaussian,
                table,
                c.gain,
                c.max_speed,
                c.epsilon,
                unicycle,
                c.max_turn_rate,
                c.lookahead,
                self.centroid,
                self.converged,
                commands,
            )
        else:
            # Any other density: its own moments code, on the cells mapped to the world frame.
            flat, offsets, half = _team_cells(
                boundary, c.radius_min, points, key, stamp, sites, view
            )
            own_flat = _to_own(flat, offsets, obs.anchor, self._delta)
            world_flat, about = _own_to_world(
                own_flat, offsets, obs.own_from_world, obs.odometry[:, :2]
            )
            world_c = cell_moments_packed(world_flat, offsets, density, about, need_cost=False)
            world_c = world_c.centroid
            self.centroid[:] = _world_to_own(world_c, obs.own_from_world)
            _commands(
                self.centroid,
                offsets,
                half,
                boundary,
                obs.anchor,
                self._delta,
                obs.odometry,
                c.gain,
                c.max_speed,
                c.epsilon,
                unicycle,
                c.max_turn_rate,
                c.lookahead,
                self.converged,
                commands,
            )
        self._cells = (flat, offsets)
        return commands

    def _cell_inputs(
        self, obs: TeamObservation
    ) -> tuple[FloatArray, IntArray, IntArray, IntArray, np.ndarray]:
        """``(points, key, stamp, sites, view)`` of :func:`cells_with_views` for this step."""
        if self._known is None:
            return self._offset, self._ids, self._zeros, self._ids, self._all_visible
        max_age = self.config.max_age
        points, key, stamp = _fresh_points(self._known, self._history, obs.step, max_age)
        # A robot's own current position is the entry (i, age 0); entries are by key.
        return points, key, stamp, np.flatnonzero(stamp == 0), self._known

    def cells_after(self, obs: TeamObservation) -> tuple[FloatArray, IntArray]:
        """The packed cells (anchor-relative frame) that :meth:`act` computed for ``obs``,
        recomputed from the state it left (for the one-call step, :mod:`anchorcov.sim.fused`,
        when they did not fit its buffer)."""
        flat, offsets, _ = _team_cells(
            self._boundary, self.config.radius_min, *self._cell_inputs(obs)
        )
        return flat, offsets

    def cells_in_own_frames(self) -> list[FloatArray]:
        """Each robot's last cell in its own frame (for inspection and tests)."""
        obs = self._require_obs()
        flat, offsets = self._cells
        own = _to_own(flat, offsets, obs.anchor, self._delta)
        return [own[offsets[i] : offsets[i + 1]].copy() for i in range(self.n)]

    def views(self) -> list[RobotView]:
        """Every robot's own view after :meth:`act`, read like a :class:`CoverageAgent`'s
        (``team_in_own_frame()``, ``workspace()``, ``centroid``, ``cell``), for observers."""
        return [RobotView(self, i) for i in range(self.n)]

    def _require_obs(self) -> TeamObservation:
        if self._obs is None:
            raise RuntimeError("BatchedTeam: observe() must be called before exchange or act")
        return self._obs


class RobotView:
    """Robot *i* of a :class:`BatchedTeam`, seen through the agent's read-only interface."""

    def __init__(self, team: BatchedTeam, index: int) -> None:
        self._team = team
        self._i = index

    @property
    def centroid(self) -> FloatArray:
        return self._team.centroid[self._i].copy()

    @property
    def cell(self) -> FloatArray:
        return self._team.cells_in_own_frames()[self._i]

    @property
    def boundary(self) -> tuple[float, float]:
        r, theta = self._team._boundary[self._i]
        return float(r), float(theta)

    def team_in_own_frame(self) -> tuple[FloatArray, int, list[int]]:
        """``ⁱP``: itself and every robot it knows within ``max_age``, by id (as the agent)."""
        t, i = self._team, self._i
        obs = t._require_obs()
        if t._known is None:
            ids = list(range(t.n))
            offsets = t._offset
        else:
            row = t._known[i]
            ids = [int(j) for j in np.flatnonzero(row <= t.config.max_age)]
            depth = t._history.shape[0]
            offsets = np.array([t._history[(obs.step - int(row[j])) % depth, j] for j in ids])
        points = _to_own(
            np.ascontiguousarray(offsets, dtype=np.float64),
            np.array([0, len(ids)]),
            obs.anchor[i : i + 1],
            t._delta[i : i + 1],
        )
        own = ids.index(i)
        points[own] = obs.odometry[i, :2]
        return np.ascontiguousarray(points), own, ids

    def workspace(self) -> Square:
        """``ⁱQ`` in the robot's own frame."""
        t, i = self._team, self._i
        obs = t._require_obs()
        r, theta = t._boundary[i]
        half = max(float(r), t.config.radius_min)
        return Square(obs.anchor[i], half, float(wrap_angle(float(theta) - t._delta[i])))
