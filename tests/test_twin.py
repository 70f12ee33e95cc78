"""The twin compiles from the description and behaves like the servos it describes."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim.actions import ACTION_NAMES
from sim.mjcf import build_spec, main
from sim.twin import Twin


@pytest.mark.parametrize("name", ["rig", "human"])
def test_joint_ranges_and_speeds_equal_the_description(name: str) -> None:
    twin = Twin(name)
    m, d = twin.model, twin.desc
    ids = [m.joint(j.name).id for j in d.joints]
    np.testing.assert_allclose(m.jnt_range[ids], np.stack([d.lower, d.upper], axis=1))
    np.testing.assert_allclose(m.actuator_ctrlrange[twin.actuators, 1], d.max_speed)
    share = [2.0 if j.name in twin.load_bearing else 1.0 for j in d.joints]
    np.testing.assert_allclose(m.actuator_forcerange[twin.actuators, 1],
                               np.multiply(share, [j.max_torque for j in d.joints]))
    np.testing.assert_allclose(m.dof_damping[twin.joint_dof],
                               np.multiply(share, [j.max_torque / j.no_load_speed
                                                   for j in d.joints]))
    assert twin.load_bearing == {"left_ankle_pitch", "left_knee", "left_hip_pitch"}
    assert m.opt.timestep * d.n_substeps == pytest.approx(d.control_period)


def test_generated_xml_reloads(tmp_path: Path) -> None:
    out = tmp_path / "rig.xml"
    assert main(["rig", str(out)]) == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.njnt == 13 and model.nu == 12


def _drive(twin: Twin, targets: np.ndarray, steps: int) -> tuple[mujoco.MjData, list[float]]:
    """Run the twin toward ``targets`` through the servo setpoint profile; return data and
    the fastest joint's speed, as a fraction of its limit, per step."""
    data, _, speeds = _drive_from(mujoco.MjData(twin.model), np.zeros(twin.n_joints), twin,
                                  targets, steps)
    return data, speeds


def _drive_from(data: mujoco.MjData, velocity: np.ndarray, twin: Twin, targets: np.ndarray,
                steps: int) -> tuple[mujoco.MjData, np.ndarray, list[float]]:
    """As ``_drive``, from ``data`` and the setpoints' ``velocity``; also return it."""
    dt = twin.desc.control_period
    speeds = []
    for _ in range(steps):
        setpoint, velocity = twin.actions.step_setpoints(data.act.copy(), velocity, targets, dt)
        data.ctrl[:] = (setpoint - data.act) / dt
        mujoco.mj_step(twin.model, data, nstep=twin.desc.n_substeps)
        speeds.append(np.abs(data.qvel[twin.joint_dof] / twin.desc.max_speed).max())
    return data, velocity, speeds


@pytest.mark.parametrize("name", ["rig", "human"])
def test_crouch_keeps_both_feet_on_their_pads_and_pelvis_straight_down(name: str) -> None:
    twin = Twin(name)
    data, _ = _drive(twin, twin.desc.crouch_pose, 100)
    foot = data.body("right_foot")
    neutral = np.array(twin.desc.body("right_foot").anchor)
    assert np.linalg.norm(foot.xpos - neutral) < 0.02
    pelvis_x = data.body("pelvis").xpos[0]
    assert abs(pelvis_x) < 0.02
    assert data.body("pelvis").xpos[2] < twin.desc.body("pelvis").anchor[2] - 0.05
    np.testing.assert_allclose(data.qpos[twin.joint_qpos], twin.desc.crouch_pose, atol=0.06)


def test_servo_speed_limit_holds_on_a_full_range_step(rig: Twin) -> None:
    target = rig.desc.upper.copy()
    target[rig.actions.crouch_index] = rig.desc.crouch_pose[rig.actions.crouch_index]
    _, speeds = _drive(rig, target, 60)
    # The setpoint never moves faster than the limit; the joint follows it, except where
    # the body's weight back-drives the servo: the crouching root knee ends ~26% fast.
    assert max(speeds) < 1.3


def test_back_emf_keeps_bang_bang_motion_near_the_speed_limits(rig: Twin) -> None:
    # Random full-scale commands switched every 3-9 control steps: the waist and neck
    # servos swing each other. Without the motors' back-EMF (joint damping) the saturated
    # waist yaw servo was whipped to 2.6x its limit by this very sequence; with it, 1.6x.
    rng = np.random.default_rng(0)
    data, velocity = mujoco.MjData(rig.model), np.zeros(rig.n_joints)
    worst = 0.0
    for _ in range(400):
        action = rng.choice([-1.0, 0.0, 1.0], len(ACTION_NAMES))
        action[0] = rng.choice([0.0, 1.0])
        data, velocity, speeds = _drive_from(data, velocity, rig,
                                             rig.actions.targets(action[None])[0],
                                             int(rng.integers(3, 10)))
        worst = max(worst, *speeds)
    assert worst < 1.8


def test_kinematics_engine_matches_the_physics_pose(rig: Twin) -> None:
    data, _ = _drive(rig, rig.desc.crouch_pose * 0.5, 30)
    mujoco.mj_forward(rig.model, data)
    pose = rig.pose(data.qpos[rig.joint_qpos])
    np.testing.assert_allclose(pose.part_centers, data.geom_xpos[rig.part_geoms], atol=1e-9)
    body_com = data.subtree_com[rig.root_body]
    np.testing.assert_allclose(pose.com, body_com, atol=1e-9)


def test_only_sphere_body_contacts_exist(rig: Twin) -> None:
    m = build_spec(rig.desc).compile()
    body = [g for g in range(m.ngeom) if g != rig.ball_geom and m.geom_bodyid[g] != 0]
    for a in body:
        for b in body:
            collide = (m.geom_contype[a] & m.geom_conaffinity[b]) or (
                m.geom_contype[b] & m.geom_conaffinity[a])
            assert not collide
    ball = rig.ball_geom
    assert all(m.geom_contype[ball] & m.geom_conaffinity[g] for g in body)
