"""The benchmark command's plumbing (never its timings: benchmarks do not run in the suite)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from anchorcov.bench import (
    SLOPE_TARGET,
    BenchPlan,
    _record,
    slopes,
    table_rows,
    team_scenario,
    write,
)
from anchorcov.cli import main


def _report() -> dict:
    cases = [
        _record("aoc-step", n, "gaussian_mixture", [t, 1.1 * t, 0.9 * t])
        for n, t in [(4, 30e-6), (200, 1e-3), (1000, 5e-3)]
    ]
    cases.append(
        {
            "case": "memory",
            "n": 1000,
            "density": "gaussian_mixture",
            "peak_mb": 120.0,
            "target_mb": 300.0,
            "met": True,
            "runs": 1,
        }
    )
    return {
        "machine": {"cores": 2, "cpu": "test", "python": "3.11", "packages": {}},
        "cases": cases,
        "slopes": slopes(cases),
    }


def test_record_compares_with_the_issue_targets() -> None:
    rec = _record("aoc-step", 4, "gaussian_mixture", [40e-6, 60e-6, 45e-6])
    assert rec["median_s"] == 45e-6 and rec["min_s"] == 40e-6 and rec["max_s"] == 60e-6
    assert rec["target_s"] == 50e-6 and rec["met"] is True
    assert "target_s" not in _record("aoc-step", 10, "gaussian_mixture", [1.0])


def test_slope_is_the_log_log_fit_over_large_n() -> None:
    (s,) = _report()["slopes"]
    # 1 ms at N = 200 and 5 ms at N = 1000: exactly slope 1.
    assert s["case"] == "aoc-step" and s["from_n"] == 200
    assert s["slope"] == pytest.approx(1.0, abs=1e-12)
    assert s["met"] is (1.0 <= SLOPE_TARGET)


def test_table_and_files(tmp_path: Path) -> None:
    report = _report()
    rows = table_rows(report)
    assert rows[0][:3] == ["aoc-step", "4", "gaussian_mixture"] and rows[0][3] == "30.0 µs"
    assert any(r[0] == "memory" and r[3] == "120 MB" for r in rows)
    assert rows[-1][0] == "slope aoc-step"
    files = write(report, tmp_path / "out")
    assert [f.name for f in files] == ["bench.json", "bench.png"]
    assert json.loads(files[0].read_text()) == report
    assert files[1].stat().st_size > 1000
    assert not list((tmp_path / "out").glob("*.tmp*"))


def test_plan_keeps_every_case_when_quick() -> None:
    quick, full = BenchPlan.make(True), BenchPlan.make(False)
    assert quick.cases == full.cases and quick.runs < full.runs
    assert (quick.reproduce_trials, full.reproduce_trials) == (2, 10)


def test_team_scenario_is_one_robot_per_square_metre() -> None:
    s = team_scenario(200)
    assert (2 * s.workspace.radius) ** 2 == pytest.approx(200)
    assert s.network.graph == "disk" and s.density.kind == "gaussian_mixture"
    assert team_scenario(50).network.graph == "complete"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["bench", "--only", "nope"], "--only: unknown case 'nope'; allowed: cells"),
        (["bench", "--frobnicate"], "unrecognized arguments"),
    ],
)
def test_bad_arguments_are_one_line(argv, message, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_out_must_be_a_directory(tmp_path: Path, capsys) -> None:
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--only", "cells", "--out", str(target)])
    assert exc.value.code == 2
    assert "is not a directory" in capsys.readouterr().err
