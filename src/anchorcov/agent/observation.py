"""What one robot can know at a control step: its own sensors, in its own frame."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry import SE2, Density
from ..geometry.polygon import FloatArray

__all__ = ["Command", "Observation"]


@dataclass(frozen=True, eq=False)
class Observation:
    """Robot *i*'s view of the world at one step (DESIGN invariant 1: nothing global).

    - ``pose``: its odometry pose ``ⁱx_i`` in its own (odometry) frame.
    - ``anchor``: its anchor estimate ``ⁱp_AP`` in its own frame, with per-axis std
      ``anchor_sigma`` (``σ_AP``).
    - ``heading``: its heading in the common heading reference (known initial headings or a
      compass; NOTES §3), with std ``heading_sigma``.
    - ``density``: φ as its sensors see it, expressed in its own frame.
    """

    step: int
    time: float
    pose: SE2
    anchor: FloatArray
    anchor_sigma: float
    heading: float
    heading_sigma: float
    density: Density

    def __post_init__(self) -> None:
        a = np.asarray(self.anchor, dtype=np.float64).reshape(2)
        if not np.isfinite(a).all():
            raise ValueError("Observation.anchor: must be finite")
        if not (math.isfinite(self.anchor_sigma) and self.anchor_sigma >= 0):
            raise ValueError("Observation.anchor_sigma: must be finite and ≥ 0")
        if not math.isfinite(self.heading):
            raise ValueError("Observation.heading: must be finite")
        object.__setattr__(self, "anchor", a)

    @property
    def position(self) -> FloatArray:
        """``ⁱp_i``: the robot's position in its own frame."""
        return self.pose.translation


@dataclass(frozen=True)
class Command:
    """A body-frame velocity command: ``(vx, vy)`` in m/s and ``omega`` in rad/s.

    A single integrator uses ``vx, vy``; a unicycle uses ``vx`` (forward) and ``omega``.
    """

    vx: float
    vy: float
    omega: float
