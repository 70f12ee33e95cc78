"""The policy runner builds training's observation and applies training's rate limit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.backend import JointState
from hil.estimator import SphereEstimate
from hil.policy_runner import PolicyRunner
from sim.observation import SphereState, observe, sphere_clearance
from sim.policy import load_policy
from sim.twin import Twin
from tests.policy_fixtures import linear_policy  # noqa: F401


@pytest.mark.parametrize("with_sphere", [False, True])
def test_the_observation_is_trainings_on_the_measured_state(rig: Twin, with_sphere: bool,
                                                            linear_policy: Path) -> None:  # noqa: F811
    runner = PolicyRunner(load_policy(linear_policy, rig.desc), rig, 0.05)
    rng = np.random.default_rng(0)
    q = rig.still_q + rng.normal(0, 0.05, 12)
    qd = rng.normal(0, 0.3, 12)
    estimate = SphereEstimate(np.array([1.2, 0.3, 1.0]), np.array([-5.0, 0.0, 1.0]), 0.06,
                              0.01, 10, 0.003) if with_sphere else None
    obs, _ = runner.observe(JointState(q, qd, np.zeros(12, bool)), estimate)
    pose = rig.pose(q)
    sphere = SphereState(np.array([1.2, 0.3, 1.0]), np.array([-5.0, 0.0, 1.0]),
                         np.asarray(0.06), np.asarray(with_sphere))
    gaps = sphere_clearance(pose, sphere.position, sphere.radius, rig.shapes)
    expected = observe(q, qd, pose, sphere, gaps, rig.actions, rig.polygon,
                       float(rig.pose(np.zeros(12)).com[2]))
    np.testing.assert_array_equal(obs, expected)


def test_decide_rate_limits_the_policys_targets_like_training(rig: Twin,
                                                              linear_policy: Path) -> None:  # noqa: F811
    runner = PolicyRunner(load_policy(linear_policy, rig.desc), rig, 0.05)
    state = JointState(rig.still_q, np.zeros(12), np.zeros(12, bool))
    estimate = SphereEstimate(np.array([1.0, 0.0, 1.0]), np.array([-5.0, 0.0, 0.0]), None,
                              0.0, 8, 0.0)
    last, velocity = np.zeros(12), np.full(12, 0.5)
    decision = runner.decide(state, estimate, last, velocity, 0.02)
    assert decision.finite
    np.testing.assert_allclose(decision.targets, rig.actions.targets(decision.action),
                               atol=1e-6)
    np.testing.assert_array_equal(decision.desired,
                                  rig.actions.step_setpoints(last, velocity, decision.targets,
                                                             0.02)[0])
    assert decision.obs[18] == 1.0  # the sphere is seen, with the default radius


def test_a_baseline_policy_gets_its_targets_from_the_action_map(rig: Twin) -> None:
    runner = PolicyRunner(load_policy("reflex", rig.desc), rig, 0.05)
    state = JointState(np.zeros(12), np.zeros(12), np.zeros(12, bool))
    estimate = SphereEstimate(np.array([1.0, 0.0, 1.0]), np.array([-5.0, 0.0, 0.0]), 0.05,
                              0.0, 8, 0.0)
    decision = runner.decide(state, estimate, np.zeros(12), np.zeros(12), 0.02)
    assert decision.action[0] == 1.0  # a frontal sphere: full crouch
    np.testing.assert_array_equal(decision.targets, rig.actions.targets(decision.action))


def test_with_no_sphere_the_waist_comes_back_at_the_return_speed(rig: Twin) -> None:
    # The runtime's return to neutral is the twin's: a turned waist, still turning back
    # at the profile speed, brakes to the slower return speed once no sphere is seen.
    runner = PolicyRunner(load_policy("reflex", rig.desc), rig, 0.05)
    yaw = rig.desc.joint_names.index("waist_yaw")
    last, velocity = np.zeros(12), np.zeros(12)
    last[yaw], velocity[yaw] = 1.0, -rig.actions.profile_speed[yaw]
    state = JointState(last, velocity, np.zeros(12, bool))
    decision = runner.decide(state, None, last, velocity, 0.02)
    step = (decision.desired[yaw] - last[yaw]) / 0.02
    accel = rig.actions.max_acceleration[yaw] * 0.02
    assert step == pytest.approx(-rig.actions.profile_speed[yaw] + accel)
    assert -rig.actions.profile_speed[yaw] < step < -rig.actions.return_speed[yaw]
