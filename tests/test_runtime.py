"""The team as separate processes over Zenoh on 127.0.0.1 (``anchorcov launch``).

Every test starts its own world and robot processes through :func:`launch` (explicit loopback
endpoints, multicast scouting off, a free port each) and ends them whatever happens; each has a
hard wall-clock limit.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from anchorcov.experiments import load_scenario, simulate
from anchorcov.runtime.launch import LaunchOptions, launch, parse_kill
from anchorcov.runtime.robot import diameter_bound

LIMIT_S = 240.0


@pytest.fixture(scope="module", autouse=True)
def _compiled_kernels() -> None:
    """Compile what the processes run (agents, world, metrics) once, into the shared cache,
    before several processes would each compile it at once."""
    s = load_scenario("small", ["steps=2", "network.graph=ring", "robots.count=3"])
    simulate(s, "aoc", 0, batched=False)


def _launch(overrides: list[str], **kw: object) -> dict:
    s = load_scenario("small", overrides)
    opts = LaunchOptions(
        scenario="small", overrides=overrides, robots=s.robots.count, timeout=LIMIT_S, **kw
    )
    return launch(opts)


def _same_run(launched: dict, overrides: list[str], seed: int | None = None) -> None:
    s = load_scenario("small", overrides)
    ref = simulate(s, "aoc", seed).summary()
    got = np.array(launched["final_positions"])
    want = np.array(ref["final_positions"])
    scale = np.abs(want).max()
    assert np.abs(got - want).max() <= 1e-9 * scale
    for key in ("steps", "consensus_rounds", "total_rounds", "converged_step"):
        assert launched[key] == ref[key], key
    assert launched["final_cost"] == pytest.approx(ref["final_cost"], rel=1e-9)
    assert launched["team_path"] == "runtime"


def test_launch_equals_run_on_a_complete_graph() -> None:
    overrides = ["steps=30"]
    out = _launch(overrides)
    _same_run(out, overrides)
    assert len(out["robots"]) == 4
    for report in out["robots"]:
        # D = 1: one round beyond the team's stopping round at every step, rolled back.
        assert report["rounds"] == out["total_rounds"] + out["steps"]
        assert report["rejected_total"] == 0 and report["round_timeouts"] == 0


def test_launch_equals_run_on_a_ring_many_hops_to_agree() -> None:
    # On a ring of 5 robots a robot learns that everyone settled 4 rounds later (D = N − 1).
    overrides = ["steps=12", "robots.count=5", "network.graph=ring"]
    assert diameter_bound("ring", 5) == 4
    out = _launch(overrides)
    _same_run(out, overrides)


def test_launch_with_a_team_key_gives_the_same_run(tmp_path: Path) -> None:
    key = tmp_path / "team.key"
    key.write_bytes(b"0123456789abcdef-a-shared-team-key\n")
    overrides = ["steps=10"]
    out = _launch(overrides, key_file=str(key), seed=3)
    _same_run(out, overrides, seed=3)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "anchorcov", *args],
        capture_output=True,
        text=True,
        timeout=LIMIT_S,
    )


def test_cli_launch_prints_the_run_summary() -> None:
    out = _cli("launch", "small", "--set", "steps=5", "--robots", "3", "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert summary["steps"] == 5 and len(summary["final_positions"]) == 3


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--kill", "two@5"], "--kill: 'two@5' is not ROBOT@STEP"),
        (["--kill", "9@5"], "--kill: robot 9 is not in the team of 4"),
        (["--drop", "1.5"], "--drop: must be in [0, 1]"),
        (["--robots", "0"], "--robots: must be ≥ 1"),
        (["--key-file", "/nonexistent/key"], "/nonexistent/key"),
        (["--team", "a/b"], "team: 'a/b' is not allowed"),
    ],
)
def test_cli_launch_refuses_bad_input_in_one_line(args: list[str], needle: str) -> None:
    out = _cli("launch", "small", *args)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], out.stderr
    assert "Traceback" not in out.stderr


def test_parse_kill() -> None:
    assert parse_kill("2@50") == (2, 50)
    with pytest.raises(ValueError, match="ROBOT@STEP"):
        parse_kill("2@")


# -- faults ----------------------------------------------------------------------------------

# Where "converges" is each robot's own test ‖C_i − p_i‖ ≤ ε (see the restart test).
_CONVERGING = ["metrics.workspace=agreed", "convergence.epsilon=0.05", "sensors.anchor_sigma=0.01"]


def test_a_killed_robot_is_noticed_and_the_survivors_re_cover() -> None:
    # The agreed workspace: the survivors cover the square they agreed on, and a fresh CVT of
    # the survivors is computed on that same square (the nominal one would charge both the
    # proposals' boundary error, see the issue-3 finding).
    overrides = ["steps=150", "metrics.workspace=agreed"]
    out = _launch(overrides, kills=[(2, 40)])
    assert out["survivors"] == 3 and out["lost_robots"] == 1
    assert out["survivor_cost"] <= 1.05 * out["survivor_optimal"]
    (kill,) = out["killed"]
    survivors = [r for r in out["robots"] if r["robot"] != 2]
    assert len(survivors) == 3
    for report in survivors:
        assert report["steps"] == 150
        assert report["gone_at"]["2"] - kill["time"] <= 1.0


def test_a_restarted_robot_rejoins_and_the_team_re_converges() -> None:
    # ε = 5 cm: Lloyd's last centimetres take hundreds of steps (also in `run`); σ_AP = 1 cm:
    # with the scenario's 10 cm, re-drawn every step, each robot's own test flickers near ε.
    overrides = [*_CONVERGING, "steps=800"]
    out = _launch(overrides, kills=[(1, 30)], restarts=[(1, 40)])
    assert "survivors" not in out  # everyone is back at the end
    # The killed process reports nothing (SIGKILL). The new one joins once it is up (the
    # world does not wait for it: a few seconds of start-up, a few hundred steps here) and
    # then takes part in every step.
    (report,) = [r for r in out["robots"] if r["robot"] == 1]
    assert 200 <= report["steps"] <= 760, report["steps"]
    # It entered consensus with its own proposal again: the team agrees anew (on a boundary
    # that is no longer the original proposals' mean, so truth's centroid distances on that
    # square do not apply) and every robot's own convergence test passes again after it.
    assert out["consensus_error"] <= 1e-4
    assert out["last_converged_step"] > out["rejoined_step"]


@pytest.mark.parametrize("drop", [0.1, 0.3])
def test_the_team_converges_under_message_loss(drop: float) -> None:
    overrides = [*_CONVERGING, "steps=400"]
    out = _launch(overrides, drop=drop)
    dropped = sum(r["dropped_at_sender"] for r in out["robots"])
    sent = sum(r["sent"] for r in out["robots"])
    assert dropped > 0 and dropped / (dropped + sent) == pytest.approx(drop, abs=0.1)
    # Lost messages make the linear consensus asymmetric, so the team agrees on a boundary
    # near, not at, the proposals' mean: convergence is each robot's own test (‖C_i − p_i‖ ≤ ε
    # in its frame, on the boundary it agreed on), and the team agrees.
    assert out["consensus_error"] <= 1e-3
    assert out["converged_step"] is not None
    for report in out["robots"]:
        assert report["steps"] == 400 and report["round_timeouts"] == 0
