"""The anchor estimator (``anchorcov.agent.anchor_estimate``, docs/estimator.md) against oracles.

- ``mean``: the running sample mean of the detections (computed here with NumPy), unbiased with
  variance σ²/t; its mean and its spread over many independent robots are checked against the
  normal and χ² distributions at a fixed false-alarm rate, on seeds drawn by hypothesis.
- ``kalman``: a constant-velocity anchor is tracked without lag in steady state, with the error
  variance of the discrete algebraic Riccati equation (scipy's solver, not the code's
  recursion); a filter told the anchor is static (a drifting frame: a random walk) lags a
  moving anchor by the analytic first-order lag ``v τ (1 − K∞)/K∞``. Without a velocity prior
  (``aoc-kf`` on a moving anchor) its start is the two-point difference, the limit of an ever
  wider prior, and it does not lag from the first step on, where a prior of mean 0 does.
- The filtered method: at σ_AP = 0 ``aoc-kf`` is ``aoc`` to rounding; with ``none`` every run is
  the paper's; the per-agent, batched and fused paths agree with the estimator on
  (tests/test_team.py, tests/test_fused.py); the scenario hash is unchanged by the default table.
"""

from __future__ import annotations

import hashlib
import json
import math
from statistics import NormalDist

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anchorcov.agent.agent import AgentConfig, CoverageAgent, anchor_weight
from anchorcov.agent.anchor_estimate import (
    AnchorEstimator,
    estimate_anchors,
    new_estimate_state,
    update_anchor_estimate,
    variance_weight,
)
from anchorcov.agent.observation import Observation
from anchorcov.experiments.config import load_scenario, scenario_hash, scenario_to_dict
from anchorcov.experiments.runner import anchor_estimator, prepare, simulate
from anchorcov.geometry import SE2, Uniform

# Two-sided false-alarm rate of each statistical check: with a few hundred checks over the
# hypothesis examples, a correct estimator fails one about once in 10⁴ runs of the suite.
ALARM = 1e-6
Z = -NormalDist().inv_cdf(ALARM / 2)  # ≈ 4.9


def _chi2_interval(dof: int) -> tuple[float, float]:
    """χ²'s two-sided ``ALARM`` interval for ``dof`` degrees of freedom (SciPy's stats imported
    here, not with the file: most of a second of every worker's collection)."""
    from scipy.stats import chi2

    lo, hi = chi2.ppf([ALARM / 2, 1 - ALARM / 2], dof)
    return float(lo), float(hi)


def _run(params: np.ndarray, detections: np.ndarray, sigma: float, dt: float) -> np.ndarray:
    """Feed detections (T, M, 2) of M independent robots through the compiled filter; returns
    the estimates (T, M, 2) and leaves the final state in ``_run.state``."""
    steps, m, _ = detections.shape
    state = new_estimate_state(m)
    sigmas = np.full(m, sigma)
    out = np.empty_like(detections)
    for k in range(steps):
        estimate_anchors(params, state, detections[k], sigmas, k * dt, out[k])
    _run.state = state  # type: ignore[attr-defined]
    return out


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    sigma=st.sampled_from([0.05, 0.5, 2.0]),
    steps=st.integers(1, 40),
)
def test_the_mean_is_unbiased_with_variance_sigma2_over_t(seed: int, sigma: float, steps: int):
    rng = np.random.default_rng(seed)
    m = 4000
    anchor = rng.uniform(-5, 5, 2)
    detections = anchor + sigma * rng.standard_normal((steps, m, 2))
    est = _run(AnchorEstimator("mean").packed(), detections, sigma, 0.5)
    # The running sample mean, to rounding.
    running = np.cumsum(detections, axis=0) / np.arange(1, steps + 1)[:, None, None]
    np.testing.assert_allclose(est, running, rtol=0, atol=1e-12 * (1 + sigma) * 10)
    # Its reported variance is σ²/t.
    np.testing.assert_allclose(_run.state[:, 4], sigma**2 / steps, rtol=1e-12)
    # Unbiased: the mean error over M robots ~ N(0, σ²/(t M)) per axis.
    err = est[-1] - anchor
    var = sigma**2 / steps
    assert np.all(np.abs(err.mean(axis=0)) <= Z * math.sqrt(var / m))
    # Variance σ²/t: Σ e² / (σ²/t) over both axes of M robots ~ χ²(2M).
    stat = float(np.sum(err**2) / var)
    lo, hi = _chi2_interval(2 * m)
    assert lo <= stat <= hi


def test_none_is_the_detection_and_its_variance():
    params = AnchorEstimator().packed()
    state = new_estimate_state()
    for k, z in enumerate([(1.0, 2.0), (-3.0, 0.5), (0.25, 7.0)]):
        update_anchor_estimate.py_func(params, state, z[0], z[1], 0.3, 0.1 * k)
        assert (state[0], state[1]) == z and state[4] == 0.3 * 0.3
    # Its consensus weight is the paper's 1/(σ² + σ₀²), bit for bit.
    assert variance_weight(state[4]) == anchor_weight(0.3)


def _steady_state(f: np.ndarray, q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """The posterior covariance and gain of the steady-state Kalman filter with transition
    ``f``, process noise ``q``, position measurement of variance ``r``, from scipy's DARE."""
    import scipy.linalg  # here, as stats (_chi2_interval)

    h = np.array([[1.0, 0.0]])
    prior = scipy.linalg.solve_discrete_are(f.T, h.T, q, np.array([[r]]))
    gain = prior @ h.T / (h @ prior @ h.T + r)
    return (np.eye(2) - gain @ h) @ prior, gain[:, 0]


def test_the_kalman_tracks_a_constant_velocity_anchor_without_steady_state_lag():
    """A constant-velocity anchor is tracked without lag: the steady-state error is unbiased,
    and its variance is what the DARE's steady-state gain K leaves of the detection noise on
    an anchor that does not accelerate: ``E = A E Aᵀ + K σ² Kᵀ``, ``A = (I − K H) F`` (scipy's
    Lyapunov solver), below the filter's own (the DARE's) posterior, which allows for
    acceleration."""
    import scipy.linalg  # here, as stats (_chi2_interval)

    dt, sigma, speed, tau = 1.0, 0.1, 0.0142, 10.0
    qa = speed**2 / tau
    est = AnchorEstimator("kalman", acceleration=qa, drift=0.0, velocity=speed)
    f = np.array([[1.0, dt], [0.0, 1.0]])
    q = qa * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    posterior, gain = _steady_state(f, q, sigma**2)
    closed = (np.eye(2) - np.outer(gain, [1.0, 0.0])) @ f
    error = scipy.linalg.solve_discrete_lyapunov(closed, sigma**2 * np.outer(gain, gain))
    assert error[0, 0] < posterior[0, 0]
    rng = np.random.default_rng(19)
    steps, m, burn = 300, 2000, 200
    t = np.arange(steps) * dt
    velocity = speed * np.array([math.cos(2.3), math.sin(2.3)])
    truth = np.array([0.6, 0.6]) + t[:, None] * velocity  # (T, 2)
    detections = truth[:, None, :] + sigma * rng.standard_normal((steps, m, 2))
    out = _run(est.packed(), detections, sigma, dt)
    # The filter's own covariance has converged to the DARE's.
    np.testing.assert_allclose(_run.state[:, 4], posterior[0, 0], rtol=1e-6)
    np.testing.assert_allclose(_run.state[:, 6], posterior[1, 1], rtol=1e-6)
    # At the last step the M robots' errors are independent draws of the steady-state error:
    # mean 0 (no lag) within the normal tolerance, spread the DARE's variance (χ²).
    err = out[-1] - truth[-1]
    p = error[0, 0]
    assert np.all(np.abs(err.mean(axis=0)) <= Z * math.sqrt(p / m))
    lo, hi = _chi2_interval(2 * m)
    assert lo <= float(np.sum(err**2) / p) <= hi
    # And the mean error over all robots stays within the same bound all along the steady state.
    lag = np.abs((out[burn:] - truth[burn:, None, :]).mean(axis=1))
    assert lag.max() <= Z * math.sqrt(p / m)
    # Steady-state variance well below a detection's: the point of filtering.
    assert p < 0.25 * sigma**2


def test_a_random_walk_filter_lags_a_moving_anchor_by_the_first_order_lag():
    """Told the anchor is static in a drifting frame (speed 0, drift q_d), the filter is the
    local-level model, gain K∞ = P⁻/(P⁻ + σ²) with P⁻ = (q + √(q² + 4qσ²))/2, q = q_d τ; on an
    anchor moving at v its steady-state lag is v τ (1 − K∞)/K∞ (noiseless detections)."""
    dt, sigma, drift, v = 0.5, 0.4, 0.05, 0.03
    est = AnchorEstimator("kalman", acceleration=0.0, drift=drift**2, velocity=0.0)
    q = drift**2 * dt
    prior = (q + math.sqrt(q * q + 4 * q * sigma**2)) / 2
    k = prior / (prior + sigma**2)
    expected = v * dt * (1 - k) / k
    steps = 400
    truth = np.column_stack([v * dt * np.arange(steps), np.zeros(steps)])
    out = _run(est.packed(), truth[:, None, :], sigma, dt)
    lag = truth[-1, 0] - out[-1, 0, 0]
    assert lag == pytest.approx(expected, rel=1e-9)
    assert out[-1, 0, 1] == 0.0
    # The constant-velocity filter, told the speed, has no such lag.
    cv = AnchorEstimator("kalman", acceleration=v**2 / 10.0, drift=drift**2, velocity=v)
    out = _run(cv.packed(), truth[:, None, :], sigma, dt)
    assert abs(truth[-1, 0] - out[-1, 0, 0]) < 1e-6 * expected


def _moving(steps: int, m: int, sigma: float, speed: float, seed: int) -> tuple:
    """A constant-velocity anchor from t = 0 (dt = 1 s) and M robots' detections of it."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps, dtype=np.float64)
    u = np.array([-1.0, -1.0]) / math.sqrt(2.0)
    truth = np.array([0.6, 0.6]) + t[:, None] * speed * u
    return truth, truth[:, None, :] + sigma * rng.standard_normal((steps, m, 2)), u


def test_without_a_velocity_prior_the_start_is_the_two_point_difference():
    """No velocity prior: the second detection sets p = z₂ and v = (z₂ − z₁)/τ with their
    covariance (module docstring), and the whole run is the limit of the same filter with an
    ever wider finite prior (computed by the general update, not the start's formula)."""
    sigma, speed, tau = 0.1, 0.0142, 1.0
    qa, qd = speed**2 / 10.0, 0.02**2
    _, detections, _ = _moving(30, 3, sigma, speed, seed=4)
    none = AnchorEstimator("kalman", acceleration=qa, drift=qd, velocity=math.inf).packed()
    out = _run(none, detections[:2], sigma, tau)
    state = _run.state
    np.testing.assert_array_equal(out[1], detections[1])
    np.testing.assert_allclose(state[:, 2:4], (detections[1] - detections[0]) / tau, rtol=1e-15)
    walk = qa * tau**3 / 3 + qd * tau
    start = [sigma**2, sigma**2 / tau, (2 * sigma**2 + walk) / tau**2]
    np.testing.assert_allclose(state[:, 4:7], [start] * 3, rtol=1e-15)
    exact = _run(none, detections, sigma, tau)
    gaps = []
    for width in (10.0, 100.0):
        wide = AnchorEstimator("kalman", acceleration=qa, drift=qd, velocity=width).packed()
        gaps.append(np.abs(_run(wide, detections, sigma, tau)[1:] - exact[1:]).max())
    # It converges to the start's values as 1/v₀² (a prior's pull on the velocity).
    assert gaps[1] <= 1e-6 and 50 <= gaps[0] / gaps[1] <= 200
    with pytest.raises(ValueError, match=r"velocity: must be ≥ 0 \(inf for no prior\)"):
        AnchorEstimator("kalman", velocity=-1.0)


def test_without_a_velocity_prior_the_filter_does_not_lag_as_it_starts():
    """dynamic-anchor's set-up (σ = 0.1 m, 0.0142 m/s, dt = 1 s): over M robots the mean error
    at every step is 0 within the normal tolerance of the filter's own variance (an upper bound
    of the error's: the anchor does not accelerate, the filter allows it to), from the first
    step on. A prior of mean 0 and std v₀ = the speed (what aoc-kf ran before) lags the anchor
    along its motion by several tolerances in the first steps, and the lag dies out."""
    sigma, speed, m, steps = 0.1, 0.0142, 4000, 60
    truth, detections, u = _moving(steps, m, sigma, speed, seed=19)
    qa = speed**2 / 10.0
    for velocity in (math.inf, speed):
        est = AnchorEstimator("kalman", acceleration=qa, drift=0.0, velocity=velocity)
        params, state = est.packed(), new_estimate_state(m)
        behind, bound = [], []
        for k in range(steps):
            out = np.empty((m, 2))
            estimate_anchors(params, state, detections[k], np.full(m, sigma), float(k), out)
            err = (out - truth[k]).mean(axis=0)
            behind.append(-float(err @ u))
            bound.append(Z * math.sqrt(float(state[:, 4].max()) / m))
            if velocity == math.inf:
                assert np.all(np.abs(err) <= bound[-1]), k
        if velocity == speed:
            assert max(b / w for b, w in zip(behind[:20], bound[:20], strict=True)) > 3
            assert abs(behind[-1]) <= bound[-1]


def test_kalman_of_a_static_anchor_in_an_exact_frame_is_the_mean():
    rng = np.random.default_rng(3)
    detections = 1.5 * rng.standard_normal((30, 5, 2))
    mean = _run(AnchorEstimator("mean").packed(), detections, 1.5, 0.5)
    kalman = _run(AnchorEstimator("kalman").packed(), detections, 1.5, 0.5)
    np.testing.assert_array_equal(kalman, mean)


def test_the_estimator_refuses_what_it_cannot_mean():
    with pytest.raises(ValueError, match="kind: unknown 'median'; allowed: none, mean, kalman"):
        AnchorEstimator("median")
    with pytest.raises(ValueError, match="drift: must be finite and ≥ 0"):
        AnchorEstimator("kalman", drift=-1.0)


def test_the_agent_filters_its_own_observations_only():
    """The agent's estimate is the filter fed nothing but its own observations (detection, σ,
    time), and it places its workspace on that estimate."""
    config = AgentConfig(0, 1.0, 0.0, estimator=AnchorEstimator("mean"))
    agent = CoverageAgent(config)
    rng = np.random.default_rng(5)
    seen = []
    for k in range(12):
        z = np.array([0.3, -0.2]) + 0.5 * rng.standard_normal(2)
        seen.append(z)
        obs = Observation(k, 0.1 * k, SE2(0.1 * k, 0.0, 0.2), z, 0.5, 0.7, 0.0, Uniform())
        agent.observe(obs)
        estimate, variance = agent.anchor_estimate
        np.testing.assert_allclose(estimate, np.mean(seen, axis=0), rtol=0, atol=1e-14)
        assert variance == pytest.approx(0.25 / (k + 1), rel=1e-12)
        np.testing.assert_allclose(agent.workspace().center, estimate, rtol=0, atol=1e-14)


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("small", ["sensors.anchor_sigma=0"]),
        ("dynamic-anchor", ["sensors.anchor_sigma=0", "plot.frames=[]", "steps=60"]),
    ],
)
def test_at_zero_anchor_noise_the_filtered_method_is_aoc(name: str, overrides: list[str]):
    s = load_scenario(name, overrides)
    scale = 2 * s.workspace.radius
    for batched in (True, False):
        aoc = simulate(s, "aoc", 2, batched=batched)
        kf = simulate(s, "aoc-kf", 2, batched=batched)
        np.testing.assert_allclose(kf.positions, aoc.positions, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(kf.cost, aoc.cost, rtol=1e-9, atol=1e-15)
        np.testing.assert_array_equal(kf.rounds, aoc.rounds)


def test_methods_pick_their_estimators():
    s = load_scenario("dynamic-anchor", ["sensors.odometry_drift=0.02"])
    kf = anchor_estimator(s, "aoc-kf")
    # A moving anchor of unknown velocity: no velocity prior; a static one: v = 0, known.
    assert kf.kind == "kalman" and kf.velocity == math.inf
    assert anchor_estimator(load_scenario("noise"), "aoc-kf").velocity == 0.0
    assert kf.acceleration == pytest.approx(s.anchor.speed**2 / s.estimator.maneuver_time)
    assert kf.drift == pytest.approx(0.02**2)
    assert anchor_estimator(s, "aoc").kind == "none"
    assert anchor_estimator(s, "cvt").kind == "none"
    mean = load_scenario("noise", ["estimator.kind=mean"])
    assert anchor_estimator(mean, "aoc").kind == anchor_estimator(mean, "aoc-nc").kind == "mean"
    assert anchor_estimator(mean, "cvt").kind == "none"
    trial = prepare(s, "aoc-kf", 0)
    assert all(a.config.estimator == kf for a in trial.agents)


def test_the_default_estimator_table_leaves_the_scenario_hash_as_before():
    """Without an [estimator] (or with its defaults) a scenario hashes as before the table
    existed: the canonical JSON of its dict without the table (and without a default
    [safety], the earlier table of the same rule)."""
    for name in ("small", "noise", "dynamic-anchor"):
        s = load_scenario(name)
        data = scenario_to_dict(s)
        del data["estimator"], data["safety"]
        data["sweep"] = [[key, values] for key, values in data["sweep"].items()]
        text = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
        assert scenario_hash(s) == hashlib.sha256(text.encode("ascii")).hexdigest()
        assert scenario_hash(load_scenario(name, ["estimator.kind=none"])) == scenario_hash(s)
        assert scenario_hash(load_scenario(name, ["estimator.kind=mean"])) != scenario_hash(s)
