"""Actions to joint targets, and the servo profile the setpoints follow toward them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim.actions import ActionMap
from sim.twin import Twin

DT = 0.02


def _profile(actions: ActionMap, target: np.ndarray, steps: int,
             start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return setpoints and velocities (steps + 1, n) from rest at ``start`` (0) toward
    ``target``."""
    setpoint = np.zeros(actions.n_joints) if start is None else start.copy()
    velocity = np.zeros(actions.n_joints)
    points, speeds = [setpoint], [velocity]
    for _ in range(steps):
        setpoint, velocity = actions.step_setpoints(setpoint, velocity, target, DT)
        points.append(setpoint)
        speeds.append(velocity)
    return np.array(points), np.array(speeds)


def test_without_an_acceleration_limit_setpoints_move_at_the_profile_speed(rig: Twin) -> None:
    actions = dataclasses.replace(rig.actions,
                                  max_acceleration=np.full(rig.n_joints, np.inf))
    target = np.zeros(rig.n_joints)
    yaw = rig.desc.joint_names.index("waist_yaw")
    target[yaw] = 0.2
    points, _ = _profile(actions, target, 4)
    step = rig.desc.profile_speed[yaw] * DT  # 0.0731 rad: 0.85 of the 4.3 rad/s limit
    np.testing.assert_allclose(points[:, yaw], [0, step, 2 * step, 0.2, 0.2])


def test_returning_rows_cruise_at_the_return_speed_the_others_at_the_profile(rig: Twin) -> None:
    actions = dataclasses.replace(rig.actions,
                                  max_acceleration=np.full(rig.n_joints, np.inf))
    yaw = rig.desc.joint_names.index("waist_yaw")
    start = np.zeros((2, rig.n_joints))
    start[:, yaw] = 1.0
    start[:, actions.crouch_index] = actions.crouch_pose[actions.crouch_index]
    moved, velocity = actions.step_setpoints(start, np.zeros_like(start),
                                             np.zeros(rig.n_joints), DT,
                                             returning=np.array([False, True]))
    # Row 0 is a dodge toward neutral, row 1 the hold: only the hold's waist comes back slower.
    np.testing.assert_allclose(velocity[:, yaw], [-actions.profile_speed[yaw],
                                                  -actions.return_speed[yaw]])
    assert actions.return_speed[yaw] < actions.profile_speed[yaw]
    np.testing.assert_allclose(moved[0, actions.crouch_index], moved[1, actions.crouch_index])


def test_the_profile_accelerates_cruises_and_brakes_onto_the_target(rig: Twin) -> None:
    actions = rig.actions
    yaw = rig.desc.joint_names.index("waist_yaw")
    accel, top = actions.max_acceleration[yaw], actions.profile_speed[yaw]
    assert np.isfinite(accel)
    target = np.zeros(rig.n_joints)
    target[yaw] = rig.desc.upper[yaw]
    points, speeds = _profile(actions, target, 150)
    v = speeds[:, yaw]
    landed = points[1:, yaw] == target[yaw]  # the step that lands on the target stops
    assert np.all((np.abs(np.diff(v)) <= accel * DT + 1e-9) | landed)
    assert v.max() == pytest.approx(top)
    assert np.argmax(v >= top - 1e-9) == int(np.ceil(top / accel / DT))  # 5 steps up
    assert points[-1, yaw] == target[yaw] and v[-1] == 0.0
    assert np.all(np.diff(points[:, yaw]) >= 0) and points[:, yaw].max() == target[yaw]


def test_a_reversed_target_brakes_first_and_never_leaves_the_limits(rig: Twin) -> None:
    actions = rig.actions
    rng = np.random.default_rng(3)
    setpoint = np.zeros(rig.n_joints)
    velocity = np.zeros(rig.n_joints)
    bound = actions.max_acceleration * DT
    for k in range(600):
        if k % 7 == 0:  # a new full-range target every 7 steps, the crouch included
            target = np.where(rng.random(rig.n_joints) < 0.5, actions.lower, actions.upper)
            target[actions.crouch_index] = actions.crouch_pose[actions.crouch_index] * (
                rng.random() < 0.5)
        new, new_velocity = actions.step_setpoints(setpoint, velocity, target, DT)
        assert np.all(new >= actions.lower) and np.all(new <= actions.upper)
        assert np.all(np.abs(new_velocity) <= actions.profile_speed + 1e-9)
        landed = new == target
        assert np.all((np.abs(new_velocity - velocity) <= bound + 1e-9) | landed)
        assert np.all(np.abs(new - setpoint) <= actions.profile_speed * DT + 1e-9)
        setpoint, velocity = new, new_velocity


def test_the_crouch_joints_move_together_on_the_straight_down_crouch(rig: Twin) -> None:
    actions = rig.actions
    points, _ = _profile(actions, actions.crouch_pose, 60)
    crouch = actions.crouch_index
    amount = points[:, crouch] / actions.crouch_pose[crouch]
    np.testing.assert_allclose(amount, amount[:, :1] * np.ones(len(crouch)), atol=1e-12)
    assert np.all(np.diff(amount[:, 0]) >= 0) and amount[-1, 0] == 1.0
