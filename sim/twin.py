"""The compiled twin: the MuJoCo model of a description and where things live in it.

``Twin`` is physics only (no task): it compiles the MJCF of ``sim.mjcf``, checks that the
joint ranges and speeds match the description, and records the addresses the dodge task
and the runtime read (joint qpos/dof addresses, the sphere's free joint, the part geoms,
the bodies the rewards measure). ``Twin.pose`` is the runtime's kinematics engine: joint
angles in, part poses and centre of mass out.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

from sim.actions import ActionMap
from sim.description import Description, load_description
from sim.geometry import PartShapes, SupportPolygon
from sim.mjcf import BALL, PARKING_POSITION_M, build_spec, load_bearing_joints

STILL_SETTLE_S = 1.0
"""How long the twin holds its neutral targets to settle into its still pose, s."""
REACH_MARGIN_M = 0.25
"""How much further than at neutral a pose can reach horizontally (a full waist pitch
brings the head about 0.25 m forward on the rig)."""


@dataclass(frozen=True)
class BodyPose:
    """Where the body is: part poses and orientations the observation and rewards need.

    ``part_centers`` (..., n_parts, 3) m and ``part_rotations`` (..., n_parts, 3, 3) the
    parts' geom poses; ``com`` (..., 3) m the centre of mass of the rig (sphere excluded);
    ``body_rotations`` (..., n_parts, 3, 3) the bodies' frames.
    """

    part_centers: np.ndarray
    part_rotations: np.ndarray
    body_rotations: np.ndarray
    com: np.ndarray


class Twin:
    """A description compiled into an ``MjModel`` with its addresses."""

    def __init__(self, desc: Description | str = "rig") -> None:
        self.desc = load_description(desc) if isinstance(desc, str) else desc
        self.spec = build_spec(self.desc)
        self.model = self.spec.compile()
        m, d = self.model, self.desc
        self.n_joints = len(d.joints)
        self.joint_qpos = np.array([m.joint(j.name).qposadr[0] for j in d.joints])
        self.joint_dof = np.array([m.joint(j.name).dofadr[0] for j in d.joints])
        self.actuators = np.array([m.actuator(j.name).id for j in d.joints])
        ball_joint = m.joint(BALL)
        self.ball_qpos = int(ball_joint.qposadr[0])
        self.ball_dof = int(ball_joint.dofadr[0])
        self.ball_geom = m.geom(BALL).id
        self.part_geoms = np.array([m.geom(b.name).id for b in d.bodies])
        self.part_bodies = np.array([m.body(b.name).id for b in d.bodies])
        self.root_body = m.body(d.bodies[0].name).id
        self.shapes = PartShapes.from_description(d)
        self.polygon = SupportPolygon.from_description(d)
        self.actions = ActionMap.from_description(d)
        self.parking = np.array(PARKING_POSITION_M)
        self._check()

    def _check(self) -> None:
        """Refuse a model whose joint ranges or speeds differ from the description."""
        m, d = self.model, self.desc
        if abs(m.opt.timestep * d.n_substeps - d.control_period) > 1e-12:
            raise ValueError("control period is not a whole number of physics steps")
        ranges = m.jnt_range[[m.joint(j.name).id for j in d.joints]]
        if not np.allclose(ranges, np.stack([d.lower, d.upper], axis=1)):
            raise ValueError("compiled joint ranges differ from the description")
        if not np.allclose(m.actuator_ctrlrange[self.actuators, 1], d.max_speed):
            raise ValueError("compiled actuator speed limits differ from the description")
        self.load_bearing = load_bearing_joints(d)

    def part_index(self, name: str) -> int:
        """Return the index of body part ``name`` in body order."""
        return self.shapes.index(name)

    @cached_property
    def still_q(self) -> np.ndarray:
        """Return the joint angles (n_joints,) rad the twin settles in holding neutral targets.

        The servos sag a little under gravity; episodes start from this pose so that a
        still body is really still.
        """
        data = mujoco.MjData(self.model)
        steps = round(STILL_SETTLE_S / self.model.opt.timestep)
        for _ in range(steps):  # the sphere falls from its parking spot; it touches nothing
            mujoco.mj_step(self.model, data)
        return data.qpos[self.joint_qpos].copy()

    @cached_property
    def still_pose(self) -> BodyPose:
        """Return the body's pose at ``still_q``."""
        return self.pose(self.still_q)

    @cached_property
    def reach_xy(self) -> float:
        """How far (m) the body reaches horizontally from its centre (the support polygon's),
        in any pose: the neutral parts' farthest extent and ``REACH_MARGIN_M``."""
        shapes = self.shapes
        return float(np.linalg.norm(np.abs(shapes.neutral_centers[:, :2] - self.polygon.center)
                                    + shapes.sizes.max(axis=1)[:, None], axis=1).max()
                     ) + REACH_MARGIN_M

    @cached_property
    def _kinematics_data(self) -> mujoco.MjData:
        return mujoco.MjData(self.model)

    def pose(self, q: np.ndarray) -> BodyPose:
        """Return the body's pose for joint angles ``q`` (n_joints,) rad (forward kinematics).

        Runs ``mj_kinematics`` and ``mj_comPos`` on a private ``MjData``, as on the real rig
        where measured servo angles stand in for the twin's state.
        """
        data = self._kinematics_data
        data.qpos[:] = self.model.qpos0
        data.qpos[self.joint_qpos] = q
        data.qpos[self.ball_qpos:self.ball_qpos + 3] = self.parking
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_comPos(self.model, data)
        # Copies: the private MjData is reused by the next call.
        return self.pose_of(data.geom_xpos.copy(), data.geom_xmat.copy(), data.xmat.copy(),
                            data.subtree_com.copy())

    def pose_of(self, geom_xpos: np.ndarray, geom_xmat: np.ndarray, xmat: np.ndarray,
                subtree_com: np.ndarray) -> BodyPose:
        """Return the ``BodyPose`` held in MjData arrays, batched (n, ...) or single."""
        lead = geom_xpos.shape[:-2]
        return BodyPose(
            part_centers=geom_xpos[..., self.part_geoms, :],
            part_rotations=geom_xmat[..., self.part_geoms, :].reshape(*lead, -1, 3, 3),
            body_rotations=xmat[..., self.part_bodies, :].reshape(*lead, -1, 3, 3),
            com=subtree_com[..., self.root_body, :],
        )
