"""The threat gate: the body holds neutral until the sphere it sees would hit the still body."""

from __future__ import annotations

import dataclasses

import numpy as np

from hil.backend import JointState
from hil.estimator import SphereEstimate
from hil.policy_runner import PolicyRunner
from sim.config import load_config
from sim.dodge import DODGED, DodgeTask
from sim.geometry import ballistic_at, part_distances
from sim.policy import load_policy
from sim.threat import THREAT_MARGIN_M, ThreatTest
from sim.throws import ThrowSampler
from sim.twin import Twin


def _throws(twin: Twin, near_miss_fraction: float, n: int, seed: int) -> list:
    config = load_config(twin.desc.name).throws
    still = twin.still_pose
    sampler = ThrowSampler(dataclasses.replace(config, near_miss_fraction=near_miss_fraction),
                           twin.shapes, (still.part_centers, still.part_rotations))
    return sampler.sample_many(np.random.default_rng(seed), n)


def test_the_threat_test_agrees_with_the_whole_flight_checked_densely(rig: Twin) -> None:
    # Hits and near misses of the training sampler: a throw is a threat exactly when its
    # path passes the still body closer than the margin, measured at 4,000 points of its
    # whole flight to the floor (away from the margin itself, where the two samplings of
    # the path may differ).
    throws = _throws(rig, 0.5, 600, 2)
    position = np.array([t.position for t in throws])
    velocity = np.array([t.velocity for t in throws])
    radius = np.array([t.radius for t in throws])
    still = rig.still_pose
    t_floor = (velocity[:, 2] + np.sqrt(velocity[:, 2] ** 2 + 2 * 9.81 * (
        position[:, 2] + radius))) / 9.81
    points = ballistic_at(position, velocity, t_floor[:, None] * np.linspace(0, 1, 4000))
    gap = part_distances(points, still.part_centers[None], still.part_rotations[None],
                         rig.shapes).min(axis=(1, 2)) - radius
    threat = ThreatTest.of(rig).threatens(position, velocity, radius)
    clear = np.abs(gap - THREAT_MARGIN_M) > 0.01
    assert (gap < 0).sum() > 200 and (gap > THREAT_MARGIN_M + 0.01).sum() > 100
    np.testing.assert_array_equal(threat[clear], gap[clear] < THREAT_MARGIN_M)


def test_a_near_miss_moves_nothing_and_a_hit_is_dodged_by_the_same_policy(rig: Twin) -> None:
    # A policy that always asks for a full crouch and lean: for near misses beyond the
    # margin the body never leaves neutral; for throws at the still body it moves at once.
    near = [t for t in _throws(rig, 1.0, 40, 3)][:8]
    hits = _throws(rig, 0.0, 8, 4)
    task = DodgeTask(rig, load_config("rig"), 16)
    task.reset(np.arange(16), near + hits)
    action = np.ones((16, 7))
    moved = np.zeros(16)
    for _ in range(40):
        result = task.step(action)
        q = task.qpos[:, rig.joint_qpos] - rig.still_q
        moved = np.maximum(moved, np.abs(q).max(axis=1))
        done = result.terminated | result.truncated
        assert not (result.outcome[:8][done[:8]] != DODGED).any()  # near misses never hit
    assert np.degrees(moved[:8]).max() < 1.0
    assert np.degrees(moved[8:]).min() > 10.0


def test_the_runtime_gates_the_policy_the_same_way(rig: Twin) -> None:
    runner = PolicyRunner(load_policy("reflex", rig.desc), rig, 0.05)
    state = JointState(rig.still_q, np.zeros(12), np.zeros(12, bool))

    def estimate(position: tuple[float, ...]) -> SphereEstimate:
        return SphereEstimate(np.array(position), np.array([-5.0, 0.0, 0.0]), 0.05, 0.0, 8,
                              0.0)

    # Flying level 1 m to the side of the body: no threat, the body holds neutral.
    decision = runner.decide(state, estimate((2.0, 1.0, 1.0)), np.zeros(12), np.zeros(12),
                             0.02)
    assert not runner.engaged and not decision.targets.any()
    # At the torso: the reflex acts, and keeps acting on a later estimate that misses.
    assert runner.decide(state, estimate((1.5, 0.0, 1.0)), np.zeros(12), np.zeros(12),
                         0.02).targets.any()
    assert runner.engaged
    assert runner.decide(state, estimate((2.0, 1.0, 1.0)), np.zeros(12), np.zeros(12),
                         0.02).targets.any()
    # No sphere seen: disengaged until the next threat.
    runner.decide(state, None, np.zeros(12), np.zeros(12), 0.02)
    assert not runner.engaged
    # At the torso, but on a fit whose velocity is 1 m/s uncertain: not yet a threat.
    uncertain = dataclasses.replace(estimate((1.5, 0.0, 1.0)), velocity_sd=1.0)
    assert not runner.decide(state, uncertain, np.zeros(12), np.zeros(12),
                             0.02).targets.any()
    assert not runner.engaged


def test_a_noisy_estimate_must_come_closer_to_be_a_threat(rig: Twin) -> None:
    test = ThreatTest.of(rig)
    chest = rig.still_pose.part_centers[rig.part_index("chest")]
    velocity = np.array([[-5.0, 0.0, 0.0]])
    radius = np.array([0.05])

    def beside(ahead_m: float) -> np.ndarray:
        """A sphere ``ahead_m`` in front of the chest at 5 m/s, aimed beside the body so
        that its path passes 3 cm clear: within the margin."""
        start = chest + np.array([ahead_m, 0.0, 0.0])
        positions = start + np.linspace(0.0, 0.6, 601)[:, None] * np.array([0.0, 1.0, 0.0])
        gaps = _gap(test, positions, velocity, radius)
        return positions[np.argmin(np.abs(gaps - 0.03))][None]

    far = beside(2.0)  # 0.4 s until it passes the body
    assert test.threatens(far, velocity, radius)[0]
    assert test.threatens(far, velocity, radius, 0.0, 0.0)[0]
    # The same estimate with 0.05 m/s of velocity error per axis: 2 standard errors at the
    # pass (0.4 s) are 4 cm, more than the 2 cm it is inside the margin.
    assert not test.threatens(far, velocity, radius, velocity_sd=np.array([0.05]))[0]
    # A sphere at the chest is a threat either way.
    at_chest = (chest + np.array([2.0, 0.0, 0.0]))[None]
    assert test.threatens(at_chest, velocity, radius, velocity_sd=np.array([0.05]))[0]
    # About to pass (10 cm, 0.02 s): the velocity's error hardly counts, the position's
    # does (2 x 1.5 cm of it: more than the 2 cm inside the margin).
    near = beside(0.1)
    assert test.threatens(near, velocity, radius, 0.0, np.array([0.05]))[0]
    assert not test.threatens(near, velocity, radius, np.array([0.015]), np.array([0.05]))[0]


def _gap(test: ThreatTest, position: np.ndarray, velocity: np.ndarray,
             radius: np.ndarray) -> np.ndarray:
    """The still body's clearance of each path (the gate's own measure), m."""
    from sim.geometry import held_clearance
    from sim.threat import THREAT_POINTS

    k = len(position)
    return held_clearance(position, np.repeat(velocity, k, axis=0), np.repeat(radius, k),
                          test.center, test.reach, (test.centers, test.rotations),
                          test.shapes, THREAT_POINTS)
