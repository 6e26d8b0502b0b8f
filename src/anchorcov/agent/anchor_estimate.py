"""The anchor estimate ``ⁱp̂_AP``: a robot's own anchor detections, filtered in its odometry frame.

The paper builds ``ⁱQ`` (eq. (5)) and the offsets it sends (eq. (8)) from each step's detection
as it comes, whose noise ``σ_AP`` is re-drawn every step (paper-notes §15), so the workspace
jitters by ``σ_AP`` every step and the regret grows with ``σ²_AP`` (paper-notes §7). A robot that
keeps the anchor in its own odometry frame, where a static anchor stays put, can average that
noise away. What it uses is its own: the detection, its ``σ`` and the observation's time; the
estimator never sees truth (DESIGN invariant 1). Settings (:class:`AnchorEstimator`):

- ``none``: the paper; the estimate is the detection, its variance ``σ²``.
- ``mean``: the recursive (inverse-variance) mean, for a static anchor: after ``t`` detections of
  equal ``σ``, unbiased with variance ``σ²/t``.
- ``kalman``: a constant-velocity Kalman filter, for a moving anchor; process noise from the
  anchor's configured speed (white acceleration) and the odometry drift (a random walk of the
  anchor's apparent position: drift moves the robot's belief of where it is, and so of where it
  placed the anchor).

The model (docs/estimator.md), per axis with the same covariance ``P`` for x and y (the noise is
isotropic), state ``(p, v)``, over the time ``τ`` since the last detection::

    predict:  p ← p + τ v
              P₀₀ ← P₀₀ + 2τ P₀₁ + τ² P₁₁ + q_a τ³/3 + q_d τ
              P₀₁ ← P₀₁ + τ P₁₁ + q_a τ²/2,      P₁₁ ← P₁₁ + q_a τ
    update:   S = P₀₀ + σ²,  K = (P₀₀, P₀₁)/S,  p ← p + K₀ (z − p),  v ← v + K₁ (z − p)
              P₁₁ ← P₁₁ − K₁ P₀₁,  P₀₁ ← (1 − K₀) P₀₁,  P₀₀ ← (1 − K₀) P₀₀

started at the first detection with ``p = z``, ``v = 0``, ``P = diag(σ², v₀²)``. With no velocity
prior, ``v₀ = ∞`` (what ``aoc-kf`` runs for a moving anchor), the second detection takes the
update's limit, the two-point start::

    p = z₂,  v = (z₂ − z₁)/τ,  P₀₀ = σ₂²,  P₀₁ = σ₂²/τ,  P₁₁ = (σ₁² + σ₂² + q_a τ³/3 + q_d τ)/τ²

so the estimate is unbiased from the first step on, whatever the anchor's velocity: a finite
prior of mean 0 makes the filter lag a moving anchor until its detections outweigh the prior
(docs/estimator.md, "Start-up"). ``mean`` is this filter with ``q_a = q_d = v₀ = 0`` (then ``v``
and ``P₀₁``, ``P₁₁`` stay 0 and ``K₀ = 1/t``), so both settings run one law; ``kalman`` with a
static anchor and exact odometry is ``mean``.
:func:`update_anchor_estimate` is that law for one robot: the agent calls its Python body, the
batched team and the fused step the compiled loop :func:`estimate_anchors`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..geometry.polygon import FloatArray

__all__ = [
    "ESTIMATOR_KINDS",
    "STATE_SIZE",
    "AnchorEstimator",
    "estimate_anchors",
    "new_estimate_state",
    "update_anchor_estimate",
    "variance_weight",
]

#: The settings, in the order of their packed code (``AnchorEstimator.packed()[0]``).
ESTIMATOR_KINDS = ("none", "mean", "kalman")

#: One robot's estimator state: ``px, py, vx, vy, P₀₀, P₀₁, P₁₁``, the time of its last
#: detection and how many it has taken.
STATE_SIZE = 9
_P00, _P01, _P11, _TIME, _COUNT = 4, 5, 6, 7, 8

#: σ floor (m) in the consensus weight ``w = 1/(σ² + σ₀²)`` (paper-notes §10), so an exact
#: estimate has a large but finite weight.
SIGMA_FLOOR = 1e-3


def variance_weight(variance: float) -> float:
    """Consensus weight ``w_i ∝ 1/σ²_i`` (eq. (6)) of an anchor estimate of per-axis variance
    ``σ²_i``, floored at :data:`SIGMA_FLOOR` (paper-notes §10)."""
    return 1.0 / (variance + SIGMA_FLOOR * SIGMA_FLOOR)


@dataclass(frozen=True)
class AnchorEstimator:
    """How a robot filters its anchor detections (module docstring).

    ``acceleration`` ``q_a`` (m²/s³): the white-noise acceleration intensity of the anchor's
    motion, per axis; ``drift`` ``q_d`` (m²/s): the odometry random walk's intensity per axis
    (the square of ``sensors.odometry_drift``); ``velocity`` ``v₀`` (m/s): the prior std of each
    velocity component at the first detection, mean 0 (``0``: the anchor is known to be static;
    ``math.inf``: no prior, the two-point start). ``mean`` ignores all three (a static anchor in
    a frame that does not drift).
    """

    kind: str = "none"
    acceleration: float = 0.0
    drift: float = 0.0
    velocity: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ESTIMATOR_KINDS:
            allowed = ", ".join(ESTIMATOR_KINDS)
            raise ValueError(f"AnchorEstimator.kind: unknown {self.kind!r}; allowed: {allowed}")
        for name in ("acceleration", "drift", "velocity"):
            value = getattr(self, name)
            # The velocity prior may be infinite (none: the two-point start).
            top = math.inf if name == "velocity" else math.nextafter(math.inf, 0.0)
            if not 0 <= value <= top:
                what = "≥ 0 (inf for no prior)" if name == "velocity" else "finite and ≥ 0"
                raise ValueError(f"AnchorEstimator.{name}: must be {what}; got {value!r}")

    @property
    def filtering(self) -> bool:
        """Whether the estimate is anything but the detection (``kind`` is not ``none``)."""
        return self.kind != "none"

    def packed(self) -> FloatArray:
        """``(code, q_a, q_d, v₀²)`` as float64, what :func:`update_anchor_estimate` reads
        (``mean`` packs no process noise and no velocity)."""
        code = float(ESTIMATOR_KINDS.index(self.kind))
        if self.kind == "kalman":
            return np.array([code, self.acceleration, self.drift, self.velocity**2])
        return np.array([code, 0.0, 0.0, 0.0])


def new_estimate_state(n: int | None = None) -> FloatArray:
    """A fresh estimator state (no detection yet): ``(STATE_SIZE,)``, or ``(n, STATE_SIZE)``."""
    return np.zeros(STATE_SIZE if n is None else (n, STATE_SIZE))


@njit(cache=True)
def update_anchor_estimate(
    params: FloatArray, state: FloatArray, zx: float, zy: float, sigma: float, time: float
) -> None:
    """Take one detection ``z = (zx, zy)`` of per-axis std ``sigma`` made at ``time`` into one
    robot's ``state`` (:data:`STATE_SIZE`), in place: the module docstring's predict and update
    (``params`` from :meth:`AnchorEstimator.packed`). The estimate is ``state[0:2]``, its
    per-axis variance ``state[4]``."""
    var = sigma * sigma
    if params[0] == 0.0 or state[_COUNT] == 0.0:
        # The paper's setting, or the first detection: the estimate is the detection.
        state[0], state[1] = zx, zy
        state[2], state[3] = 0.0, 0.0
        state[_P00], state[_P01] = var, 0.0
        state[_P11] = params[3]
        state[_TIME] = time
        state[_COUNT] += 1.0
        return
    qa, qd = params[1], params[2]
    tau = time - state[_TIME]
    vx, vy = state[2], state[3]
    p00, p01, p11 = state[_P00], state[_P01], state[_P11]
    if p11 == math.inf:
        # No velocity prior (v₀ = ∞) and one detection so far: the update's limit for an
        # infinite P₁₁, the two-point start. The velocity is the difference of the two
        # detections over τ, unbiased whatever the anchor's velocity, with the covariance of
        # (z₂, (z₂ − z₁)/τ) under the model; P₀₀ is the first detection's σ².
        if tau > 0.0:
            walk = qa * tau * tau * tau / 3.0 + qd * tau
            state[2] = (zx - state[0]) / tau
            state[3] = (zy - state[1]) / tau
            state[_P11] = (p00 + var + walk) / (tau * tau)
            state[_P01] = var / tau
        # (Two detections at one time tell nothing of the velocity: start again at the later.)
        state[0], state[1] = zx, zy
        state[_P00] = var
        state[_TIME] = time
        state[_COUNT] += 1.0
        return
    # Predict over τ (a constant-velocity model with white acceleration and a drifting frame).
    px = state[0] + tau * vx
    py = state[1] + tau * vy
    p00 = p00 + 2.0 * tau * p01 + tau * tau * p11 + qa * tau * tau * tau / 3.0 + qd * tau
    p01 = p01 + tau * p11 + qa * tau * tau / 2.0
    p11 = p11 + qa * tau
    # Update with the detection.
    s = p00 + var
    if s > 0.0:
        k0, k1 = p00 / s, p01 / s
    else:
        # An exact detection of an exactly known anchor (σ = 0, P = 0): take the detection.
        k0, k1 = 1.0, 0.0
    ex, ey = zx - px, zy - py
    state[0] = px + k0 * ex
    state[1] = py + k0 * ey
    state[2] = vx + k1 * ex
    state[3] = vy + k1 * ey
    state[_P11] = p11 - k1 * p01
    state[_P01] = (1.0 - k0) * p01
    state[_P00] = (1.0 - k0) * p00
    state[_TIME] = time
    state[_COUNT] += 1.0


@njit(cache=True)
def estimate_anchors(
    params: FloatArray,
    state: FloatArray,
    detections: FloatArray,
    sigmas: FloatArray,
    time: float,
    estimate: FloatArray,
) -> None:
    """Every robot's :func:`update_anchor_estimate` (row *i* of ``state`` (N, STATE_SIZE) with
    detection ``detections[i]`` (N, 2) of std ``sigmas[i]``); the estimates into ``estimate``
    (N, 2)."""
    for i in range(detections.shape[0]):
        row = state[i]
        update_anchor_estimate(params, row, detections[i, 0], detections[i, 1], sigmas[i], time)
        estimate[i, 0] = row[0]
        estimate[i, 1] = row[1]
