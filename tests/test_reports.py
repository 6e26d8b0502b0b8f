"""Figures, report and animation from a results directory (anchorcov.reports).

The fixture writes a tiny results directory in the sweep runner's format from ``simulate()``
results (short runs of the ``small`` scenario and sweeps of it), so these tests stand alone.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import re
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pytest
from PIL import Image

from anchorcov.experiments import load_scenario, scenario_hash, scenario_to_dict, simulate
from anchorcov.experiments.config import Scenario
from anchorcov.experiments.reading import apply_overrides
from anchorcov.experiments.results import ResultsDir
from anchorcov.reports import (
    animate,
    draw_figures,
    fit_growth_exponent,
    load_results,
    markdown_to_html,
    plot_results,
    write_report,
)
from anchorcov.reports.figures import record_run
from anchorcov.sim.engine import RunResult

STEPS = 12
BASE = [f"steps={STEPS}", "metrics.restarts=0"]


# --- a results directory in the sweep runner's format ------------------------------------------


def _rows(result: RunResult, centres: bool = True) -> pa.Table:
    """One row per state t = 0 … T, as the sweep runner writes them (without the safety
    columns, as an older sweep did; ``centres=False``: without the headings and workspace
    centres too)."""
    t_count = result.positions.shape[0]
    boundary = np.concatenate([result.proposals[None], result.boundary], axis=0)[:t_count]
    rounds = np.concatenate([[0], result.rounds]).astype(np.int64)
    return pa.table(
        {
            "step": np.arange(t_count, dtype=np.int64),
            "time": np.arange(t_count) * result.dt,
            "cost": result.cost,
            "optimal": result.optimal,
            "regret": result.regret,
            "cumulative_regret": result.cumulative_regret,
            "max_centroid_distance": result.centroid_distance.max(axis=1),
            "rounds": rounds,
            "radius_spread": np.ptp(boundary[:, :, 0], axis=1),
            "mean_radius": boundary[:, :, 0].mean(axis=1),
            "anchor_x": result.anchor[:, 0],
            "anchor_y": result.anchor[:, 1],
            "x": result.positions[:, :, 0].tolist(),
            "y": result.positions[:, :, 1].tolist(),
            "radius": boundary[:, :, 0].tolist(),
            "angle": boundary[:, :, 1].tolist(),
            **(_centre_rows(result) if centres else {}),
        }
    )


def _centre_rows(result: RunResult) -> dict[str, list]:
    """The headings and, per state, the workspace centres of the step that led to it (the first
    step's at t = 0)."""
    c = np.concatenate([result.centres[:1], result.centres], axis=0)
    return {
        "heading": result.headings.tolist(),
        "centre_x": c[:, :, 0].tolist(),
        "centre_y": c[:, :, 1].tolist(),
    }


def _write_scenario(
    out: Path,
    name: str,
    overrides: Sequence[str],
    points: Sequence[Sequence[tuple[str, Any]]],
    methods: Sequence[str],
    seeds: Sequence[int],
    plot: dict[str, Any] | None = None,
    run: bool = True,
    centres: bool = True,
) -> dict[str, Any]:
    base = load_scenario("small", [*BASE, *overrides])
    config = scenario_to_dict(base)
    config["name"] = name
    if plot is not None:
        config["plot"] = {**config.get("plot", {}), **plot}
    entry_points = []
    for index, point in enumerate(points):
        label = ", ".join(f"{k}={json.dumps(v)}" for k, v in point) or "base"
        s = Scenario.model_validate(apply_overrides(config, point))
        entry_points.append(
            {
                "index": index,
                "label": label,
                "overrides": [list(o) for o in point],
                "hash": scenario_hash(s),
            }
        )
        if not run:
            continue
        for method in methods:
            folder = out / name / "tasks" / method
            folder.mkdir(parents=True, exist_ok=True)
            for seed in seeds:
                result = simulate(s, method, seed)
                summary = {
                    **result.summary(),
                    "scenario": name,
                    "point": index,
                    "point_label": label,
                    "overrides": [list(o) for o in point],
                    "task_id": f"{name}/{method}/p{index}-s{seed}",
                    "config_hash": scenario_hash(s),
                }
                if not centres:
                    for key in ("final_centre_error", "max_centre_error", "mean_centre_error"):
                        del summary[key]
                # The sweep's writer: the marker carries the checksums the reader verifies.
                rows = _rows(result, centres)
                ResultsDir(out).write_task(name, method, index, seed, rows, summary)
    return {
        "config": config,
        "hash": scenario_hash(base),
        "methods": list(methods),
        "seeds": list(seeds),
        "points": entry_points,
    }


def build_results(out: Path) -> Path:
    """small (three methods), a two-point noise sweep, a two-point N sweep, orientation, the two
    dynamic cases, and ``large`` listed in the manifest without any finished task."""
    scenarios = {
        "small": _write_scenario(out, "small", [], [[]], ("cvt", "aoc", "aoc-nc"), (0, 1)),
        "large": _write_scenario(out, "large", [], [[]], ("cvt", "aoc"), (0, 1), run=False),
        "noise": _write_scenario(
            out,
            "noise",
            [],
            [[("sensors.anchor_sigma", 0.0)], [("sensors.anchor_sigma", 0.1)]],
            ("cvt", "aoc"),
            (0, 1),
        ),
        "scalability": _write_scenario(
            out,
            "scalability",
            [],
            [[("robots.count", 3)], [("robots.count", 5)]],
            ("aoc",),
            (0, 1),
        ),
        "orientation": _write_scenario(
            out,
            "orientation",
            ["robots.headings_deg=[0, 90, 45, 180]"],
            [[]],
            ("aoc",),
            (0,),
            plot={"own_frame_robots": [0, 1]},
        ),
        "dynamic-anchor": _write_scenario(
            out,
            "dynamic-anchor",
            ["anchor.waypoints=[[-0.5, -0.5]]", "anchor.speed=0.1"],
            [[]],
            ("aoc",),
            (0,),
            plot={"frames": [0, 6, STEPS]},
        ),
        "dynamic-density": _write_scenario(
            out,
            "dynamic-density",
            [
                'density.kind="moving_gaussian"',
                "density.means=[[-0.5, 0.5]]",
                "density.covs=[[[0.1, 0.0], [0.0, 0.1]]]",
                "density.weights=[1.0]",
                "density.velocity=[0.1, -0.05]",
            ],
            [[]],
            ("aoc",),
            (0,),
            plot={"frames": [0, 6, STEPS]},
        ),
    }
    _write_manifest(out, {"package_version": "0.1.0", "scenarios": scenarios, "runs": []})
    return out


def _write_manifest(out: Path, manifest: dict[str, Any]) -> None:
    """A manifest as the sweep writes it (sealed with its checksum)."""
    ResultsDir(out).write_manifest(manifest)


@pytest.fixture(scope="session")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The results directory with its figures and report, built once per test run.

    Under pytest-xdist the workers share it through a lock file in their common temporary
    folder (the pattern pytest-xdist documents), so the simulations and figures are made once.
    """
    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent
    out = shared / "reports-results"
    with open(shared / "reports-results.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / "built").is_file():
            shutil.rmtree(out, ignore_errors=True)
            out.mkdir()
            build_results(out)
            drawn = draw_figures(out, ("png",))
            # The figures were just drawn: pass them rather than draw them all again.
            write_report(out, drawn)
            names = [p.name for f in drawn for p in f.paths]
            (out / "built").write_text(json.dumps(names))
    return out


@pytest.fixture
def results(built: Path) -> Path:
    return built


@pytest.fixture
def figures(built: Path) -> list[Path]:
    return [built / "figures" / name for name in json.loads((built / "built").read_text())]


@pytest.fixture
def report(built: Path) -> tuple[Path, Path]:
    return built / "REPORT.md", built / "REPORT.html"


# --- figures --------------------------------------------------------------------------------------

EXPECTED = (
    "small_coverage",
    "orientation_own_frames",
    "scalability_curves",
    "scalability_vs_n",
    "noise_curves",
    "noise_regret",
    "noise_growth",
    "dynamic-anchor_frames",
    "dynamic-density_frames",
)


def test_every_scenario_in_the_directory_gets_its_figures(results: Path, figures: list[Path]):
    assert sorted(p.name for p in figures) == sorted(f"{stem}.png" for stem in EXPECTED)
    assert all(p.parent == results / "figures" and p.is_file() for p in figures)
    # large is in the manifest but has no finished task: nothing drawn, nothing raised.
    assert not any(p.name.startswith("large") for p in figures)


def test_pngs_are_valid_images(figures: list[Path]):
    for path in figures:
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            assert im.format == "PNG" and im.size[0] > 200 and im.size[1] > 200


def test_a_slow_legend_search_is_not_a_warning(tmp_path: Path, monkeypatch, recwarn):
    """matplotlib warns when its search for the best legend place took over a second of wall
    time, as it does on a busy machine: a written figure's warnings must not depend on load.
    Here every clock reading is two seconds after the last."""
    from matplotlib.legend import time as legend_time

    from anchorcov.reports.figures.style import new_figure, save_figure

    clock = iter(range(0, 10**6, 2))
    monkeypatch.setattr(legend_time, "perf_counter", lambda: float(next(clock)))
    fig = new_figure(3, 2)
    ax = fig.add_subplot()
    ax.plot(np.arange(2000.0), label="H(t)")
    ax.legend()  # loc="best", matplotlib's default
    named = type("Named", (), {"name": "x"})()  # all save_figure reads of the results
    save_figure(named, fig, tmp_path, "legend", "a legend", ["png"])  # type: ignore[arg-type]
    assert not [w for w in recwarn if "legend" in str(w.message)], [str(w.message) for w in recwarn]
    # The same figure without the filter does warn: the clock above is what triggers it.
    with pytest.warns(UserWarning, match="can be slow"):
        fig.savefig(tmp_path / "again.png", dpi=20)


def test_plot_results_and_write_report_on_their_own(tmp_path: Path):
    """The public entry points: PNG and SVG on request, and a report that draws its figures."""
    manifest = {
        "package_version": "0.1.0",
        "scenarios": {
            "small": _write_scenario(tmp_path, "small", [], [[]], ("cvt", "aoc"), (0, 1))
        },
        "runs": [],
    }
    _write_manifest(tmp_path, manifest)
    paths = plot_results(tmp_path, ("png", "svg"))
    assert [p.name for p in paths] == ["small_coverage.png", "small_coverage.svg"]
    assert "<svg" in paths[1].read_text(encoding="utf-8")[:2000]
    paths[0].unlink()
    md, page = write_report(tmp_path)
    assert (tmp_path / "figures" / "small_coverage.png").is_file()  # drawn again by the report
    assert "](figures/small_coverage.png)" in md.read_text(encoding="utf-8")
    assert "data:image/png;base64," in page.read_text(encoding="utf-8")


def test_a_missing_scenario_or_an_empty_directory_does_not_crash(tmp_path: Path):
    """An empty directory gets a report that says so, with none of the paper's claims: none of
    the experiments they rest on ran."""
    _write_manifest(tmp_path, {"scenarios": {}})
    assert plot_results(tmp_path) == []
    md, _ = write_report(tmp_path)
    text = md.read_text(encoding="utf-8")
    assert "records no scenario" in text
    assert "claims" not in text and "not run" not in text.lower()


def test_a_scenario_that_no_longer_validates_is_skipped_with_a_warning(tmp_path: Path):
    entry = _write_scenario(tmp_path, "orientation", [], [[]], ("aoc",), (0,))
    entry["config"]["workspace"]["radius"] = -1.0  # as if written by another version
    _write_manifest(tmp_path, {"scenarios": {"orientation": entry}, "runs": []})
    with pytest.warns(UserWarning, match="orientation: figures not drawn: .*workspace.radius"):
        assert plot_results(tmp_path) == []


def test_no_manifest_is_a_clear_error(tmp_path: Path):
    with pytest.raises(FileNotFoundError, match=r"manifest\.json"):
        plot_results(tmp_path)


def test_unknown_format_is_refused(tmp_path: Path):
    with pytest.raises(ValueError, match="allowed: png, svg, pdf"):
        plot_results(tmp_path, ("bmp",))


def test_re_simulation_reproduces_the_stored_trajectory(results: Path):
    data = load_results(results).scenarios["dynamic-anchor"]
    task = data.task("aoc", 0, 0)
    assert task is not None
    snaps = record_run(data.point(0).scenario(), "aoc", 0, lambda k: True, final=True)
    stored = task.robots()
    assert [sn.step for sn in snaps] == list(range(STEPS + 1))
    for sn in snaps:
        np.testing.assert_array_equal(sn.positions[:, 0], stored["x"][sn.step])
        np.testing.assert_array_equal(sn.positions[:, 1], stored["y"][sn.step])
        np.testing.assert_allclose(
            sn.anchor, [task.series["anchor_x"][sn.step], task.series["anchor_y"][sn.step]]
        )


# --- statistics -------------------------------------------------------------------------------


@pytest.mark.parametrize("exponent", [0.5, 1.0, 0.25, 1.5])
def test_growth_fit_recovers_a_known_exponent(exponent: float):
    t = np.arange(0, 401, dtype=np.float64)
    r = 3.7 * t**exponent
    fit = fit_growth_exponent(t, r)
    assert fit.exponent == pytest.approx(exponent, abs=1e-9)
    assert math.exp(fit.log_coefficient) == pytest.approx(3.7, rel=1e-9)
    assert fit.points == 201  # T = 200 … 400: the second half


def test_growth_fit_ignores_the_transient_and_needs_two_points():
    t = np.arange(0, 101, dtype=np.float64)
    r = np.where(t < 50, 100.0 * t, 2.0 * t)  # a steep start, then linear growth
    assert fit_growth_exponent(t, r).exponent == pytest.approx(1.0, abs=1e-9)
    assert math.isnan(fit_growth_exponent([0.0, 1.0], [0.0, 1.0]).exponent)
    assert math.isnan(fit_growth_exponent(t, np.zeros_like(t)).exponent)


# --- the report -------------------------------------------------------------------------------


def _section(text: str, heading: str) -> list[str]:
    lines = text.splitlines()
    start = lines.index(heading) + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("## ")), len(lines))
    return [line for line in lines[start:end] if line.strip()]


def test_report_links_every_figure_and_every_link_resolves(
    results: Path, report: tuple[Path, Path]
):
    md, _ = report
    assert md == results / "REPORT.md"
    text = md.read_text(encoding="utf-8")
    links = re.findall(r"!\[([^\]]*)\]\(([^)]+)\)", text)
    assert links
    for alt, target in links:
        assert not target.startswith(("/", "http"))
        path = results / target
        assert path.is_file(), target
        assert Path(target).stem in alt  # the image names the figure it shows
    linked = {Path(t).name for _, t in links}
    assert linked == {p.name for p in (results / "figures").glob("*.png")}


def test_report_has_a_table_per_experiment(report: tuple[Path, Path]):
    text = report[0].read_text(encoding="utf-8")
    for name in ("small", "noise", "scalability", "orientation", "dynamic-anchor"):
        assert f"### {name}" in text
    small = text[text.index("### small") : text.index("### large")]
    rows = [line for line in small.splitlines() if line.startswith("| ")]
    header = rows[0]
    for column in (
        "final H",
        "H*",
        "final r",
        "R(T)",
        "steps to convergence",
        "consensus rounds",
        "agreed radius",
        "agreed angle",
        "n trials",
    ):
        assert column in header
    body = rows[1:]
    assert len(body) == 3  # cvt, aoc-nc, aoc at the one point
    assert all(row.rstrip(" |").endswith("2") for row in body)  # two trials each
    assert any("±" in row for row in body)
    large = text[text.index("### large") :].split("###")[1]
    assert "Not run" in large


def test_claims_section_has_one_line_per_claim_with_numbers(report: tuple[Path, Path]):
    lines = _section(report[0].read_text(encoding="utf-8"), "## The paper's claims, measured")
    assert len(lines) == 5
    for k, line in enumerate(lines, start=1):
        assert line.startswith(f"- **({k})"), line
        assert re.search(r"\d", line.split("**", 2)[2]) or "not run" in line
        assert re.search(r"holds|does not hold|not run", line, re.IGNORECASE)
    assert "large: not run" in lines[0] and "small: " in lines[0]
    assert "%" in lines[0] and "%" in lines[1]
    assert "Spearman ρ" in lines[2]
    assert "N = 3" in lines[3] and "N = 5" in lines[3]
    assert "σ_AP = 0.1 m: exponent" in lines[4]


def test_report_states_the_radius_error(report: tuple[Path, Path]):
    text = report[0].read_text(encoding="utf-8")
    rows = _section(text, "## Boundary agreement versus localisation error")
    table = [r for r in rows if r.startswith("| small |")]
    assert len(table) == 3
    cvt = next(r for r in table if "CVT" in r)
    assert cvt.split("|")[4].strip().startswith("0")  # CVT uses r* exactly


def test_html_is_standalone(report: tuple[Path, Path]):
    md, page = report
    text = page.read_text(encoding="utf-8")
    images = re.findall(r"!\[", md.read_text(encoding="utf-8"))
    assert text.count('<img src="data:image/png;base64,') == len(images)
    assert "http://" not in text and "https://" not in text
    assert 'src="figures' not in text and "href=" not in text
    assert "<table>" in text and "<h2>The paper&#x27;s claims, measured</h2>" in text


def test_markdown_converter_escapes_and_embeds(tmp_path: Path):
    Image.new("RGB", (4, 4)).save(tmp_path / "a.png")
    md = "\n".join(
        [
            "# Title <b>",
            "",
            "Some **bold** and `code` with <script>alert(1)</script>.",
            "",
            "- one *item*",
            "- two & three",
            "",
            "| a | b |",
            "|---|---|",
            "| <i>x</i> | 1 |",
            "",
            "![a figure](a.png)",
        ]
    )
    page = markdown_to_html(md, tmp_path)
    assert "<h1>Title &lt;b&gt;</h1>" in page
    assert "<strong>bold</strong>" in page and "<code>code</code>" in page
    assert "<script>" not in page and "&lt;script&gt;" in page
    assert "<ul><li>one <em>item</em></li><li>two &amp; three</li></ul>" in page
    assert "<td>&lt;i&gt;x&lt;/i&gt;</td>" in page and "<th>a</th>" in page
    assert 'src="data:image/png;base64,' in page


# --- animation --------------------------------------------------------------------------------


def test_mp4_without_ffmpeg_names_the_missing_tool(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None)
    with pytest.raises(ValueError, match="ffmpeg"):
        animate("small", "aoc", 0, tmp_path / "run.mp4")
    assert not (tmp_path / "run.mp4").exists()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"out": "run.avi"}, "allowed: a path ending in .gif or .mp4"),
        ({"robot": 7}, "robot 7"),
        ({"stride": 0}, "stride"),
        ({"method": "gps"}, "method 'gps'"),
    ],
)
def test_animate_refuses_bad_arguments(tmp_path: Path, kwargs: dict[str, Any], match: str):
    args = {"method": "aoc", "out": "run.gif", **kwargs}
    s = load_scenario("small", ["steps=2", "metrics.restarts=0"])
    with pytest.raises(ValueError, match=match):
        animate(s, args.pop("method"), 0, tmp_path / args.pop("out"), **args)


def test_plot_reports_a_skipped_scenario_in_one_line(tmp_path: Path, capsys):
    """On the command line the warning is one line, not Python's file, line and source."""
    from anchorcov.cli import main

    entry = _write_scenario(tmp_path, "orientation", [], [[]], ("aoc",), (0,))
    entry["config"]["workspace"]["radius"] = -1.0
    _write_manifest(tmp_path, {"scenarios": {"orientation": entry}, "runs": []})
    assert main(["plot", str(tmp_path)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("anchorcov: warning: orientation: figures not drawn:")
