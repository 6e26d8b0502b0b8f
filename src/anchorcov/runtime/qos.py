"""The QoS profile of a ROS 2 node's topics as rmw_zenoh maps it onto Zenoh (docs/robots.md §4a).

Apart from :mod:`.rosgraph`, which uses it, so that the command line can offer the choices
without importing the message codecs (and NumPy with them) for every command.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..validate import integer
from . import ros

__all__ = [
    "DURABILITIES",
    "HEARTBEAT_PERIOD",
    "HISTORIES",
    "MAX_QOS_DEPTH",
    "RELIABILITIES",
    "RMW_ZENOH_DEFAULT_DEPTH",
    "QosProfile",
]

RELIABILITIES = ("reliable", "best_effort")
DURABILITIES = ("volatile", "transient_local")
HISTORIES = ("keep_last", "keep_all")
#: The deepest history a profile takes: a transient-local publisher caches that many samples
#: of each topic (a MarkerArray is a few kB), and a late subscriber asks for as many.
MAX_QOS_DEPTH = 10_000
#: The depth rmw_zenoh gives a profile whose depth is 0, which is what rclcpp's ``KeepAll()``
#: sets (``qos.cpp``, ``RMW_ZENOH_DEFAULT_HISTORY_DEPTH``); a keep-all profile here has it
#: unless a depth is given.
RMW_ZENOH_DEFAULT_DEPTH = 42
#: Seconds between a reliable transient-local publisher's sporadic heartbeats (rmw_zenoh's
#: ``SAMPLE_MISS_DETECTION_HEARTBEAT_PERIOD``, 500 ms).
HEARTBEAT_PERIOD = 0.5


@dataclass(frozen=True)
class QosProfile:
    """A ROS 2 QoS profile as far as rmw_zenoh maps it onto Zenoh: reliability, durability,
    history and depth (deadline, lifespan and liveliness stay rmw's defaults).

    ``depth`` None is 10 for keep last (the ROS default profile) and rmw_zenoh's 42 for keep
    all; for keep all it is the transient-local cache's size, as in rmw_zenoh.

    Raises:
        ValueError: A field is not one of the allowed values; the message names them.
    """

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int | None = None

    def __post_init__(self) -> None:
        for field, value, allowed in (
            ("reliability", self.reliability, RELIABILITIES),
            ("durability", self.durability, DURABILITIES),
            ("history", self.history, HISTORIES),
        ):
            if value not in allowed:
                raise ValueError(
                    f"qos {field}: {value!r} is not allowed; allowed: {', '.join(allowed)}"
                )
        if self.depth is None:
            default = RMW_ZENOH_DEFAULT_DEPTH if self.history == "keep_all" else 10
            object.__setattr__(self, "depth", default)
        else:
            object.__setattr__(self, "depth", integer("qos depth", self.depth, 1, MAX_QOS_DEPTH))

    @property
    def reliable(self) -> bool:
        return self.reliability == "reliable"

    @property
    def transient_local(self) -> bool:
        return self.durability == "transient_local"

    @property
    def keep_all(self) -> bool:
        return self.history == "keep_all"

    def keyexpr(self) -> str:
        """The ``<qos>`` field of the entities' liveliness tokens (:func:`.ros.rmw_qos_keyexpr`)."""
        return ros.rmw_qos_keyexpr(
            reliable=self.reliable,
            transient_local=self.transient_local,
            keep_all=self.keep_all,
            depth=int(self.depth or 0),
        )

    def publisher_options(self) -> dict[str, Any]:
        """Zenoh reliability and congestion control, as ``PublisherData::make`` sets them:
        BLOCK only for reliable keep-all (a full queue waits rather than drops)."""
        import zenoh

        block = self.reliable and self.keep_all
        return {
            "reliability": zenoh.Reliability.RELIABLE
            if self.reliable
            else zenoh.Reliability.BEST_EFFORT,
            "congestion_control": zenoh.CongestionControl.BLOCK
            if block
            else zenoh.CongestionControl.DROP,
        }
