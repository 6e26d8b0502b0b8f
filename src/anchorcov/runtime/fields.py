"""What a field of the runtime's envelopes may hold, and how a refusal is named and counted.

The bounds (``MAX_SPEED``, ``MAX_SIGMA``, ``MAX_VARIANCE``, ``MAX_MIXTURE_WEIGHT``,
``MAX_COMPONENTS``; coordinates are ``anchorcov.agent.messages.MAX_COORDINATE``), the checks
that :mod:`.wire`'s encoders and decoders apply to each value, :class:`WireError` with its
machine-readable reason, and :class:`DropCounter`, a receiver's tally of refusals by reason.
Every name is importable from :mod:`anchorcov.runtime.wire` too.

Reasons (:attr:`WireError.reason`, :data:`REASONS`): ``"type"`` (not bytes), ``"oversize"``
(input, declared payload or carried AgentMessage over its cap), ``"magic"``, ``"schema"``,
``"truncated"`` (fewer bytes than the header or length field needs), ``"kind"``, ``"flags"``,
``"length"`` (more bytes than the length field declares, or a payload whose own counts disagree
with its length), ``"untagged"``, ``"bad-tag"``, ``"key"`` (an unusable key),
``"message"`` (the carried AgentMessage is invalid), ``"mismatch"`` (its robot_id/step/round
disagree with the envelope) and ``"field"`` (any other value out of range). A robot tallies its
drops by reason with :class:`DropCounter`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Final

from ..agent.messages import MAX_COORDINATE
from ..validate import integer, real

__all__ = [
    "MAX_COMPONENTS",
    "MAX_MIXTURE_WEIGHT",
    "MAX_SIGMA",
    "MAX_SPEED",
    "MAX_VARIANCE",
    "REASONS",
    "WORLD_ID",
    "DropCounter",
    "WireError",
]

#: The world's sender id; robots are 0 … WORLD_ID − 1.
WORLD_ID: Final = 0xFFFFFFFF

#: Largest |v| of a velocity component (m/s) and |ω| (rad/s) in a command.
MAX_SPEED: Final = 1e3
#: Largest anchor_sigma (m) and heading_sigma (rad) in an observation.
MAX_SIGMA: Final = 1e6
#: Largest variance (cov xx, cov yy) of a mixture component: a squared coordinate.
MAX_VARIANCE: Final = MAX_COORDINATE * MAX_COORDINATE
#: Largest weight of a mixture component (so a sum of MAX_COMPONENTS weights stays finite).
MAX_MIXTURE_WEIGHT: Final = 1e12
#: Most components in a Gaussian-mixture density.
MAX_COMPONENTS: Final = 64

REASONS: Final = (
    "type",
    "oversize",
    "magic",
    "schema",
    "truncated",
    "kind",
    "flags",
    "length",
    "untagged",
    "bad-tag",
    "key",
    "message",
    "mismatch",
    "field",
)

_UINT16 = 2**16
_PI = math.pi

_COORD_TEXT = f"MAX_COORDINATE = {MAX_COORDINATE:g}"
_SIGMA_TEXT = f"MAX_SIGMA = {MAX_SIGMA:g}"
_SPEED_TEXT = f"MAX_SPEED = {MAX_SPEED:g}"
_VARIANCE_TEXT = f"MAX_VARIANCE = {MAX_VARIANCE:g}"
_MIX_WEIGHT_TEXT = f"MAX_MIXTURE_WEIGHT = {MAX_MIXTURE_WEIGHT:g}"


class WireError(ValueError):
    """A malformed envelope, or a value the wire format cannot carry.

    ``reason`` is a short machine-readable word from :data:`REASONS` (for drop counters);
    ``str(error)`` is a one-line message naming the field and what is allowed.
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class DropCounter:
    """Counts rejected messages by :attr:`WireError.reason`, for a robot's log and summary.

    ``count(error_or_reason)`` records one drop and returns how many of that reason have been
    counted so far (1 on the first: log it); ``counter[reason]`` reads a count (0 if none),
    ``total`` is the number of drops and ``as_dict()`` the counts by reason, sorted by reason.
    """

    def __init__(self) -> None:
        self._counts: dict[str, int] = {}
        self._total = 0

    def count(self, reason: str | WireError) -> int:
        """Record one dropped message; return the running count for its reason."""
        word = reason.reason if isinstance(reason, WireError) else str(reason)
        n = self._counts.get(word, 0) + 1
        self._counts[word] = n
        self._total += 1
        return n

    def __getitem__(self, reason: str) -> int:
        return self._counts.get(reason, 0)

    @property
    def total(self) -> int:
        """How many messages were dropped, all reasons together."""
        return self._total

    def as_dict(self) -> dict[str, int]:
        """A copy of the counts by reason, sorted by reason."""
        return dict(sorted(self._counts.items()))

    def __repr__(self) -> str:
        return f"DropCounter(total={self._total}, {self.as_dict()})"


# -- value checks (encode side: arbitrary Python values) ------------------------------------------


def _field(message: str) -> WireError:
    return WireError("field", message)


def _real(name: str, value: object) -> float:
    """A finite float by the same rule (and words) as an AgentMessage field, as a field error."""
    return real(name, value, _field)


def _integer(name: str, value: object, low: int, high: int, range_text: str) -> int:
    """An int in ``[low, high]``, as a field error."""
    return integer(name, value, low, high, _field, range_text)


def _robot_id(name: str, value: object) -> int:
    return _integer(name, value, 0, WORLD_ID - 1, "[0, 2**32 - 2] (a robot id, not WORLD_ID)")


# -- value checks (both sides: floats) -------------------------------------------------------------
# Each takes a float (decode: straight from struct; encode: through _real) and raises or returns.
# NaN fails every comparison and ±inf every bound, so no isfinite is needed on the fast path.


def _closed(low: float, high: float, allowed: str) -> Callable[[str, float], float]:
    """The check ``low <= x <= high`` of a float named by its caller; its error reads ``"{name}
    must be finite{allowed}; got {x!r}"``."""

    def check(name: str, x: float) -> float:
        if not low <= x <= high:
            raise _field(f"{name} must be finite{allowed}; got {x!r}")
        return x

    return check


_coordinate = _closed(-MAX_COORDINATE, MAX_COORDINATE, f" with absolute value <= {_COORD_TEXT}")
_angle = _closed(-_PI, _PI, " and in [-pi, pi] radians (wrapped)")
_sigma = _closed(0.0, MAX_SIGMA, f", >= 0 and <= {_SIGMA_TEXT}")
_speed = _closed(-MAX_SPEED, MAX_SPEED, f" with absolute value <= {_SPEED_TEXT}")


def _radius(name: str, x: float) -> float:
    if not 0.0 < x <= MAX_COORDINATE:
        raise _field(f"{name} must be finite, > 0 and <= {_COORD_TEXT}; got {x!r}")
    return x


def _time(name: str, x: float) -> float:
    if not 0.0 <= x < math.inf:
        raise _field(f"{name} must be finite and >= 0 seconds; got {x!r}")
    return x


def _component(k: int, mx: float, my: float, xx: float, xy: float, yy: float, w: float) -> None:
    name = f"obs.density.component[{k}]"
    _coordinate(f"{name}.mean.x", mx)
    _coordinate(f"{name}.mean.y", my)
    if not 0.0 < xx <= MAX_VARIANCE:
        raise _field(f"{name}.cov.xx must be finite, > 0 and <= {_VARIANCE_TEXT}; got {xx!r}")
    if not 0.0 < yy <= MAX_VARIANCE:
        raise _field(f"{name}.cov.yy must be finite, > 0 and <= {_VARIANCE_TEXT}; got {yy!r}")
    if not xx * yy - xy * xy > 0.0:  # NaN or inf xy fails here too
        raise _field(
            f"{name}.cov must be positive definite (xx*yy - xy**2 > 0, xy finite); got "
            f"xx={xx!r}, xy={xy!r}, yy={yy!r}"
        )
    if not 0.0 < w <= MAX_MIXTURE_WEIGHT:
        raise _field(f"{name}.weight must be finite, > 0 and <= {_MIX_WEIGHT_TEXT}; got {w!r}")


def _neighbours(values: Iterable[int], robot_id: int) -> None:
    """Strictly increasing robot ids, none of them the recipient."""
    previous = -1
    for k, j in enumerate(values):
        if not 0 <= j < WORLD_ID:
            raise _field(f"obs.neighbours[{k}] must be a robot id in [0, 2**32 - 2]; got {j}")
        if j == previous:
            raise _field(f"obs.neighbours must not repeat a robot id; id {j} appears twice")
        if j < previous:
            raise _field(
                f"obs.neighbours must be strictly increasing (sorted, no duplicates); id {j} at "
                f"entry {k} follows id {previous}"
            )
        if j == robot_id:
            raise _field(f"obs.neighbours must not contain the recipient robot {robot_id}")
        previous = j
