"""The fresh-clone cases of ``anchorcov bench`` (``anchorcov.bench_clone``): ``make`` of the
README's targets in a new clone with an empty cache, timed, with the machine's work beside it.

The real cases take minutes and the package index; here they run against a small git
repository of the test's own whose Makefile checks what a fresh clone must be (a new directory,
an empty cache, a new user's environment) and reports what it did, so that the bench's figures
are checked against the recipe's own account (its CPU seconds, its test count)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from anchorcov import bench, bench_clone
from anchorcov.bench import CASES, OPT_IN_CASES, TARGETS, BenchError, BenchPlan, table_rows
from anchorcov.bench_clone import (
    FRESH_CLONE,
    bench_fresh_clone,
    checkout_root,
    clean_env,
    cpu_times,
    speed_reference_all_cores,
)
from anchorcov.cli import main

# The recipe's checks, each exiting with its own status and line, then some CPU in a child of
# make (a Python loop that prints its own CPU seconds), then pytest's summary line.
_MAKEFILE = """\
test:
\t@echo "$(CURDIR)" >> {where}
\t@test -z "$$(ls -A $(XDG_CACHE_HOME))" || {{ echo "the cache is not empty"; exit 3; }}
\t@touch $(XDG_CACHE_HOME)/used
\t@test ! -e built || {{ echo "not a fresh clone"; exit 4; }}
\t@touch built
\t@test -z "$$PYTHONPATH$$VIRTUAL_ENV$$NUMBA_CACHE_DIR$$ANCHORCOV_X" || \\
\t  {{ echo "not a new user"; exit 5; }}
\t@test "$$KEPT" = kept || {{ echo "the user's variables lost"; exit 6; }}
\t@{python} -c "import time; sum(i * i for i in range(3_000_000)); \\
\t  print('cpu', time.process_time())" >> {where}.cpu
\t@echo "==== 7 passed in 0.12s ===="

reproduce:
\t@echo "$(CURDIR)" >> {where}

failing:
\t@echo "tests/test_x.py::test_y FAILED"
\t@echo "==== 1 failed, 6 passed in 0.2s ===="
\t@exit 1

slow:
\t@echo $$$$ > {where}.pid; exec sleep 60

leaves:
\t@sleep 60 & echo $$! > {where}.pid
\t@echo "==== 1 passed ===="
"""


def _git(*args: str, cwd: Path) -> str:
    done = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True)
    return done.stdout.strip()


@pytest.fixture
def checkout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A git repository with the recipes above, committed; the speed references replaced by
    stand-ins (the real ones take seconds each and are tested on their own below)."""
    repo = tmp_path / "repo"
    repo.mkdir()
    where = tmp_path / "where"
    (repo / "Makefile").write_text(_MAKEFILE.format(where=where, python=sys.executable))
    (repo / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    _git("init", "--quiet", cwd=repo)
    _git("add", "Makefile", "pyproject.toml", cwd=repo)
    # A user's git configuration may sign commits or lack an identity: neither is the point.
    identity = ("-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false")
    _git(*identity, "commit", "--quiet", "-m", "x", cwd=repo)
    monkeypatch.setattr(bench_clone, "speed_reference", lambda: 0.25)
    monkeypatch.setattr(bench_clone, "speed_reference_all_cores", lambda: 0.5)
    monkeypatch.setenv("PYTHONPATH", "/somewhere/src")
    monkeypatch.setenv("VIRTUAL_ENV", "/somewhere/.venv")
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/somewhere/warm")
    monkeypatch.setenv("ANCHORCOV_X", "1")
    monkeypatch.setenv("KEPT", "kept")
    return repo


def test_each_run_is_make_in_a_fresh_clone_with_an_empty_cache(checkout: Path) -> None:
    """Two runs: each in a clone of its own (the recipe refuses a used directory or cache, and
    the checkout itself is never built in), both removed afterwards; the record's CPU seconds
    hold the CPU its child reported, and the test count is pytest's line."""
    (rec,) = bench_fresh_clone("fresh-test", 2, source=checkout)
    where = checkout.parent / "where"
    clones = where.read_text().split()
    assert len(clones) == 2 and len(set(clones)) == 2
    assert not any(Path(c).exists() for c in clones)  # each clone and its cache removed
    assert not (checkout / "built").exists()
    cpu = [float(line.split()[1]) for line in Path(f"{where}.cpu").read_text().splitlines()]
    assert rec["case"] == "fresh-test" and rec["runs"] == 2 and rec["command"] == "make test"
    assert rec["commit"] == _git("rev-parse", "HEAD", cwd=checkout)
    assert rec["uncommitted_changes_left_out"] is False
    for run, child_cpu in zip(rec["each"], cpu, strict=True):
        assert run["passed"] == 7
        assert run["cpu_s"] >= child_cpu > 0.0  # make's CPU holds what its child spent
        assert run["wall_s"] > 0.0
        assert run["speed_reference_s"] == [0.25, 0.25]
        assert run["all_cores_reference_s"] == [0.5, 0.5]
    walls = sorted(r["wall_s"] for r in rec["each"])
    assert rec["median_s"] == pytest.approx(sum(walls) / 2) and rec["min_s"] == walls[0]
    assert rec["median_cpu_s"] == pytest.approx(sum(r["cpu_s"] for r in rec["each"]) / 2)
    assert rec["target_s"] == 240.0 and rec["met"] is True


def test_the_clone_is_the_committed_head(checkout: Path) -> None:
    """An uncommitted change is not what a fresh clone runs, and the record says it was left
    out; the reproduce case runs its own target."""
    (checkout / "Makefile").write_text("reproduce:\n\t@exit 9\n")
    (rec,) = bench_fresh_clone("fresh-reproduce", 1, source=checkout)
    assert rec["command"] == "make reproduce" and rec["uncommitted_changes_left_out"] is True
    assert "passed" not in rec["each"][0]
    assert rec["target_s"] == 150.0


def test_a_failed_make_is_one_line_with_what_failed(checkout: Path, monkeypatch) -> None:
    """make's own last line (``*** [Makefile:…] Error 1``) names the target, not what failed:
    the error carries the line before it, pytest's summary, and names a copy of the output."""
    monkeypatch.setitem(FRESH_CLONE, "fresh-test", "failing")
    with pytest.raises(BenchError) as info:
        bench_fresh_clone("fresh-test", 1, source=checkout)
    message = str(info.value)
    assert "\n" not in message and "`make failing` in a fresh clone of" in message
    assert "failed (exit 2): ==== 1 failed, 6 passed in 0.2s ==== (its output: " in message
    kept = Path(message.rsplit("(its output: ", 1)[1].rstrip(")"))
    try:  # the whole output kept, the failed test's line included
        assert "tests/test_x.py::test_y FAILED" in kept.read_text()
    finally:
        kept.unlink()


def _gone_within(pid: int, seconds: float) -> bool:
    """Within ``seconds``, no such process or a zombie (killed, not yet reaped by whoever
    adopted it: the recipe's shell is gone)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            return True
        if stat.rsplit(")", 1)[1].split()[0] in ("Z", "X"):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads /proc")
def test_a_make_past_its_time_is_killed_with_its_children(checkout: Path, monkeypatch) -> None:
    """The recipe records its pid, then sleeps for a minute: past the limit, make and the sleep
    are killed. The limit leaves a machine that runs the whole suite beside this test time to
    start the recipe."""
    monkeypatch.setitem(FRESH_CLONE, "fresh-test", "slow")
    with pytest.raises(BenchError, match="did not finish in time") as info:
        bench_fresh_clone("fresh-test", 1, source=checkout, timeout=3.0)
    Path(str(info.value).rsplit("(its output: ", 1)[1].rstrip(")")).unlink()
    recorded = (checkout.parent / "where.pid").read_text().strip()
    assert recorded, "the recipe did not start within the limit"
    assert _gone_within(int(recorded), 5.0)


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads /proc")
def test_what_a_target_leaves_running_ends_with_it(checkout: Path, monkeypatch) -> None:
    monkeypatch.setitem(FRESH_CLONE, "fresh-test", "leaves")
    (rec,) = bench_fresh_clone("fresh-test", 1, source=checkout)
    assert rec["each"][0]["passed"] == 1
    pid = int((checkout.parent / "where.pid").read_text())
    assert _gone_within(pid, 5.0)


def test_the_checkout_is_found_from_the_package_and_refused_elsewhere(tmp_path: Path) -> None:
    root = checkout_root()
    assert (root / "Makefile").is_file() and (root / "src" / "anchorcov").is_dir()
    with pytest.raises(BenchError, match="need the git checkout anchorcov runs from"):
        checkout_root(tmp_path / "site-packages" / "anchorcov" / "bench_clone.py")
    with pytest.raises(BenchError, match=r"`git rev-parse HEAD` failed \(exit \d+\)"):
        bench_fresh_clone("fresh-test", 1, source=tmp_path)  # not a repository


def test_a_new_users_environment(tmp_path: Path) -> None:
    venv_bin = str(Path(sys.prefix, "bin"))
    base = {
        "PATH": os.pathsep.join([venv_bin, "/usr/bin", "/bin"]),
        "PYTHONPATH": "/wt/src", "VIRTUAL_ENV": sys.prefix, "NUMBA_CACHE_DIR": "/warm",
        "ANCHORCOV_COMPILE_LOG": "/log", "MAKEFLAGS": "-j8", "MAKELEVEL": "1",
        "XDG_CACHE_HOME": "/old", "HOME": "/home/u", "PIP_INDEX_URL": "https://index.example",
    }  # fmt: skip
    env = clean_env(tmp_path, base)
    in_venv = sys.prefix != sys.base_prefix
    path = "/usr/bin" + os.pathsep + "/bin" if in_venv else base["PATH"]
    assert env == {"PATH": path, "XDG_CACHE_HOME": str(tmp_path), "HOME": "/home/u",
                   "PIP_INDEX_URL": "https://index.example"}  # fmt: skip
    assert base["PYTHONPATH"] == "/wt/src"  # the caller's mapping is left alone


def test_the_machines_shares_over_a_run() -> None:
    assert bench_clone._shares((1000, 10, 500), (2000, 30, 600)) == {"steal": 0.02, "busy": 0.9}
    assert bench_clone._shares(None, (2000, 30, 600)) == {"steal": None, "busy": None}
    ticks = cpu_times()
    if sys.platform.startswith("linux"):
        assert ticks is not None and ticks[0] >= ticks[1] + ticks[2] and ticks[0] > 0
    else:
        assert ticks is None


def test_the_all_cores_reference_is_the_slowest_core(monkeypatch) -> None:
    """The loop in two processes at once (a shorter one than the bench's): the slower one's
    best of 3, in seconds; a child that fails is one line."""
    both = speed_reference_all_cores(2, n=200_000)
    assert 0.0 < both < 30.0
    monkeypatch.setattr(bench_clone, "_ALL_CORES_CODE", "raise SystemExit(1)")
    with pytest.raises(BenchError, match="all-cores speed reference failed"):
        speed_reference_all_cores(2, n=10)


def test_the_cases_are_opt_in_and_run_by_only(monkeypatch, tmp_path: Path, capsys) -> None:
    """Not in the default set; ``--only`` runs them with the plan's repetitions (3, quick 1),
    and the table shows the CPU seconds beside the wall time's target."""
    assert set(OPT_IN_CASES) == set(FRESH_CLONE) and not set(OPT_IN_CASES) & set(CASES)
    assert not set(OPT_IN_CASES) & set(BenchPlan.make(False).cases)
    assert TARGETS[("fresh-reproduce", None, None)] == 150.0
    assert TARGETS[("fresh-test", None, None)] == 240.0
    calls: list[tuple[str, int]] = []

    def fresh(case: str, runs: int) -> list[dict]:
        calls.append((case, runs))
        rec = bench._record(case, None, None, [200.0] * runs)
        return [dict(rec, scenario="fresh clone", median_cpu_s=400.0)]

    monkeypatch.setattr(bench_clone, "bench_fresh_clone", fresh)
    monkeypatch.setattr(bench, "speed_reference", lambda: 0.25)  # seconds each, not the point
    argv = ["bench", "--json", "--out", str(tmp_path), "--only", "fresh-test", "fresh-reproduce"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert calls == [("fresh-test", 3), ("fresh-reproduce", 3)]
    assert [c["case"] for c in report["cases"]] == ["fresh-test", "fresh-reproduce"]
    rows = table_rows(report)
    assert rows[0][:4] == ["fresh-test", "", "fresh clone", "200.00 s"]
    assert rows[0][-1] == "CPU 400.00 s, ≤ 240.00 s ✓"
    calls.clear()
    assert main(["bench", "--quick", "--out", str(tmp_path), "--only", "fresh-test"]) == 0
    assert calls == [("fresh-test", 1)]


def test_a_fresh_case_that_fails_is_an_error_record(monkeypatch, tmp_path: Path, capsys) -> None:
    def fails(case: str, runs: int) -> list[dict]:
        raise BenchError("`make test` in a fresh clone of abc1234 failed (exit 2): 1 failed")

    monkeypatch.setattr(bench_clone, "bench_fresh_clone", fails)
    monkeypatch.setattr(bench, "speed_reference", lambda: 0.25)
    assert main(["bench", "--quick", "--out", str(tmp_path), "--only", "fresh-test"]) == 1
    (case,) = json.loads((tmp_path / "bench.json").read_text())["cases"]
    assert case["met"] is False and "1 failed" in case["error"]
    assert "fresh-test" in capsys.readouterr().err
