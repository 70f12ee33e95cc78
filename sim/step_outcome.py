"""Each simulation's outcome of one step: passed, fell, and its reward terms, compiled.

``sim.dodge.DodgeTask.step`` decides, after the physics and the hit check, whether each
sphere is past the body and whether each body fell, and prices the step (the paper's
rewards, ``sim.rewards``). As numpy that was forty calls on small arrays per step; here
one loop per simulation does it, with the rewards' own compiled pieces (``alphas_row``,
``equation1``, ``hit_cost``), so the terms are those of ``step_alphas``, ``equation1`` and
``hit_cost`` called on their own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from sim.rewards import (
    REWARD_TERMS,
    RewardBodies,
    RewardConfig,
    alphas_row,
    equation1,
    hit_cost,
)
from sim.twin import BodyPose, Twin


@dataclass(frozen=True)
class OutcomeRules:
    """What the outcome of a step depends on besides the state: the reward bodies'
    indices, the rewards' weights and the pass test's distances."""

    thighs: np.ndarray
    torso: int
    waist: int
    head: int
    center: np.ndarray
    scales: np.ndarray
    """(4,) the alphas' scales, in ``STEP_TERMS`` order."""
    weights: np.ndarray
    """(7,) the step weight, the near-miss price, the fall, dodge and hit-per-rank
    rewards, the deviation weight and the held-clearance discount."""
    vulnerability: np.ndarray
    max_rank: int
    reach_xy: float
    pass_clearance: float

    @classmethod
    def of(cls, twin: Twin, bodies: RewardBodies, rewards: RewardConfig, reach_xy: float,
           pass_clearance: float) -> OutcomeRules:
        return cls(np.array(bodies.thighs), bodies.torso, bodies.waist, bodies.head,
                   twin.polygon.center,
                   np.array([rewards.crouch_scale, rewards.torso_scale, rewards.neck_scale,
                             rewards.com_scale]),
                   np.array([rewards.step_weight, rewards.near_miss_step_scale,
                             rewards.fall, rewards.dodge, rewards.hit_per_rank,
                             rewards.deviation_weight, rewards.held_clearance_discount]),
                   twin.shapes.vulnerability.astype(float),
                   int(twin.shapes.vulnerability.max()), reach_xy, pass_clearance)


def step_outcome(rules: OutcomeRules, pose: BodyPose, sphere: tuple[np.ndarray, ...],
                 flying: np.ndarray, gap: np.ndarray, com_margin: np.ndarray,
                 hit: np.ndarray, hit_part: np.ndarray, near_miss: np.ndarray,
                 potential: np.ndarray, reached: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return ``passed``, ``fell`` (n,) bool, the reward terms (n, 9) in ``REWARD_TERMS``
    order and the rewards (n,) of one step.

    ``pose`` the body's (n, ...) at the step's end; ``sphere`` its true position and
    velocity (n, 3) m, m/s and radius (n,) m; ``flying`` (n,) bool; ``gap`` (n,) m its
    nearest gap to the body; ``com_margin`` (n,) m the CoM's margin in the support
    polygon; ``hit``, ``hit_part`` (n,) this step's hits; ``near_miss`` (n,) bool the
    episodes whose throw misses the still body (their motion priced higher).
    ``potential`` (n,) the held-clearance potential before the step
    (``sim.rewards.held_clearance_potential``), updated in place to the one after it:
    ``reached`` (n,) where the sphere still flies, 0 where it passed, hit or the body fell
    (the shaping term is the discounted one after less the one before).

    Past: below the floor, or moving away from the body horizontally (the horizontal
    speed is constant in flight), beyond its horizontal reach and clear of every part (a
    lob rising above the head still comes down, so height does not count).
    """
    n = len(flying)
    passed, fell = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
    terms, reward = np.empty((n, len(REWARD_TERMS))), np.empty(n)
    position, velocity, radius = sphere
    _step_outcome(pose.body_rotations, pose.com, position, velocity, radius, flying, gap,
                  com_margin, hit, hit_part, near_miss, potential, reached, rules.thighs,
                  rules.torso, rules.waist, rules.head, rules.center, rules.scales, rules.weights,
                  rules.vulnerability, rules.max_rank, rules.reach_xy, rules.pass_clearance,
                  passed, fell, terms, reward)
    return passed, fell, terms, reward


@numba.njit(cache=True, nogil=True)
def _step_outcome(body_rotations: np.ndarray, com: np.ndarray, position: np.ndarray,
                  velocity: np.ndarray, radius: np.ndarray, flying: np.ndarray,
                  gap: np.ndarray, com_margin: np.ndarray, hit: np.ndarray,
                  hit_part: np.ndarray, near_miss: np.ndarray, potential: np.ndarray,
                  reached: np.ndarray, thighs: np.ndarray,
                  torso: int, waist: int, head: int, center: np.ndarray, scales: np.ndarray,
                  weights: np.ndarray, vulnerability: np.ndarray, max_rank: int,
                  reach_xy: float, pass_clearance: float, passed: np.ndarray,
                  fell: np.ndarray, terms: np.ndarray, reward: np.ndarray) -> None:
    """Fill ``passed``, ``fell``, ``terms`` and ``reward`` (see ``step_outcome``)."""
    step_weight, near_miss_price, fall, dodge, hit_per_rank, deviation, discount = (
        weights[0], weights[1], weights[2], weights[3], weights[4], weights[5], weights[6])
    alphas = np.empty(4)
    for i in range(flying.shape[0]):
        rx, ry = position[i, 0] - com[i, 0], position[i, 1] - com[i, 1]
        receding = (rx * velocity[i, 0] + ry * velocity[i, 1] > 0) and (
            np.sqrt(rx * rx + ry * ry) > reach_xy + radius[i])
        passed[i] = flying[i] and not hit[i] and (
            position[i, 2] < -radius[i] or (receding and gap[i] > pass_clearance))
        fell[i] = com_margin[i] < 0 and not hit[i]
        alphas_row(body_rotations[i], com[i], thighs, torso, waist, head, center, scales,
                   alphas)
        price = near_miss_price if near_miss[i] else 1.0
        for k in range(4):
            terms[i, k] = step_weight * equation1(alphas[k]) * price
        terms[i, 4] = (hit_cost(vulnerability[hit_part[i]], max_rank, hit_per_rank)
                       if hit[i] else 0.0)
        terms[i, 5] = fall if fell[i] else 0.0
        terms[i, 6] = dodge if passed[i] else 0.0
        terms[i, 7] = -deviation * (alphas[0] + alphas[1] + alphas[2]) * price
        after = reached[i] if flying[i] and not (passed[i] or hit[i] or fell[i]) else 0.0
        terms[i, 8] = discount * after - potential[i]
        potential[i] = after
        total = 0.0
        for k in range(terms.shape[1]):
            total += terms[i, k]
        reward[i] = total
