"""Who a wall-clock robot node hears, and how old what they said is: no step numbers on the wire.

The lock-stepped runtime numbers every message with the world's control step. A robot node
(:mod:`.node`) has no world and no team-wide counter, so its gossip carries **times** instead,
in the same envelope and :class:`~anchorcov.agent.messages.AgentMessage` layout (wire.py, HMAC
tags included):

* ``step`` = the sender's wall clock when it sent the message, in milliseconds since the Unix
  epoch modulo 2³² (it wraps every 49.7 days; comparisons are serial-number arithmetic,
  RFC 1982, so a wrap is harmless). Receivers never compare it with their own clock: no clock
  synchronisation is assumed. It orders one sender's messages (newest wins, a copy or an older
  one is dropped and counted) and anchors the ages below.
* ``round`` = the sender's own tick count modulo 2¹⁶ (diagnostics only).
* each relayed position's ``step`` = the sender's clock when that position was measured, so
  ``message.step − entry.step`` is the entry's **age** on the sender's clock.

Inside the receiver, :class:`~anchorcov.agent.agent.CoverageAgent` keeps counting in its own
ticks (its ``Observation.step``), which start at ``max_age + 1`` so that every age the agent
still uses can be written as a tick. :meth:`NeighbourTable.current` turns each neighbour's latest
message into one of the receiver's current tick (the agent's consensus takes only messages of
its own tick), relayed positions aged by the ticks since it arrived plus their age on the
sender's clock; :meth:`NeighbourTable.ages` gives the ticks since it arrived, the age of the
sender's own position, which the agent keeps it at (``CoverageAgent.receive``'s ``ages``: a
position heard 5 ticks ago gets the safety filter's margin for 5 ticks, and is relayed as that
old). Transit time is not counted: no clock is shared. A message heard within ``window``
seconds makes its sender a neighbour (paper-notes §2's ``N_i``, asynchronous); the agent
receives the latest one of every neighbour once per tick, the same message again if nothing
newer came (flooding, which the node runs, is idempotent: a message taken twice changes
nothing).

**Replays.** With a team key (``guard_replays``) the table keeps the newest wire time of every
sender it has ever heard, also after the sender falls silent: a message that is not newer is
dropped, a copy as a ``duplicate``, an older one within ``window`` as ``late``, and an older one
still as ``replayed`` (a recording played back). Without a key a message older by more than
``window`` is taken as the sender's clock having been set back (a restart after a clock change):
unsigned gossip can be forged anyway, so there is nothing to guard.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..agent.messages import AgentMessage

__all__ = ["CLOCK_MODULUS", "NeighbourTable", "clock_ms", "serial_newer", "to_wire"]

#: The wire's time field is a uint32 of milliseconds.
CLOCK_MODULUS = 2**32
_HALF = CLOCK_MODULUS // 2


def clock_ms(time_ns: int) -> int:
    """Wall-clock nanoseconds as the wire's time field (ms modulo 2³²)."""
    return (int(time_ns) // 1_000_000) % CLOCK_MODULUS


def serial_newer(a: int, b: int) -> bool:
    """Whether wire time ``a`` is after ``b`` (RFC 1982 serial arithmetic on 32 bits)."""
    d = (a - b) % CLOCK_MODULUS
    return 0 < d < _HALF


def _age_ms(now: int, then: int) -> int:
    return (now - then) % CLOCK_MODULUS


def to_wire(msg: AgentMessage, now_ms: int, tick_period_s: float) -> AgentMessage:
    """The agent's message of its tick ``msg.step`` as it goes on the wire: ``step`` = the clock
    ``now_ms``, each relayed entry stamped with the clock at its (tick) age. An entry older than
    the clock field can hold since its last wrap is written at 0 (a wrap every 49.7 days makes
    at most ``max_age`` ticks of entries look younger than they are)."""
    period_ms = 1e3 * tick_period_s
    relay = tuple(
        (j, max(0, now_ms - round((msg.step - stamp) * period_ms)), ox, oy)
        for j, stamp, ox, oy in msg.relay
    )
    return dataclasses.replace(msg, step=now_ms, round=msg.round % 2**16, relay=relay)


@dataclass
class _Heard:
    message: AgentMessage
    #: The receiver's monotonic clock (s) when it arrived.
    received: float


class NeighbourTable:
    """The latest message of every robot heard, by sender; counts copies, late ones and replays.

    ``window`` (s): a robot heard within it is a neighbour. A message older than the one held
    (wire time, :func:`serial_newer`) is ``late``, an equal one a ``duplicate``; both are dropped.
    One that is older by more than ``window`` is, with ``guard_replays``, ``replayed`` and
    dropped (module docstring), and otherwise taken as the sender's clock having been set back
    (a restart after a clock change): it replaces the held one.
    """

    def __init__(self, window: float, guard_replays: bool = False) -> None:
        if not (math.isfinite(window) and window > 0):
            raise ValueError(f"neighbour window: must be a number of seconds > 0; got {window}")
        self.window = window
        self.guard_replays = guard_replays
        self._heard: dict[int, _Heard] = {}
        #: The newest wire time heard from each sender, kept after it falls silent.
        self._newest: dict[int, int] = {}
        self.duplicates = 0
        self.late = 0
        self.replayed = 0

    def accept(self, msg: AgentMessage, received: float) -> str:
        """Take one neighbour message that arrived at ``received`` (monotonic s): ``"new"``,
        ``"duplicate"``, ``"late"`` or ``"replayed"``."""
        j = msg.robot_id
        held = self._heard.get(j)
        if self.guard_replays:
            last = self._newest.get(j)
        else:
            last = None if held is None else held.message.step
        if last is not None and not serial_newer(msg.step, last):
            if msg.step == last:
                self.duplicates += 1
                return "duplicate"
            if _age_ms(last, msg.step) <= 1e3 * self.window:
                self.late += 1
                return "late"
            if self.guard_replays:
                self.replayed += 1
                return "replayed"
        if self.guard_replays:
            self._newest[j] = msg.step
        self._heard[j] = _Heard(msg, received)
        return "new"

    def neighbours(self, now: float) -> list[int]:
        """The robots heard within ``window`` of ``now``, by id."""
        return sorted(j for j, h in self._heard.items() if now - h.received <= self.window)

    def silent(self, now: float) -> list[int]:
        """The robots once heard but not within ``window``; they are dropped from the table."""
        gone = [j for j, h in self._heard.items() if now - h.received > self.window]
        for j in gone:
            del self._heard[j]
        return sorted(gone)

    def current(self, now: float, tick: int, tick_period_s: float) -> list[AgentMessage]:
        """Every neighbour's latest message as one of the receiver's tick ``tick`` (module
        docstring): ``step = tick``, relayed stamps moved to the receiver's ticks, entries
        older than the receiver's tick 0 left out (the agent has aged them out anyway)."""
        out = []
        period_ms = 1e3 * tick_period_s
        for j in self.neighbours(now):
            h = self._heard[j]
            m = h.message
            waited = self._waited(h, now, tick_period_s)
            relay = []
            for r, stamp, ox, oy in m.relay:
                ticks = tick - waited - round(_age_ms(m.step, stamp) / period_ms)
                if ticks >= 0:
                    relay.append((r, min(ticks, tick), ox, oy))
            out.append(dataclasses.replace(m, step=tick, relay=tuple(relay)))
        return out

    def ages(self, now: float, tick: int, tick_period_s: float) -> dict[int, int]:
        """For every neighbour, the receiver's ticks since its latest message arrived: the age
        of the position it sent (its ``anchor_offset``, measured when it sent it), at most
        ``tick`` (no stamp before the receiver's tick 0)."""
        return {
            j: min(tick, self._waited(self._heard[j], now, tick_period_s))
            for j in self.neighbours(now)
        }

    @staticmethod
    def _waited(h: _Heard, now: float, tick_period_s: float) -> int:
        return max(0, round((now - h.received) / tick_period_s))
