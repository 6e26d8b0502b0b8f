"""Inputs that would hang, exhaust memory or be silently off: stated limits, a memory estimate
checked before anything is allocated, regular files only, and numeric options checked before
anything starts (issue 13, group 4)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from anchorcov import limits
from anchorcov.cli import main
from anchorcov.experiments import load_scenario
from anchorcov.experiments import runner as runner_module
from anchorcov.sim import SimulationError


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("steps=9223372036854775807", f"<= {limits.MAX_STEPS}"),
        ("steps=0", ">= 1"),
        ("robots.count=100000", f"<= {limits.MAX_ROBOTS}"),
        ("trials=1000000000", f"<= {limits.MAX_TRIALS}"),
        ("metrics.restarts=1000000000", f"<= {limits.MAX_RESTARTS}"),
        ("seed=18446744073709551616", f"<= {limits.MAX_SEED}"),
        ("boundary.max_rounds=70000", "<= 65535"),
    ],
)
def test_size_keys_have_stated_limits(capsys, override, needle):
    """The cases that ran forever or died allocating 74.5 GiB now stop at validation."""
    err = _one_line_error(capsys, ["run", "small", "--set", override])
    assert override.split("=")[0] in err and needle in err


def test_memory_is_estimated_before_anything_is_allocated(monkeypatch):
    """Within the schema's limits, a run larger than the machine's memory is refused first."""
    s = load_scenario("small", ["steps=1000000", "robots.count=10000", "robots.positions=[]"])
    need = runner_module.run_memory_bytes(s)
    assert need > 2**40  # 10⁶ states × 10⁴ robots: terabytes
    monkeypatch.setattr(runner_module, "available_memory", lambda: 2**34)
    with pytest.raises(
        SimulationError, match=r"steps, robots.count: .* GiB.*fewer steps or robots"
    ):
        runner_module.preflight(s, ["aoc"], [0])
    # Unknown available memory (not Linux, no sysconf): the schema's limits still hold.
    monkeypatch.setattr(runner_module, "available_memory", lambda: None)
    runner_module.check_memory(s)


def test_the_cli_refuses_a_run_too_large_for_this_machine(capsys, monkeypatch):
    monkeypatch.setattr(runner_module, "available_memory", lambda: 2**30)
    err = _one_line_error(capsys, ["run", "small", "--set", "steps=1000000"])
    assert "needs about" in err and "1.0 GiB" in err


def test_available_memory_reads_this_machine():
    have = runner_module.available_memory()
    assert have is None or have > 0


_MEASURE = r"""
import sys
from anchorcov.experiments import load_scenario, simulate
from anchorcov.experiments.results import parquet_bytes, step_columns, steps_table
from anchorcov.experiments.runner import run_memory_bytes

def high_water():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024

s = load_scenario("small", sys.argv[1:])
simulate(load_scenario("small", ["steps=2", *sys.argv[2:]]), "aoc", 0)  # kernels loaded
import pyarrow.parquet  # loaded where a table is first written: a library, not the run's data
before = high_water()
table = parquet_bytes(steps_table(step_columns(simulate(s, "aoc", 0))))
print(high_water() - before, run_memory_bytes(s))
"""


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs Linux /proc")
@pytest.mark.parametrize(
    "overrides",
    [
        ["steps=20000"],
        ["steps=300", "robots.count=300", "robots.positions=[]", "network.graph=complete"],
    ],
)
def test_the_memory_estimate_bounds_a_real_run(overrides):
    """An independent measurement (the child's high-water mark while it simulates and writes
    the per-step table) stays below the estimate the preflight checks."""
    proc = subprocess.run(
        [sys.executable, "-c", _MEASURE, *overrides],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "NUMBA_NUM_THREADS": "1"},
    )
    assert proc.returncode == 0, proc.stderr
    used, estimate = (int(v) for v in proc.stdout.split())
    assert used < estimate, (used, estimate)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "small", "--trials", "0"], "--trials: must be an integer in [1, "),
        (["run", "small", "--trials", "1000000000"], "--trials: must be an integer in [1, "),
        (["run", "small", "--seed", "-1"], "--seed: must be an integer in [0, "),
        (["run", "small", "--seed", str(2**64)], "--seed: must be an integer in [0, "),
        (["sweep", "small", "--jobs", "0"], "--jobs: must be an integer in [1, 1024]"),
        (["sweep", "small", "--jobs", "100000"], "--jobs: must be an integer in [1, 1024]"),
        (["sweep", "small", "--trials", "-3"], "--trials: must be an integer in [1, "),
        (["reproduce", "--trials", "0"], "--trials: must be an integer in [1, "),
        (["animate", "small", "--method", "aoc", "-o", "x.gif", "--seed", "-2"], "--seed"),
        (["run", "small", "--trials", "nan"], "invalid int value"),
    ],
)
def test_numeric_options_are_checked_before_anything_starts(capsys, argv, needle, tmp_path):
    os.chdir(tmp_path)  # nothing may be written, wherever it would go
    err = _one_line_error(capsys, argv)
    assert needle in err
    assert list(tmp_path.iterdir()) == []


def _anchorcov(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "anchorcov", *args], capture_output=True, text=True, timeout=120
    )


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_scenario_that_is_a_fifo_is_refused_not_waited_on(tmp_path):
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)
    proc = _anchorcov("show", str(fifo))  # used to block forever (timeout=120 fails it)
    assert proc.returncode == 2
    assert "a FIFO, not a regular file" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("path", ["/dev/zero", "."])
def test_special_files_and_directories_are_refused(capsys, path):
    if not os.path.exists(path):
        pytest.skip(f"{path} missing")
    err = _one_line_error(capsys, ["show", path])
    assert "not a regular file" in err


def test_read_regular_stops_at_its_limit(tmp_path):
    from anchorcov._files import read_regular

    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * 1001)
    with pytest.raises(OSError, match="larger than 1000 bytes"):
        read_regular(big, limit=1000)
    assert read_regular(big, limit=1001) == b"#" * 1001
    with pytest.raises(FileNotFoundError):
        read_regular(tmp_path / "missing.toml")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_key_file_that_is_a_fifo_is_refused(tmp_path):
    from anchorcov.runtime.wire import WireError, load_key

    fifo = tmp_path / "team.key"
    os.mkfifo(fifo)
    with pytest.raises(WireError, match="a FIFO, not a regular file"):
        load_key(fifo)


def test_a_sweep_grid_larger_than_its_limit_is_refused_before_any_point_is_checked(capsys):
    """A grid of 10⁶ points used to validate point after point, silently, for minutes."""
    grid = "[" + ",".join(str(0.5 + i * 1e-4) for i in range(2000)) + "]"
    err = _one_line_error(
        capsys,
        ["show", "small", "--set", f"sweep={{'robots.gain' = {grid}, 'seed' = [0,1,2,4,5,6]}}"],
    )
    assert "12000 grid points" in err and f"at most {limits.MAX_SWEEP_POINTS} points" in err
