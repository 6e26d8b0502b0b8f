"""The report's section "Beyond the paper": the filtered anchor estimate (``aoc-kf``) measured.

Each robot may filter its anchor detections in its own odometry frame (docs/estimator.md), which
no published AOC does. From the stored summaries and per-state tables this section gives, where
the experiments ran (a part whose experiment is absent is left out, the whole section when none
ran):

- ``noise``: r(T) of every method against σ_AP, the ratio of AOC's to the filtered method's, the
  growth exponent of each method's trial-mean R(T) (paper-notes §7), the fitted law
  ``R(T) ≈ c · σ^a · T^b`` with bootstrap intervals for AOC and the filtered method, and the
  issue's targets (≥ :data:`GAIN_TARGET` × lower r(T) at the largest σ_AP, exponent ≤
  :data:`EXPONENT_TARGET` at every σ_AP, the same results at σ_AP = 0);
- ``dynamic-anchor``: r(T), R(T) and where each robot centred its workspace against the moving
  anchor (its distance from it and its lag behind it along the motion), with and without the
  filter (no worse: neither paired difference significantly positive);
- ``drift``: r(T) of both against the odometry drift, and the drift from which the filtered
  final regret is no longer significantly lower (a paired one-sided t-test over seeds).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..experiments.reading import Results, ScenarioResults
from ._numbers import pm, values
from .figures import FigureFile, method_label, noise_growth
from .figures.beyond import (
    FILTER_TAG,
    FILTERED,
    LAW_LEVEL,
    LAW_RESAMPLES,
    LAW_START_FRACTION,
    RegretLaw,
    centre_lag,
    drift_values,
    fit_regret_law,
)

__all__ = ["EXPONENT_TARGET", "GAIN_TARGET", "IDENTICAL_RTOL", "beyond_section", "law_text"]

# Issue 19's targets on `noise`: at the largest σ_AP the filtered final regret at least this many
# times lower than AOC's, and its R(T) growth exponent at most this at every σ_AP.
GAIN_TARGET = 10.0
EXPONENT_TARGET = 0.5
# "The filter changes nothing at σ_AP = 0": paired final regrets equal to this relative tolerance.
IDENTICAL_RTOL = 1e-9
BASELINE = "aoc"
# Paired one-sided t-tests over seeds at this level: on the drift sweep, whether the filter still
# lowers the final regret; on dynamic-anchor, whether it lags more than AOC.
SIGNIFICANCE = 0.05


def _figures(figures: Sequence[FigureFile], scenario: str) -> list[str]:
    lines = []
    for fig in figures:
        if fig.scenario != scenario or FILTER_TAG not in fig.name:
            continue
        path = next((p for ext in (".png", ".svg") for p in fig.paths if p.suffix == ext), None)
        if path is not None:
            alt = f"{fig.name}: {fig.caption}".replace("[", "(").replace("]", ")")
            lines += [f"![{alt}](figures/{path.name})", ""]
    return lines


def _mean(data: ScenarioResults, method: str, point: int, key: str = "final_regret") -> float:
    v = values(data.tasks_for(method, point), key)
    return float(v.mean()) if v.size else math.nan


def _greater_p(diff: np.ndarray) -> float:
    """p of a one-sided t-test that the mean of paired differences ``diff`` is above 0 (NaN
    with fewer than two; 0 or 1 for a constant positive or non-positive difference)."""
    if diff.size < 2:
        return math.nan
    if np.ptp(diff) == 0:
        return 0.0 if diff[0] > 0 else 1.0
    from scipy import stats  # here, not at import: most of a second that plot and animate skip

    return float(stats.ttest_1samp(diff, 0.0, alternative="greater").pvalue)


def _lower_p(data: ScenarioResults, point: int) -> float:
    """p of a paired one-sided t-test that the filtered final regret is below AOC's, over the
    seeds both finished at ``point`` (NaN with fewer than two)."""
    a = {t.seed: t.value("final_regret") for t in data.tasks_for(BASELINE, point)}
    b = {t.seed: t.value("final_regret") for t in data.tasks_for(FILTERED, point)}
    seeds = sorted(s for s in set(a) & set(b) if math.isfinite(a[s]) and math.isfinite(b[s]))
    return _greater_p(np.array([a[s] - b[s] for s in seeds]))


def _met(ok: bool) -> str:
    return "met" if ok else "not met"


def law_text(law: RegretLaw) -> str:
    """``R(T) ≈ c · σ^a · T^b`` with each interval, as the report and paper-notes §7 quote it."""
    c = math.exp(law.log_c)
    c_lo, c_hi = (math.exp(x) for x in law.log_c_ci)
    return (
        f"R(T) ≈ {c:.3g} · σ^{law.a:.2f} · T^{law.b:.2f} "
        f"(a ∈ [{law.a_ci[0]:.2f}, {law.a_ci[1]:.2f}], b ∈ [{law.b_ci[0]:.2f}, "
        f"{law.b_ci[1]:.2f}], c ∈ [{c_lo:.3g}, {c_hi:.3g}]; residual std of log R "
        f"{law.rms:.2f}; {law.trials} trials at σ_AP = "
        f"{', '.join(f'{s:g}' for s in law.sigmas)} m)"
    )


def _noise_part(data: ScenarioResults, figures: Sequence[FigureFile]) -> list[str]:
    methods = data.run_methods()
    points = sorted(data.run_points(), key=lambda p: p.anchor_sigma)
    growth = {m: {g.point: g.fit.exponent for g in noise_growth(data, m)} for m in methods}
    head = [f"r(T) {method_label(m)}" for m in methods]
    expo = [f"exponent {method_label(m)}" for m in methods]
    lines = [
        "### Anchor noise (`noise`)",
        "",
        f"Final regret r(T) (mean ± std over trials), the ratio of {method_label(BASELINE)}'s "
        f"mean to {method_label(FILTERED)}'s, and the exponent of R(T) ≈ c T^a fitted to each "
        "method's trial-mean R(T) over the second half of the run (paper-notes §7).",
        "",
        "| σ_AP (m) | " + " | ".join([*head, "ratio", *expo]) + " |",
        "|" + "---|" * (2 + 2 * len(methods)),
    ]
    for p in points:
        ratio = _mean(data, BASELINE, p.index) / _mean(data, FILTERED, p.index)
        cells = [pm(values(data.tasks_for(m, p.index), "final_regret"), 3) for m in methods]
        cells.append(f"{ratio:.3g}" if math.isfinite(ratio) else "—")
        for m in methods:
            a = growth[m].get(p.index, math.nan)
            cells.append(f"{a:.2f}" if math.isfinite(a) else "—")
        lines.append(f"| {p.anchor_sigma:g} | " + " | ".join(cells) + " |")
    lines.append("")
    targets = []
    if points and BASELINE in methods and points[-1].anchor_sigma > 0:
        top = points[-1]
        ratio = _mean(data, BASELINE, top.index) / _mean(data, FILTERED, top.index)
        if math.isfinite(ratio):
            targets.append(
                f"at σ_AP = {top.anchor_sigma:g} m, {method_label(FILTERED)}'s mean r(T) is "
                f"{ratio:.3g}× lower than {method_label(BASELINE)}'s (target ≥ "
                f"{GAIN_TARGET:g}×: {_met(ratio >= GAIN_TARGET)})"
            )
    exps = [a for a in growth.get(FILTERED, {}).values() if math.isfinite(a)]
    if exps:
        targets.append(
            f"{method_label(FILTERED)}'s growth exponent is at most {max(exps):.2f} over the "
            f"{len(exps)} σ_AP > 0 (target ≤ {EXPONENT_TARGET:g} at every σ_AP: "
            f"{_met(max(exps) <= EXPONENT_TARGET)})"
        )
    zero = next((p for p in points if p.anchor_sigma == 0), None)
    if zero is not None and BASELINE in methods:
        a = {t.seed: t.value("final_regret") for t in data.tasks_for(BASELINE, zero.index)}
        b = {t.seed: t.value("final_regret") for t in data.tasks_for(FILTERED, zero.index)}
        seeds = sorted(set(a) & set(b))
        if seeds:
            gap = max(abs(a[s] - b[s]) / max(abs(a[s]), 1e-300) for s in seeds)
            same = gap <= IDENTICAL_RTOL
            targets.append(
                f"at σ_AP = 0 the two methods' final regrets differ by at most {gap:.2g} "
                f"(relative, {len(seeds)} paired seeds; target: the same to rounding, "
                f"{IDENTICAL_RTOL:g}: {_met(same)})"
            )
    if targets:
        lines += ["Targets (issue 19):", "", *(f"- {t}" for t in targets), ""]
    laws = [law for m in (BASELINE, FILTERED) if (law := fit_regret_law(data, m)) is not None]
    if laws:
        lines += [
            "The law that holds in place of Theorem 2's √T: least squares on log R = log c + "
            "a log σ_AP + b log T over every trial's R(T) at T ≥ "
            f"{LAW_START_FRACTION:g} T_max and σ_AP > 0; {100 * LAW_LEVEL:g} % intervals from "
            f"{LAW_RESAMPLES} bootstrap resamples of whole trials within each σ_AP "
            "(paper-notes §7):",
            "",
            *(f"- {method_label(law.method)}: {law_text(law)}" for law in laws),
            "",
        ]
    return lines + _figures(figures, data.name)


def _cell(v: np.ndarray) -> str:
    """``pm`` of the finite values (trials stored without the centres give NaN), "—" if none."""
    v = v[np.isfinite(v)]
    return pm(v, 3) if v.size else "—"


def _anchor_part(data: ScenarioResults, figures: Sequence[FigureFile]) -> list[str]:
    lines = [
        "### Moving anchor (`dynamic-anchor`)",
        "",
        "Each robot builds its workspace about its own anchor estimate, in its own frame; the "
        "run records where that centre lay in the world (docs/results.md). Per trial, over the "
        "robots and the steps: the centre's distance to the true anchor at the state the step "
        "observed (mean, and the worst robot's), and its lag, the distance behind the anchor "
        "along its motion, over the steps from which the anchor moves on (0 on average for an "
        "unbiased estimate). Mean ± std over trials.",
        "",
        "| method | final r | R(T) | lag behind the moving anchor (m) | centre distance (m) "
        "| worst robot's distance (m) | n trials |",
        "|---|---|---|---|---|---|---|",
    ]
    lags: dict[str, dict[int, tuple[float, float, float]]] = {}
    for method in data.run_methods():
        tasks = data.tasks_for(method)
        lags[method] = {t.seed: centre_lag(t) for t in tasks if t.has_series}
        lag, dist, worst = (np.array([v[k] for v in lags[method].values()]) for k in range(3))
        lines.append(
            f"| {method_label(method)} | {pm(values(tasks, 'final_regret'), 3)} | "
            f"{pm(values(tasks, 'cumulative_regret'), 3)} | {_cell(lag)} | {_cell(dist)} "
            f"| {_cell(worst)} | {len(tasks)} |"
        )
    lines.append("")
    if BASELINE in lags:
        r_kf, r_aoc = (
            values(data.tasks_for(m), "final_regret").mean() for m in (FILTERED, BASELINE)
        )
        seeds = sorted(set(lags[FILTERED]) & set(lags[BASELINE]))
        regret = _met(bool(r_kf <= r_aoc))
        verdicts = [f"mean final regret {r_kf:.3g} against {r_aoc:.3g} ({regret})"]
        for k, what in ((0, "lag"), (1, "centre distance")):
            pairs = np.array([(lags[FILTERED][s][k], lags[BASELINE][s][k]) for s in seeds])
            pairs = pairs[np.isfinite(pairs).all(axis=1)] if pairs.size else pairs
            if not pairs.size:
                verdicts.append(f"{what} not measured (the tasks were stored without the centres)")
                continue
            worse = pairs[:, 0] - pairs[:, 1]
            p = _greater_p(worse)
            mean_kf, mean_aoc = pairs.mean(axis=0)
            verdicts.append(
                f"mean {what} {mean_kf:.3g} m against {mean_aoc:.3g} m, paired difference "
                f"{worse.mean():+.2g} m over {worse.size} seeds, larger with p = {p:.2g} "
                f"(one-sided paired t-test; met unless p < {SIGNIFICANCE:g}: "
                f"{_met(not p < SIGNIFICANCE)})"
            )
        lines += [
            f"Target (issue 19): {method_label(FILTERED)} no worse than "
            f"{method_label(BASELINE)}: " + "; ".join(verdicts) + ".",
            "",
        ]
    return lines + _figures(figures, data.name)


def _drift_part(data: ScenarioResults, figures: Sequence[FigureFile]) -> list[str]:
    drift = drift_values(data)
    order = sorted(drift, key=lambda i: drift[i])
    sigma = data.points[0].anchor_sigma if data.points else math.nan
    lines = [
        "### Odometry drift (`drift`)",
        "",
        f"At σ_AP = {sigma:g} m, each robot's odometry a random walk of the given strength; the "
        "filter models it (docs/estimator.md), so its steady-state variance rises towards σ_AP² "
        "as the drift grows.",
        "",
        f"| drift (m/√s) | r(T) {method_label(BASELINE)} | r(T) {method_label(FILTERED)} "
        "| ratio | p (filtered lower) |",
        "|---|---|---|---|---|",
    ]
    stops = None
    for i in order:
        ratio = _mean(data, BASELINE, i) / _mean(data, FILTERED, i)
        p = _lower_p(data, i)
        if stops is None and not p < SIGNIFICANCE:
            stops = drift[i]
        lines.append(
            f"| {drift[i]:g} | {pm(values(data.tasks_for(BASELINE, i), 'final_regret'), 3)} | "
            f"{pm(values(data.tasks_for(FILTERED, i), 'final_regret'), 3)} | "
            f"{f'{ratio:.3g}' if math.isfinite(ratio) else '—'} | "
            f"{f'{p:.2g}' if math.isfinite(p) else '—'} |"
        )
    lines.append("")
    if data.tasks_for(BASELINE) and data.tasks_for(FILTERED):
        lines += [
            (
                f"Filtering stops helping at drift {stops:g} m/√s: from there the filtered "
                f"final regret is no longer significantly below AOC's (paired one-sided t-test "
                f"over seeds, p ≥ {SIGNIFICANCE:g})."
                if stops is not None
                else "Filtering lowers the final regret significantly at every drift swept "
                f"(paired one-sided t-test over seeds, p < {SIGNIFICANCE:g})."
            ),
            "",
        ]
    return lines + _figures(figures, data.name)


def beyond_section(results: Results, figures: Sequence[FigureFile]) -> list[str]:
    """The section's lines (empty when neither ``noise`` nor ``dynamic-anchor`` ran the
    filtered method and ``drift`` did not run)."""
    parts: list[str] = []
    noise = results.get("noise")
    if noise is not None and noise.tasks_for(FILTERED):
        parts += _noise_part(noise, figures)
    anchor = results.get("dynamic-anchor")
    if anchor is not None and anchor.tasks_for(FILTERED):
        parts += _anchor_part(anchor, figures)
    drift = results.get("drift")
    if drift is not None:
        parts += _drift_part(drift, figures)
    if not parts:
        return []
    return [
        "## Beyond the paper: a filtered anchor estimate",
        "",
        f"{method_label(FILTERED)} (`{FILTERED}`) is AOC with each robot filtering its anchor "
        "detections in its own odometry frame, a constant-velocity Kalman filter whose variance "
        "also weighs the consensus (docs/estimator.md); no published AOC does this. The paper's "
        'figures (section "Experiments") keep the paper\'s methods; these are its own.',
        "",
        *parts,
    ]
