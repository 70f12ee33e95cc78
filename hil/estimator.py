"""Sphere state at the present time from noisy, late tracker samples.

The sphere flies ballistically (gravity ``sim.geometry.GRAVITY``, no drag). Over a sliding
window of the current track the estimator fits, by least squares per axis,

    y_i = p + v (c_i - c_n) + ½ g (c_i - c_n)²

to the positions ``y_i`` captured at ``c_i = arrival_i - latency_s`` (``c_n`` the newest
capture), then extrapolates the parabola to ``now``: this is the latency compensation. The
fit is ``sim.ballistic.fit_ballistic``, the one the twin's tracker model fits its samples
with (training and ``hil eval --perturb``). With N samples spread over T seconds and noise
σ per axis, the velocity error is about σ·sqrt(12 / N) / T (3 mm, 30 samples, 0.3 s: 6
mm/s).

Tracks: a sample arriving more than ``stale_s`` after the previous one starts a new track.
A sample further than ``gate_m`` from the current fit's prediction is dropped as a tracker
glitch, unless the next sample is off the track too and agrees with it (within ``gate_m``
plus ``max_speed`` times their interval): the two then start a new track (a new throw).
``estimate`` returns None ("no sphere") while the track is stale (no arrival for
``stale_s``) or has fewer than ``min_samples`` samples.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from hil.tracker import TrackerSample
from sim.ballistic import FIT_WINDOW_S, MAX_SAMPLES, MIN_SAMPLES, STALE_S, fit_ballistic
from sim.geometry import GRAVITY

AHEAD_SLACK_S = 1e-3
"""How far after the present a sample's time may be (clock rounding), s."""


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the ballistic estimator.

    ``latency_s`` s: capture-to-arrival delay of the tracker (its samples carry arrival
    times). ``window_s`` s: the fit uses samples captured at most this long before the
    newest. ``max_samples``: and at most this many. ``min_samples``: fewer give no
    estimate. ``stale_s`` s: no arrival for this long means no sphere. ``gate_m`` m: a
    sample this far from the prediction starts a new track.
    """

    latency_s: float = 0.02
    window_s: float = FIT_WINDOW_S
    max_samples: int = MAX_SAMPLES
    min_samples: int = MIN_SAMPLES
    stale_s: float = STALE_S
    gate_m: float = 0.3
    max_speed: float = 40.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.latency_s) and self.latency_s >= 0 and self.window_s > 0
                and self.max_samples >= self.min_samples >= 3 and self.stale_s > 0
                and self.gate_m > 0 and self.max_speed > 0):
            raise ValueError(f"estimator config {self}: need latency_s >= 0, window_s > 0, "
                             "max_samples >= min_samples >= 3, stale_s > 0, gate_m > 0, "
                             "max_speed > 0")


@dataclass(frozen=True, eq=False)
class SphereEstimate:
    """The sphere at the requested time, rig frame.

    ``position`` (3,) m; ``velocity`` (3,) m/s; ``radius`` m (the latest reported) or None;
    ``age_s`` s since the newest capture (how far it was extrapolated); ``n_samples`` used;
    ``rms_m`` m the fit's residual (about the tracker noise when the model holds);
    ``position_sd`` m and ``velocity_sd`` m/s the standard errors per axis of ``position``
    and ``velocity`` (0: exact); the position's at the newest capture plus the velocity's
    times ``age_s``, a bound on it (and a close one: a fit's two errors are correlated).
    """

    position: np.ndarray
    velocity: np.ndarray
    radius: float | None
    age_s: float
    n_samples: int
    rms_m: float
    position_sd: float = 0.0
    velocity_sd: float = 0.0


@dataclass(frozen=True)
class _Fit:
    reference: float  # capture time c_n of the newest sample, s
    position: np.ndarray  # (3,) m at ``reference``
    velocity: np.ndarray  # (3,) m/s at ``reference``
    rms: float
    position_sd: float  # m per axis, at ``reference``
    velocity_sd: float  # m/s per axis

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        tau = t - self.reference
        return (self.position + self.velocity * tau + 0.5 * GRAVITY * tau**2,
                self.velocity + GRAVITY * tau)


def _fit(captures: np.ndarray, positions: np.ndarray) -> _Fit:
    """Least-squares ballistic fit to ``captures`` (N,) s and ``positions`` (N, 3) m
    (``sim.ballistic.fit_ballistic``, the twin's own)."""
    return _Fit(float(captures[-1]), *fit_ballistic(captures - captures[-1], positions,
                                                     GRAVITY))


class BallisticEstimator:
    """Turns TrackerSamples into SphereEstimates (see the module docstring).

    ``tracks_started``: tracks begun so far; ``out_of_gate``: samples further than
    ``gate_m`` from the prediction; ``ignored``: samples not after the newest one (out of
    order), which are dropped; ``ahead``: samples timed after the present, dropped.
    """

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = config or EstimatorConfig()
        self._track: collections.deque[TrackerSample] = collections.deque(
            maxlen=self.config.max_samples)
        self._fit: _Fit | None = None
        self._outlier: TrackerSample | None = None  # the last sample, if out of the gate
        self.tracks_started = 0
        self.out_of_gate = 0
        self.ignored = 0
        self.ahead = 0
        # Compile the fit (or load it from numba's cache) now, not in the first tick that
        # sees a sphere.
        _fit(np.array([-0.01, 0.0]), np.zeros((2, 3)))

    def reset(self) -> None:
        """Forget the current track."""
        self._track.clear()
        self._fit = None
        self._outlier = None

    def add(self, samples: Iterable[TrackerSample], now: float | None = None) -> None:
        """Add samples in arrival order (a feed's ``poll`` result) at clock ``now`` s.

        A sample that claims to have arrived after ``now`` (more than ``AHEAD_SLACK_S``) is
        ignored (``ahead``): it would otherwise end the track it belongs to and hide the
        samples after it until the clock caught up.
        """
        config = self.config
        for sample in samples:
            if now is not None and sample.time > now + AHEAD_SLACK_S:
                self.ahead += 1
                continue
            latest = self._outlier or (self._track[-1] if self._track else None)
            if latest is not None and sample.time <= latest.time:
                self.ignored += 1
                continue
            if not self._track or sample.time - self._track[-1].time > config.stale_s:
                self._start([sample])
            elif self._fit is not None and np.linalg.norm(
                    sample.position - self._fit.at(sample.time - config.latency_s)[0]
                    ) > config.gate_m:
                self.out_of_gate += 1
                # One sample off the track is a tracker glitch and is dropped; two in a row
                # that agree with each other are a new sphere.
                previous = self._outlier
                if previous is not None and np.linalg.norm(
                        sample.position - previous.position) <= config.gate_m + (
                        config.max_speed * (sample.time - previous.time)):
                    self._start([previous, sample])
                else:
                    self._outlier = sample
                    continue
            else:
                self._outlier = None
                self._track.append(sample)
            while self._track[0].time < sample.time - config.window_s:
                self._track.popleft()
            self._refit()

    def _start(self, samples: list[TrackerSample]) -> None:
        self.reset()
        self.tracks_started += 1
        self._track.extend(samples)

    def _refit(self) -> None:
        if len(self._track) < self.config.min_samples:
            self._fit = None
            return
        captures = np.array([s.time for s in self._track]) - self.config.latency_s
        self._fit = _fit(captures, np.array([s.position for s in self._track]))

    def estimate(self, now: float) -> SphereEstimate | None:
        """Return the sphere at ``now`` (s, monotonic), or None when there is no sphere."""
        if self._fit is None or now - self._track[-1].time > self.config.stale_s:
            return None
        position, velocity = self._fit.at(now)
        radius = next((s.radius for s in reversed(self._track) if s.radius is not None), None)
        fit, age = self._fit, now - self._fit.reference
        return SphereEstimate(position, velocity, radius, age, len(self._track), fit.rms,
                              fit.position_sd + age * fit.velocity_sd, fit.velocity_sd)
