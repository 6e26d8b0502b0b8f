"""The runtime's decoded messages: one record per envelope kind (:mod:`.wire` encodes and decodes
them). Every name is importable from :mod:`anchorcov.runtime.wire` too."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..agent.messages import AgentMessage
from ..agent.observation import Command, Observation
from ..geometry import SE2, Density

__all__ = ["CmdEnvelope", "Envelope", "HelloEnvelope", "ObsEnvelope", "StateEnvelope"]


@dataclass(frozen=True)
class StateEnvelope:
    """A decoded state envelope: robot ``sender``'s consensus message for ``(step, round)``.

    ``message.robot_id``, ``.step`` and ``.round`` equal ``sender``, ``step`` and ``round``.
    """

    sender: int
    step: int
    round: int
    settled: int
    message: AgentMessage


@dataclass(frozen=True, eq=False)
class ObsEnvelope:
    """A decoded observation for robot ``robot_id`` at ``step`` (sent by the world).

    Everything is in the robot's own frame; ``neighbours`` are the robots it can hear this step
    (strictly increasing ids). Compared by identity (the density is).
    """

    robot_id: int
    step: int
    time: float
    pose: tuple[float, float, float]
    anchor: tuple[float, float]
    anchor_sigma: float
    heading: float
    heading_sigma: float
    neighbours: tuple[int, ...]
    density: Density

    def observation(self) -> Observation:
        """The agent's :class:`Observation` (pose as an :class:`SE2`, which wraps a pose angle
        of exactly π to −π; anchor as a float64 array; the decoded density)."""
        return Observation(
            self.step,
            self.time,
            SE2(*self.pose),
            np.array(self.anchor, dtype=np.float64),
            self.anchor_sigma,
            self.heading,
            self.heading_sigma,
            self.density,
        )


@dataclass(frozen=True)
class CmdEnvelope:
    """A decoded command from robot ``sender`` for ``step``: its velocity ``command``, its
    boundary estimate ``(radius, angle)``, whether it ``converged``, the consensus ``rounds``
    it used and the ``centre`` ``(x, y)`` of its workspace in its own frame."""

    sender: int
    step: int
    command: Command
    radius: float
    angle: float
    converged: bool
    rounds: int
    centre: tuple[float, float]


@dataclass(frozen=True)
class HelloEnvelope:
    """A decoded hello (heartbeat) from robot ``sender`` (or the world, ``WORLD_ID``): its
    process's random ``incarnation`` and this hello's ``seq`` (from 1) within it."""

    sender: int
    incarnation: int
    seq: int


Envelope = StateEnvelope | ObsEnvelope | CmdEnvelope | HelloEnvelope
