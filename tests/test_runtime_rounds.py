"""The round protocol (:mod:`anchorcov.runtime.rounds`) over an in-memory link, one thread per
robot, against the engine's rule written out here: rounds in lockstep, each robot receiving its
neighbours' messages in sender-id order, until every robot is settled or ``max_rounds``."""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import pytest

from anchorcov.agent.agent import CoverageAgent
from anchorcov.experiments import load_scenario
from anchorcov.experiments.runner import agent_config, prepare
from anchorcov.runtime.rounds import Gathered, diameter_bound, exchange

WAIT_S = 30.0


def _neighbours(graph: str, n: int) -> list[list[int]]:
    """By robot id (the graphs that do not depend on positions)."""
    if graph == "complete":
        return [[j for j in range(n) if j != i] for i in range(n)]
    if graph == "ring":
        return [sorted({(i - 1) % n, (i + 1) % n} - {i}) for i in range(n)]
    assert graph == "line"
    return [[j for j in (i - 1, i + 1) if 0 <= j < n] for i in range(n)]


def _agents(overrides: list[str], seed: int = 0) -> tuple[list[CoverageAgent], Any]:
    s = load_scenario("small", overrides)
    trial = prepare(s, "aoc", seed)
    agents = [CoverageAgent(agent_config(s, "aoc", seed, i)) for i in range(s.robots.count)]
    for agent, obs in zip(agents, trial.world.observe(trial.spec.exact_global), strict=True):
        agent.observe(obs)
    return agents, s


def _lockstep(agents: Sequence[CoverageAgent], links: list[list[int]], max_rounds: int) -> int:
    """The engine's rounds, independently of the protocol: every robot sends round r, every
    robot receives its neighbours' round r in id order; stop once all are settled."""
    used = 0
    while True:
        messages = [a.message(used) for a in agents]
        for i, agent in enumerate(agents):
            agent.receive([messages[j] for j in links[i]])
        used += 1
        if used >= max_rounds or all(a.consensus_converged for a in agents):
            return used


@dataclass(frozen=True)
class _State:
    message: Any
    settled: int


class _Board:
    """The team's shared medium: every round message and stop notice, under one lock."""

    def __init__(self) -> None:
        self.cv = threading.Condition()
        self.rounds: dict[int, dict[int, _State]] = {}
        self.newest: dict[int, int] = {}
        self.done: dict[int, int] = {}


class _MemoryLink:
    """One robot's :class:`~anchorcov.runtime.rounds.RoundLink` on a :class:`_Board`: nothing is
    lost, every neighbour stays live."""

    stopping = False

    def __init__(self, board: _Board, me: int, neighbours: list[int]) -> None:
        self.board, self.me, self.neighbours = board, me, neighbours
        self.gathered = 0

    def send(self, round_index: int, message: Any, mask: int) -> None:
        with self.board.cv:
            self.board.rounds.setdefault(round_index, {})[self.me] = _State(message, mask)
            self.board.newest[self.me] = round_index
            self.board.cv.notify_all()

    def _complete(self, r: int) -> bool:
        b = self.board
        if any(b.done.get(j, r) < r for j in self.neighbours):
            return True
        slot = b.rounds.get(r, {})
        return all(j in slot or b.newest.get(j, -1) > r for j in self.neighbours)

    def gather(self, round_index: int) -> Gathered:
        self.gathered += 1
        with self.board.cv:
            if not self.board.cv.wait_for(lambda: self._complete(round_index), WAIT_S):
                raise TimeoutError(f"robot {self.me}: round {round_index} never completed")
            slot = self.board.rounds.get(round_index, {})
            got = {j: slot[j] for j in self.neighbours if j in slot}
            stops = [self.board.done[j] for j in self.neighbours if j in self.board.done]
            return Gathered(got, list(self.neighbours), min(stops) if stops else None)

    def announce(self, stop: int, message: Any) -> None:
        with self.board.cv:
            self.board.done[self.me] = stop
            self.board.cv.notify_all()


def _protocol(agents: Sequence[CoverageAgent], links: list[list[int]], depth: int, max_rounds: int):
    board = _Board()
    memory = [_MemoryLink(board, i, links[i]) for i in range(len(agents))]
    used: list[int | BaseException | None] = [None] * len(agents)

    def robot(i: int) -> None:
        try:
            used[i] = exchange(agents[i], memory[i], depth, max_rounds)
        except BaseException as exc:  # reported by the main thread
            used[i] = exc
            with board.cv:
                board.done[i] = -1  # release the others
                board.cv.notify_all()

    threads = [threading.Thread(target=robot, args=(i,)) for i in range(len(agents))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(2 * WAIT_S)
    for u in used:
        if isinstance(u, BaseException):
            raise u
    return used, [m.gathered for m in memory]


@pytest.mark.parametrize(
    ("graph", "count", "max_rounds"),
    [("complete", 4, 200), ("ring", 5, 200), ("line", 4, 200), ("ring", 5, 7)],
)
def test_rounds_over_memory_reach_the_engines_boundary(
    graph: str, count: int, max_rounds: int
) -> None:
    overrides = [
        f"network.graph={graph}",
        f"robots.count={count}",
        f"boundary.max_rounds={max_rounds}",
        "network.drop=0",
    ]
    engine, s = _agents(overrides)
    robots, _ = _agents(overrides)
    n = s.robots.count
    links = _neighbours(graph, n)
    depth = diameter_bound(graph, n)
    expected = _lockstep(engine, links, s.boundary.max_rounds)
    used, gathered = _protocol(robots, links, depth, s.boundary.max_rounds)
    # Every robot stops at the engine's round, having run at most D rounds past it, and is in
    # that round's state: the same boundary and settled flag as the engine's robot.
    assert used == [expected] * n
    assert all(expected <= g <= expected + depth for g in gathered), (expected, gathered)
    for mine, theirs in zip(robots, engine, strict=True):
        assert mine.boundary == theirs.boundary
        assert mine.consensus_converged == theirs.consensus_converged
        assert mine.message(expected).to_bytes() == theirs.message(expected).to_bytes()
    if max_rounds == 7:
        assert expected == 7  # the cap binds, not agreement
