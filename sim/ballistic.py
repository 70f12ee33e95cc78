"""The sphere's ballistic fit: one least-squares fit for the runtime and for the twin.

The runtime's estimator (``hil.estimator``) fits the parabola of the tracker's samples to
see the sphere now; the twin's view of a tracked sphere (``sim.perturbation.SeenSphere``,
training's randomisation and ``hil eval --perturb``) fits the same samples with the same
function, so a policy trains and is judged on the estimate the rig will give it, its error
carried from tick to tick as the fit's is, large at first sight and shrinking as samples
come. Per axis, over samples ``y_i`` captured ``tau_i`` s from the newest (``tau`` <= 0):

    y_i = p + v tau_i + ½ g tau_i²

With N samples spread over T seconds and noise sigma per axis, the velocity error is about
sigma sqrt(12 / N) / T, and the position's at the newest sample about sigma sqrt(4 / N) (the
fit's centre is T / 2 behind it).
"""

from __future__ import annotations

import numba
import numpy as np

FIT_WINDOW_S = 0.3
"""The fit uses the samples captured at most this long before the newest, s."""
MAX_SAMPLES = 64
"""And at most this many."""
MIN_SAMPLES = 4
"""Fewer samples in the window give no estimate: no sphere is seen."""
STALE_S = 0.15
"""No sample for this long, s, means no sphere; the next sample starts a new track."""


@numba.njit(cache=True, nogil=True)
def fit_ballistic(tau: np.ndarray, positions: np.ndarray, gravity: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """Return the position (3,) m and velocity (3,) m/s at ``tau`` = 0 of the parabola
    under ``gravity`` (3,) m/s² that best fits ``positions`` (N, 3) m captured at ``tau``
    (N,) s (at least two distinct times), the RMS of the residual, m, and the standard
    errors per axis of that position, m, and of the velocity, m/s: from the noise the
    residual shows (over its N - 2 degrees of freedom an axis; 0 with two samples), the
    velocity's over the root of the times' spread S about their mean, the position's times
    sqrt(1 / N + mean(tau)² / S)."""
    n = tau.shape[0]
    free = np.empty((n, 3))
    for k in range(n):  # remove the known gravity term
        free[k] = positions[k] - 0.5 * gravity * tau[k] ** 2
    tau_mean = tau.mean()
    free_mean = np.empty(3)
    for a in range(3):
        free_mean[a] = free[:, a].mean()
    d_tau = tau - tau_mean
    spread = (d_tau * d_tau).sum()
    velocity = np.empty(3)
    for a in range(3):
        velocity[a] = (d_tau * (free[:, a] - free_mean[a])).sum() / spread
    position = free_mean - velocity * tau_mean
    residual = 0.0
    for k in range(n):
        for a in range(3):
            residual += (free[k, a] - position[a] - velocity[a] * tau[k]) ** 2
    noise = np.sqrt(residual / (3 * (n - 2))) if n > 2 else 0.0
    return (position, velocity, float(np.sqrt(residual / n)),
            float(noise * np.sqrt(1.0 / n + tau_mean * tau_mean / spread)),
            float(noise / np.sqrt(spread)))
