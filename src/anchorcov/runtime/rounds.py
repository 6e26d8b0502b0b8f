"""The round/stop protocol of one robot's control step, free of any transport.

The engine runs rounds until *every* robot's consensus is settled (or ``max_rounds``); no robot can
see that at once. Each round message therefore carries a bit mask: bit d is the AND of the settled
flags of round r − 1 − d over every robot within d hops of the sender, as far as it knows. Merging
the neighbours' masks widens each AND by one hop per round, so after D rounds (D ≥ the graph's
diameter: 1 on a complete graph, N − 1 otherwise, at most 63) every robot knows, at the same round,
whether round r − D was the first at which all robots were settled. The robot runs those D rounds
ahead (they are cheap) and then goes back to the state it had after the stopping round: it decides
before handing round r to the agent, so round r − 1 is where it already is, and only older rounds
come from a snapshot (:meth:`CoverageAgent.exchange_state`, taken when D ≥ 2). With no loss this
reproduces the engine's rounds, so ``launch`` gives ``run``'s positions to rounding.

:func:`exchange` is that protocol; it talks to the neighbours through a :class:`RoundLink` (send a
round's message with its mask, gather a round's messages, announce a stop), so the Zenoh robot
(:mod:`.robot`), a world-free robot node or a test with an in-memory link run the same rounds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

__all__ = [
    "DONE_BIT",
    "MAX_DIAMETER",
    "Gathered",
    "RoundAgent",
    "RoundLink",
    "RoundState",
    "diameter_bound",
    "exchange",
]

#: Most rounds a settled mask can look back (its low bits).
MAX_DIAMETER = 63
#: The mask's top bit marks a "stopped this step at this round" notice instead of a round.
DONE_BIT = 1 << 63


def diameter_bound(graph: str, n: int) -> int:
    """D, an upper bound of the communication graph's diameter that every robot knows."""
    if graph == "complete":
        return 1
    if graph in ("ring", "line") and n - 1 > MAX_DIAMETER:
        raise ValueError(
            f"runtime: a {graph} of {n} robots may have a diameter above {MAX_DIAMETER}, the "
            "most the round protocol supports; allowed: at most 64 robots on a ring or line"
        )
    return max(1, min(n - 1, MAX_DIAMETER))


class RoundState(Protocol):
    """A neighbour's round message as received: the agent's message and its settled mask."""

    @property
    def message(self) -> Any: ...

    @property
    def settled(self) -> int: ...


@dataclass(frozen=True)
class Gathered:
    """What a link gathered for one round.

    Attributes:
        got: sender → its round message (only robots the radio hears).
        live: the neighbours still counted this step (alive, not timed out): one of them whose
            message is missing leaves the rounds it would have confirmed unconfirmed.
        done: the earliest round a neighbour announced it stopped this step at, if any.
    """

    got: Mapping[int, RoundState]
    live: Sequence[int]
    done: int | None


class RoundAgent(Protocol):
    """What :func:`exchange` needs of the agent (:class:`~anchorcov.agent.agent.CoverageAgent`)."""

    def message(self, round_index: int) -> Any: ...

    def receive(self, messages: Sequence[Any]) -> None: ...

    @property
    def consensus_converged(self) -> bool: ...

    def exchange_state(self) -> object: ...

    def restore_exchange_state(self, state: object) -> None: ...


class RoundLink(Protocol):
    """How :func:`exchange` reaches the neighbours during one step."""

    @property
    def stopping(self) -> bool:
        """Whether the robot is asked to stop (it then ends the rounds where it is)."""
        ...

    def send(self, round_index: int, message: Any, mask: int) -> None:
        """Send this robot's message of a round with its settled mask (it may be lost)."""

    def gather(self, round_index: int) -> Gathered:
        """Wait for the round's messages of the neighbours (or a timeout) and return them."""
        ...

    def announce(self, stop: int, message: Any) -> None:
        """Tell the neighbours this robot stopped the step at round ``stop``; ``message`` is its
        state after that round (never lost)."""


def exchange(agent: RoundAgent, link: RoundLink, depth: int, max_rounds: int) -> int:
    """One step's rounds, ``depth`` = D (:func:`diameter_bound`); returns the rounds the team
    used: the stopping round + 1, what the engine's rounds count (this robot ran up to D more,
    one :meth:`RoundLink.gather` each).

    Round r's mask has bit d set when round r − 1 − d was settled for every robot within d hops,
    as far as this robot knows; merging the neighbours' masks widens each AND by one hop a
    round. The stop decision needs only the masks, so it is taken before round r's messages are
    handed to the agent: a robot that stops at an earlier round never runs round r's update (it
    would be thrown away), and one that stops at round r − 1 is already in that round's state.
    Only rounds further back are restored from a snapshot, so snapshots are taken only when
    D ≥ 2 (never on a complete graph).
    """
    settled: dict[int, bool] = {}
    saved: dict[int, object] = {}
    r = 0
    while True:
        mask = 0
        for d in range(depth):
            if settled.get(r - 1 - d, False):
                mask |= 1 << d
        link.send(r, agent.message(r), mask)
        heard = link.gather(r)
        got = heard.got
        for d in range(depth):
            rp = r - 1 - d
            if rp < 0:
                break
            if not settled.get(rp, False):
                continue
            # A neighbour that is gone or silent no longer counts; a live one whose message
            # was lost leaves the round unconfirmed.
            for j in heard.live:
                if j not in got or not (got[j].settled >> d) & 1:
                    settled[rp] = False
                    break
        stop = _stop_round(r, depth, max_rounds, settled, saved, heard.done, link.stopping)
        if stop is None or stop == r:
            agent.receive([got[j].message for j in sorted(got)])
            settled[r] = agent.consensus_converged
            if stop is None and depth >= 2:
                # Rounds r − D + 1 … r: with the current one and the next, the D + 1 rounds a
                # later stop may go back to.
                saved[r] = agent.exchange_state()
                saved.pop(r - depth, None)
        elif stop < r - 1:
            agent.restore_exchange_state(saved[stop])
        if stop is not None:
            link.announce(stop, agent.message(stop))
            return stop + 1
        r += 1


def _stop_round(
    r: int,
    depth: int,
    max_rounds: int,
    settled: Mapping[int, bool],
    saved: Mapping[int, object],
    done: int | None,
    stopping: bool,
) -> int | None:
    """The round to stop this step at, decided before round r is handed to the agent, or None
    to go on."""
    if stopping:
        return r
    if done is not None and done <= r:
        # A neighbour has stopped this step at round `done`: stop there too (where this robot
        # still has that round's state), so the team acts on one decision.
        return done if done >= r - 1 or done in saved else r
    rp = r - depth
    if 0 <= rp <= max_rounds - 2 and settled.get(rp, False):
        return rp
    if rp >= max_rounds - 2:
        return max_rounds - 1
    return None
