"""A scenario of the user's own, through the command line: run, sweep, plot, report, reproduce.

The scenario is a file in a temporary folder, named like none of the shipped ones: 7 robots on a
ring graph, a density of two Gaussian hot spots, a sweep over σ_AP, ``[plot] frames`` and
``own_frame_robots``. The figures it gets follow from what its results hold (coverage panels,
curves, frames, own-frame views, final metrics against the swept key), and its report is about
its own runs, with none of the paper's claims.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Callable
from pathlib import Path
from subprocess import CompletedProcess

import numpy as np
import pytest
from PIL import Image

from anchorcov.cli import main
from anchorcov.reports import load_results
from anchorcov.reports.figures import plot_frames, plot_orientation

# One xdist worker runs this file: its module fixture (the sweep of the file) is made once, not
# in each worker that draws one of its tests.
pytestmark = pytest.mark.xdist_group("user-scenario")

NAME = "hotspots"
ROBOTS = 7
STEPS = 30
FRAMES = (0, 10, 30)
OWN_FRAME_ROBOTS = (0, 3)
SIGMAS = (0.0, 0.1)
METHODS = ("cvt", "aoc")
TRIALS = 2

SCENARIO = f"""
name = "{NAME}"
description = "Seven robots on a ring covering two Gaussian hot spots"
steps = {STEPS}
dt = 0.1
seed = 0
trials = {TRIALS}
methods = {json.dumps(list(METHODS))}

[workspace]
radius = 1.0
angle_deg = 0.0

[anchor]
position = [0.0, 0.0]
waypoints = []
speed = 0.0

[robots]
count = {ROBOTS}
positions = []
headings_deg = []
dynamics = "single_integrator"
max_speed = 0.3
gain = 1.0
max_turn_rate_deg = 180.0
lookahead = 0.05

[sensors]
anchor_sigma = 0.05
heading_sigma_deg = 0.0
heading_reference = "compass"
odometry_drift = 0.0

[boundary]
radius_sigma = 0.2
radius_min = 0.1
angle_sigma_deg = 0.0
consensus = "linear"
alpha = 0.5
tolerance = 1e-6
max_rounds = 1000

[network]
graph = "ring"
drop = 0.0
max_age = 50

[density]
kind = "gaussian_mixture"
means = [[-0.5, 0.5], [0.5, -0.4]]
covs = [[[0.05, 0.0], [0.0, 0.05]], [[0.08, 0.02], [0.02, 0.04]]]
weights = [0.6, 0.4]

[convergence]
epsilon = 0.005
stop = false

[metrics]
restarts = 0
workspace = "nominal"

[plot]
frames = {json.dumps(list(FRAMES))}
own_frame_robots = {json.dumps(list(OWN_FRAME_ROBOTS))}
trials_shown = 1

[sweep]
"sensors.anchor_sigma" = {json.dumps(list(SIGMAS))}
"""

# What the results hold decides the figures: a coverage, frames and own-frames figure per sweep
# point, the curves, and the final metrics against the one swept key.
EXPECTED_FIGURES = sorted(
    [f"{NAME}_p{i}_{kind}" for i in range(len(SIGMAS)) for kind in ("coverage", "frames")]
    + [f"{NAME}_p{i}_own_frames" for i in range(len(SIGMAS))]
    + [f"{NAME}_curves", f"{NAME}_vs_sensors_anchor_sigma"]
)

Cli = Callable[..., CompletedProcess[str]]


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("mine") / "my-scenario.toml"
    path.write_text(SCENARIO, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def swept(scenario_file: Path) -> Path:
    """The sweep of the file, run in this process (``anchorcov sweep FILE``)."""
    out = scenario_file.parent / "results"
    assert main(["sweep", str(scenario_file), "--out", str(out), "--jobs", "1", "--quiet"]) == 0
    return out


def _valid_png(path: Path) -> None:
    assert path.is_file() and path.stat().st_size > 0, path
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size[0] > 200 and im.size[1] > 200


def _one_line_refusal(result: CompletedProcess[str], *needles: str) -> None:
    assert result.returncode == 2, result
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("anchorcov: error: "), result.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_run_simulates_the_file(scenario_file: Path, cli_here: Cli):
    argv = ("run", str(scenario_file), "--method", "aoc", "--trials", "2", "--json", "--quiet")
    result = cli_here(*argv)
    assert result.returncode == 0, result.stderr
    runs = [json.loads(line) for line in result.stdout.splitlines()]
    assert [(r["method"], r["seed"]) for r in runs] == [("aoc", 0), ("aoc", 1)]
    for r in runs:
        assert r["steps"] == STEPS and len(r["final_positions"]) == ROBOTS
        assert r["final_cost"] > 0 and r["consensus_rounds"] > 0  # a ring needs several rounds


def test_sweep_writes_every_task_of_the_grid(swept: Path):
    with open(swept / NAME / "summary.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(METHODS) * len(SIGMAS) * TRIALS
    assert {(r["method"], r["point"]) for r in rows} == {
        (m, str(p)) for m in METHODS for p in range(len(SIGMAS))
    }


def test_frames_and_own_frame_robots_are_honoured(swept: Path, tmp_path: Path):
    """The frames figure has one panel per ``[plot] frames`` state and the own-frames figure
    one per robot of ``own_frame_robots`` beside the initial view (titles of the drawn axes)."""
    data = load_results(swept).scenarios[NAME]
    first = data.run_points()[:1]
    (frames,) = plot_frames(data, tmp_path, ["png"], first)
    assert len(frames.panels) == len(FRAMES)
    for title, step in zip(frames.panels, FRAMES, strict=True):
        assert title.endswith(f"(step {step})"), title
    (own,) = plot_orientation(data, tmp_path, ["png"], first)
    assert len(own.panels) == 1 + len(OWN_FRAME_ROBOTS)
    assert own.panels[0].startswith("Initial, global frame")
    for title, robot in zip(own.panels[1:], OWN_FRAME_ROBOTS, strict=True):
        assert title.startswith(f"Robot {robot}'s frame"), title
    _valid_png(frames.paths[0])
    _valid_png(own.paths[0])


def test_a_frame_past_the_last_state_is_left_out_with_one_warning(swept: Path, tmp_path: Path):
    """Frames past the run's last state, as a manifest may list them, are named in one warning
    and left out; the states the run has are drawn. With none left there is no frames figure."""
    data = load_results(swept).scenarios[NAME]
    first = data.run_points()[:1]
    data.config["plot"]["frames"] = [0, 10, STEPS + 5, STEPS + 9]
    with pytest.warns(UserWarning) as caught:
        (frames,) = plot_frames(data, tmp_path, ["png"], first)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1 and "\n" not in messages[0]
    assert f"plot.frames {STEPS + 5}, {STEPS + 9} past the run's last state {STEPS}" in messages[0]
    assert [t.rsplit("step ", 1)[1] for t in frames.panels] == ["0)", "10)"]
    data.config["plot"]["frames"] = [STEPS + 1]
    with pytest.warns(UserWarning, match="no frames figure"):
        assert plot_frames(data, tmp_path, ["png"], first) == []


def test_own_frame_robots_outside_the_team_are_left_out_with_one_warning(
    swept: Path, tmp_path: Path
):
    data = load_results(swept).scenarios[NAME]
    data.config["plot"]["own_frame_robots"] = [1, ROBOTS + 2]
    with pytest.warns(UserWarning, match=rf"own_frame_robots {ROBOTS + 2} not in the team"):
        (own,) = plot_orientation(data, tmp_path, ["png"], data.run_points()[:1])
    assert len(own.panels) == 2 and own.panels[1].startswith("Robot 1's frame")


def test_report_draws_the_figures_its_results_hold_and_is_about_the_users_runs(
    swept: Path, scenario_file: Path, cli_here: Cli
):
    """``report`` draws what ``plot`` draws (the figures, then the two report files): one test
    of both, as drawing the figures is most of either's time (``plot`` alone: test_cli)."""
    result = cli_here("report", str(swept), "--only", str(scenario_file))
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""  # nothing left out, nothing warned
    written = [Path(line) for line in result.stdout.splitlines()]
    assert [p.name for p in written[-2:]] == ["REPORT.md", "REPORT.html"]
    assert sorted(p.stem for p in written[:-2]) == EXPECTED_FIGURES
    assert sorted(p.stem for p in (swept / "figures").glob("*.png")) == EXPECTED_FIGURES
    for path in written[:-2]:
        _valid_png(path)
    text = (swept / "REPORT.md").read_text(encoding="utf-8")
    # No paper-claims filler: none of the paper's experiments ran here.
    assert "claims" not in text.lower() and "not run" not in text.lower()
    for paper in ("small", "large", "noise", "scalability", "orientation"):
        assert f"### {paper}" not in text
    assert f"### {NAME}" in text
    # The scenario's summary says what ran.
    assert f"Team: {ROBOTS} robots" in text
    assert "Network: ring graph" in text
    assert "a mixture of 2 Gaussian(s)" in text
    assert "Sweep (2 points" in text and "sensors.anchor_sigma ∈ {0, 0.1}" in text
    assert "CVT (GPS), AOC (consensus)" in text
    # Every figure is linked, and the final metrics table has a row per method and point.
    linked = sorted(Path(t).stem for t in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text))
    assert linked == EXPECTED_FIGURES
    section = text[text.index(f"### {NAME}") :]
    table = [line for line in section.splitlines() if line.startswith(("| CVT", "| AOC"))]
    assert len(table) == len(METHODS) * len(SIGMAS)
    assert all(r.rstrip(" |").endswith(str(TRIALS)) for r in table)
    page = (swept / "REPORT.html").read_text(encoding="utf-8")
    assert page.count('<img src="data:image/png;base64,') == len(EXPECTED_FIGURES)


def test_reproduce_takes_a_scenario_file(scenario_file: Path, tmp_path: Path, cli_here: Cli):
    """``reproduce --only FILE``: the file's sweep, its figures and its report. (A short,
    single-point variant of the file: the sweep above already covers the grid.)"""
    short = tmp_path / "short.toml"
    text = SCENARIO.split("[sweep]")[0].replace(f"steps = {STEPS}", "steps = 8")
    text = text.replace(f"frames = {json.dumps(list(FRAMES))}", "frames = []")
    text = text.replace(f"own_frame_robots = {json.dumps(list(OWN_FRAME_ROBOTS))}", "")
    short.write_text(text.replace('methods = ["cvt", "aoc"]', 'methods = ["aoc"]'), "utf-8")
    out = tmp_path / "out"
    result = cli_here(
        "reproduce", "--only", str(short), "--out", str(out), "--trials", "1", "--jobs", "1"
    )
    assert result.returncode == 0, result.stderr
    assert sorted(p.stem for p in (out / "figures").glob("*.png")) == [
        f"{NAME}_coverage",
        f"{NAME}_curves",
    ]
    report = (out / "REPORT.md").read_text(encoding="utf-8")
    assert f"### {NAME}" in report and "claims" not in report.lower()


def test_reproduce_refuses_two_files_of_one_name(
    scenario_file: Path, tmp_path: Path, cli_here: Cli
):
    """Two configurations under one scenario name would share its results folder."""
    other = tmp_path / "other.toml"
    other.write_text(SCENARIO.replace("dt = 0.1", "dt = 0.2"), encoding="utf-8")
    out = tmp_path / "out"
    result = cli_here("reproduce", "--only", str(scenario_file), str(other), "--out", str(out))
    _one_line_refusal(result, "--only", f"both name scenario '{NAME}'", "distinct names")
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["reproduce", "--only", "{missing}"], ["missing.toml", "cannot be read"]),
        (["reproduce", "--only", "nosuch"], ["--only", "'nosuch'", "small", ".toml"]),
        (["sweep", "{missing}"], ["missing.toml", "cannot be read"]),
        (["sweep", "{folder}/"], ["a directory, not a regular file"]),
        (["plot", "{results}", "--only", "{missing}"], ["missing.toml", "cannot be read"]),
        (["plot", "{results}", "--only", "nosuch"], ["holds no scenario 'nosuch'", NAME]),
        (["report", "{results}", "--only", "small"], ["holds no scenario 'small'", NAME]),
        (["report", "{folder}"], ["no manifest.json"]),
    ],
)
def test_bad_paths_and_names_are_one_line(
    swept: Path, tmp_path: Path, cli_here: Cli, argv: list[str], needles: list[str]
):
    where = {"missing": tmp_path / "missing.toml", "folder": tmp_path, "results": swept}
    args = [a.format(**where) for a in argv]
    if args[0] == "reproduce":
        args += ["--out", str(tmp_path / "out")]
    _one_line_refusal(cli_here(*args), *needles)
    assert not (tmp_path / "out").exists()


def test_a_png_density_is_shaded_and_summarised(tmp_path: Path, cli_here: Cli):
    """A grid density read from a picture (bright top-left corner): the coverage figure shades
    it, darkest where the picture is brightest, and the report names the grid."""
    picture = Image.new("L", (16, 16), 10)
    picture.paste(255, (0, 0, 6, 6))  # the top-left corner (top row: y-max)
    picture.save(tmp_path / "field.png")
    text = SCENARIO.split("[density]")[0] + (
        '[density]\nkind = "grid"\nfile = "field.png"\nextent = [-1.0, 1.0, -1.0, 1.0]\n'
    )
    text = text.replace(f"steps = {STEPS}", "steps = 6").replace(f"trials = {TRIALS}", "trials = 1")
    path = tmp_path / "field.toml"
    path.write_text(text.replace('methods = ["cvt", "aoc"]', 'methods = ["aoc"]'), "utf-8")
    out = tmp_path / "out"
    result = cli_here("reproduce", "--only", str(path), "--out", str(out), "--jobs", "1")
    assert result.returncode == 0, result.stderr
    with Image.open(out / "figures" / f"{NAME}_coverage.png") as im:
        rgb = np.asarray(im.convert("RGB"), dtype=np.int64)
    # In the first panel (the canvas' left half: the initial positions) the strongly red pixels
    # are the shaded density (robots are grey, the anchor's star is small): they must cover a
    # good part of it and sit in its upper left, where the picture is bright.
    height, width = rgb.shape[:2]
    left = rgb[:, : width // 2]
    red = (left[..., 0] - left[..., 1] > 50) & (left[..., 1] < 130)
    rows, cols = np.nonzero(red)
    assert rows.size > 0.01 * left.shape[0] * left.shape[1]
    assert cols.mean() < 0.5 * left.shape[1] and rows.mean() < 0.5 * height, (cols, rows)
    report = (out / "REPORT.md").read_text(encoding="utf-8")
    assert "Density: a grid of 16 × 16 cells over x ∈ [-1, 1], y ∈ [-1, 1] m" in report


def test_animate_draws_every_state_of_the_users_run(scenario_file: Path, tmp_path: Path, cli_here):
    """``animate`` on the file: one GIF frame per shown state (``--stride 10`` of 30 steps: states
    0, 10, 20, 30, the last included) at ``--fps 4``, the two hot spots' colour bar and the ring's
    links on the map, and the robot's own view beside it."""
    from anchorcov.experiments import load_scenario
    from anchorcov.reports.animation import build_movie

    gif = tmp_path / "run.gif"
    argv = ("animate", str(scenario_file), "--method", "aoc", "--seed", "1", "-o", str(gif))
    result = cli_here(*argv, "--fps", "4", "--stride", "10", "--robot", "3")
    assert result.returncode == 0, result.stderr
    with Image.open(gif) as im:
        assert im.n_frames == STEPS // 10 + 1
        assert im.info["duration"] == 250
    movie = build_movie(load_scenario(str(scenario_file)), "aoc", 1, 3, 10)
    texts = {t.get_text() for ax in movie.figure.axes for t in ax.texts}
    assert {str(i) for i in range(ROBOTS)} <= texts  # every robot's id
    labels = [t.get_text() for legend in movie.figure.legends for t in legend.get_texts()]
    assert any("ring" in label for label in labels), labels  # the graph's links
    assert any(ax.get_ylabel().startswith("density") for ax in movie.figure.axes)  # colour bar
