"""The linear boundary consensus for a whole team, one compiled round at a time.

What :class:`~anchorcov.agent.consensus.BoundaryConsensus` (method ``linear``) does for one
robot from its neighbours' messages, done for every robot from arrays, through the same law
(:mod:`anchorcov.agent.law`) in the same order of operations: neighbours by id, the one-round
admission lag, the symmetric steps, the weight sums correctly rounded like ``math.fsum``, and the
local stopping rule (docs/paper-notes.md §1–2). The team's state is ``(N, 3)`` rows
``(r, cos θ, sin θ)``; robot *j*'s message is its pre-round row.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..geometry.polygon import FloatArray, IntArray
from .law import agrees, linear_increment

__all__ = ["boundary_from_state", "consensus_rounds"]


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
def boundary_from_state(state: FloatArray, boundary: FloatArray) -> None:
    """``(r, θ)`` each robot reports from its consensus state ``(r, c, s)``: θ = atan2(s, c)."""
    for i in range(state.shape[0]):
        boundary[i, 0] = state[i, 0]
        boundary[i, 1] = math.atan2(state[i, 2], state[i, 1])


@njit(cache=True)
def consensus_rounds(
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
    """This step's synchronous rounds of the linear consensus for every robot, in place, until
    every robot is settled or ``max_rounds`` (at least one); counts each robot's rounds and
    refreshes ``boundary``. Returns the rounds used (the engine's loop of
    ``CoverageAgent.exchange`` calls).

    A round is ``BoundaryConsensus``'s update for every robot, through the same law
    (``linear_increment``, ``agrees``): robot *j*'s message carries ``(r_j, atan2(s_j, c_j),
    min(‖(c_j, s_j)‖, 1), S_j)`` of its pre-round state; robot *i* hears its neighbours
    ``indices[indptr[i]:indptr[i+1]]`` in id order, admits those it heard in the previous round
    (``previous[i, j]``; ``previous_count[i]`` of them), steps by ``α w_j / max(S_i, S_j)``, and
    is settled when its estimate and every neighbour's sent estimate are within ``tol`` of its
    pre-round one.
    """
    n = state.shape[0]
    # What a receiver computes from j's message, the same for every receiver: computed once a
    # round, from every robot's pre-round state.
    radius = np.empty(n)
    angle = np.empty(n)
    sent_c = np.empty(n)
    sent_s = np.empty(n)
    sent_sum = np.empty(n)
    used = 0
    while True:
        for j in range(n):
            # Element by element: a slice assignment compiles numba's shape-mismatch error
            # formatting (about a second of a first run; issue 15).
            sent_sum[j] = weight_sum[j]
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
                er, ec, es = linear_increment(
                    alpha, weight[j], sent_sum[i], sent_sum[j], r, c, s, radius[j], sent_c[j],
                    sent_s[j],
                )  # fmt: skip
                dr += er
                dc += ec
                ds += es
            r1 = r + dr
            c1 = c + dc
            s1 = s + ds
            state[i, 0] = r1
            state[i, 1] = c1
            state[i, 2] = s1
            a1 = math.atan2(s1, c1)
            if hi == lo:
                settled[i] = r1 == r and a1 == a0 and math.hypot(c1, s1) == math.hypot(c, s)
            else:
                ok = agrees(r1, a1, r, a0, tol)
                if ok:
                    for m in range(lo, hi):
                        j = indices[m]
                        if not agrees(radius[j], angle[j], r, a0, tol):
                            ok = False
                            break
                settled[i] = ok
            if admitted != hi - lo or previous_count[i] != hi - lo:
                # The neighbourhood changed: remember it and its Σ of weights (what robot i
                # advertises next round), correctly rounded like the agent's math.fsum.
                previous[i, :] = False
                for m in range(lo, hi):
                    previous[i, indices[m]] = True
                previous_count[i] = hi - lo
                weight_sum[i] = _fsum(weight, indices[lo:hi])
        for i in range(rounds.shape[0]):
            rounds[i] += 1
        boundary_from_state(state, boundary)
        used += 1
        if used >= max_rounds or settled.all():
            return used
