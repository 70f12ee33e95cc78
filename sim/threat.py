"""Whether a sphere threatens the body: the gate in front of every policy.

A sphere whose path, as the policy sees it, would pass the still body with more than
``THREAT_MARGIN_M`` to spare needs no motion at all (the issue's "no motion for throws that
would miss a still body by more than 5 cm"). Trained policies could not tell: every one
moved fully for every near miss of the training sampler, and was hit by some of them
(docs/training.md, "What the rig's policy misses"). So the body holds neutral, whatever the
policy says, until the sphere it sees is a threat; from then on the policy acts until the
sphere is gone, even if a noisy estimate wavers back over the margin (a dodge begun is not
broken off). In training, in evaluation and on the rig alike, as ``ActionMap.hold_neutral``
is for no sphere at all, so a policy trains in the loop it runs in.

The test is ``sim.geometry.held_clearance`` against the still pose: the same path sampling
as the held-clearance shaping, from the sphere's seen position and velocity. A tracked
sphere's velocity is a fit of noisy samples, worst at first sight (4 samples over 30 ms at
3 mm of noise: about 0.17 m/s, 9 cm at the body 0.5 s later), and the gate, latching on its
first verdict, took one such estimate of a near miss for a threat: so the path must come
within the margin less ``THREAT_SPREAD_Z`` standard errors of where it will pass (the
fit's position error, and its velocity error times the time until it passes) before the
body moves. Without the position's error the margin was the full 5 cm as the sphere came
near, where a 3 mm tracker's fit is still 1-2 mm off, and misses of 5.0-5.7 cm moved the
body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.geometry import PartShapes, held_clearance
from sim.twin import Twin

THREAT_MARGIN_M = 0.05
"""A sphere whose path passes the still body closer than this, m, is a threat."""
THREAT_SPREAD_Z = 2.0
"""Standard errors of the predicted pass that the margin shrinks by (0: the estimate is
taken as exact). Chosen on the development sets through `hil run`'s simulated tracker (100
Hz, 3 mm, 20 ms): of 150 near misses the rig's policy moved for 28% / 13% / 1.3% / 0.7% at
0 / 1 / 2 / 3, the human's for 33% / - / 4.7% / -, with the same dodges of 300 throws (the
rig 23.7%, the human 36.0%) and of the clean twin's, which has no spread (with the
velocity's error alone, and the twin's tracker then sampled at 50 Hz at most). With the
position's error too and the tracker at its own 100 Hz, of 300 development near misses the
rig's policy moves for 1.7% (3.3% without it), the human's for 3.0% (5.3%), all of the
rig's and all but two of the human's passing within 6 cm, and the same 300 development
throws are dodged. A larger Z buys the last near misses with the dodges of a noisy
tracker: at 2.5 and at 3 the rig's policy moves for 1 of those 300 near misses (5 at 2), the
planner for 1 (2), but loses 5.9 / 7.7 points of 600 development throws at 30 Hz with 20 mm
of noise (4.5 at 2), past the robustness target of 5; 4 for the position's error alone
leaves 2 and 2 moving and loses 6.0."""
THREAT_POINTS = 32
"""Points sampling the path's stretch near the body (about 4 cm apart for the envelope's
throws; the decision agrees with 4,000 points over the whole flight but within 1 cm of the
margin, tested)."""


@dataclass(frozen=True)
class ThreatTest:
    """The still body's parts (centers (n, 3) m, rotations (n, 3, 3)), its centre (2,) m
    and horizontal reach m, against which a seen sphere's path is measured."""

    centers: np.ndarray
    rotations: np.ndarray
    center: np.ndarray
    reach: float
    shapes: PartShapes

    @classmethod
    def of(cls, twin: Twin) -> ThreatTest:
        still = twin.still_pose
        return cls(still.part_centers, still.part_rotations, twin.polygon.center,
                   twin.reach_xy, twin.shapes)

    def threatens(self, position: np.ndarray, velocity: np.ndarray, radius: np.ndarray,
                  position_sd: np.ndarray | float = 0.0,
                  velocity_sd: np.ndarray | float = 0.0) -> np.ndarray:
        """Return (k,) bool: the spheres at ``position``, ``velocity`` (k, 3) m, m/s of
        ``radius`` (k,) m would pass the still body closer than ``THREAT_MARGIN_M``, less
        ``THREAT_SPREAD_Z`` standard errors of where they pass: ``position_sd`` (k,) m plus
        ``velocity_sd`` (k,) m/s (the estimate's, per axis) times the time until the
        sphere is horizontally nearest the body (a bound on the pass's standard error, and
        a close one: a fit's two errors are correlated)."""
        gap = held_clearance(position, velocity, radius, self.center, self.reach,
                             (self.centers, self.rotations), self.shapes, THREAT_POINTS)
        ahead = self.center - position[:, :2]
        horizontal = velocity[:, :2]
        with np.errstate(divide="ignore", invalid="ignore"):
            # s until the sphere is horizontally nearest the body's centre (0 if falling
            # straight down or past); an unknown spread (one sample: inf) is no threat yet.
            until = np.nan_to_num(np.maximum((ahead * horizontal).sum(axis=1)
                                             / (horizontal * horizontal).sum(axis=1), 0.0))
            spread = THREAT_SPREAD_Z * (np.asarray(position_sd, dtype=float)
                                        + np.asarray(velocity_sd, dtype=float) * until)
        return gap < THREAT_MARGIN_M - np.where(np.isnan(spread), np.inf, spread)
