"""The benchmark command's plumbing (never its timings: benchmarks do not run in the suite)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from anchorcov import bench
from anchorcov.bench import (
    CASES,
    FIRST_RUNS,
    MAX_RUNS,
    SLOPE_TARGET,
    TARGETS,
    BenchError,
    BenchPlan,
    _record,
    _timed_child,
    _times,
    anchorcov_command,
    busy_processes,
    child_failure,
    compile_record,
    empty_cache_env,
    error_record,
    nearest_rank,
    quiet_and_loaded,
    run_bench,
    runtime_record,
    slopes,
    steady_step_seconds,
    table_rows,
    team_scenario,
    under_load_record,
    write,
)
from anchorcov.cli import main

#: The real speed reference, for the test that times it (the others get a constant).
_speed_reference = bench.speed_reference


@pytest.fixture(autouse=True)
def _constant_speed_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """The bench times its speed reference's loop before and after the cases (about 2 s of
    CPU); the tests of the bench's logic get a constant instead."""
    monkeypatch.setattr(bench, "speed_reference", lambda repeats=3: 0.5)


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
    assert 0 < quick.budget_s < full.budget_s
    assert (quick.reproduce_trials, full.reproduce_trials) == (2, 10)


def _robot_reports() -> list[dict]:
    """Ten fake robot reports: step 0 slow (consensus to agreement), then 1 … 10 ms; robot i's
    steady steps are (i + 1) ms and (i + 1) + 0.5 ms."""
    return [
        {"robot": i, "step_ms": [900.0, i + 1.0, i + 1.5], "round_timeouts": i % 2}
        for i in range(10)
    ]


def test_nearest_rank_quantile() -> None:
    values = list(range(1, 101))  # 1 … 100
    assert nearest_rank(values, 0.99) == 99 and nearest_rank(values, 1.0) == 100
    assert nearest_rank(values, 0.5) == 50 and nearest_rank([7.0], 0.99) == 7.0
    assert nearest_rank([3.0, 1.0, 2.0], 0.99) == 3.0  # ⌈2.97⌉ = 3rd smallest
    with pytest.raises(ValueError, match="no values"):
        nearest_rank([], 0.99)


def test_runtime_pools_the_steady_steps_of_every_robot() -> None:
    reports = _robot_reports()
    pooled = steady_step_seconds(reports)
    assert len(pooled) == 20 and 0.9 not in pooled  # step 0 of every robot left out
    assert sorted(pooled) == pytest.approx(
        sorted(1e-3 * (i + d) for i in range(1, 11) for d in (0, 0.5))
    )
    rec = runtime_record(reports, steps=3)
    assert set(rec) == {
        "case", "n", "density", "median_s", "min_s", "max_s", "runs",
        "target_s", "met", "p99_s", "steps", "round_timeouts",
    }  # fmt: skip
    assert (rec["case"], rec["n"], rec["density"], rec["runs"]) == ("runtime", 10, "uniform", 20)
    # 20 samples: median between the 10th (5.5 ms) and 11th (6 ms); p99 the 20th, 10.5 ms.
    assert rec["median_s"] == pytest.approx(5.75e-3)
    assert rec["p99_s"] == pytest.approx(10.5e-3)
    assert rec["min_s"] == pytest.approx(1e-3) and rec["max_s"] == pytest.approx(10.5e-3)
    assert rec["target_s"] == TARGETS[("runtime", 10, "uniform")] == 20e-3 and rec["met"] is True
    assert (rec["steps"], rec["round_timeouts"]) == (3, 5)
    slow = [{"step_ms": [900.0, 30.0, 40.0]} for _ in range(10)]
    assert runtime_record(slow, steps=3)["met"] is False
    with pytest.raises(RuntimeError, match="no steady-state steps"):
        runtime_record([{"step_ms": [900.0]}] * 10, steps=1)


def test_runtime_is_a_case_with_its_p99_in_the_table(tmp_path: Path) -> None:
    assert "runtime" in CASES and "runtime" in BenchPlan.make(False).cases
    assert (BenchPlan.make(True).runtime_steps, BenchPlan.make(False).runtime_steps) == (20, 60)
    assert BenchPlan.make(True, ["runtime"]).cases == ("runtime",)
    report = _report()
    report["cases"].append(runtime_record(_robot_reports(), steps=3))
    report["slopes"] = slopes(report["cases"])
    rows = table_rows(report)
    i = next(k for k, r in enumerate(rows) if r[0] == "runtime")
    assert rows[i] == [
        "runtime",
        "10",
        "uniform",
        "5.75 ms",
        "1.00 ms",
        "10.50 ms",
        "20",
        "≤ 20.00 ms ✓",
    ]
    assert rows[i + 1] == ["runtime p99", "10", "uniform", "10.50 ms", "", "", "20", ""]
    assert [s["case"] for s in report["slopes"]] == ["aoc-step"]  # no slope for runtime
    files = write(report, tmp_path)  # the plot ignores the case
    assert json.loads(files[0].read_text())["cases"][-1]["p99_s"] == pytest.approx(10.5e-3)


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


def test_times_repeats_short_cases_within_the_budget() -> None:
    """``runs`` calls without a budget; with one, at least ``runs`` and at most MAX_RUNS (a
    call that costs nothing exhausts the cap before the budget; one that exceeds the budget on
    its own is timed exactly ``runs`` times)."""
    calls: list[int] = []
    assert len(_times(lambda: calls.append(1), 7, warmup=2)) == 7
    assert len(calls) == 9
    assert len(_times(lambda: None, 7, budget_s=1e9)) == MAX_RUNS
    assert len(_times(lambda: sum(range(10_000)), 7, budget_s=1e-9)) == 7


def test_blocked_times_alternate_the_cases_block_by_block() -> None:
    """Each block times every case in turn (one warm-up call, then its share of the runs), so
    a slow phase of the host falls on all of them; fewer runs than blocks: one block a run."""
    calls: list[str] = []
    fns = {k: (lambda k=k: calls.append(k)) for k in ("a", "b")}
    times = bench._blocked_times(fns, 6, blocks=3)
    assert calls == ["a"] * 3 + ["b"] * 3 + ["a"] * 3 + ["b"] * 3 + ["a"] * 3 + ["b"] * 3
    assert {k: len(v) for k, v in times.items()} == {"a": 6, "b": 6}
    calls.clear()
    times = bench._blocked_times(fns, 2, blocks=20)
    assert calls == ["a", "a", "b", "b"] * 2 and len(times["a"]) == 2


def test_the_slope_cases_time_their_sizes_in_alternating_blocks(monkeypatch) -> None:
    """cells, aoc-step and cvt-step hand every size to one :func:`bench._blocked_times` call
    (a size timed after another would take the host's phase of its own)."""
    seen: list[tuple] = []
    real = bench._blocked_times

    def spy(fns, runs, budget_s=0.0, blocks=bench.TIMING_BLOCKS):
        seen.append(tuple(fns))
        return real(fns, runs, budget_s, blocks)

    monkeypatch.setattr(bench, "_blocked_times", spy)
    cells = bench.bench_cells(1, sizes=(4, 8))
    steps = bench.bench_aoc_step(1, sizes=(4, 5))
    cvt = bench.bench_cvt_step(1, sizes=(4, 6))
    assert seen == [(4, 8), (4, 8), (4, 5), (4, 6)]  # cells: uniform, then the mixture
    assert [(r["case"], r["n"]) for r in cells + steps + cvt] == [
        ("cells", 4), ("cells", 8), ("cells", 4), ("cells", 8),
        ("aoc-step", 4), ("aoc-step", 5), ("cvt-step", 4), ("cvt-step", 6),
    ]  # fmt: skip


def test_the_cells_case_takes_the_next_point_set_at_every_call(monkeypatch) -> None:
    """CELL_POINT_SETS different random sets of N points in [−1, 1]², in turn (one set timed
    over and over would train the branch predictor on its cells), the same sets every run."""
    seen: list[np.ndarray] = []
    monkeypatch.setattr(bench, "_all_cells", lambda points, region, density: seen.append(points))
    region, densities = bench._cells_setup()
    call = bench._CellsCall(7, region, densities[0][1])
    for _ in range(bench.CELL_POINT_SETS + 1):
        call()
    k = bench.CELL_POINT_SETS
    assert k >= 4 and all(p.shape == (7, 2) and np.all(np.abs(p) <= 1.0) for p in seen)
    assert all(not np.array_equal(seen[i], seen[j]) for i in range(k) for j in range(i))
    assert seen[k] is seen[0]
    again = []
    monkeypatch.setattr(bench, "_all_cells", lambda points, region, density: again.append(points))
    bench._CellsCall(7, region, densities[0][1])()
    assert np.array_equal(again[0], seen[0])


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="VmHWM is Linux's")
def test_memory_is_the_childs_own_peak_not_its_parents() -> None:
    """A child of a big process reads its parent's peak from ``ru_maxrss`` (exec carries it
    over); :func:`peak_rss_mb` reads the child's own, as the ``memory`` case needs."""
    ballast = np.ones(400 * 2**17)  # 400 MB, touched
    code = (
        "import resource; from anchorcov.bench import peak_rss_mb; "
        "print(peak_rss_mb(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    own, inherited = map(float, done.stdout.split())
    assert ballast.sum() == ballast.size
    assert inherited > 400.0  # the control: ru_maxrss includes this process's 400 MB
    assert 10.0 < own < 300.0


# -- issue 15's cases: first use, compile-all, under load --------------------------------------


def test_the_new_cases_are_in_the_default_set_and_quick_keeps_them() -> None:
    new = ("under-load", "first-run", "first-run-gauss", "compile-all")
    assert set(new) <= set(CASES) and CASES[-len(new) :] == new  # the slow ones last
    quick, full = BenchPlan.make(True), BenchPlan.make(False)
    assert set(new) <= set(full.cases) and quick.cases == full.cases
    assert (quick.first_runs, full.first_runs) == (1, 3)
    assert BenchPlan.make(False, ["first-run", "compile-all"]).cases == ("first-run", "compile-all")
    assert TARGETS[("first-run", None, None)] == 20.0
    assert TARGETS[("first-run-gauss", None, None)] == 30.0
    assert TARGETS[("compile-all", None, None)] == 60.0
    assert TARGETS[("under-load", None, None)] == 3.0


def test_first_run_commands_run_this_interpreter() -> None:
    assert FIRST_RUNS["first-run"] == ("run", "small", "--method", "all", "--trials", "1")
    assert FIRST_RUNS["first-run-gauss"][:2] == ("run", "dynamic-density")
    assert FIRST_RUNS["first-run-gauss"][2:] == FIRST_RUNS["first-run"][2:]
    assert anchorcov_command(["run", "small"]) == [
        sys.executable,
        "-m",
        "anchorcov",
        "run",
        "small",
    ]


def test_the_empty_cache_environment(tmp_path: Path) -> None:
    base = {"NUMBA_CACHE_DIR": "/warm", "XDG_CACHE_HOME": "/old", "PYTHONPATH": "/wt/src"}
    env = empty_cache_env(tmp_path, base)
    assert env == {"XDG_CACHE_HOME": str(tmp_path), "PYTHONPATH": "/wt/src"}
    assert base["NUMBA_CACHE_DIR"] == "/warm"  # the caller's mapping is left alone
    # By default this process's environment, PYTHONPATH (a worktree's src) included.
    assert empty_cache_env(tmp_path)["PATH"] == os.environ["PATH"]


def test_each_first_run_gets_a_new_empty_cache(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "warm"))
    monkeypatch.setenv("PYTHONPATH", "/wt/src")
    seen: list[tuple[tuple[str, ...], str]] = []
    seconds = iter([3.0, 1.0, 2.0])

    def child(args, env, timeout=0.0):
        cache = Path(env["XDG_CACHE_HOME"])
        assert cache.is_dir() and not any(cache.iterdir())
        assert "NUMBA_CACHE_DIR" not in env and env["PYTHONPATH"] == "/wt/src"
        seen.append((tuple(args), str(cache)))
        return next(seconds), 0, ""

    monkeypatch.setattr(bench, "_timed_child", child)
    (rec,) = bench.bench_first_run("first-run", 3)
    assert [a for a, _ in seen] == [FIRST_RUNS["first-run"]] * 3
    caches = [c for _, c in seen]
    assert len(set(caches)) == 3 and not any(Path(c).exists() for c in caches)  # removed
    assert (rec["median_s"], rec["min_s"], rec["max_s"], rec["runs"]) == (2.0, 1.0, 3.0, 3)
    assert (rec["target_s"], rec["met"]) == (20.0, True)
    assert rec["command"] == "anchorcov run small --method all --trials 1"
    assert rec["scenario"] == "small"


def test_a_failed_child_is_one_line_naming_the_command() -> None:
    """A real child: ``anchorcov run`` of a scenario that does not exist fails at once."""
    args = ("run", "no-such-scenario")
    _, status, stderr = _timed_child(args, dict(os.environ), timeout=120)
    message = child_failure(args, status, stderr)
    assert message.startswith("`anchorcov run no-such-scenario` failed (exit 2): ")
    assert "no-such-scenario" in message.split(": ", 1)[1] and "\n" not in message
    assert (
        child_failure(args, None, "") == "`anchorcov run no-such-scenario` did not finish in time"
    )
    assert (
        child_failure(args, 1, "")
        == "`anchorcov run no-such-scenario` failed (exit 1): (no output)"
    )


def test_a_case_that_fails_is_an_error_record_and_the_bench_goes_on(monkeypatch) -> None:
    monkeypatch.setattr(bench, "_timed_child", lambda args, env, timeout=0.0: (1.0, 1, "a\nboom\n"))
    report = run_bench(BenchPlan.make(True, ["first-run", "first-run-gauss"]))
    first, gauss = report["cases"]
    assert first == {
        "case": "first-run",
        "n": None,
        "density": None,
        "runs": 0,
        "error": "`anchorcov run small --method all --trials 1` failed (exit 1): boom",
        "met": False,
    }
    assert gauss["case"] == "first-run-gauss" and "dynamic-density" in gauss["error"]
    row = next(r for r in table_rows(report) if r[0] == "first-run")
    assert row[3] == "error" and row[7] == f"✗ {first['error']}" and len(row) == 8


def _profile() -> dict:
    """12 kernels: kernel k (k = 0 … 11) has k % 3 + 1 signatures of k + 1 ms exclusive each
    (kernel 11: 3 signatures, 36 ms), one of them listed twice (two workers)."""
    kernels = [
        {
            "kernel": f"anchorcov.geometry.k{k:02d}",
            "signature": f"(float64[:], int{s})",
            "inclusive_s": 10.0,  # ignored: a callee's seconds are in its callers' too
            "exclusive_s": (k + 1) * 1e-3,
            "worker": s % 2,
        }
        for k in range(12)
        for s in range(k % 3 + 1)
    ]
    kernels.append(dict(kernels[-1], worker=1))  # k11's last signature again
    return {"wall_s": 12.5, "cpu_s": 40.0, "jobs": 1, "kernels": kernels}


def test_compile_record_ranks_kernels_by_exclusive_seconds() -> None:
    rec = compile_record(_profile(), child_wall_s=14.0)
    assert (rec["case"], rec["n"], rec["density"], rec["runs"]) == ("compile-all", None, None, 1)
    assert (rec["cpu_s"], rec["wall_s"], rec["jobs"], rec["child_wall_s"]) == (40.0, 12.5, 1, 14.0)
    assert (rec["target_cpu_s"], rec["met"]) == (60.0, True)
    assert (rec["kernel_count"], rec["signature_count"]) == (12, 24)
    top = rec["top_kernels"]
    assert len(top) == 10
    # k11: 4 entries of 12 ms (one signature twice), 3 signatures; then k10: 2 × 11 ms; k08 …
    assert top[0] == {"kernel": "anchorcov.geometry.k11", "exclusive_s": pytest.approx(48e-3),
                      "signatures": 3}  # fmt: skip
    assert [t["kernel"][-3:] for t in top[:4]] == ["k11", "k08", "k10", "k05"]
    assert [t["exclusive_s"] for t in top] == sorted((t["exclusive_s"] for t in top), reverse=True)
    assert rec["exclusive_s"] == pytest.approx(sum(k["exclusive_s"] for k in _profile()["kernels"]))
    assert json.loads(json.dumps(rec)) == rec  # bench.json can hold it
    assert compile_record(dict(_profile(), cpu_s=61.0))["met"] is False
    assert "child_wall_s" not in compile_record(_profile())


@pytest.mark.parametrize(
    "profile",
    [{"wall_s": 1.0, "kernels": []}, {"wall_s": 1.0, "cpu_s": "x", "kernels": []},
     {"wall_s": 1.0, "cpu_s": 1.0, "kernels": [{"kernel": "k"}]}],
)  # fmt: skip
def test_compile_record_refuses_another_format(profile) -> None:
    with pytest.raises(BenchError, match=r"^compile-all: not a warm profile"):
        compile_record(profile)


def test_compile_all_runs_warm_with_one_job_and_an_empty_cache(monkeypatch) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/warm")

    def child(args, env, timeout=0.0):
        assert list(args[:4]) == ["warm", "--jobs", "1", "--profile"]
        cache = Path(env["XDG_CACHE_HOME"])
        assert cache.is_dir() and not any(cache.iterdir()) and "NUMBA_CACHE_DIR" not in env
        Path(args[4]).write_text(json.dumps(_profile()))
        return 13.0, 0, ""

    monkeypatch.setattr(bench, "_timed_child", child)
    (rec,) = bench.bench_compile_all()
    assert rec == compile_record(_profile(), 13.0)


def test_compile_all_without_a_warm_command_is_one_line(monkeypatch) -> None:
    stderr = (
        "usage: anchorcov [-h] ...\n"
        "anchorcov: error: argument command: invalid choice: 'warm' (choose from 'run', ...)\n"
    )
    monkeypatch.setattr(bench, "_timed_child", lambda args, env, timeout=0.0: (0.5, 2, stderr))
    (rec,) = run_bench(BenchPlan.make(True, ["compile-all"]))["cases"]
    assert rec["error"] == "compile-all: this anchorcov has no `anchorcov warm` command"
    assert rec["met"] is False
    monkeypatch.setattr(bench, "_timed_child", lambda args, env, timeout=0.0: (0.5, 0, ""))
    (rec,) = run_bench(BenchPlan.make(True, ["compile-all"]))["cases"]  # no profile written
    assert rec["error"].startswith("compile-all: no readable profile") and "\n" not in rec["error"]


def test_under_load_record_is_the_ratio_of_the_medians() -> None:
    threads = {"numba_threads": 2, "threading_layer": "omp"}
    rec = under_load_record("aoc-step", 4, "gaussian_mixture", [1.0, 2.0, 9.0], [5.0, 6.0, 4.0],
                            2, threads)  # fmt: skip
    assert (rec["case"], rec["of"], rec["n"], rec["density"]) == (
        "under-load", "aoc-step", 4, "gaussian_mixture"
    )  # fmt: skip
    assert (rec["quiet_median_s"], rec["median_s"], rec["min_s"], rec["max_s"]) == (2, 5, 4, 6)
    assert (rec["ratio"], rec["target_ratio"], rec["met"]) == (2.5, 3.0, True)
    assert (rec["busy"], rec["numba_threads"], rec["threading_layer"]) == (2, 2, "omp")
    assert under_load_record("cells", 1000, "uniform", [1.0], [3.0], 2, threads)["met"] is True
    assert under_load_record("cells", 1000, "uniform", [1.0], [3.01], 2, threads)["met"] is False


def _gone(pid: int) -> bool:
    """No such process, or a zombie (ended, not yet reaped by whoever adopted it)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] == "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads /proc")
def test_busy_processes_spin_while_timed_and_are_gone_after() -> None:
    with busy_processes(2) as procs:
        pids = [p.pid for p in procs]
        assert len(procs) == 2 and all(p.poll() is None for p in procs)
        quiet, loaded = quiet_and_loaded(lambda: sum(range(100)), 3, 1, 0.0, 1)
    assert (len(quiet), len(loaded)) == (3, 3)
    assert all(p.returncode is not None for p in procs) and all(map(_gone, pids))
    with pytest.raises(KeyboardInterrupt), busy_processes(1) as procs:  # Ctrl-C in the body
        raise KeyboardInterrupt
    assert procs[0].returncode is not None and _gone(procs[0].pid)


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads /proc")
def test_a_busy_process_ends_itself_once_its_parent_is_gone() -> None:
    """A bench killed outright (no ``finally``) leaves no busy process spinning."""
    code = (
        "import os; from anchorcov.bench import busy_processes; "
        "procs = busy_processes(1).__enter__(); print(procs[0].pid, flush=True); os._exit(0)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    pid = int(done.stdout.split()[-1])
    deadline = time.monotonic() + 30.0  # a bound, not a timing: it ends within 0.1 s unloaded
    while not _gone(pid) and time.monotonic() < deadline:
        time.sleep(0.02)
    if not _gone(pid):
        os.kill(pid, 9)
        pytest.fail("the orphaned busy process kept spinning")


def test_table_rows_of_the_new_cases(tmp_path: Path) -> None:
    threads = {"numba_threads": 2, "threading_layer": "workqueue"}
    report = _report()
    report["cases"] += [
        under_load_record("aoc-step", 4, "gaussian_mixture", [30e-6], [60e-6], 2, threads),
        under_load_record("cells", 1000, "uniform", [1e-3], [4e-3], 2, threads),
        dict(_record("first-run", None, None, [10.0, 12.0, 30.0]), scenario="small"),
        compile_record(_profile(), 14.0),
        error_record("first-run-gauss", "`anchorcov run dynamic-density …` failed (exit 1): x"),
    ]
    rows = table_rows(report)
    assert all(len(r) == 8 for r in rows)
    by = {r[0]: r for r in rows}
    assert by["under-load aoc-step"] == ["under-load aoc-step", "4", "gaussian_mixture",
                                         "60.0 µs", "60.0 µs", "60.0 µs", "1",
                                         "×2.00 of quiet 30.0 µs, ≤ ×3 ✓"]  # fmt: skip
    assert by["under-load cells"][7] == "×4.00 of quiet 1.00 ms, ≤ ×3 ✗"
    assert by["under-load numba"][2] == "2 threads, workqueue"
    assert [r[0] for r in rows].count("under-load numba") == 1
    assert by["first-run"][2:] == ["small", "12.00 s", "10.00 s", "30.00 s", "3", "≤ 20.00 s ✓"]
    i = next(k for k, r in enumerate(rows) if r[0] == "compile-all")
    assert rows[i][2:4] == ["CPU", "40.00 s"] and rows[i][7] == "≤ 60.00 s CPU ✓"
    assert rows[i + 1][0] == "compile-all wall" and rows[i + 1][3] == "12.50 s"
    kernels = rows[i + 2 : i + 12]
    assert [r[0] for r in kernels][:2] == ["  anchorcov.geometry.k11", "  anchorcov.geometry.k08"]
    assert kernels[0][2:4] == ["3 signatures", "48.00 ms"]
    assert by["first-run-gauss"][3] == "error" and by["first-run-gauss"][7].startswith("✗ `")
    assert [s["case"] for s in report["slopes"]] == ["aoc-step"]
    files = write(report, tmp_path)  # the plot leaves the new cases out
    saved = json.loads(files[0].read_text())["cases"]
    assert saved[-2]["top_kernels"][0]["kernel"] == "anchorcov.geometry.k11"


def test_only_accepts_the_new_cases(monkeypatch, tmp_path: Path, capsys) -> None:
    """``bench --only`` with every new name, the cases replaced by stand-ins (the real ones take
    minutes): each is dispatched once with the plan's repetitions, in the order given."""
    calls: list[tuple] = []
    threads = {"numba_threads": 1, "threading_layer": None}

    def under_load(runs, budget_s):
        calls.append(("under-load", runs))
        return [under_load_record("aoc-step", 4, "gaussian_mixture", [1.0], [2.0], 2, threads)]

    def first_run(case, runs):
        calls.append((case, runs))
        return [dict(_record(case, None, None, [5.0] * runs), scenario=FIRST_RUNS[case][1])]

    def compile_all():
        calls.append(("compile-all",))
        return [compile_record(_profile())]

    monkeypatch.setattr(bench, "bench_under_load", under_load)
    monkeypatch.setattr(bench, "bench_first_run", first_run)
    monkeypatch.setattr(bench, "bench_compile_all", compile_all)
    names = ["compile-all", "first-run-gauss", "under-load", "first-run"]
    assert main(["bench", "--quick", "--json", "--out", str(tmp_path), "--only", *names]) == 0
    report = json.loads(capsys.readouterr().out)
    assert calls == [("compile-all",), ("first-run-gauss", 1), ("under-load", 5), ("first-run", 1)]
    assert [c["case"] for c in report["cases"]] == names
    calls.clear()
    assert main(["bench", "--out", str(tmp_path), "--only", "first-run", "under-load"]) == 0
    assert calls == [("first-run", 3), ("under-load", 21)]
    out = capsys.readouterr().out
    assert "first-run" in out and "under-load numba" in out


def test_a_failed_case_makes_the_bench_exit_1_after_writing_everything(
    monkeypatch, tmp_path: Path, capsys
) -> None:
    """A failing case is an error record, the report is still written, and the exit status is
    1 (0 only when every case ran), with one line naming the failed case after the table."""
    monkeypatch.setattr(bench, "_timed_child", lambda args, env, timeout=0.0: (1.0, 1, "a\nboom\n"))
    assert main(["bench", "--quick", "--out", str(tmp_path), "--only", "first-run"]) == 1
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == "anchorcov: bench: 1 case(s) failed: first-run"
    (case,) = json.loads((tmp_path / "bench.json").read_text())["cases"]
    assert "boom" in case["error"]
    assert main(["bench", "--quick", "--json", "--out", str(tmp_path), "--only", "first-run"]) == 1


def test_an_unknown_case_lists_the_new_ones(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["bench", "--only", "first_run"])
    err = capsys.readouterr().err
    assert "unknown case 'first_run'" in err
    assert "under-load, first-run, first-run-gauss, compile-all" in err


def test_the_safety_case_reports_its_ratio_to_the_unfiltered_step_and_its_slope() -> None:
    """``safety`` rows: the filtered median against the unfiltered one of the same team (the
    target ×2 only at N = 50), the time per robot, and a slope over N ≥ 200 like the step cases."""
    from anchorcov.bench import SAFETY_RATIO_AT, safety_record

    rows = [
        safety_record(n, [3e-6 * n, 4e-6 * n, 5e-6 * n], [1e-6 * n] * 3, "batched")
        for n in (4, SAFETY_RATIO_AT, 200, 1000)
    ]
    at50 = rows[1]
    assert at50["ratio"] == pytest.approx(4.0) and at50["met"] is False
    assert at50["per_robot_s"] == pytest.approx(4e-6) and at50["target_ratio"] == 2.0
    assert "met" not in rows[0] and "target_ratio" not in rows[2]
    (slope,) = slopes(rows)
    assert slope["case"] == "safety" and slope["slope"] == pytest.approx(1.0)
    report = {"cases": rows, "slopes": [slope]}
    row50 = next(r for r in table_rows(report) if r[:2] == ["safety", "50"])
    assert row50[7] == "×4.00 of unfiltered 50.0 µs, 4.0 µs/robot, ≤ ×2 ✗"


def test_the_filtered_step_case_reports_its_ratio_to_the_unfiltered_step() -> None:
    """``aoc-kf-step`` rows: the filtered median against the unfiltered one of the same team,
    with the target ×1.1 at every N, and the table's ratio column."""
    from anchorcov.bench import ESTIMATOR_RATIO_TARGET, estimator_record

    fast = estimator_record(50, [1.0e-4, 1.05e-4, 1.2e-4], [1.0e-4] * 3, ([2.0] * 3, [1.6] * 3))
    slow = estimator_record(4, [2e-5, 3e-5, 4e-5], [2e-5] * 3)
    assert fast["ratio"] == pytest.approx(1.05) and fast["met"] is True
    assert slow["ratio"] == pytest.approx(1.5) and slow["met"] is False
    assert fast["target_ratio"] == slow["target_ratio"] == ESTIMATOR_RATIO_TARGET == 1.1
    assert fast["per_robot_s"] == pytest.approx(1.05e-4 / 50)
    row = next(r for r in table_rows({"cases": [fast, slow], "slopes": []}) if r[1] == "50")
    assert fast["exact_anchor_ratio"] == pytest.approx(1.25) and "exact_anchor_ratio" not in slow
    assert row[0] == "aoc-kf-step"
    assert row[7] == (
        "×1.05 of unfiltered 100.0 µs, 2.1 µs/robot, ×1.25 with exact detections, ≤ ×1.1 ✓"
    )
    # Beside aoc-step, before the slow cases.
    assert CASES.index("aoc-kf-step") == CASES.index("aoc-step") + 1


def test_the_filtered_step_case_steps_both_teams(monkeypatch) -> None:
    """One size, a few steps: both methods timed in every block, each its own team."""
    made: list[str] = []
    real = bench._TeamStepper

    def counting(n: int, method: str = "aoc", overrides=()) -> object:
        made.append((method, tuple(overrides)))
        return real(n, method, overrides)

    monkeypatch.setattr(bench, "_TeamStepper", counting)
    (rec,) = bench.bench_estimator(2, sizes=(4,))
    exact = ("sensors.anchor_sigma=0",)
    assert sorted(made) == [("aoc", ()), ("aoc", exact), ("aoc-kf", ()), ("aoc-kf", exact)]
    assert rec["case"] == "aoc-kf-step" and rec["n"] == 4
    assert rec["runs"] == 2  # one block per run when there are fewer runs than blocks
    assert all(np.isfinite(rec[k]) and rec[k] > 0 for k in ("ratio", "exact_anchor_ratio"))


def test_the_safety_case_times_the_filter_itself_and_gives_it_a_slope() -> None:
    """The ``safety-filter`` rows time the filter alone (``BatchedTeam.filter_commands``) at
    each step the ``safety`` row times, and get a slope of their own."""
    from anchorcov.bench import _SafeTeamStepper, bench_safety

    safe = _SafeTeamStepper(4)
    assert safe.filter_s == []  # the warm-up steps are not counted
    safe.step()
    safe.step()
    assert len(safe.filter_s) == 2 and all(t > 0 for t in safe.filter_s)
    rows = bench_safety(3, sizes=(4,))
    assert [r["case"] for r in rows] == ["safety", "safety-filter"]
    assert rows[1]["runs"] >= 3 and rows[1]["median_s"] <= rows[0]["max_s"]
    fake = [
        {"case": "safety-filter", "n": n, "density": "gaussian_mixture", "median_s": 1e-6 * n}
        for n in (200, 1000)
    ]
    (slope,) = slopes(fake)
    assert slope["case"] == "safety-filter" and slope["slope"] == pytest.approx(1.0)


def test_the_report_carries_the_machines_speed_before_and_after(
    monkeypatch, tmp_path: Path, cli_here
) -> None:
    """A shared VM's speed moves within minutes: the bench times a fixed loop before and after
    its cases, writes both in the report and prints them in the table's title."""
    calls = iter([0.31, 0.47])
    monkeypatch.setattr(bench, "speed_reference", lambda repeats=3: next(calls))
    monkeypatch.setattr(bench, "_timed_child", lambda args, env, timeout=0.0: (1.0, 1, "boom\n"))
    done = cli_here("bench", "--quick", "--only", "first-run", "--out", str(tmp_path / "b"))
    assert done.returncode == 1  # the faked child failed: an error record, exit 1
    report = json.loads((tmp_path / "b" / "bench.json").read_text())
    assert report["machine"]["speed_reference_s"] == [0.31, 0.47]
    assert "speed reference 0.31 → 0.47 s" in " ".join(done.stdout.split())


def test_the_speed_reference_is_the_best_of_its_repeats(monkeypatch) -> None:
    monkeypatch.setattr(bench, "SPEED_REFERENCE_N", 1000)
    one = _speed_reference(1)
    assert 0.0 < one < 1.0 and math.isfinite(one)
    ticks = iter([0.0, 5.0, 10.0, 12.0, 20.0, 27.0])  # loops of 5, 2 and 7 s

    class Clock:
        @staticmethod
        def perf_counter() -> float:
            return next(ticks)

    monkeypatch.setattr(bench, "time", Clock)
    assert _speed_reference(3) == 2.0
