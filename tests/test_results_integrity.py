"""Results that are wrong but look finished (issue 13, group 1): every damaged, swapped, edited
or foreign file of a results directory is recomputed by the next sweep, or refused in one line
(exit 2), and never read as a finished result by a sweep, ``summary.csv``, the figures or the
report."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from anchorcov.cli import main
from anchorcov.experiments import load_scenario, scenario_to_dict
from anchorcov.experiments.config import Scenario
from anchorcov.experiments.results import (
    MARKER_KEYS,
    ResultsError,
    ResultsFileError,
    canonical_sha256,
    sealed,
)
from anchorcov.experiments.tasks import SweepReport, run_sweeps
from anchorcov.experiments.verify import verify_results
from anchorcov.reports import load_results, write_report

METHODS = ("cvt", "aoc", "aoc-nc")
SEEDS = (0, 1)
TASKS = [f"tiny/{m}/p0-s{s}" for m in METHODS for s in SEEDS]


def _toml_value(value: Any) -> str:
    if isinstance(value, dict):
        return (
            "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
        )
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(value)


def _scenario_file(folder: Path) -> Path:
    """The small scenario cut down to 3 steps, 2 trials, no restarts, no sweep: 6 fast tasks."""
    data = scenario_to_dict(load_scenario("small"))
    data.update({"name": "tiny", "steps": 3, "trials": 2, "sweep": {}})
    data["metrics"] = {**data["metrics"], "restarts": 0}
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += [f"[{k}]", *(f"{json.dumps(kk)} = {_toml_value(vv)}" for kk, vv in v.items())]
    path = folder / "tiny.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _scenario_file(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def scenario(scenario_file: Path) -> Scenario:
    return load_scenario(str(scenario_file))


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory, scenario: Scenario) -> Path:
    """A finished results directory, made once; tests damage copies of it."""
    out = tmp_path_factory.mktemp("pristine") / "out"
    (report,) = run_sweeps([scenario], out, jobs=1)
    assert report.tasks_run == len(TASKS)
    return out


@pytest.fixture
def out(pristine: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "out"
    shutil.copytree(pristine, copy)
    return copy


def _task(out: Path, name: str, suffix: str) -> Path:
    scenario, method, stem = name.split("/")
    return out / scenario / "tasks" / method / f"{stem}{suffix}"


def _sweep(scenario: Scenario, out: Path, trials: int | None = None) -> SweepReport:
    (report,) = run_sweeps([scenario], out, trials=trials, jobs=1)
    return report


def _cli_sweep(scenario_file: Path, out: Path, *extra: str) -> int:
    argv = ["sweep", str(scenario_file), "--trials", "2", "--jobs", "1", "--out", str(out)]
    return main([*argv, "--quiet", *extra])


def _refused(capsys: pytest.CaptureFixture[str], command: Callable[[], Any], needle: str) -> str:
    """``command`` exits 2 with one line on stderr (no traceback) that contains ``needle``."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        command()
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert needle in err, err
    return err


def _rows_without_wall(path: Path) -> list[list[str]]:
    rows = list(csv.reader(io.StringIO(path.read_text())))
    drop = rows[0].index("wall_s")
    return [[cell for i, cell in enumerate(row) if i != drop] for row in rows]


def _assert_like_pristine(out: Path, pristine: Path) -> None:
    """Every task verifies and holds exactly what a fresh sweep computed (determinism: the
    parquet bytes are identical; summaries differ in ``wall_s`` only)."""
    report = verify_results(out)
    assert report.ok, report.lines()
    assert sorted(t.task_id for t in report.tasks if t.ok) == sorted(TASKS)
    for name in TASKS:
        parquet = _task(out, name, ".parquet")
        assert parquet.read_bytes() == _task(pristine, name, ".parquet").read_bytes(), name
        mine, theirs = (json.loads(_task(d, name, ".json").read_text()) for d in (out, pristine))
        for data in (mine, theirs):
            data.pop("wall_s")
            data.pop("marker_sha256")
        assert mine == theirs, name
    summary = Path("tiny") / "summary.csv"
    assert _rows_without_wall(out / summary) == _rows_without_wall(pristine / summary)
    loaded = load_results(out).scenarios["tiny"]
    assert len(loaded.tasks) == len(TASKS)


# --- the marker format ----------------------------------------------------------------------------


def test_markers_and_manifest_seal_themselves(pristine: Path, scenario: Scenario):
    for name in TASKS:
        marker = json.loads(_task(pristine, name, ".json").read_text())
        parquet = _task(pristine, name, ".parquet").read_bytes()
        assert list(marker)[-1] == "marker_sha256"
        body = {k: v for k, v in marker.items() if k != "marker_sha256"}
        assert marker["marker_sha256"] == canonical_sha256(body)
        assert marker["parquet_sha256"] == hashlib.sha256(parquet).hexdigest()
        assert marker["parquet_size"] == len(parquet)
        assert marker["results_format"] == 2
        assert marker["task_id"] == name
        manifest = json.loads((pristine / "manifest.json").read_text())
        assert marker["config_hash"] == manifest["scenarios"]["tiny"]["points"][0]["hash"]
    manifest = json.loads((pristine / "manifest.json").read_text())
    assert list(manifest)[-1] == "manifest_sha256"
    body = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    assert manifest["manifest_sha256"] == canonical_sha256(body)
    header = (pristine / "tiny" / "summary.csv").read_text().splitlines()[0].split(",")
    assert not set(MARKER_KEYS) & set(header)
    assert verify_results(pristine).lines() == [
        f"{pristine}: 6 task(s) verified, 0 damaged, 0 unfinished"
    ]
    assert verify_results(pristine).exit_code == 0


def test_a_rerun_of_verified_results_computes_nothing(out: Path, scenario: Scenario):
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*.parquet")}
    report = _sweep(scenario, out)
    assert (report.tasks_run, report.tasks_skipped, report.damaged) == (0, 6, [])
    assert before == {p: p.stat().st_mtime_ns for p in out.rglob("*.parquet")}


# --- damaged tasks: recomputed, named, never adopted ------------------------------------------


def _truncate(out: Path) -> Path:
    path = _task(out, "tiny/aoc/p0-s1", ".parquet")
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    return path


def _swap_parquet(out: Path) -> Path:
    path = _task(out, "tiny/aoc/p0-s1", ".parquet")
    shutil.copyfile(_task(out, "tiny/aoc/p0-s0", ".parquet"), path)
    return path


def _swap_task(out: Path) -> Path:
    # Both files of another task copied over this one: the marker says whose it is.
    for suffix in (".parquet", ".json"):
        shutil.copyfile(_task(out, "tiny/cvt/p0-s0", suffix), _task(out, "tiny/aoc/p0-s1", suffix))
    return _task(out, "tiny/aoc/p0-s1", ".json")


def _marker_edit(edit: Callable[[Any], Any]) -> Callable[[Path], Path]:
    def damage(out: Path) -> Path:
        path = _task(out, "tiny/aoc/p0-s1", ".json")
        path.write_text(json.dumps(edit(json.loads(path.read_text()))))
        return path

    return damage


def _empty_marker(_: Any) -> Any:
    return {}


def _list_marker(_: Any) -> Any:
    return [1, 2, 3]


def _edited_cost(data: dict[str, Any]) -> dict[str, Any]:
    return {**data, "final_cost": data["final_cost"] * 0.5}


def _bad_point(data: dict[str, Any]) -> dict[str, Any]:
    return {**data, "point": "x"}


def _garbage_marker(out: Path) -> Path:
    path = _task(out, "tiny/aoc/p0-s1", ".json")
    path.write_bytes(b"\xff\x00not json")
    return path


def _deleted_parquet(out: Path) -> Path:
    path = _task(out, "tiny/aoc/p0-s1", ".parquet")
    path.unlink()
    return path


DAMAGE = {
    "truncated parquet": (_truncate, "parquet truncated"),
    "parquet of another task": (_swap_parquet, "parquet"),
    "both files of another task": (_swap_task, "marker names another task"),
    "{} marker": (_marker_edit(_empty_marker), "marker has no checksum"),
    "[1,2,3] marker": (_marker_edit(_list_marker), "marker is not a JSON object"),
    "edited final_cost": (_marker_edit(_edited_cost), "marker checksum mismatch"),
    '"point": "x"': (_marker_edit(_bad_point), "marker checksum mismatch"),
    "garbage marker": (_garbage_marker, "marker is not JSON"),
    "deleted parquet": (_deleted_parquet, "parquet missing"),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_a_damaged_task_is_refused_by_plot_and_recomputed_by_a_rerun(
    case: str, out: Path, pristine: Path, scenario: Scenario, scenario_file: Path, capsys
):
    damage, reason = DAMAGE[case]
    path = damage(out)
    # Figures of damaged results would look right: plot refuses, naming the file.
    _refused(capsys, lambda: main(["plot", str(out)]), str(path))
    with pytest.raises(ResultsFileError, match=reason):
        load_results(out)
    with pytest.raises(ResultsFileError, match=reason):
        write_report(out)
    assert not (out / "REPORT.md").exists()
    found = verify_results(out)
    assert found.exit_code == 1
    assert [(t.task_id, t.path) for t in found.damaged] == [("tiny/aoc/p0-s1", path)]
    assert all("\n" not in line for line in found.lines())
    assert any(reason in line and "tiny/aoc/p0-s1" in line for line in found.lines())

    report = _sweep(scenario, out)
    assert report.tasks_run == 1 and report.tasks_skipped == 5
    ((task, why),) = report.damaged
    assert task == "tiny/aoc/p0-s1" and reason in why
    assert report.damage_lines() == [f"recomputing tiny/aoc/p0-s1: {why}"]
    _assert_like_pristine(out, pristine)
    rows = list(csv.DictReader((out / "tiny" / "summary.csv").open()))
    assert sorted(r["task_id"] for r in rows) == sorted(TASKS)


@pytest.mark.parametrize("case", ["{} marker", "[1,2,3] marker", '"point": "x"'])
def test_the_cli_sweep_recomputes_a_damaged_marker_without_a_traceback(
    case: str, out: Path, pristine: Path, scenario_file: Path, capsys
):
    DAMAGE[case][0](out)
    assert _cli_sweep(scenario_file, out) == 0
    assert "Traceback" not in capsys.readouterr().err
    _assert_like_pristine(out, pristine)


def test_a_marker_of_another_configuration_is_recomputed(
    out: Path, pristine: Path, scenario: Scenario, tmp_path: Path
):
    other = tmp_path / "other"
    faster = scenario.model_copy(
        update={"robots": scenario.robots.model_copy(update={"max_speed": 0.3})}
    )
    run_sweeps([faster], other, trials=1, jobs=1)
    for suffix in (".parquet", ".json"):
        shutil.copyfile(
            _task(other, "tiny/aoc/p0-s0", suffix), _task(out, "tiny/aoc/p0-s0", suffix)
        )
    report = _sweep(scenario, out)
    ((task, why),) = report.damaged
    assert task == "tiny/aoc/p0-s0" and "made with another configuration" in why
    _assert_like_pristine(out, pristine)


def test_a_parquet_without_its_marker_is_unfinished_not_damaged(
    out: Path, pristine: Path, scenario: Scenario
):
    _task(out, "tiny/cvt/p0-s1", ".json").unlink()
    loaded = load_results(out).scenarios["tiny"]
    assert len(loaded.tasks) == 5  # an unfinished task is simply not there yet
    found = verify_results(out)
    assert (
        found.damaged == [] and "5 task(s) verified, 0 damaged, 1 unfinished" in found.lines()[-1]
    )
    # summary.csv still has the task's row, which no verified marker vouches for any more.
    assert len(found.summary_problems) == 1
    report = _sweep(scenario, out)
    assert (report.tasks_run, report.damaged) == (1, [])
    _assert_like_pristine(out, pristine)


def test_a_damaged_task_outside_this_sweep_is_left_out_of_summary_csv(
    out: Path, scenario: Scenario
):
    _truncate(out)  # tiny/aoc/p0-s1: seed 1, not in a one-trial sweep
    report = _sweep(scenario, out, trials=1)
    assert report.damaged == []
    ((task, why),) = report.left_out
    assert task == "tiny/aoc/p0-s1" and "parquet truncated" in why
    assert report.damage_lines() == [
        f"not in this sweep, left out of summary.csv: tiny/aoc/p0-s1: {why}"
    ]
    rows = list(csv.DictReader((out / "tiny" / "summary.csv").open()))
    assert sorted(r["task_id"] for r in rows) == sorted(set(TASKS) - {"tiny/aoc/p0-s1"})
    assert verify_results(out).exit_code == 1


def test_an_edited_summary_csv_is_reported_and_rebuilt(
    out: Path, pristine: Path, scenario: Scenario
):
    path = out / "tiny" / "summary.csv"
    path.write_text(path.read_text().replace(",aoc,", ",cvt,", 1))
    found = verify_results(out)
    assert found.exit_code == 1 and found.summary_problems
    assert str(path) in found.summary_problems[0]
    assert _sweep(scenario, out).tasks_run == 0
    _assert_like_pristine(out, pristine)


def test_stray_files_are_listed_and_left_alone(out: Path, pristine: Path, scenario: Scenario):
    stray = _task(out, "tiny/aoc/p9-s9", ".json")
    stray.write_text("{}")
    found = verify_results(out)
    assert found.ok and found.strays == (stray,)
    assert any(str(stray) in line for line in found.lines())
    assert _sweep(scenario, out).tasks_run == 0
    assert stray.read_text() == "{}"
    _assert_like_pristine(out, pristine)


# --- the manifest -----------------------------------------------------------------------------


def test_a_deleted_manifest_is_rebuilt_from_the_markers(
    out: Path, pristine: Path, scenario: Scenario
):
    (out / "manifest.json").unlink()
    with pytest.raises(FileNotFoundError):
        load_results(out)
    assert verify_results(out).exit_code == 1  # the tasks are there, their record is not
    # A one-trial rerun: the markers of seed 1 verify and match, so seed 1 is recorded again.
    report = _sweep(scenario, out, trials=1)
    assert (report.tasks_run, report.tasks_skipped, report.damaged) == (0, 3, [])
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scenarios"]["tiny"]["seeds"] == [0, 1]
    _assert_like_pristine(out, pristine)


def test_a_deleted_manifest_and_another_configuration_is_refused(
    out: Path, scenario_file: Path, capsys
):
    (out / "manifest.json").unlink()
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    _refused(
        capsys,
        lambda: _cli_sweep(scenario_file, out, "--set", "robots.max_speed=0.3"),
        "another configuration",
    )
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_a_deleted_manifest_with_damaged_markers_adopts_only_what_verifies(
    out: Path, pristine: Path, scenario: Scenario
):
    (out / "manifest.json").unlink()
    _marker_edit(_edited_cost)(out)  # tiny/aoc/p0-s1: establishes nothing
    parquet = _task(out, "tiny/cvt/p0-s0", ".parquet")
    parquet.write_bytes(parquet.read_bytes()[:100])  # its marker still says which config
    report = _sweep(scenario, out)
    assert report.tasks_run == 2
    assert sorted(t for t, _ in report.damaged) == ["tiny/aoc/p0-s1", "tiny/cvt/p0-s0"]
    _assert_like_pristine(out, pristine)


def _manifest_edit(edit: Callable[[dict[str, Any]], Any], reseal: bool) -> Callable[[Path], None]:
    def damage(out: Path) -> None:
        path = out / "manifest.json"
        data = edit(json.loads(path.read_text()))
        if reseal:  # as a tool that knows the checksum would: the shape check must catch it
            data = sealed(data, "manifest_sha256")
        path.write_text(json.dumps(data))

    return damage


def _no_scenarios(m: dict[str, Any]) -> dict[str, Any]:
    return {**m, "scenarios": []}


def _runs_table(m: dict[str, Any]) -> dict[str, Any]:
    return {**m, "runs": {}}


def _seeds_seven(m: dict[str, Any]) -> dict[str, Any]:
    m["scenarios"]["tiny"]["seeds"] = 7
    return m


MANIFEST_DAMAGE: dict[str, tuple[Callable[[Path], None], str]] = {
    "scenarios: []": (_manifest_edit(_no_scenarios, False), "checksum mismatch"),
    "runs: {}": (_manifest_edit(_runs_table, False), "checksum mismatch"),
    "seeds: 7": (_manifest_edit(_seeds_seven, False), "checksum mismatch"),
    "scenarios: [] resealed": (_manifest_edit(_no_scenarios, True), "scenarios: must be"),
    "runs: {} resealed": (_manifest_edit(_runs_table, True), "runs: must be"),
    "seeds: 7 resealed": (_manifest_edit(_seeds_seven, True), "scenarios.tiny.seeds: must be"),
    "garbage": (lambda out: (out / "manifest.json").write_bytes(b"\x00\xffgarbage"), "not JSON"),
}


@pytest.mark.parametrize("case", list(MANIFEST_DAMAGE))
def test_a_damaged_manifest_is_refused_in_one_line(
    case: str, out: Path, scenario_file: Path, capsys
):
    damage, reason = MANIFEST_DAMAGE[case]
    damage(out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    err = _refused(capsys, lambda: _cli_sweep(scenario_file, out), "manifest.json")
    assert reason in err
    err = _refused(capsys, lambda: main(["plot", str(out)]), "manifest.json")
    assert reason in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    found = verify_results(out)
    assert found.exit_code == 1 and reason in found.manifest_problem
    # The remedy the message names: delete it, rerun, and it is rebuilt from the markers.
    (out / "manifest.json").unlink()
    assert _cli_sweep(scenario_file, out) == 0
    assert verify_results(out).ok


def test_a_manifest_of_a_newer_format_is_refused(out: Path, scenario: Scenario):
    data = json.loads((out / "manifest.json").read_text())
    (out / "manifest.json").write_text(json.dumps({**data, "format": 3}))
    with pytest.raises(ResultsError, match="results format 3"):
        _sweep(scenario, out)
    with pytest.raises(ResultsError, match="results format 3"):
        verify_results(out)


def test_not_a_results_directory(tmp_path: Path):
    with pytest.raises(ResultsError, match=r"no manifest\.json"):
        verify_results(tmp_path)
    with pytest.raises(ResultsError, match="not a directory"):
        verify_results(tmp_path / "absent")


# --- results format 1 (no checksums) ----------------------------------------------------------


def _as_format_1(out: Path) -> None:
    for marker in out.glob("tiny/tasks/*/*.json"):
        data = json.loads(marker.read_text())
        marker.write_text(json.dumps({k: v for k, v in data.items() if k not in MARKER_KEYS}))
    data = json.loads((out / "manifest.json").read_text())
    data.pop("manifest_sha256")
    (out / "manifest.json").write_text(json.dumps({**data, "format": 1}))


def test_a_format_1_directory_is_refused_by_plot_and_recomputed_by_a_sweep(
    out: Path, pristine: Path, scenario: Scenario, capsys
):
    _as_format_1(out)
    _refused(capsys, lambda: main(["plot", str(out)]), "results format 1")
    assert verify_results(out).exit_code == 1
    report = _sweep(scenario, out)
    assert report.tasks_run == 6
    assert {why for _, why in report.damaged} == {"written without checksums (results format 1)"}
    (line,) = report.damage_lines()
    assert line.startswith("recomputing 6 tasks of tiny (") and "results format 1" in line
    assert json.loads((out / "manifest.json").read_text())["format"] == 2
    _assert_like_pristine(out, pristine)


# --- randomised damage ------------------------------------------------------------------------


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file())


_OPS = st.one_of(
    st.tuples(st.just("truncate"), st.integers(0, 99), st.floats(0.0, 0.99)),
    st.tuples(st.just("flip"), st.integers(0, 99), st.floats(0.0, 0.999), st.integers(0, 7)),
    st.tuples(st.just("delete"), st.integers(0, 99)),
    st.tuples(st.just("copy"), st.integers(0, 99), st.integers(0, 99)),
    st.tuples(st.just("directory"), st.integers(0, 99)),
    st.tuples(
        st.just("stray"),
        st.sampled_from(["tiny/tasks/aoc/p0-s7.json", "tiny/tasks/cvt/p3-s0.parquet", "x.json"]),
        st.binary(max_size=64),
    ),
)


def _apply(out: Path, op: tuple[Any, ...]) -> None:
    files = _files(out)
    kind = op[0]
    if kind == "stray":
        (out / op[1]).parent.mkdir(parents=True, exist_ok=True)
        (out / op[1]).write_bytes(op[2])
        return
    if not files:
        return
    path = files[op[1] % len(files)]
    data = path.read_bytes()
    if kind == "truncate":
        path.write_bytes(data[: int(len(data) * op[2])])
    elif kind == "flip" and data:
        at = int(len(data) * op[2])
        path.write_bytes(data[:at] + bytes([data[at] ^ (1 << op[3])]) + data[at + 1 :])
    elif kind == "delete":
        path.unlink()
    elif kind == "copy" and files[op[2] % len(files)] != path:
        shutil.copyfile(files[op[2] % len(files)], path)
    elif kind == "directory":
        path.unlink()
        path.mkdir()


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(ops=st.lists(_OPS, min_size=1, max_size=3))
def test_any_damage_is_recomputed_or_refused_in_one_line(
    ops: list[tuple[Any, ...]], pristine: Path, scenario: Scenario
):
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        shutil.copytree(pristine, out)
        for op in ops:
            _apply(out, op)
        try:
            report = _sweep(scenario, out)
        except ResultsError as exc:
            message = str(exc)
            assert "\n" not in message and str(out) in message, message
            return
        assert report.status == "complete"
        _assert_like_pristine(out, pristine)
        # Whatever was damaged among this sweep's tasks was named.
        assert report.tasks_run >= len(report.damaged)


# --- the command line: verify, and the damage a rerun names -----------------------------------


def test_verify_command_reports_damage_then_a_rerun_repairs_it(out, scenario_file, capsys):
    """`anchorcov verify` exits 0 on a sound directory, 1 with the damaged task named, and 0
    again after the rerun, which names on stderr what it recomputed."""
    capsys.readouterr()
    assert main(["verify", str(out)]) == 0
    assert f"{len(TASKS)} task(s) verified, 0 damaged" in capsys.readouterr().out
    parquet = _task(out, "tiny/aoc/p0-s1", ".parquet")
    parquet.write_bytes(parquet.read_bytes()[: parquet.stat().st_size // 2])
    assert main(["verify", str(out)]) == 1
    assert "tiny/aoc/p0-s1" in capsys.readouterr().out
    assert _cli_sweep(scenario_file, out) == 0  # --quiet: only the damage line is printed
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "recomputing" in err[0] and "tiny/aoc/p0-s1" in err[0], err
    assert main(["verify", str(out)]) == 0


def test_verify_command_refuses_what_is_not_a_results_directory(tmp_path, capsys):
    _refused(capsys, lambda: main(["verify", str(tmp_path)]), str(tmp_path))
    # A damaged manifest is damage to report, not a reason to refuse.
    (tmp_path / "manifest.json").write_bytes(b"\x00garbage")
    assert main(["verify", str(tmp_path)]) == 1
    assert "manifest.json is damaged" in capsys.readouterr().out


@pytest.mark.skipif(not hasattr(__import__("os"), "mkfifo"), reason="needs FIFOs")
def test_a_fifo_planted_in_a_results_directory_never_blocks(out, scenario, capsys):
    """Reading a FIFO waits for a writer forever; results files are read only when regular.
    A FIFO in place of a marker is damage: verify names it, a rerun replaces it."""
    import os

    marker = _task(out, "tiny/cvt/p0-s0", ".json")
    marker.unlink()
    os.mkfifo(marker)
    report = verify_results(out)
    assert report.exit_code == 1
    assert any("tiny/cvt/p0-s0" in line and "FIFO" in line for line in report.lines())
    rerun = _sweep(scenario, out)
    assert rerun.tasks_run == 1
    assert verify_results(out).ok


def test_a_symlinked_folder_is_refused_not_written_through(out, scenario, tmp_path, capsys):
    """A `tasks/` folder that links into another results directory: writing through it would
    recompute (overwrite) the other directory's tasks. Refused in one line; the other
    directory still verifies."""
    other = tmp_path / "other"
    shutil.copytree(out, other)
    tasks = out / "tiny" / "tasks"
    shutil.rmtree(tasks)
    tasks.symlink_to(other / "tiny" / "tasks", target_is_directory=True)
    with pytest.raises(ResultsError, match="symbolic link"):
        _sweep(scenario, out)
    assert verify_results(other).ok
