"""The report's section "Beyond the paper" (anchorcov.reports.beyond) and its fitted law.

A tiny results directory in the sweep runner's format (short ``small`` runs, as
``tests/test_reports.py`` writes them) holds ``noise``, ``dynamic-anchor`` and ``drift`` with
the filtered method; the section's numbers are recomputed here from the stored summaries and
per-state tables, and the law is checked against an exact power law.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from anchorcov.experiments.reading import FinishedTask, PointSpec, ScenarioResults, load_results
from anchorcov.reports import draw_figures, write_report
from anchorcov.reports.beyond import beyond_section
from anchorcov.reports.figures.beyond import (
    LAW_START_FRACTION,
    fit_regret_law,
    plot_filter_tracking,
)
from test_reports import _write_manifest, _write_scenario

# One xdist worker runs this file: its module fixture (three sweeps and their report, some 3 s
# of CPU) is then made once, not in each worker that draws one of its tests.
pytestmark = pytest.mark.xdist_group("beyond")

SIGMAS = (0.0, 0.3, 0.6)
DRIFTS = (0.0, 2.0)


def _paired_greater_p(a: np.ndarray, b: np.ndarray) -> float:
    """SciPy's one-sided paired t-test that ``a`` is above ``b`` (the section computes it its own
    way, from the differences); SciPy's stats imported here, not at collection."""
    from scipy import stats

    return float(stats.ttest_rel(a, b, alternative="greater").pvalue)


@pytest.fixture(scope="module")
def beyond(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("beyond")
    scenarios = {
        "noise": _write_scenario(
            out,
            "noise",
            [],
            [[("sensors.anchor_sigma", s)] for s in SIGMAS],
            ("cvt", "aoc", "aoc-kf"),
            (0, 1, 2),
        ),
        "dynamic-anchor": _write_scenario(
            out,
            "dynamic-anchor",
            ["anchor.waypoints=[[-0.5, -0.5]]", "anchor.speed=0.1", "sensors.anchor_sigma=0.1"],
            [[]],
            ("aoc", "aoc-kf"),
            (0, 1),
        ),
        "drift": _write_scenario(
            out,
            "drift",
            ["sensors.anchor_sigma=0.5"],
            [[("sensors.odometry_drift", d)] for d in DRIFTS],
            ("aoc", "aoc-kf"),
            (0, 1, 2),
        ),
    }
    _write_manifest(out, {"package_version": "0.1.0", "scenarios": scenarios, "runs": []})
    md, _ = write_report(out, draw_figures(out, ("png",)))
    return out, md.read_text(encoding="utf-8")


def _part(text: str, heading: str) -> str:
    start = text.index(heading)
    end = text.find("\n#", start + len(heading))
    return text[start : end if end >= 0 else len(text)]


def _pm(v: np.ndarray) -> str:
    return f"{v.mean():.3g} ± {np.std(v, ddof=1):.2g}"


def test_the_noise_table_is_the_stored_summaries(beyond: tuple[Path, str]) -> None:
    out, text = beyond
    part = _part(text, "### Anchor noise")
    data = load_results(out).scenarios["noise"]
    regrets = {}
    for k, sigma in enumerate(SIGMAS):
        row = next(line for line in part.splitlines() if line.startswith(f"| {sigma:g} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        for j, method in enumerate(("cvt", "aoc", "aoc-kf"), start=1):
            v = np.array([t.summary["final_regret"] for t in data.tasks_for(method, k)])
            assert cells[j] == _pm(v)
            regrets[method, k] = v
        assert cells[4] == f"{regrets['aoc', k].mean() / regrets['aoc-kf', k].mean():.3g}"
    top = regrets["aoc", 2].mean() / regrets["aoc-kf", 2].mean()
    assert f"mean r(T) is {top:.3g}× lower" in part
    assert ("target ≥ 10×: met" in part) == (top >= 10)
    # σ_AP = 0: the filter is the recursive mean of exact detections, the same as AOC.
    assert np.array_equal(regrets["aoc", 0], regrets["aoc-kf", 0])
    assert "differ by at most 0 (relative, 3 paired seeds" in part


def test_the_law_is_an_independent_least_squares_fit(beyond: tuple[Path, str]) -> None:
    out, text = beyond
    part = _part(text, "### Anchor noise")
    for method, label in (("aoc", "AOC (consensus)"), ("aoc-kf", "AOC (filtered anchor)")):
        rows = []
        for k in (1, 2):
            for seed in (0, 1, 2):
                table = pq.read_table(out / "noise" / "tasks" / method / f"p{k}-s{seed}.parquet")
                r = table.column("cumulative_regret").to_numpy()
                t = np.arange(r.size)
                keep = (t >= LAW_START_FRACTION * (r.size - 1)) & (t > 0) & (r > 0)
                rows += [(1.0, math.log(SIGMAS[k]), math.log(ti), math.log(ri))
                         for ti, ri in zip(t[keep], r[keep], strict=True)]  # fmt: skip
        x = np.array(rows)
        (log_c, a, b), *_ = np.linalg.lstsq(x[:, :3], x[:, 3], rcond=None)
        line = next(s for s in part.splitlines() if s.startswith(f"- {label}: R(T) ≈"))
        assert f"{math.exp(log_c):.3g} · σ^{a:.2f} · T^{b:.2f}" in line
        lo, hi = map(float, re.search(r"b ∈ \[([-\d.]+), ([-\d.]+)\]", line).groups())
        assert lo <= round(b, 2) <= hi and "6 trials at σ_AP = 0.3, 0.6 m" in line


def _synthetic(tmp_path: Path, law: tuple[float, float, float], scatter: float) -> ScenarioResults:
    """A noise sweep whose every trial's R(T) is c σ^a T^b times exp(trial offset)."""
    c, a, b = law
    rng = np.random.default_rng(1)
    points, tasks = [], []
    for k, sigma in enumerate((0.5, 1.0, 2.0)):
        points.append(PointSpec(k, "", (), {"sensors": {"anchor_sigma": sigma}}))
        for seed in range(4):
            t = np.arange(41, dtype=np.float64)
            r = c * sigma**a * t**b * math.exp(scatter * rng.standard_normal())
            path = tmp_path / f"p{k}-s{seed}.parquet"
            pq.write_table(pa.table({"step": t.astype(np.int64), "cumulative_regret": r}), path)
            tasks.append(FinishedTask("noise", "aoc", k, seed, {}, path))
    return ScenarioResults("noise", {}, ["aoc"], list(range(4)), points, tasks)


def test_the_law_recovers_an_exact_power_law_with_an_interval_of_zero_width(tmp_path: Path):
    law = fit_regret_law(_synthetic(tmp_path, (3.0, 1.7, 0.4), 0.0), "aoc")
    assert law is not None
    assert (math.exp(law.log_c), law.a, law.b) == pytest.approx((3.0, 1.7, 0.4), rel=1e-9)
    assert law.a_ci == pytest.approx((1.7, 1.7), rel=1e-9) and law.rms < 1e-9
    assert (law.trials, law.points) == (12, 12 * 21)


def test_trial_scatter_widens_the_interval_around_the_exponents(tmp_path: Path):
    law = fit_regret_law(_synthetic(tmp_path, (3.0, 1.7, 0.4), 0.3), "aoc")
    assert law is not None
    # A per-trial factor moves the level, not the slope in T: b stays exact, a gets an interval.
    assert law.b_ci == pytest.approx((0.4, 0.4), rel=1e-9)
    assert law.a_ci[0] < law.a < law.a_ci[1] and law.a_ci[1] - law.a_ci[0] > 0.05
    assert fit_regret_law(_synthetic(tmp_path, (3.0, 1.7, 0.4), 0.0), "aoc-kf") is None


def test_the_centre_lag_is_each_robots_workspace_centre_behind_the_true_anchor(beyond) -> None:
    """Lag along the anchor's motion, distance and the worst robot's distance, from the stored
    workspace centres and true anchor (row t holds step t − 1's centres, measured against the
    anchor of row t − 1); the verdicts' paired tests recomputed with scipy."""
    out, text = beyond
    part = _part(text, "### Moving anchor")
    found: dict[str, dict[str, np.ndarray]] = {}
    for method, label in (("aoc", "AOC (consensus)"), ("aoc-kf", "AOC (filtered anchor)")):
        rows: dict[str, list[float]] = {"lag": [], "distance": [], "worst": []}
        for seed in (0, 1):
            table = pq.read_table(out / "dynamic-anchor" / "tasks" / method / f"p0-s{seed}.parquet")
            cx = np.array(table.column("centre_x").to_pylist())
            cy = np.array(table.column("centre_y").to_pylist())
            ax, ay = (table.column(c).to_numpy() for c in ("anchor_x", "anchor_y"))
            # The anchor moves at constant speed towards (-0.5, -0.5) from (0, 0) and stops.
            u = -np.array([1.0, 1.0]) / math.sqrt(2)
            behind, dist, worst = [], [], []
            for t in range(1, ax.size):
                gx, gy = ax[t - 1] - cx[t], ay[t - 1] - cy[t]
                d = np.sqrt(gx**2 + gy**2)
                dist.append(d.mean())
                worst.append(d.max())
                if (ax[t], ay[t]) != (ax[t - 1], ay[t - 1]):
                    behind.append(np.mean(gx * u[0] + gy * u[1]))
            rows["lag"].append(np.mean(behind))
            rows["distance"].append(np.mean(dist))
            rows["worst"].append(np.mean(worst))
            # The summary's mean_centre_error is the same distance.
            marker = json.loads(
                (out / "dynamic-anchor" / "tasks" / method / f"p0-s{seed}.json").read_text()
            )
            assert marker["mean_centre_error"] == pytest.approx(rows["distance"][-1], rel=1e-12)
        cells = next(s for s in part.splitlines() if s.startswith(f"| {label} |")).split("|")
        for column, key in ((4, "lag"), (5, "distance"), (6, "worst")):
            assert cells[column].strip() == _pm(np.array(rows[key])), key
        found[method] = {k: np.array(v) for k, v in rows.items()}
    for key, what in (("lag", "lag"), ("distance", "centre distance")):
        kf, aoc = found["aoc-kf"][key], found["aoc"][key]
        p = _paired_greater_p(kf, aoc)
        assert f"mean {what} {kf.mean():.3g} m against {aoc.mean():.3g} m" in part
        verdict = "not met" if p < 0.05 else "met"
        assert (
            f"larger with p = {p:.2g} (one-sided paired t-test; met unless p < 0.05: {verdict})"
            in part
        )


def test_the_drift_sweep_says_where_filtering_stops_helping(beyond: tuple[Path, str]) -> None:
    out, text = beyond
    part = _part(text, "### Odometry drift")
    data = load_results(out).scenarios["drift"]
    stops = None
    for k, drift in enumerate(DRIFTS):
        a, b = (
            np.array([t.summary["final_regret"] for t in data.tasks_for(m, k)])
            for m in ("aoc", "aoc-kf")
        )
        p = _paired_greater_p(a, b)
        row = next(s for s in part.splitlines() if s.startswith(f"| {drift:g} |"))
        assert row.split("|")[5].strip() == f"{p:.2g}"
        if stops is None and p >= 0.05:
            stops = drift
    if stops is None:
        assert "lowers the final regret significantly at every drift swept" in part
    else:
        assert f"Filtering stops helping at drift {stops:g} m/√s" in part


def test_the_filter_figures_are_in_the_section_and_not_beside_the_papers(beyond):
    out, text = beyond
    section = text[text.index("## Beyond the paper") : text.index("## Boundary agreement")]
    experiments = text[text.index("## Experiments") :]
    for name in ("noise_filter_regret", "noise_filter_growth", "dynamic-anchor_filter_tracking"):
        assert f"(figures/{name}.png)" in section and name not in experiments
        assert (out / "figures" / f"{name}.png").is_file()
    assert "(figures/drift_filter_regret.png)" in section
    assert "(figures/noise_regret.png)" in experiments  # the paper's Fig. 9 stays where it was
    # The paper's claims cite the paper's figures only.
    claims = text[text.index("## The paper's claims") : text.index("## Beyond the paper")]
    assert "figure `noise_regret`" in claims and "_filter_" not in claims


def test_the_section_is_absent_without_its_experiments(tmp_path: Path) -> None:
    """noise and dynamic-anchor without the filtered method: no section, no filter figure."""
    scenarios = {
        "noise": _write_scenario(
            tmp_path, "noise", [], [[("sensors.anchor_sigma", 0.3)]], ("aoc",), (0,)
        ),
        "dynamic-anchor": _write_scenario(
            tmp_path,
            "dynamic-anchor",
            ["anchor.waypoints=[[-0.5, -0.5]]", "anchor.speed=0.1"],
            [[]],
            ("aoc",),
            (0,),
        ),
    }
    _write_manifest(tmp_path, {"package_version": "0.1.0", "scenarios": scenarios, "runs": []})
    figures = draw_figures(tmp_path, ("png",))
    md, _ = write_report(tmp_path, figures)
    text = md.read_text(encoding="utf-8")
    assert "Beyond the paper" not in text and not any("_filter_" in f.name for f in figures)


def test_tasks_stored_without_the_centres_still_read_and_say_so(tmp_path: Path) -> None:
    """A directory written before the workspace centres were recorded verifies and reads (the
    list columns it has); the moving-anchor table shows "—" for what it cannot measure, the
    verdict says so, and the tracking figure is left out."""
    scenarios = {
        "dynamic-anchor": _write_scenario(
            tmp_path,
            "dynamic-anchor",
            ["anchor.waypoints=[[-0.5, -0.5]]", "anchor.speed=0.1", "sensors.anchor_sigma=0.1"],
            [[]],
            ("aoc", "aoc-kf"),
            (0, 1),
            centres=False,
        )
    }
    _write_manifest(tmp_path, {"package_version": "0.1.0", "scenarios": scenarios, "runs": []})
    results = load_results(tmp_path)
    data = results.scenarios["dynamic-anchor"]
    assert set(data.tasks_for("aoc")[0].robots()) == {"x", "y", "radius", "angle"}
    text = "\n".join(beyond_section(results, []))
    row = next(s for s in text.splitlines() if s.startswith("| AOC (filtered anchor) |"))
    assert [c.strip() for c in row.split("|")[4:7]] == ["—", "—", "—"]
    assert "lag not measured (the tasks were stored without the centres)" in text
    assert plot_filter_tracking(data, tmp_path, ("png",)) == []
