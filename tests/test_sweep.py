"""Sweeps on disk: the results layout, resume, refusing to mix configs, executors, Ctrl-C."""

from __future__ import annotations

import csv
import io
import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psutil
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from anchorcov.cli import main
from anchorcov.experiments import load_scenario, scenario_hash, scenario_to_dict, simulate
from anchorcov.experiments import tasks as tasks_module
from anchorcov.experiments.results import STEP_SCHEMA

METHODS = ("cvt", "aoc", "aoc-nc")
ADDED = {
    "scenario",
    "point",
    "point_label",
    "overrides",
    "task_id",
    "config_hash",
    "wall_s",
    # The marker's integrity keys (results format 2).
    "results_format",
    "parquet_size",
    "parquet_sha256",
    "marker_sha256",
}


def _toml_value(value: Any) -> str:
    if isinstance(value, dict):
        return (
            "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
        )
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(value)


def _scenario_file(folder: Path, sweep: dict[str, list[Any]] | None = None, **top: Any) -> Path:
    """A scenario file of its own (the shipped ones change as the paper's experiments grow):
    the small scenario, short, without restarts and with only the given sweep."""
    data = scenario_to_dict(load_scenario("small"))
    data.update({"name": "tiny", "steps": 5, "trials": 2, **top})
    data["metrics"] = {**data["metrics"], "restarts": 0}
    data["sweep"] = sweep or {}
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += [f"[{k}]", *(f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in v.items())]
    path = folder / f"tiny-{len(list(folder.glob('tiny-*.toml')))}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    """The tiny scenario: 5 steps, 2 trials, 3 methods, one point (6 tasks)."""
    folder = tmp_path / "scenarios"
    folder.mkdir()
    return _scenario_file(folder)


def _sweep(scenario: Path, out: Path, *extra: str) -> int:
    return main(["sweep", str(scenario), "--jobs", "1", "--out", str(out), *extra])


def _files(out: Path) -> dict[str, tuple[int, int]]:
    """Every task file → (inode, mtime_ns): both change when a file is rewritten."""
    return {
        str(p.relative_to(out / "tiny" / "tasks")): (p.stat().st_ino, p.stat().st_mtime_ns)
        for p in sorted((out / "tiny" / "tasks").rglob("*"))
        if p.is_file()
    }


def _summary(path: Path) -> dict[str, Any]:
    data = json.loads(path.read_text())
    data.pop("wall_s")
    data.pop("marker_sha256")  # covers wall_s
    return data


def _csv_without_wall(path: Path) -> list[list[str]]:
    rows = list(csv.reader(io.StringIO(path.read_text())))
    drop = rows[0].index("wall_s")
    return [[cell for i, cell in enumerate(row) if i != drop] for row in rows]


def _assert_same_results(a: Path, b: Path) -> None:
    names = sorted(p.relative_to(a) for p in (a / "tiny" / "tasks").rglob("*") if p.is_file())
    assert names == sorted(
        p.relative_to(b) for p in (b / "tiny" / "tasks").rglob("*") if p.is_file()
    )
    assert names
    for name in names:
        if name.suffix == ".parquet":
            assert pq.read_table(a / name).equals(pq.read_table(b / name)), name
            assert (a / name).read_bytes() == (b / name).read_bytes(), name
        else:
            assert _summary(a / name) == _summary(b / name), name
    summary_csv = Path("tiny") / "summary.csv"
    assert _csv_without_wall(a / summary_csv) == _csv_without_wall(b / summary_csv)


def _one_line_error(text: str, needle: str) -> None:
    err = text.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert needle in err, err


def test_sweep_writes_the_layout(tiny, tmp_path, capsys):
    out = tmp_path / "results"
    assert _sweep(tiny, out, "--quiet") == 0
    assert capsys.readouterr().out == ""
    scenario = load_scenario(str(tiny))

    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["format"] == 2
    assert {"package_version", "created", "updated", "scenarios", "runs"} <= set(manifest)
    assert list(manifest)[-1] == "manifest_sha256"
    entry = manifest["scenarios"]["tiny"]
    assert entry["hash"] == scenario_hash(scenario)
    assert entry["config"] == scenario_to_dict(scenario)
    assert entry["methods"] == list(METHODS)
    assert entry["seeds"] == [0, 1]
    assert entry["points"] == [
        {"index": 0, "label": "base", "overrides": [], "hash": scenario_hash(scenario)}
    ]
    (run,) = manifest["runs"]
    assert run["scenario"] == "tiny" and run["tasks_run"] == 6 and run["tasks_skipped"] == 0
    assert run["started"] <= run["finished"]

    for method in METHODS:
        for seed in (0, 1):
            folder = out / "tiny" / "tasks" / method
            table = pq.read_table(folder / f"p0-s{seed}.parquet")
            assert table.schema.equals(STEP_SCHEMA)
            result = simulate(scenario, method, seed)
            cols = table.to_pydict()
            assert table.num_rows == 6 == result.cost.shape[0]
            assert cols["step"] == list(range(6))
            assert cols["rounds"][0] == 0 and cols["rounds"][1:] == result.rounds.tolist()
            assert cols["cost"] == result.cost.tolist()
            assert cols["regret"] == result.regret.tolist()
            assert cols["cumulative_regret"] == result.cumulative_regret.tolist()
            assert all(len(v) == 4 for k in ("x", "y", "radius", "angle") for v in cols[k])
            assert [list(p) for p in zip(cols["x"][-1], cols["y"][-1], strict=True)] == (
                result.positions[-1].tolist()
            )
            assert cols["radius"][1:] == result.boundary[:, :, 0].tolist()
            if method != "cvt":
                assert cols["radius"][0] == result.proposals[:, 0].tolist()

            summary = json.loads((folder / f"p0-s{seed}.json").read_text())
            assert {k: v for k, v in summary.items() if k not in ADDED} == result.summary()
            assert summary["task_id"] == f"tiny/{method}/p0-s{seed}"
            assert summary["scenario"] == "tiny"
            assert summary["point"] == 0 and summary["point_label"] == "base"
            assert summary["overrides"] == [] and summary["config_hash"] == scenario_hash(scenario)
            assert summary["wall_s"] >= 0

    rows = list(csv.DictReader((out / "tiny" / "summary.csv").open()))
    assert [(r["method"], r["seed"]) for r in rows] == [(m, s) for m in METHODS for s in "01"]


def test_sweep_points_are_tasks(tmp_path, capsys):
    path = _scenario_file(tmp_path, {"sensors.anchor_sigma": [0.0, 0.2]}, trials=1)
    path = path.rename(tmp_path / "pts.toml")
    out = tmp_path / "r"
    assert main(["sweep", str(path), "--jobs", "1", "--out", str(out), "--quiet"]) == 0
    entry = json.loads((out / "manifest.json").read_text())["scenarios"]["tiny"]
    assert [(p["index"], p["overrides"]) for p in entry["points"]] == [
        (0, [["sensors.anchor_sigma", 0.0]]),
        (1, [["sensors.anchor_sigma", 0.2]]),
    ]
    for point, sigma in ((0, 0.0), (1, 0.2)):
        summary = json.loads((out / "tiny" / "tasks" / "aoc" / f"p{point}-s0.json").read_text())
        assert summary["overrides"] == [["sensors.anchor_sigma", sigma]]
        assert summary["point_label"] == entry["points"][point]["label"]
        assert summary["config_hash"] == entry["points"][point]["hash"] != entry["hash"]
        point_scenario = load_scenario(str(path), ["sweep={}", f"sensors.anchor_sigma={sigma}"])
        expected = simulate(point_scenario, "aoc", 0).summary()
        assert {k: v for k, v in summary.items() if k not in ADDED} == expected
    assert len(list(csv.DictReader((out / "tiny" / "summary.csv").open()))) == 6


def test_resume_recomputes_only_unfinished_tasks(tiny, tmp_path, monkeypatch):
    calls: list[str] = []
    real = tasks_module.run_task

    def counting(task):
        calls.append(task.task_id)
        return real(task)

    monkeypatch.setattr(tasks_module, "run_task", counting)
    out = tmp_path / "a"
    assert _sweep(tiny, out, "--quiet") == 0
    assert len(calls) == 6
    before = _files(out)
    # A crash after the parquet was in place but before its marker: the task is unfinished.
    (out / "tiny" / "tasks" / "aoc" / "p0-s1.json").unlink()
    calls.clear()
    assert _sweep(tiny, out, "--quiet") == 0
    assert calls == ["tiny/aoc/p0-s1"]
    after = _files(out)
    changed = {k for k in before if before[k] != after.get(k)} | (set(after) - set(before))
    assert changed == {"aoc/p0-s1.parquet", "aoc/p0-s1.json"}

    calls.clear()
    assert _sweep(tiny, out, "--quiet") == 0
    assert calls == []
    assert _files(out) == after
    runs = json.loads((out / "manifest.json").read_text())["runs"]
    assert [(r["tasks_run"], r["tasks_skipped"]) for r in runs] == [(6, 0), (1, 5), (0, 6)]

    fresh = tmp_path / "b"
    assert _sweep(tiny, fresh, "--quiet") == 0
    _assert_same_results(out, fresh)


def test_more_trials_extend_the_same_directory(tiny, tmp_path, capsys):
    out = tmp_path / "r"
    assert _sweep(tiny, out, "--trials", "1") == 0
    assert "3 task(s) run, 0 already finished" in capsys.readouterr().out
    assert _sweep(tiny, out, "--trials", "2") == 0
    assert "3 task(s) run, 3 already finished" in capsys.readouterr().out
    # The trial count only chooses seeds, so setting it in the scenario is not another config.
    assert _sweep(tiny, out, "--set", "trials=3") == 0
    assert "3 task(s) run, 6 already finished" in capsys.readouterr().out
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scenarios"]["tiny"]["seeds"] == [0, 1, 2]
    assert manifest["scenarios"]["tiny"]["config"]["trials"] == 2
    assert len(list(csv.DictReader((out / "tiny" / "summary.csv").open()))) == 9


def test_refuses_to_mix_configurations(tiny, tmp_path, capsys):
    out = tmp_path / "r"
    assert _sweep(tiny, out, "--quiet", "--trials", "1") == 0
    before = _files(out)
    manifest = (out / "manifest.json").read_bytes()
    with pytest.raises(SystemExit) as exc:
        _sweep(tiny, out, "--set", "sensors.anchor_sigma=0", "--trials", "1")
    assert exc.value.code == 2
    _one_line_error(capsys.readouterr().err, "--out")
    assert _files(out) == before
    assert (out / "manifest.json").read_bytes() == manifest


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--jobs", "0"], "--jobs"),
        (["--trials", "0"], "--trials"),
        (["--dask", "localhost:8786"], "--dask"),
        (["--dask", "tcp://localhost:99999"], "--dask"),
        (["--dask", "tcp://127.0.0.1:8786", "--jobs", "2"], "--jobs"),
    ],
)
def test_bad_sweep_arguments(tiny, tmp_path, capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", str(tiny), "--out", str(tmp_path / "r"), *argv])
    assert exc.value.code == 2
    _one_line_error(capsys.readouterr().err, needle)
    assert not (tmp_path / "r").exists()


def test_unknown_scenario_lists_the_known_ones(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "nosuch", "--jobs", "1"])
    assert exc.value.code == 2
    _one_line_error(capsys.readouterr().err, "small")


def _cli(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "anchorcov", *argv], capture_output=True, text=True, timeout=timeout
    )


def test_unwritable_out_is_one_line_exit_2(tiny, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    proc = _cli("sweep", str(tiny), "--jobs", "1", "--out", str(blocker / "results"))
    assert proc.returncode == 2, proc.stderr
    _one_line_error(proc.stderr, "--out")
    assert proc.stdout == ""


def test_local_pool_and_dask_give_identical_results(tiny, tmp_path):
    distributed = pytest.importorskip("distributed")
    pool, remote = tmp_path / "pool", tmp_path / "dask"
    proc = _cli("sweep", str(tiny), "--jobs", "2", "--out", str(pool), "--quiet")
    assert proc.returncode == 0, proc.stderr
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        address = cluster.scheduler_address
        proc = _cli("sweep", str(tiny), "--dask", address, "--out", str(remote), "--quiet")
    assert proc.returncode == 0, proc.stderr
    _assert_same_results(pool, remote)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_stops_cleanly(tmp_path):
    out = tmp_path / "r"
    # Long enough that the sweep is still running when SIGINT arrives: 1500 tasks of 1000
    # steps (a task takes ~0.05 s or more, so finishing them all takes over a minute).
    trials = 500
    scenario = _scenario_file(tmp_path, steps=1000, trials=trials)
    argv = ["sweep", str(scenario), "--jobs", "2", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "anchorcov", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A process started with SIGINT ignored keeps ignoring it (Python then installs no
        # KeyboardInterrupt handler), and a test runner's worker may ignore it: give the
        # sweep the disposition a terminal would.
        preexec_fn=_default_sigint,
    )
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("tiny/tasks/*/*.json")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no task finished in time"
            time.sleep(0.05)
        workers = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stderr
    _one_line_error(stderr, "interrupted")
    assert stdout == ""
    _, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive
    markers = list(out.glob("tiny/tasks/*/*.json"))
    assert 0 < len(markers) < 3 * trials
    for marker in markers:
        assert marker.with_suffix(".parquet").is_file(), marker
        json.loads(marker.read_text())
    assert not list(out.rglob(".tmp-*"))
    runs = json.loads((out / "manifest.json").read_text())["runs"]
    assert runs[-1]["status"] == "interrupted"
    assert runs[-1]["tasks_run"] == len(markers)
    rows = list(csv.DictReader((out / "tiny" / "summary.csv").open()))
    assert len(rows) == len(markers)


def test_write_failure_leaves_no_finished_task(tiny, tmp_path, monkeypatch, capsys):
    """A full disk mid-sweep: one-line error, exit 2, and no task looks finished that is not."""
    from anchorcov.experiments import results as results_module

    real = results_module.os.replace
    parquets: list[str] = []

    def full_after_two(src: str, dst: str) -> None:
        # The temporary file is complete; the disk fills up as it is renamed into place.
        if str(dst).endswith(".parquet"):
            parquets.append(str(dst))
            if len(parquets) > 2:
                raise OSError(28, "No space left on device")
        real(src, dst)

    out = tmp_path / "r"
    with monkeypatch.context() as patch:
        patch.setattr(results_module.os, "replace", full_after_two)
        with pytest.raises(SystemExit) as exc:
            _sweep(tiny, out, "--quiet")
    assert exc.value.code == 2
    _one_line_error(capsys.readouterr().err, "No space left on device")
    markers = list(out.glob("tiny/tasks/*/*.json"))
    assert len(markers) == 2
    for marker in markers:
        assert marker.with_suffix(".parquet").is_file()
    assert not list(out.rglob(".tmp-*"))
    assert _sweep(tiny, out, "--quiet") == 0
    fresh = tmp_path / "fresh"
    assert _sweep(tiny, fresh, "--quiet") == 0
    _assert_same_results(out, fresh)


def test_parquet_bytes_are_deterministic():
    from anchorcov.experiments.results import parquet_bytes, step_columns, steps_table

    s = load_scenario("small", ["steps=3", "metrics.restarts=0"])
    a = parquet_bytes(steps_table(step_columns(simulate(s, "aoc", 4))))
    b = parquet_bytes(steps_table(step_columns(simulate(s, "aoc", 4))))
    assert a == b
    meta = pq.read_metadata(pa.BufferReader(a))
    assert meta.num_rows == 4


_ORPHAN_PARENT = """
import multiprocessing, os, sys, time
from concurrent.futures import ProcessPoolExecutor
from anchorcov.experiments.tasks import _init_worker

if __name__ == "__main__":
    pool = ProcessPoolExecutor(
        1, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker,
        initargs=(1,),
    )
    pid = pool.submit(os.getpid).result(timeout=60)
    pool.submit(time.sleep, 600)
    print(pid, flush=True)
    os._exit(0)  # gone without stopping its pool
"""


def test_a_pool_worker_ends_when_its_sweep_is_gone(tmp_path: Path) -> None:
    """A worker whose parent vanished (killed, or exited without stopping its pool) ends
    itself instead of running on with the parent's standard streams open."""
    script = tmp_path / "parent.py"
    script.write_text(_ORPHAN_PARENT)
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    worker = psutil.Process(int(done.stdout.split()[0]))
    deadline = time.monotonic() + 30
    while worker.is_running() and worker.status() != psutil.STATUS_ZOMBIE:
        assert time.monotonic() < deadline, "the orphaned worker is still running"
        time.sleep(0.1)


@pytest.mark.parametrize(("told", "threads"), [(None, 1), ("3", 3), ("0", 1), ("many", 1)])
def test_pool_workers_run_one_thread_unless_told(
    monkeypatch: pytest.MonkeyPatch, told: str | None, threads: int
) -> None:
    """Two workers on two cores with numba's default threads each would start four threads
    that contend; a worker runs one unless the user set NUMBA_NUM_THREADS (issue 15)."""
    from anchorcov.experiments.tasks import worker_threads

    if told is None:
        monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    else:
        monkeypatch.setenv("NUMBA_NUM_THREADS", told)
    assert worker_threads() == threads
