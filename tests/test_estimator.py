"""The ballistic estimator on synthetic throws through the simulated tracker."""

from __future__ import annotations

import numpy as np
import pytest

from hil.estimator import BallisticEstimator, EstimatorConfig, SphereEstimate
from hil.tracker import CorruptedFeed, TrackerImperfections, TrackerSample, ballistic_truth
from sim.geometry import GRAVITY
from sim.throws import Throw

TICK = 0.02  # the loop polls the feed and asks for an estimate every 20 ms


def random_throw(rng: np.random.Generator) -> Throw:
    """A throw from 3-5 m away towards the rig at 5-10 m/s, 0.5-1.5 m up."""
    azimuth = rng.uniform(-np.pi, np.pi)
    start = np.array([4 * np.cos(azimuth), 4 * np.sin(azimuth), rng.uniform(0.5, 1.5)])
    speed = rng.uniform(5.0, 10.0)
    direction = -start / np.linalg.norm(start) + np.array([0.0, 0.0, 0.3])
    velocity = speed * direction / np.linalg.norm(direction)
    x, y, z = start.tolist()
    vx, vy, vz = velocity.tolist()
    return Throw((x, y, z), (vx, vy, vz), 0.05)


def true_state(throw: Throw, tau: float) -> tuple[np.ndarray, np.ndarray]:
    p0, v0 = np.array(throw.position), np.array(throw.velocity)
    return p0 + v0 * tau + 0.5 * GRAVITY * tau**2, v0 + GRAVITY * tau


def track(
    throw: Throw,
    imperfections: TrackerImperfections,
    config: EstimatorConfig,
    seed: int,
    duration: float,
) -> list[tuple[float, SphereEstimate | None]]:
    """Run feed → estimator for ``duration`` s after launch at t = 100 s; return estimates."""
    feed = CorruptedFeed(
        ballistic_truth(throw, 100.0),
        imperfections,
        np.random.default_rng(seed),
        start=100.0,
        radius=throw.radius,
    )
    estimator = BallisticEstimator(config)
    out = []
    for k in range(1, round(duration / TICK) + 1):
        now = 100.0 + k * TICK
        estimator.add(feed.poll(now))
        out.append((now, estimator.estimate(now)))
    return out


def test_noise_free_fit_is_exact_and_latency_compensated() -> None:
    throw = random_throw(np.random.default_rng(0))
    imperfect = TrackerImperfections(rate_hz=100, noise_m=0.0, latency_s=0.05)
    now, estimate = track(throw, imperfect, EstimatorConfig(latency_s=0.05), 1, 0.3)[-1]
    assert estimate is not None
    position, velocity = true_state(throw, now - 100.0)
    assert estimate.position == pytest.approx(position, abs=1e-9)
    assert estimate.velocity == pytest.approx(velocity, abs=1e-9)
    assert estimate.age_s == pytest.approx(0.05, abs=0.011)  # latency, up to one capture
    assert estimate.radius == 0.05 and estimate.rms_m < 1e-9


def test_error_bounds_with_noise_over_many_throws() -> None:
    """3 mm noise, 100 Hz, 20 ms latency: the state 0.3 s into each flight."""
    rng = np.random.default_rng(42)
    imperfect = TrackerImperfections(rate_hz=100, noise_m=0.003, latency_s=0.02)
    position_errors, velocity_errors = [], []
    for seed in range(100):
        throw = random_throw(rng)
        now, estimate = track(throw, imperfect, EstimatorConfig(latency_s=0.02), seed, 0.3)[-1]
        assert estimate is not None
        position, velocity = true_state(throw, now - 100.0)
        position_errors.append(np.linalg.norm(estimate.position - position))
        velocity_errors.append(np.linalg.norm(estimate.velocity - velocity))
        assert estimate.rms_m == pytest.approx(0.003 * np.sqrt(3), rel=0.5)
    # Predicted spreads (module docstring): ~6 mm/s per axis on velocity, ~2 mm on
    # position; the bounds leave a factor of about 4 over the worst of 100 throws.
    assert max(velocity_errors) < 0.08
    assert max(position_errors) < 0.01
    assert np.median(velocity_errors) < 0.03


def test_standard_errors_are_the_fits_own_errors_at_first_sight() -> None:
    """The velocity's and position's standard errors the fit reports (4-8 samples, 3 mm,
    100 Hz: the first ticks of a track) against the spread of its errors over 400 throws;
    the position's, extrapolated 20-30 ms from the newest capture, is a bound."""
    rng = np.random.default_rng(5)
    imperfect = TrackerImperfections(rate_hz=100, noise_m=0.003, latency_s=0.02)
    for duration in (0.06, 0.08):
        velocity_errors, position_errors, velocity_sd, position_sd = [], [], [], []
        for seed in range(400):
            throw = random_throw(rng)
            now, estimate = track(throw, imperfect, EstimatorConfig(latency_s=0.02), seed,
                                  duration)[-1]
            assert estimate is not None
            position, velocity = true_state(throw, now - 100.0)
            velocity_errors.append(estimate.velocity - velocity)
            position_errors.append(estimate.position - position)
            velocity_sd.append(estimate.velocity_sd)
            position_sd.append(estimate.position_sd)
        # Per axis over the throws; the reported error is noisy itself (few samples), so
        # its RMS over the throws is compared.
        def rms(x: list[float]) -> float:
            return float(np.sqrt(np.mean(np.square(x))))

        assert rms(velocity_sd) == pytest.approx(np.std(np.concatenate(velocity_errors)),
                                                 rel=0.2)
        measured = float(np.std(np.concatenate(position_errors)))
        assert measured * 0.9 < rms(position_sd) < measured * 1.5
    noiseless = TrackerImperfections(rate_hz=100, noise_m=0.0, latency_s=0.02)
    _, exact = track(random_throw(rng), noiseless, EstimatorConfig(latency_s=0.02), 1, 0.1)[-1]
    assert exact is not None and exact.velocity_sd < 1e-6 and exact.position_sd < 1e-6


def test_ignoring_the_latency_costs_its_flight_distance() -> None:
    throw = random_throw(np.random.default_rng(3))
    imperfect = TrackerImperfections(rate_hz=100, noise_m=0.0, latency_s=0.05)
    speed = np.linalg.norm(throw.velocity)
    for latency, bound in ((0.05, 1e-9), (0.0, None)):
        now, estimate = track(throw, imperfect, EstimatorConfig(latency_s=latency), 1, 0.3)[-1]
        assert estimate is not None
        error = np.linalg.norm(estimate.position - true_state(throw, now - 100.0)[0])
        if bound is None:  # 50 ms at 5-10 m/s is 25-50 cm behind
            assert error > 0.8 * 0.05 * speed
        else:
            assert error < bound


def test_too_short_and_stale_tracks_give_no_sphere() -> None:
    estimator = BallisticEstimator(EstimatorConfig(min_samples=4, stale_s=0.1, latency_s=0.0))
    for i in range(3):
        estimator.add([TrackerSample(1.0 + 0.01 * i, np.array([1.0, 0.0, 1.0]))])
    assert estimator.estimate(1.03) is None  # 3 samples < 4
    estimator.add([TrackerSample(1.03, np.array([1.0, 0.0, 1.0]))])
    assert estimator.estimate(1.04) is not None
    assert estimator.estimate(1.03 + 0.09) is not None
    assert estimator.estimate(1.03 + 0.11) is None  # stale: no arrival for 0.11 s > 0.1 s


def test_sphere_disappears_after_landing() -> None:
    throw = Throw((3.0, 0.0, 1.0), (-6.0, 0.0, 0.0), 0.05)  # lands after ~0.44 s
    estimates = track(throw, TrackerImperfections(noise_m=0.0), EstimatorConfig(), 0, 1.0)
    seen = [now - 100.0 for now, e in estimates if e is not None]
    assert 0.05 < seen[0] < 0.1 and 0.4 < seen[-1] < 0.65


def test_new_throw_starts_a_new_track() -> None:
    config = EstimatorConfig(latency_s=0.0)
    estimator = BallisticEstimator(config)
    first = ballistic_truth(Throw((3.0, 0.0, 1.5), (-5.0, 0.0, 1.0), 0.05), 0.0)
    second = ballistic_truth(Throw((0.0, 3.0, 1.5), (0.0, -5.0, 1.0), 0.05), 0.0)
    times = [0.01 * k for k in range(1, 21)]
    estimator.add(TrackerSample(t, first(t)) for t in times[:10])  # type: ignore[arg-type]
    estimator.add(TrackerSample(t, second(t)) for t in times[10:])  # type: ignore[arg-type]
    estimate = estimator.estimate(0.2)
    # The first sample of the second throw is off the first track; with the next one,
    # which agrees with it, it starts the second track.
    assert (estimator.tracks_started, estimator.out_of_gate) == (2, 2)
    assert estimate is not None and estimate.n_samples == 10
    assert estimate.position == pytest.approx(second(0.2), abs=1e-9)


def test_single_outlier_is_dropped_without_losing_the_track() -> None:
    config = EstimatorConfig(latency_s=0.0)
    estimator = BallisticEstimator(config)
    truth = ballistic_truth(Throw((3.0, 0.0, 1.5), (-5.0, 0.0, 1.0), 0.05), 0.0)
    times = [0.01 * k for k in range(1, 21)]
    for t in times:
        position = truth(t)
        assert position is not None
        if t == times[12]:
            position = position + np.array([0.0, 2.0, 0.0])  # a false detection
        estimator.add([TrackerSample(t, position)])
    estimate = estimator.estimate(0.2)
    assert (estimator.tracks_started, estimator.out_of_gate) == (1, 1)
    assert estimate is not None and estimate.n_samples == 19
    assert estimate.position == pytest.approx(truth(0.2), abs=1e-9)


def test_out_of_order_samples_are_ignored() -> None:
    estimator = BallisticEstimator()
    estimator.add([TrackerSample(1.0, np.zeros(3)), TrackerSample(0.9, np.ones(3))])
    assert estimator.ignored == 1


def test_config_rejects_too_few_samples() -> None:
    with pytest.raises(ValueError, match="min_samples"):
        EstimatorConfig(min_samples=2)
