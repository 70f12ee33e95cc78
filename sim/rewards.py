"""The paper's rewards (section IV-B), as pure functions over batched arrays.

Step rewards follow the paper's Equation 1, which the text garbles. Our reading::

    r(alpha) = -exp(alpha / 100) / 100   for alpha > 0
    r(alpha) = 0                         for alpha = 0

with alpha in degrees for angles and in centimetres for distances. So a step costs at least
0.01 per moving term and the cost grows exponentially with the size of the deviation, and
the sum of step rewards over an episode stays well below the terminal rewards (+-5 and
more), as the paper asks. The alphas:

- crouch: 3 x the total angle of the upper legs (thighs) from vertical, deg;
- torso: the angle between the torso and the waist (the pelvis), deg;
- neck: half the angle between the head and the torso, deg;
- com: the distance between the support polygon's centre and the CoM's ground
  projection, cm, every step.

Terminal rewards: a hit costs ``hit_per_rank * (max_rank + 1 - rank)`` (the head, rank 1,
costs most); the CoM leaving the support polygon gives -5 and ends the episode; a sphere
that passes untouched gives +5 and ends it. The paper gives the hit no scale; ours (1 per
rank: the head -5, the feet -1) keeps every hit no worse than a fall, because a policy
that could lose less by falling than by being hit learns to throw itself over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from sim.geometry import SupportPolygon, rows
from sim.twin import BodyPose

STEP_TERMS = ("crouch", "torso", "neck", "com")
TERMINAL_TERMS = ("hit", "fall", "dodge")
ADDED_TERMS = ("deviation", "held_clearance")
"""Terms the paper has not (both 0 unless configured): see ``RewardConfig``."""
REWARD_TERMS = STEP_TERMS + TERMINAL_TERMS + ADDED_TERMS


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights; the defaults are the paper's.

    ``*_scale`` multiply each alpha (crouch 3, torso 1, neck 0.5, com 1 per cm);
    ``step_weight`` multiplies every step reward (1 in the paper);
    ``near_miss_step_scale`` multiplies them again in an episode whose sampled throw would
    miss the still body (the paper has none: its throws all hit).

    Two terms the paper has not, off by default. ``deviation_weight`` (reward per degree,
    each step, times the near-miss price) prices the crouch, torso and neck alphas
    linearly: Equation 1 is nearly flat (-0.0100 at 1 degree, -0.0110 at 10), so it
    prices that the body moves, hardly how far, and a policy whose mean sits a few
    degrees off neutral pays as much as one at rest a hair away. ``held_clearance_weight``
    (reward per m, 0: off) prices each step's change of the held pose's clearance
    (``held_clearance_potential``), discounted by ``held_clearance_discount``, which must
    be the learner's gamma for the shaping to leave the best policy unchanged.
    """

    crouch_scale: float = 3.0
    torso_scale: float = 1.0
    neck_scale: float = 0.5
    com_scale: float = 1.0
    step_weight: float = 1.0
    hit_per_rank: float = 1.0
    fall: float = -5.0
    dodge: float = 5.0
    near_miss_step_scale: float = 1.0
    deviation_weight: float = 0.0
    held_clearance_weight: float = 0.0
    held_clearance_band_m: tuple[float, float] = (-0.2, 0.05)
    held_clearance_discount: float = 0.99

    def __post_init__(self) -> None:
        low, high = self.held_clearance_band_m
        if not low < high:
            raise ValueError(f"held_clearance_band_m: {low} .. {high} is empty; give "
                             "[lowest, highest] gap in m, lowest first")


def held_clearance_potential(gap: np.ndarray, rewards: RewardConfig) -> np.ndarray:
    """Return the shaping potential (n,) of gaps (n,) m between the sphere's coming path
    and the body held in its pose (``sim.geometry.held_clearance``; +inf: it comes nowhere
    near).

    A step's shaping reward is the potential after it, discounted
    (``held_clearance_discount``, the learner's gamma), less the one before, and the
    potential is 0 once the sphere is gone or the episode over, so over an episode the
    discounted shaping sums to minus the potential at the launch, whatever the policy does
    (Ng et al., 1999: it cannot change which policy is best; undiscounted, a gain now and
    its payback later would net a gain). What it changes is when the credit
    comes: a step that moves the body out of the sphere's path is paid at once, not only
    when the sphere has passed, and one that moves into it is charged at once. The gap is
    clipped to ``held_clearance_band_m``: beyond its top (5 cm) a pose gains nothing by
    clearing further, so a near miss pays for no motion; below its bottom a pose deep in
    the path is no worse than one a little less deep.
    """
    low, high = rewards.held_clearance_band_m
    return rewards.held_clearance_weight * np.clip(gap, low, high)


@dataclass(frozen=True)
class RewardBodies:
    """Indices, in body order, of the bodies the step rewards measure."""

    thighs: tuple[int, ...]
    torso: int
    waist: int
    head: int


@numba.vectorize(["float64(float64)"], cache=True)
def equation1(alpha: float) -> float:
    """Return the paper's step reward for ``alpha`` >= 0 (deg or cm, see module); a numpy
    ufunc over arrays, and callable from compiled code."""
    return -np.exp(alpha / 100.0) / 100.0 if alpha > 0 else 0.0


def step_alphas(pose: BodyPose, bodies: RewardBodies, polygon: SupportPolygon,
                config: RewardConfig) -> dict[str, np.ndarray]:
    """Return each step term's alpha (...,) in degrees or centimetres."""
    alphas = _alpha_array(pose, bodies, polygon, config)
    return {name: alphas[..., k] for k, name in enumerate(STEP_TERMS)}


def _alpha_array(pose: BodyPose, bodies: RewardBodies, polygon: SupportPolygon,
                 config: RewardConfig) -> np.ndarray:
    """Return the alphas (..., 4) of ``STEP_TERMS`` in order (one compiled pass)."""
    lead = pose.com.shape[:-1]
    out = np.empty((math.prod(lead), len(STEP_TERMS)))
    _alphas(rows(pose.body_rotations, lead, 3), rows(pose.com, lead, 1),
            np.array(bodies.thighs), bodies.torso, bodies.waist, bodies.head, polygon.center,
            np.array([config.crouch_scale, config.torso_scale, config.neck_scale,
                      config.com_scale]), out)
    return out.reshape(*lead, len(STEP_TERMS))


@numba.njit(cache=True, nogil=True)
def _relative_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Return the rotation angle rad between frames a and b (3, 3): from the trace of
    a^T b, 1 + 2 cos(angle)."""
    trace = 0.0
    for i in range(3):
        for j in range(3):
            trace += a[i, j] * b[i, j]
    return np.arccos(min(max((trace - 1.0) / 2.0, -1.0), 1.0))


@numba.njit(cache=True, nogil=True)
def _alphas(rot: np.ndarray, com: np.ndarray, thighs: np.ndarray, torso: int, waist: int,
            head: int, center: np.ndarray, scales: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` (b, 4) with the alphas of body rotations (b, n_parts, 3, 3) and CoMs
    (b, 3) m (``alphas_row`` for each)."""
    for b in range(out.shape[0]):
        alphas_row(rot[b], com[b], thighs, torso, waist, head, center, scales, out[b])


@numba.njit(cache=True, nogil=True)
def alphas_row(rot: np.ndarray, com: np.ndarray, thighs: np.ndarray, torso: int, waist: int,
               head: int, center: np.ndarray, scales: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` (4,) with one pose's alphas, each times its scale: the thighs' total
    tilt from vertical, the torso against the waist and the head against the torso in
    degrees, the CoM's (3,) m offset from the polygon's ``center`` (2,) in centimetres;
    ``rot`` (n_parts, 3, 3) the bodies' frames. Compiled; shared by ``step_alphas`` and the
    batched task (``sim.step_outcome``)."""
    tilt = 0.0
    for k in thighs:
        tilt += np.arccos(min(max(rot[k, 2, 2], -1.0), 1.0))
    out[0] = scales[0] * np.degrees(tilt)
    out[1] = scales[1] * np.degrees(_relative_angle(rot[torso], rot[waist]))
    out[2] = scales[2] * np.degrees(_relative_angle(rot[head], rot[torso]))
    dx, dy = com[0] - center[0], com[1] - center[1]
    out[3] = scales[3] * 100.0 * np.sqrt(dx * dx + dy * dy)


@numba.vectorize(["float64(float64, float64, float64)"], cache=True)
def hit_cost(rank: float, max_rank: float, hit_per_rank: float) -> float:
    """Return the terminal reward of a hit on a part of vulnerability ``rank`` (the head,
    rank 1, costs most), ``hit_per_rank`` per rank below ``max_rank + 1``; a numpy ufunc,
    and callable from compiled code."""
    return -hit_per_rank * (max_rank + 1 - rank)
