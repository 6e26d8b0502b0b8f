"""Communication graphs and the in-process message bus (the default transport)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..agent.consensus import graph_diameter, is_connected
from ..agent.messages import AgentMessage
from ..geometry.polygon import FloatArray

__all__ = ["GRAPHS", "InProcessBus", "adjacency", "graph_diameter", "is_connected"]

GRAPHS = ("complete", "ring", "line", "disk")


def adjacency(kind: str, positions: FloatArray, comm_range: float | None = None) -> np.ndarray:
    """Symmetric boolean adjacency (no self loops) of the chosen graph over robots in id order.

    ``disk`` links robots within ``comm_range`` of each other (true positions: it changes as
    they move); ``ring`` and ``line`` follow robot ids.
    """
    n = positions.shape[0]
    a = np.zeros((n, n), dtype=bool)
    if kind == "complete":
        a[:] = True
    elif kind in ("ring", "line"):
        idx = np.arange(n - 1)
        a[idx, idx + 1] = True
        if kind == "ring" and n > 2:
            a[n - 1, 0] = True
        a |= a.T
    elif kind == "disk":
        if comm_range is None or not comm_range > 0:
            raise ValueError("network.range: a disk graph needs range > 0")
        d = np.hypot(*(positions[:, None, :] - positions[None, :, :]).transpose(2, 0, 1))
        a = d <= comm_range
    else:
        raise ValueError(f"network.graph: unknown {kind!r}; allowed: {', '.join(GRAPHS)}")
    np.fill_diagonal(a, False)
    return a


class InProcessBus:
    """Delivers each robot's message to its current neighbours, dropping each link's copy with
    probability ``drop``.

    Every message crosses the same byte encoding a network transport would use: it is encoded
    once by its sender and decoded once (all receivers get the same bytes, so they would decode
    equal, immutable objects).
    """

    def __init__(self, drop: float, rng: np.random.Generator) -> None:
        self.drop = drop
        self.rng = rng
        self.sent = 0
        self.delivered = 0

    def deliver(self, messages: Sequence[AgentMessage], a: np.ndarray) -> list[list[AgentMessage]]:
        decoded = [AgentMessage.from_bytes(m.to_bytes()) for m in messages]
        links = a.copy()
        if self.drop > 0:
            links &= self.rng.random(a.shape) >= self.drop
        self.sent += int(a.sum())
        self.delivered += int(links.sum())
        # inbox[i] holds what i hears: messages from every j with a live link j → i.
        return [[decoded[j] for j in np.flatnonzero(links[:, i])] for i in range(a.shape[0])]
