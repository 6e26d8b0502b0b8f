"""``anchorcov warm`` and the first-use notice (issue 15): what is compiled ahead, and when the
command line says that it is about to compile."""

from __future__ import annotations

import io
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from anchorcov import _compile_lock, _jitcache, _terminal, cli, warm
from anchorcov.experiments.config import list_scenarios, loading

_SCENARIOS = Path(loading.__file__).resolve().parents[1] / "scenarios"

# -- what warm compiles --------------------------------------------------------------------------


def test_every_shipped_scenario_and_method_is_warmed_on_every_path() -> None:
    todo = warm.workloads(bench=True)
    base = {(w.scenario, w.method, w.path) for w in todo if w.overrides == warm.CUT}
    expected = {(s, m, p) for s in list_scenarios() for m in warm.METHODS for p in warm.PATHS}
    assert base == expected
    assert {w.scenario for w in todo if w.path == "bench"} == {"cells", "aoc-step", "cvt-step"}
    # Without --bench: what reproduce can use, the same runs without the bench's set-ups.
    assert warm.workloads() == [w for w in todo if w.path != "bench"]
    # Every run is cut short by the overrides a user would type, and they still validate.
    from anchorcov.experiments.config import load_scenario

    # One workload for the density kernels of every kind, last (run_warm moves it forward).
    assert [w.path for w in todo].count(warm.DENSITY) == 1 and todo[-1].path == warm.DENSITY
    for w in todo:
        if w.path not in ("bench", warm.DENSITY):
            assert w.overrides[: len(warm.CUT)] == warm.CUT
            s = load_scenario(w.scenario, w.overrides)
            assert s.steps == warm.STEPS and s.trials == 1


def test_the_stages_run_the_density_kernels_beside_the_first_run_and_each_kind_alone() -> None:
    """Every workload once; the density workload beside the first engine run (not beside the
    bench's cells, which compile the mixture's moments themselves); then the second workload;
    then one engine run of each density kind not yet run, each alone; the rest last."""
    from anchorcov.experiments.config import load_scenario

    def kind(w: warm.Workload) -> str:
        return load_scenario(w.scenario, w.overrides).density.kind

    for bench in (False, True):
        todo = warm.workloads(bench=bench)
        stages = warm._stages(todo)
        flat = [w for stage in stages for w in stage]
        assert sorted(flat, key=str) == sorted(todo, key=str) and len(set(flat)) == len(flat)
        runs = [w for w in todo if w.path != warm.DENSITY]
        if bench:
            assert stages[0] == [runs[0]] and stages[-1][-1].path == warm.DENSITY
        else:
            assert stages[0] == [runs[0], todo[-1]] and todo[-1].path == warm.DENSITY
        assert stages[1] == [runs[1]]
        alone = [s[0] for s in stages[2:-1]]
        assert all(len(s) == 1 and s[0].path == "engine" for s in stages[2:-1])
        engine_kinds = {kind(w) for w in runs if w.path == "engine"}
        first_two = {kind(w) for w in runs[:2] if w.path == "engine"}
        assert sorted(kind(w) for w in alone) == sorted(engine_kinds - first_two)
        assert len(stages[-1]) > 10


def test_the_density_workload_compiles_every_kind_s_moments_and_no_cell(monkeypatch) -> None:
    """It takes the moments of each shipped density kind (mixtures first) on the four quarters
    of the workspace, with and without the cost, as the metrics and the team's step do, and
    never computes a Voronoi cell (whose kernels the first run beside it compiles)."""
    import anchorcov.experiments.runner  # noqa: F401  (see below)
    import anchorcov.geometry as geometry
    from anchorcov.geometry import voronoi

    # Everything the workload imports is imported before the spies go in: a module imported
    # for the first time under them would bind a spy into its own namespace for good (the
    # metrics' module did, and a later run in the same worker called the spy).

    def no_cells(*args, **kwargs):
        raise AssertionError("the density workload computed Voronoi cells")

    monkeypatch.setattr(voronoi, "voronoi_cells_packed", no_cells)
    scenarios = warm._one_per_density_kind()
    kinds = [s.density.kind for s in scenarios]
    assert sorted(kinds) == ["gaussian_mixture", "moving_gaussian", "uniform"]
    assert kinds[-1] == "uniform" and all(s.steps == warm.STEPS for s in scenarios)
    radius = {s.density.kind: s.workspace.radius for s in scenarios}
    moments = geometry.cell_moments_packed
    seen: list[tuple[str, bool]] = []

    def spy(flat, offsets, density, about, need_cost=True):
        out = moments(flat, offsets, density, about, need_cost=need_cost)
        name = type(density).__name__
        seen.append((name, need_cost))
        assert out.mass.shape == (4,) and (out.mass > 0).all()
        if name == "Uniform":  # the quarters partition the square workspace: area (2 r*)²
            r = radius["uniform"]
            assert abs(out.mass.sum() - 4 * r * r) <= 1e-12 * r * r
        return out

    monkeypatch.setattr(geometry, "cell_moments_packed", spy)
    warm.Workload("", "", warm.DENSITY).run()
    names = ("GaussianMixture", "MovingGaussian", "Uniform")
    assert sorted(seen) == sorted((n, c) for n in names for c in (True, False))


def test_the_sweeps_reach_their_largest_team_and_their_other_settings() -> None:
    variants = {name: warm.sweep_variants(name) for name in list_scenarios()}
    assert ("robots.count=50",) in variants["scalability"]
    assert ("robots.count=5",) not in variants["scalability"]  # the base configuration
    assert ('metrics.workspace="agreed"',) in variants["small"]
    noise = [v[0] for v in variants["noise"]]
    assert "sensors.anchor_sigma=2.0" in noise
    for name, sets in variants.items():
        for v in sets:
            assert [w for w in warm.workloads() if w.scenario == name and w.overrides[4:] == v]


def test_a_new_scenario_file_is_warmed_without_a_change(tmp_path, monkeypatch) -> None:
    """The workloads come from the scenario files: one more file, with a sweep over a graph
    kind and a robot count, is covered on every path and method, and its sweep adds the ring
    graph and the largest team (not the middle count, nor the base's)."""
    text = (_SCENARIOS / "small.toml").read_text(encoding="utf-8")
    text = re.sub(r'(?m)^name = "small"', 'name = "extra"', text)
    text = re.sub(r"(?ms)^\[sweep\].*", "", text)
    text += '[sweep]\n"network.graph" = ["complete", "ring"]\n"robots.count" = [4, 8, 12]\n'
    extra = tmp_path / "extra.toml"
    extra.write_text(text, encoding="utf-8")
    shipped = loading._scenario_files()
    monkeypatch.setattr(loading, "_scenario_files", lambda: {**shipped, "extra": extra})
    assert "extra" in list_scenarios()
    todo = [w for w in warm.workloads() if w.scenario == "extra"]
    base = {(w.method, w.path) for w in todo if w.overrides == warm.CUT}
    assert base == {(m, p) for m in warm.METHODS for p in warm.PATHS}
    swept = {w.overrides[len(warm.CUT) :] for w in todo if w.overrides != warm.CUT}
    assert swept == {
        ('network.graph="ring"', "robots.count=4"),
        ('network.graph="complete"', "robots.count=12"),
    }
    assert all(w.path == "engine" for w in todo if w.overrides != warm.CUT)


def test_ends_keeps_both_ends_of_numbers_and_every_other_value() -> None:
    assert warm._ends([5, 10, 50, 20]) == [5, 50]
    assert warm._ends([0.0, 0.25, 2.0]) == [0.0, 2.0]
    assert warm._ends(["nominal", "agreed", "nominal"]) == ["nominal", "agreed"]
    assert warm._ends([True, False]) == [True, False]


# -- the command line ----------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["0", "x", "-3", "1025"])
def test_a_bad_jobs_value_is_one_line_and_exit_2(value, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["warm", "--jobs", value])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("anchorcov: error: argument --jobs: must be an integer in [1, 1024]")
    assert repr(value) in err


def test_a_profile_in_no_directory_is_refused_before_anything_runs(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["warm", "--profile", str(tmp_path / "missing" / "p.json")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("anchorcov: error: --profile:"), err


# -- cold or warm ----------------------------------------------------------------------------------


def test_a_missing_or_nearly_empty_cache_is_cold(tmp_path) -> None:
    cache = tmp_path / "cache"
    assert _jitcache.is_cold(cache)
    cache.mkdir()
    assert _jitcache.is_cold(cache)
    folder = cache / "geometry_1a2b"  # numba nests its files in a folder per source folder
    folder.mkdir()
    (folder / "voronoi.cells-12.py311.nbi").write_bytes(b"")
    (folder / "voronoi.cells-12.py311.1.nbc").write_bytes(b"x" * 10)
    assert _jitcache.is_cold(cache) and _jitcache.index_files(cache) == 1
    for i in range(_jitcache._WARM_INDEXES):
        (folder / f"k{i}-1.py311.nbi").write_bytes(b"")
    assert not _jitcache.is_cold(cache)
    assert warm.cache_bytes(cache) == 10


def test_the_cache_directory_is_the_one_numba_is_pointed_at(tmp_path, monkeypatch) -> None:
    import anchorcov

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    digest = _jitcache.source_digest(Path(anchorcov.__file__).parent)
    assert _jitcache.cache_dir() == tmp_path / "anchorcov" / "numba" / digest
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert _jitcache.cache_dir() == tmp_path / "mine"


class _Tty(io.StringIO):
    """A terminal's stderr: it says it is one, and tells the test of its first write."""

    def __init__(self) -> None:
        super().__init__()
        self.written = threading.Event()

    def isatty(self) -> bool:
        return True

    def write(self, text: str) -> int:
        n = super().write(text)
        self.written.set()
        return n


@pytest.mark.parametrize(
    ("argv", "terminal", "cold", "shown"),
    [
        (["run", "small"], True, True, True),
        (["run", "small", "--quiet"], True, True, False),
        (["run", "small"], False, True, False),
        (["run", "small"], True, False, False),
        (["sweep", "small"], True, True, True),
        (["sweep", "small", "--quiet"], True, True, False),
        (["sweep", "small", "--dask", "tcp://127.0.0.1:8786"], True, True, False),
        (["bench", "--quick"], True, True, True),
        (["list"], True, True, False),
        (["warm"], True, True, False),
    ],
)
def test_the_notice_is_for_a_terminal_a_cold_cache_and_a_simulating_command(
    argv, terminal, cold, shown, monkeypatch
) -> None:
    stream = _Tty() if terminal else io.StringIO()
    monkeypatch.setattr(sys, "stderr", stream)
    monkeypatch.setattr(_terminal, "_columns", lambda stream: 200)
    monkeypatch.setattr(_jitcache, "is_cold", lambda directory=None: cold)
    args = cli._build_parser().parse_args(argv)
    with cli._first_use(args) as spinner:
        assert (spinner is not None) == shown
        if shown:
            assert stream.written.wait(10)
    text = stream.getvalue()
    if shown:
        assert text.startswith("\ranchorcov: compiling kernels for first use (one time, about ")
        assert "`anchorcov warm` does it ahead)" in text
        assert text.endswith(_terminal._ERASE)
    else:
        assert text == ""


def _notice(monkeypatch) -> tuple[_Tty, io.StringIO]:
    err, out = _Tty(), io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    monkeypatch.setattr(sys, "stdout", out)
    monkeypatch.setattr(_terminal, "_columns", lambda stream: 200)
    return err, out


def test_the_spinner_stops_and_erases_its_line_before_the_first_output(monkeypatch) -> None:
    err, out = _notice(monkeypatch)
    with _terminal.first_use_notice(True) as spinner:
        assert spinner is not None
        assert err.written.wait(10)
        print('{"method": "aoc"}')  # --json's first line, on stdout
        spinner.thread.join(10)
        assert not spinner.thread.is_alive()
        after = err.getvalue()
        assert after.endswith(_terminal._ERASE)
    assert err.getvalue() == after  # nothing more from the notice
    assert out.getvalue() == '{"method": "aoc"}\n'  # stdout holds the output alone
    assert sys.stdout is out and sys.stderr is err  # the streams are given back


def test_an_error_or_interruption_leaves_no_half_line(monkeypatch) -> None:
    err, _ = _notice(monkeypatch)
    with _terminal.first_use_notice(True, keep_on_stderr=True):
        assert err.written.wait(10)
        print("anchorcov: error: small: steps: must be ≥ 1", file=sys.stderr)
    assert err.getvalue().endswith(
        _terminal._ERASE + "anchorcov: error: small: steps: must be ≥ 1\n"
    )
    err, _ = _notice(monkeypatch)
    with pytest.raises(KeyboardInterrupt), _terminal.first_use_notice(True) as spinner:
        assert err.written.wait(10)
        raise KeyboardInterrupt
    assert spinner is not None
    spinner.thread.join(10)
    assert not spinner.thread.is_alive() and err.getvalue().endswith(_terminal._ERASE)
    assert sys.stderr is err


def test_other_output_on_stderr_keeps_the_notice_as_a_line_above_it(monkeypatch) -> None:
    """bench's case lines and a sweep's progress bar come while compiling goes on: the notice
    stays, finished as a line of its own, spinner gone."""
    err, _ = _notice(monkeypatch)
    with _terminal.first_use_notice(True, keep_on_stderr=True):
        assert err.written.wait(10)
        print("bench: cells …", file=sys.stderr)
    lines = err.getvalue().split("\n")
    assert lines[-2:] == ["bench: cells …", ""]
    assert lines[-3].endswith(_terminal._ERASE + _terminal.first_use_line())
    # On a narrow terminal the spinning line is the short form; the line it leaves is whole.
    err, _ = _notice(monkeypatch)
    monkeypatch.setattr(_terminal, "_columns", lambda stream: 80)
    with _terminal.first_use_notice(True, keep_on_stderr=True):
        assert err.written.wait(10)
        print("tasks 0/6", file=sys.stderr)
    text = err.getvalue()
    assert _terminal.first_use_line(hint=False) + " " in text
    assert text.endswith(_terminal._ERASE + _terminal.first_use_line() + "\ntasks 0/6\n")


@pytest.mark.parametrize("columns", [200, 80, 40])
def test_the_notice_fits_the_terminal_on_one_line(columns, monkeypatch) -> None:
    """A wrapped line cannot be redrawn in place: 80 columns get the words without the hint,
    fewer a cut."""
    monkeypatch.setattr(_terminal, "_columns", lambda stream: columns)
    full, short = _terminal.first_use_line(), _terminal.first_use_line(hint=False)
    spinner = _terminal.Spinner(full, io.StringIO(), short)
    assert len(spinner.text) + 2 <= columns
    assert spinner.text == {200: full, 80: short}.get(columns, spinner.text)
    assert spinner.text.startswith("anchorcov: compiling kernels")


# -- end to end ------------------------------------------------------------------------------------


def _warm(*args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "anchorcov", "warm", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_warm_writes_its_profile_and_a_second_warm_compiles_nothing(tmp_path) -> None:
    """Into the cache the rest of the suite uses (the Makefile fills it; on an empty one the
    first warm costs the one cold compile, and a second warm runs): on a full cache a warm
    finds everything there."""
    first = tmp_path / "first.json"
    done = _warm("--jobs", "2", "--profile", str(first), timeout=1500)
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    line = done.stdout.strip()
    assert re.fullmatch(
        r"compiled \d+ kernels in [\d.]+ s \([\d.]+ s of CPU, 2 workers\); cache: .+, [\d.]+ [kM]B",
        line,
    ), line
    profile = json.loads(first.read_text())
    assert set(profile) == {"wall_s", "cpu_s", "jobs", "kernels"}
    assert profile["jobs"] == 2 and profile["wall_s"] > 0 and profile["cpu_s"] > 0
    for k in profile["kernels"]:
        assert {"kernel", "signature", "inclusive_s", "exclusive_s", "worker"} <= set(k)
        assert 0 <= k["exclusive_s"] <= k["inclusive_s"] and k["worker"] in (0, 1)
    if len(profile["kernels"]) <= 2:
        # The cache was full already (`make` warms it before the tests): this warm found
        # everything there, which is what a second one is for. Not run again: it loads every
        # workload's kernels in two workers, some 12 s of CPU for nothing new.
        return
    second = tmp_path / "second.json"
    done = _warm("--jobs", "2", "--quiet", "--profile", str(second), timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "" and done.stderr == ""
    again = json.loads(second.read_text())
    assert len(again["kernels"]) <= 2, [k["kernel"] for k in again["kernels"]]


def test_ctrl_c_ends_warm_and_its_workers_with_one_line() -> None:
    psutil = pytest.importorskip("psutil")
    proc = subprocess.Popen(
        [sys.executable, "-m", "anchorcov", "warm", "--jobs", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )
    parent = psutil.Process(proc.pid)
    workers: list[psutil.Process] = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(workers) < 2 and proc.poll() is None:
        workers = [c for c in parent.children() if "spawn_main" in " ".join(c.cmdline())]
        time.sleep(0.05)
    assert len(workers) == 2, "the pool never started"
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole group
    _, err = proc.communicate(timeout=60)
    _, alive = psutil.wait_procs(workers, timeout=30)
    assert not alive, alive
    assert proc.returncode == 130, err
    assert err.strip() == "anchorcov: interrupted", err


# -- compiling ahead of a first run ----------------------------------------------------------------


def _load(name: str):
    from anchorcov.experiments.config import load_scenario

    return load_scenario(name)


def test_ahead_jobs_are_a_mixtures_uncached_kernels_and_a_cold_caches_steps(tmp_path, monkeypatch):
    """A helper only with a second core; its ``density`` job only for a Gaussian mixture
    (moving or not) whose kernels are not in this version's cache (nor numba's fallback beside
    the sources); its ``steps`` job only while the cache is cold and compiles are locked."""
    cache = tmp_path / "cache"
    cache.mkdir()
    monkeypatch.setattr(_jitcache, "cache_dir", lambda package=None: cache)
    monkeypatch.setattr(_jitcache, "__file__", str(tmp_path / "pkg" / "_jitcache.py"))
    swap, moving, small = _load("swap"), _load("dynamic-density"), _load("small")
    assert warm.ahead_jobs(swap, cores=2) == warm.ahead_jobs(moving, cores=2) == warm.AHEAD_JOBS
    assert warm.ahead_jobs(small, cores=2) == ("steps",)  # uniform: no density kernels
    assert warm.ahead_jobs(swap, cores=1) == ()
    folder = cache / "gaussian_58e51d"  # numba nests its files in a folder per source folder
    folder.mkdir()
    (folder / "mixture._mixture_core-269.py311.nbi").write_bytes(b"")
    assert warm.ahead_jobs(swap, cores=2) == ("steps",)
    for k in range(5):  # a warm cache: the steps are there (or compile in the run as before)
        (folder / f"other-{k}.py311.nbi").write_bytes(b"")
    assert warm.ahead_jobs(swap, cores=2) == () == warm.ahead_jobs(small, cores=2)
    (folder / "mixture._mixture_core-269.py311.nbi").unlink()
    assert warm.ahead_jobs(swap, cores=2) == ("density",)
    monkeypatch.setattr(_compile_lock, "install", lambda: False)
    for k in range(5):
        (folder / f"other-{k}.py311.nbi").unlink()
    assert warm.ahead_jobs(small, cores=2) == ()  # unlocked, the helper would duplicate


def test_the_helper_compiles_beside_the_block_and_is_gone_after_it(monkeypatch, capfd):
    """Started for a mixture on a cache without its kernels (here: said to be without them): a
    process of its own while the block runs, which compiles (or, on the suite's full cache,
    loads) the density's kernels and exits 0, silently; ended and reaped when the block ends
    first, normally or by an exception; none when it is not worth it."""
    monkeypatch.setattr(warm, "ahead_jobs", lambda s, cores=None: warm.AHEAD_JOBS)
    s = _load("swap")
    with warm.compiling_ahead(s, ["aoc"]) as helper:
        assert helper is not None and helper.pid != os.getpid()
        assert helper.wait(timeout=600) == 0  # its workload ran to the end
    with warm.compiling_ahead(s) as early:
        assert early is not None
    assert early.returncode is not None  # ended (or done) and reaped with the block
    with pytest.raises(RuntimeError), warm.compiling_ahead(s) as failed:
        raise RuntimeError("the run failed")
    assert failed is not None and failed.returncode is not None
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    monkeypatch.setattr(warm, "ahead_jobs", lambda s, cores=None: ())
    with warm.compiling_ahead(s) as none:
        assert none is None


def test_the_helper_ends_itself_once_the_process_it_helps_is_gone() -> None:
    """The pid it is given, watched: here one that has ended already (as after an ``os._exit``
    while the helper was still starting). Waiting for its scenario, it ends within seconds."""
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    helper = subprocess.Popen(
        [sys.executable, "-c", warm._AHEAD_CODE, str(gone.pid)],
        stdin=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        assert helper.wait(timeout=60) == 1
    finally:
        helper.kill()
        helper.wait()
        assert helper.stdin is not None
        helper.stdin.close()


@pytest.mark.parametrize("name", ["swap", "dynamic-density"])
def test_the_helper_s_scenario_survives_the_trip_and_its_workload_runs(name) -> None:
    """What the helper does, here, with nothing suppressed: the scenario from its JSON, then
    the density workload and the team's first steps (a failure there would only be an exit
    status in the helper)."""
    from anchorcov.experiments.config import scenario_from_dict, scenario_to_dict

    s = _load(name)
    again = scenario_from_dict(json.loads(json.dumps(scenario_to_dict(s))))
    assert again == s
    warm._density_moments(again)
    warm._team_steps(again, ["cvt", "aoc"])


def test_ahead_is_not_worth_it_for_a_cache_nobody_may_write(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(_jitcache, "cache_dir", lambda package=None: tmp_path / "a" / "b")
    monkeypatch.setattr(_jitcache, "__file__", str(tmp_path / "pkg" / "_jitcache.py"))
    assert warm.ahead_jobs(_load("swap"), cores=2)  # tmp_path, the nearest existing one
    monkeypatch.setattr(warm.os, "access", lambda path, mode: False)
    assert warm.ahead_jobs(_load("swap"), cores=2) == ()


def test_stages_keep_duplicates_and_a_workload_that_does_not_load() -> None:
    todo = warm.workloads()
    broken = warm.Workload("no-such-scenario", "aoc", "engine", warm.CUT)
    mine = [*todo[:3], todo[2], broken]
    flat = [w for stage in warm._stages(mine) for w in stage]
    assert sorted(flat, key=str) == sorted(mine, key=str)
    assert warm._stages(mine)[-1][-1] == broken  # with the rest: its worker reports it


def test_run_compiles_a_mixture_ahead_and_its_results_do_not_depend_on_it(monkeypatch, cli_here):
    """`run` takes the helper for its scenario; what it prints is the same with and without it
    (the helper's output never reaches the run's)."""
    seen: list[str] = []
    real = warm.compiling_ahead

    def spy(s, methods=()):
        seen.append(s.name)
        return real(s, methods)

    monkeypatch.setattr(warm, "compiling_ahead", spy)
    args = ("run", "swap", "--method", "aoc", "--trials", "1", "--set", "steps=3", "--json")
    monkeypatch.setattr(warm, "ahead_jobs", lambda s, cores=None: warm.AHEAD_JOBS)
    helped = cli_here(*args)
    monkeypatch.setattr(warm, "ahead_jobs", lambda s, cores=None: ())
    alone = cli_here(*args)
    assert helped.returncode == alone.returncode == 0, helped.stderr + alone.stderr
    assert seen == ["swap", "swap"]
    strip = [json.loads(line) for line in helped.stdout.splitlines()]
    again = [json.loads(line) for line in alone.stdout.splitlines()]
    for row in strip + again:
        row.pop("wall_s", None)
    assert strip == again


def test_the_summary_counts_distinct_signatures_and_names_its_workers() -> None:
    from anchorcov.warm import WarmReport

    twice = [{"kernel": "k", "signature": "(int64,)"}] * 2 + [{"kernel": "k", "signature": "()"}]
    one = WarmReport(1.25, 2.5, 1, twice).summary()
    assert one.startswith("compiled 2 kernels in 1.2 s (2.5 s of CPU, 1 worker); cache: "), one
    assert "(0.0 s of CPU, 2 workers)" in WarmReport(0.0, 0.0, 2).summary()
