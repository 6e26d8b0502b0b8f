"""The command line: the JSON contract, readable output, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from anchorcov.cli import main

REQUIRED = {
    "method",
    "seed",
    "steps",
    "final_cost",
    "optimal_cost",
    "final_regret",
    "cumulative_regret",
    "consensus_rounds",
    "agreed_radius",
    "agreed_angle_deg",
    "final_positions",
}


def test_run_json_one_object_per_method(capsys):
    argv = ["run", "small", "--method", "all", "--seed", "2", "--trials", "1", "--set", "steps=15"]
    assert main([*argv, "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    rows = [json.loads(line) for line in lines]
    assert [r["method"] for r in rows] == ["cvt", "aoc", "aoc-nc"]
    for r in rows:
        assert REQUIRED <= set(r)
        assert r["seed"] == 2 and r["steps"] == 15
        assert len(r["final_positions"]) == 4


def test_run_table(capsys):
    assert main(["run", "small", "--method", "aoc", "--set", "steps=5", "--trials", "2"]) == 0
    out = capsys.readouterr().out
    assert "aoc" in out and "final H" in out


def test_set_override_changes_the_run(capsys):
    main(["run", "small", "--method", "aoc", "--trials", "1", "--set", "steps=5", "--json"])
    a = json.loads(capsys.readouterr().out)
    main(
        [
            "run",
            "small",
            "--method",
            "aoc",
            "--trials",
            "1",
            "--set",
            "steps=5",
            "--set",
            "sensors.anchor_sigma=0",
            "--json",
        ]
    )
    b = json.loads(capsys.readouterr().out)
    assert a["final_positions"] != b["final_positions"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "nosuch"], "small"),
        (["run", "small", "--set", "robots.count=0"], "robots.count"),
        (["run", "small", "--set", "robots.cont=3"], "robots.cont"),
        (["run", "small", "--set", "workspace.radius=-1"], "workspace.radius"),
        (["run", "small", "--set", "sensors.anchor_sigma=-0.1"], "sensors.anchor_sigma"),
        (["run", "small", "--set", "network.drop=1.5"], "network.drop"),
        (["run", "small", "--set", "steps=abc"], "steps"),
        (["run", "small", "--set", "noequals"], "KEY=VALUE"),
        (["run", "small", "--method", "gps"], "--method"),
        (["run", "small", "--trials", "0"], "--trials"),
        (
            ["run", "small", "--set", "network.graph=disk", "--set", "network.range=0.001"],
            "disconnected",
        ),
        (
            [
                "run",
                "small",
                "--set",
                "density.kind=gaussian_mixture",
                "--set",
                "density.means=[[0,0]]",
                "--set",
                "density.covs=[[[1,2],[2,1]]]",
                "--set",
                "density.weights=[1]",
            ],
            "density.covs",
        ),
    ],
)
def test_bad_input_is_one_line_exit_2(argv, needle):
    proc = subprocess.run(
        [sys.executable, "-m", "anchorcov", *argv], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert needle in err
    assert proc.stdout == ""


def test_list_and_show(capsys):
    assert main(["list"]) == 0
    assert "small" in capsys.readouterr().out
    assert main(["show", "small", "--set", "robots.count=5"]) == 0
    assert json.loads(capsys.readouterr().out)["robots"]["count"] == 5
