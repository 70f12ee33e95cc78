"""Build the MuJoCo twin (an ``MjSpec``) from a rig description.

The model holds the rig's bodies (one geom each, colliding only with the sphere, so that a
hit sphere bounces off), a hinge and a servo-like actuator per joint, and the free sphere
``ball``. Hits are not read from MuJoCo's contacts: ``sim.geometry`` measures the sphere's
distance to every part along its swept path, which no thin part can tunnel through; a
sphere whose path MuJoCo bent (a graze that path passes outside) has hit too (``sim.dodge``).

Servo model: each actuator integrates its control (a setpoint velocity, rad/s, limited to
the joint's max speed) into its activation (the setpoint, limited to the joint range) and
pushes with ``kp * (setpoint - q) - kv * qdot``, limited to the joint's max torque. That is
a Dynamixel in position mode with a velocity profile: the setpoint never moves faster than
the speed limit and the torque never exceeds the limit (the setpoint's acceleration is the
caller's, ``ActionMap.step_setpoints``). The motor's back-EMF is joint
damping ``max_torque / no_load_speed`` outside that limit: the torque the servo can give
falls to zero at its no-load speed, so neither its own push nor the torso swinging on it
drives a joint much past its speed limit (without it the waist yaw servo, saturated, was
whipped to twice its limit by the pitch and roll servos' motion).

``python -m sim.mjcf rig out.xml`` writes the generated XML, which MuJoCo's viewer opens
(``python -m mujoco.viewer --mjcf out.xml``).
"""

from __future__ import annotations

import sys

import mujoco
import numpy as np

from sim.description import Body, Description, load_description

BALL = "ball"
BALL_MAX_RADIUS_M = 0.15
BALL_MASS_KG = 0.1
PARKING_POSITION_M = (0.0, 0.0, -5.0)
"""Where the sphere waits, under the floor and out of reach, before it is thrown."""

# Contact bits: body geoms accept contacts, only the sphere initiates them, so the body's
# parts never collide with each other or with the floor.
_BODY_CONTYPE, _BODY_CONAFFINITY = 0, 1
_BALL_CONTYPE, _BALL_CONAFFINITY = 1, 0
_HIT_RGBA = {1: (0.85, 0.15, 0.1, 1), 2: (0.9, 0.4, 0.1, 1), 3: (0.95, 0.65, 0.15, 1),
             4: (0.95, 0.85, 0.3, 1), 5: (0.95, 0.95, 0.55, 1)}
"""Vulnerability rank -> colour, red (most vulnerable) to yellow, as the paper's Figure 1."""


def _add_body(spec: mujoco.MjSpec, parent: mujoco.MjsBody, body: Body, parent_anchor: np.ndarray,
              desc: Description) -> mujoco.MjsBody:
    anchor = np.array(body.anchor)
    child = parent.add_body(name=body.name, pos=anchor - parent_anchor)
    for index in desc.joints_of(body.name):
        joint = desc.joints[index]
        child.add_joint(
            name=joint.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=joint.axis,
            range=[joint.lower, joint.upper], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=joint.armature,
        )
    geom = body.geom
    kwargs: dict[str, object] = {
        "name": body.name, "pos": np.array(geom.center) - anchor, "mass": body.mass_kg,
        "contype": _BODY_CONTYPE, "conaffinity": _BODY_CONAFFINITY,
        "rgba": _HIT_RGBA.get(body.vulnerability, _HIT_RGBA[5]),
    }
    if geom.type == "box":
        kwargs.update(type=mujoco.mjtGeom.mjGEOM_BOX, size=geom.half_size)
    elif geom.type == "sphere":
        kwargs.update(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[geom.radius, 0, 0])
    else:
        kwargs.update(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[geom.radius, geom.half_length, 0])
    child.add_geom(**kwargs)
    return child


LOAD_SHARE = 2.0
"""The root leg's servos stand for both legs': twice the gain, damping and torque."""


def load_bearing_joints(desc: Description) -> set[str]:
    """Return the joints between the welded foot and the pelvis (the root leg's).

    On the rig both legs carry the body. In the twin the root leg carries it alone while
    the other leg hangs from the pelvis mirroring its angles, so the root leg's actuators
    get ``LOAD_SHARE`` times the servo's gain and torque: two servos' worth, as on the rig.
    """
    parents = {b.name: b.parent for b in desc.bodies}
    chain = set()
    body = desc.waist_parent
    while parents.get(body, "world") != "world":
        chain.add(body)
        body = parents[body]
    return {j.name for j in desc.joints if j.body in chain}


def build_spec(desc: Description) -> mujoco.MjSpec:
    """Return the twin's spec for ``desc`` (compile it with ``spec.compile()``)."""
    spec = mujoco.MjSpec()
    spec.modelname = f"hil_dodge_{desc.name}"
    spec.compiler.degree = False
    spec.option.timestep = desc.physics_timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = 960
    spec.visual.global_.offheight = 720

    world = spec.worldbody
    world.add_light(pos=[0, 0, 4], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.05],
                   rgba=[0.35, 0.4, 0.45, 1], contype=0, conaffinity=0)
    height = max(b.geom.center[2] + b.geom.extent()[2] for b in desc.bodies)
    world.add_camera(name="front_left", pos=[1.5 * height, 1.0 * height, 0.85 * height],
                     mode=mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY, targetbody=desc.torso)

    created: dict[str, mujoco.MjsBody] = {"world": world}
    anchors: dict[str, np.ndarray] = {"world": np.zeros(3)}
    for body in desc.bodies:
        created[body.name] = _add_body(spec, created[body.parent], body, anchors[body.parent], desc)
        anchors[body.name] = np.array(body.anchor)

    bearing = load_bearing_joints(desc)
    for joint in desc.joints:
        share = LOAD_SHARE if joint.name in bearing else 1.0
        spec.joint(joint.name).damping = [share * joint.max_torque / joint.no_load_speed, 0, 0]
        spec.add_actuator(
            name=joint.name, target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
            dyntype=mujoco.mjtDyn.mjDYN_INTEGRATOR, gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[share * joint.kp] + [0] * 9,
            biasprm=[0, -share * joint.kp, -share * joint.kv] + [0] * 7,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            ctrlrange=[-joint.max_speed, joint.max_speed],
            actlimited=mujoco.mjtLimited.mjLIMITED_TRUE, actrange=[joint.lower, joint.upper],
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-share * joint.max_torque, share * joint.max_torque], actearly=True,
        )

    ball = world.add_body(name=BALL, pos=PARKING_POSITION_M)
    ball.add_freejoint(name=BALL)
    ball.add_geom(name=BALL, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[BALL_MAX_RADIUS_M, 0, 0],
                  mass=BALL_MASS_KG, rgba=[0.1, 0.35, 0.9, 1],
                  contype=_BALL_CONTYPE, conaffinity=_BALL_CONAFFINITY)
    return spec


def main(argv: list[str]) -> int:
    """Write the generated MJCF of a description: ``python -m sim.mjcf [rig|human|FILE] OUT``."""
    if len(argv) != 2:
        print("usage: python -m sim.mjcf rig|human|DESCRIPTION.yaml OUT.xml", file=sys.stderr)
        return 2
    spec = build_spec(load_description(argv[0]))
    spec.compile()
    with open(argv[1], "w") as out:
        out.write(spec.to_xml())
    print(f"wrote {argv[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
