"""The Python API a script uses: what ``anchorcov`` exports (lazily), ``simulate``'s argument
checks, ``RunResult``'s repr, frame and figure, the README's quick start, and docs/results.md
against the files a sweep writes."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest

import anchorcov
from anchorcov.experiments import load_scenario, simulate
from anchorcov.experiments.results import LIST_COLUMNS, SCALAR_COLUMNS, step_columns
from anchorcov.geometry import cell_moments_packed, pack
from anchorcov.sim.metrics import coverage_state

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny() -> anchorcov.Scenario:
    return load_scenario("small", ["steps=6", "metrics.restarts=0"])


@pytest.fixture(scope="module")
def aoc_run(tiny):
    return simulate(tiny, "aoc", 2)


# --- exports ----------------------------------------------------------------------------------


def test_the_package_exports_what_a_script_needs():
    from anchorcov.experiments.config import Scenario as ConfigScenario
    from anchorcov.geometry import ConvexPolygon, GaussianMixture, Square, Uniform
    from anchorcov.sim.engine import RunResult

    assert anchorcov.load_scenario is load_scenario
    assert anchorcov.simulate is simulate
    assert anchorcov.Scenario is ConfigScenario
    assert anchorcov.RunResult is RunResult
    assert anchorcov.Square is Square and anchorcov.ConvexPolygon is ConvexPolygon
    assert anchorcov.Uniform is Uniform and anchorcov.GaussianMixture is GaussianMixture
    for name in anchorcov.__all__:
        assert getattr(anchorcov, name) is not None, name
    assert {"simulate", "load_scenario", "RunResult", "Square"} <= set(dir(anchorcov))
    with pytest.raises(AttributeError, match="no attribute 'nosuch'"):
        _ = anchorcov.nosuch


def test_importing_the_package_loads_no_numba_until_a_name_needs_it():
    code = (
        "import sys, anchorcov; assert 'numba' not in sys.modules, 'eager'; "
        "from anchorcov import simulate, Square; assert 'numba' in sys.modules; print('ok')"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


# What reading a scenario, and the command line before its command runs, must not import: the
# compiled geometry (numba), SciPy's spatial package, the results' columnar format. Each is
# tenths of a second of every `anchorcov show`, every refusal, every robot process's start.
_HEAVY = ("numba", "scipy.spatial", "pyarrow")


@pytest.mark.parametrize(
    ("code", "absent"),
    [
        # Every shipped scenario, Gaussian mixtures included (their covariances are checked).
        ("from anchorcov.experiments.config import list_scenarios, load_scenario\n"
         "for name in list_scenarios(): load_scenario(name)", _HEAVY),
        ("from anchorcov.cli import main\nmain(['--version'])", _HEAVY),
        # Every command builds the whole parser first: its choices (the nodes' QoS ones too)
        # import no NumPy, which `--help` and every refusal would wait for.
        ("from anchorcov.cli import main\nmain(['--help'])", ("numpy", *_HEAVY)),
        ("from anchorcov.cli import main\nmain(['show', 'dynamic-density'])", _HEAVY),
        # A robot process needs the kernels, never truth's k-d tree or the results' files.
        ("import anchorcov.runtime.robot, anchorcov.runtime.cli", ("scipy.spatial", "pyarrow")),
        # A run that keeps no results (no --out) writes no table.
        ("from anchorcov.cli import main\n"
         "main(['run', 'small', '--set', 'steps=2', '--trials', '1', '--quiet'])", ("pyarrow",)),
        # A refusal of a command that simulates comes before its simulator is imported; a
        # launcher's key file is read without the message codecs (the geometry, numba).
        ("from anchorcov.cli import main\n"
         "for argv in (['run', 'small', '--set', 'steps=-1'], ['robot', '--scenario', 'small',\n"
         "             '--id', '4'], ['node', '--scenario', 'small', '--id', '4'],\n"
         "             ['world', '--scenario', 'small', '--set', 'steps=-1'],\n"
         "             ['launch', 'small', '--key-file', '/dev/null'],\n"
         "             ['fleet', 'small', '--key-file', '/dev/null']):\n"
         "    try:\n"
         "        main(argv)\n"
         "    except SystemExit as exc:\n"
         "        assert exc.code == 2, argv\n"
         "    else:\n"
         "        raise AssertionError(argv)", _HEAVY),
    ],
    ids=["load-every-scenario", "version", "help", "show", "robot-process", "run", "refusals"],
)  # fmt: skip
def test_what_a_command_does_not_need_it_does_not_import(code: str, absent: tuple) -> None:
    check = (
        f"import sys\ntry:\n{textwrap.indent(code, '    ')}\nexcept SystemExit:\n    pass\n"
        f"print(sorted(m for m in {list(absent)!r} if m in sys.modules))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", check], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "[]", proc.stdout


# --- simulate's arguments -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "error", "needles"),
    [
        ({"s": [1, 2]}, TypeError, ("simulate.scenario", "Scenario", "list")),
        ({"s": "small"}, TypeError, ("simulate.scenario", "load_scenario('small')")),
        ({"method": 3}, TypeError, ("simulate.method", "cvt, aoc, aoc-nc", "int")),
        ({"method": "gps"}, ValueError, ("simulate.method", "'gps'", "cvt, aoc, aoc-nc")),
        ({"seed": "3"}, TypeError, ("simulate.seed", "integer", "str")),
        ({"seed": 1.5}, TypeError, ("simulate.seed", "float")),
        ({"seed": True}, TypeError, ("simulate.seed", "bool")),
        (
            {"seed": -1},
            ValueError,
            (
                "simulate.seed",
                "[0,",
            ),
        ),
        ({"observer": 3}, TypeError, ("simulate.observer", "function", "int")),
        ({"progress": "bar"}, TypeError, ("simulate.progress", "function", "str")),
        ({"batched": "yes"}, TypeError, ("simulate.batched", "bool")),
    ],
)
def test_wrong_arguments_name_the_argument_and_what_is_accepted(tiny, kwargs, error, needles):
    args = {"s": tiny, "method": "aoc", "seed": 0, **kwargs}
    s, method = args.pop("s"), args.pop("method")
    with pytest.raises(error) as info:
        simulate(s, method, **args)
    text = str(info.value)
    assert len(text.splitlines()) == 1
    for needle in needles:
        assert needle in text, text


def test_numpy_integers_are_seeds(tiny, aoc_run):
    again = simulate(tiny, "aoc", np.int64(2))
    assert np.array_equal(again.positions, aoc_run.positions)


@pytest.mark.parametrize(
    "call",
    [
        lambda pts, sq: anchorcov.cell_moments(anchorcov.voronoi_cells(pts, sq), "uniform", pts),
        lambda pts, sq: anchorcov.partition_cost(pts, sq, "uniform"),
        lambda pts, sq: anchorcov.lloyd(pts, sq, "uniform"),
        lambda pts, sq: cell_moments_packed(
            *pack(anchorcov.voronoi_cells(pts, sq)), "uniform", pts
        ),
        lambda pts, sq: coverage_state(pts, sq, "uniform"),
    ],
    ids=["cell_moments", "partition_cost", "lloyd", "cell_moments_packed", "coverage_state"],
)
def test_a_density_given_by_name_is_a_type_error(call):
    points = np.array([[0.1, 0.2], [-0.5, 0.3], [0.4, -0.6]])
    with pytest.raises(TypeError) as info:
        call(points, anchorcov.Square())
    text = str(info.value)
    assert ".density: must be a Density" in text and "str" in text, text
    assert "AttributeError" not in text


def test_a_pose_or_an_angle_given_as_text_is_a_type_error():
    with pytest.raises(TypeError, match=r"SE2\.x: must be a real number .*got str"):
        anchorcov.SE2("1", 0.0, 0.0)
    with pytest.raises(ValueError, match=r"SE2\.theta: must be finite"):
        anchorcov.SE2(0.0, 0.0, float("nan"))
    assert anchorcov.SE2(np.float64(1.0), 2, 0.5).x == 1.0
    with pytest.raises(TypeError, match=r"wrap_angle: must be an angle"):
        anchorcov.wrap_angle("3.5")
    assert anchorcov.wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)


def test_a_region_given_by_name_is_a_type_error():
    with pytest.raises(TypeError, match=r"voronoi_cells\.region: must be a ConvexPolygon"):
        anchorcov.voronoi_cells([[0.0, 0.0], [0.5, 0.5]], "square")
    with pytest.raises(TypeError, match=r"Square\.half_width: must be a real number"):
        anchorcov.Square((0.0, 0.0), "1")


# --- the progress hook --------------------------------------------------------------------------


def test_the_progress_hook_sees_every_step_and_changes_no_bit(tiny, aoc_run):
    seen: list[int] = []
    watched = simulate(tiny, "aoc", 2, progress=seen.append)
    assert seen == list(range(tiny.steps))
    assert watched.extra["team_path"] == aoc_run.extra["team_path"]
    for name in ("positions", "headings", "cost", "optimal", "boundary", "rounds"):
        a, b = getattr(watched, name), getattr(aoc_run, name)
        assert a.tobytes() == b.tobytes(), name


# --- RunResult ---------------------------------------------------------------------------------


def test_the_repr_is_one_short_line_without_arrays(aoc_run, tiny):
    text = repr(aoc_run)
    assert text.startswith("RunResult(method='aoc', seed=2, steps=6, robots=4, ")
    assert "\n" not in text and "array" not in text and len(text) < 300
    assert f"final_regret={float(aoc_run.cost[-1] - aoc_run.optimal[-1]):.6g}" in text
    assert "agreed_radius=" in text
    # No consensus, nothing agreed.
    assert "agreed_radius" not in repr(simulate(tiny, "aoc-nc", 2))


class _FakeFrame:
    def __init__(self, data):
        self.data = data


def test_to_frame_hands_pandas_the_parquet_scalar_columns(monkeypatch, aoc_run):
    monkeypatch.setitem(sys.modules, "pandas", types.SimpleNamespace(DataFrame=_FakeFrame))
    frame = aoc_run.to_frame()
    assert list(frame.data) == list(SCALAR_COLUMNS)
    n_states = aoc_run.steps + 1
    assert all(len(v) == n_states for v in frame.data.values())
    assert np.array_equal(frame.data["step"], np.arange(n_states))
    assert np.allclose(frame.data["time"], np.arange(n_states) * 0.1)
    assert np.array_equal(frame.data["regret"], aoc_run.cost - aoc_run.optimal)
    assert frame.data["rounds"][0] == 0
    assert np.array_equal(frame.data["rounds"][1:], aoc_run.rounds)
    assert np.array_equal(frame.data["anchor_x"], np.zeros(n_states))


def test_to_frame_without_pandas_is_one_import_error_naming_the_extra(monkeypatch, aoc_run):
    monkeypatch.setitem(sys.modules, "pandas", None)  # what an absent package looks like
    with pytest.raises(ImportError) as info:
        aoc_run.to_frame()
    text = str(info.value)
    assert len(text.splitlines()) == 1 and "anchorcov[pandas]" in text
    assert info.value.__cause__ is None and info.value.__suppress_context__


def test_the_pandas_extra_is_declared():
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert any(d.startswith("pandas") for d in project["optional-dependencies"]["pandas"])
    assert not any(d.startswith("pandas") for d in project["dependencies"])


def test_plot_draws_the_paths_and_the_curves(aoc_run, tmp_path):
    from matplotlib.figure import Figure

    fig = aoc_run.plot()
    assert isinstance(fig, Figure)
    paths, curves = fig.axes
    n = aoc_run.positions.shape[1]
    # A path per robot, the whole run long, through its true positions.
    robots = [ln for ln in paths.lines if (ln.get_gid() or "").startswith("robot ")]
    assert len(robots) == n
    for i, line in enumerate(robots):
        assert np.array_equal(line.get_xydata(), aoc_run.positions[:, i])
    labels = [ln.get_label() for ln in curves.lines]
    assert labels == ["H(t)", "H*", "r(t) = H(t) − H*"]
    assert np.allclose(curves.lines[0].get_ydata(), aoc_run.cost)
    fig.savefig(tmp_path / "run.png")
    assert (tmp_path / "run.png").stat().st_size > 1000


def test_step_columns_are_the_result_views_columns(aoc_run):
    columns = step_columns(aoc_run)
    assert tuple(columns) == (*SCALAR_COLUMNS, *LIST_COLUMNS)
    assert np.array_equal(columns["x"], aoc_run.positions[:, :, 0])
    # t = 0: the proposals the robots start from.
    assert np.array_equal(columns["radius"][0], aoc_run.proposals[:, 0])


# --- the README's quick start -------------------------------------------------------------------


def test_the_readme_quick_start_runs_as_written(tmp_path, monkeypatch, capsys):
    readme = (ROOT / "README.md").read_text()
    section = re.search(r"## Python quick start.*?\n(.*?)\n## ", readme, re.S)
    assert section is not None
    toml = re.search(r"```toml\n(.*?)```", section.group(1), re.S)
    code = re.search(r"```python\n(.*?)```", section.group(1), re.S)
    assert toml is not None and code is not None
    assert 'load_scenario("my-team.toml")' in code.group(1)
    (tmp_path / "my-team.toml").write_text(toml.group(1))
    monkeypatch.chdir(tmp_path)
    exec(compile(code.group(1), "README.md", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("RunResult(method='aoc', seed=0, steps=100, robots=6, ")
    assert 1.0 < float(out[1]) < 2.5  # the radius agreed on: r* = 1.5 m, proposals σ = 0.5 m
    assert (tmp_path / "my-team.png").stat().st_size > 1000


# --- docs/results.md ---------------------------------------------------------------------------


def _documented(doc: str, heading: str) -> set[str]:
    """The names in the first column of the table under the heading that starts so."""
    part = doc.split(f"\n## {heading}", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"^\| `([^`]+)` \|", part, re.M))


def test_docs_results_lists_every_column_the_files_have(tmp_path):
    from anchorcov.experiments.results import read_steps
    from anchorcov.experiments.tasks import run_sweeps

    doc = (ROOT / "docs" / "results.md").read_text()
    parquet = _documented(doc, "Per-state columns")
    summary = _documented(doc, "Summary keys")
    added = _documented(doc, "Keys a sweep adds")
    integrity = _documented(doc, "Integrity keys")

    s = load_scenario("small", ["steps=3", "metrics.restarts=0"])
    run_sweeps([s], tmp_path, trials=1, jobs=1)
    tasks = sorted((tmp_path / "small" / "tasks").glob("*/*.json"))
    assert len(tasks) == 6  # 2 sweep points × 3 methods
    for marker in tasks:
        assert set(read_steps(marker.with_suffix(".parquet")).column_names) == parquet
        assert set(json.loads(marker.read_text())) == summary | added | integrity, marker
    with open(tmp_path / "small" / "summary.csv", newline="") as f:
        assert set(next(csv.reader(f))) == summary | added
    assert set(simulate(s, "cvt", 0).summary()) == summary
