"""The policy's observation: pure functions shared by training and the runtime.

The paper observes the crouch amount, the change in torso and neck orientation, the
position of the body's centre of mass, and the sphere's distance and speed. A working
policy also needs to know where the sphere is and where it is going, and how fast its own
joints move, so we add the sphere's position and velocity as vectors, the joint
velocities and whether a sphere is seen at all ("no sphere": all sphere entries zero).

=====  ==================  ====  =======================================================
index  name                unit  meaning
=====  ==================  ====  =======================================================
0      crouch              1     crouch amount, 0 standing .. 1 full crouch
1-3    waist_{yaw,pitch,   rad   torso orientation change (the waist joint angles)
       roll}
4-6    neck_{yaw,pitch,    rad   neck orientation change (the neck joint angles)
       roll}
7-8    com_{x,y}           m     centre of mass on the ground, from the support polygon's
                                 centre
9      com_dz              m     centre of mass height change from the neutral pose
10     com_margin          m     distance of the CoM projection inside the polygon's edge
11     crouch_rate         1/s   rate of the crouch amount
12-17  *_vel               rad/s waist and neck joint velocities
18     sphere_visible      1     1 when a sphere is tracked, else 0
19-21  sphere_{x,y,z}      m     sphere centre relative to the body's centre of mass
22-24  sphere_v{x,y,z}     m/s   sphere velocity (rig frame)
25     sphere_distance     m     gap between the sphere's surface and the nearest part
26     sphere_speed        m/s   |sphere velocity|
27-29  pass_{x,y,z}        m     where the sphere's ballistic path passes the CoM
                                 horizontally closest, relative to the CoM
30     time_to_pass        s     when it gets there (0 once it is past)
=====  ==================  ====  =======================================================

The last four are the sphere's own state seen ahead: the policy could infer them from the
position and velocity, but giving them directly makes learning several times faster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from sim.actions import UPPER_JOINTS, ActionMap
from sim.geometry import GRAVITY, PartShapes, SupportPolygon, part_distances, rows
from sim.twin import BodyPose

OBSERVATION_NAMES = (
    "crouch",
    "waist_yaw", "waist_pitch", "waist_roll",
    "neck_yaw", "neck_pitch", "neck_roll",
    "com_x", "com_y", "com_dz", "com_margin",
    "crouch_rate",
    *(f"{j}_vel" for j in UPPER_JOINTS),
    "sphere_visible",
    "sphere_x", "sphere_y", "sphere_z",
    "sphere_vx", "sphere_vy", "sphere_vz",
    "sphere_distance", "sphere_speed",
    "pass_x", "pass_y", "pass_z", "time_to_pass",
)
PASS_HORIZON_S = 2.0
"""Longest look-ahead of the pass prediction, s."""
N_OBS = len(OBSERVATION_NAMES)


@dataclass(frozen=True)
class SphereState:
    """The sphere as the policy knows it: ``position``, ``velocity`` (..., 3) m, m/s,
    ``radius`` (...,) m and ``visible`` (...,) bool (False: no sphere tracked)."""

    position: np.ndarray
    velocity: np.ndarray
    radius: np.ndarray
    visible: np.ndarray


def sphere_clearance(pose: BodyPose, position: np.ndarray, radius: np.ndarray,
                     shapes: PartShapes) -> np.ndarray:
    """Return per-part gaps (..., n_parts) m between the sphere's surface and each part."""
    d = part_distances(position[..., None, :], pose.part_centers, pose.part_rotations, shapes)
    return d[..., 0, :] - np.asarray(radius)[..., None]


def observe(q: np.ndarray, qd: np.ndarray, pose: BodyPose, sphere: SphereState,
            gaps: np.ndarray, actions: ActionMap, polygon: SupportPolygon,
            neutral_com_z: float) -> np.ndarray:
    """Return observations (..., N_OBS) float32 for joint positions q, velocities qd (..., n).

    ``gaps`` (..., n_parts) m from ``sphere_clearance``; ``neutral_com_z`` m the CoM height
    at the neutral pose. One compiled pass per simulation (``_observe``).
    """
    lead = q.shape[:-1]
    out = np.empty((math.prod(lead), N_OBS), dtype=np.float32)
    _observe(rows(q, lead, 1), rows(qd, lead, 1), rows(pose.com, lead, 1),
             rows(sphere.position, lead, 1), rows(sphere.velocity, lead, 1),
             rows(sphere.visible, lead, 0, np.bool_), rows(gaps, lead, 1),
             actions.crouch_pose, actions.upper_index, polygon.center, polygon.normals,
             polygon.offsets, neutral_com_z, GRAVITY, out)
    return out.reshape(*lead, N_OBS)


@numba.njit(cache=True, nogil=True)
def _observe(q: np.ndarray, qd: np.ndarray, com: np.ndarray, position: np.ndarray,
             velocity: np.ndarray, visible: np.ndarray, gaps: np.ndarray,
             crouch_pose: np.ndarray, upper_index: np.ndarray, center: np.ndarray,
             normals: np.ndarray, offsets: np.ndarray, neutral_com_z: float,
             gravity: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` (b, N_OBS) with the observations of b simulations (arguments as in
    ``observe``, one row per simulation)."""
    for b in range(out.shape[0]):
        nearest = np.inf
        for n in range(gaps.shape[1]):
            nearest = min(nearest, gaps[b, n])
        observe_row(q[b], qd[b], com[b], position[b], velocity[b], visible[b], nearest,
                    crouch_pose, upper_index, center, normals, offsets, neutral_com_z,
                    gravity, out[b])


@numba.njit(cache=True, nogil=True)
def observe_row(q: np.ndarray, qd: np.ndarray, com: np.ndarray, position: np.ndarray,
                velocity: np.ndarray, visible: bool, nearest: float, crouch_pose: np.ndarray,
                upper_index: np.ndarray, center: np.ndarray, normals: np.ndarray,
                offsets: np.ndarray, neutral_com_z: float, gravity: np.ndarray,
                out: np.ndarray) -> None:
    """Fill ``out`` (N_OBS,) with one simulation's observation (see the module's table):
    joints q, qd (n,), CoM (3,) m, the sphere as seen (position, velocity (3,), visible)
    and its ``nearest`` gap m to the body; the support polygon's ``center`` (2,),
    ``normals`` (e, 2) and ``offsets`` (e,) as in ``SupportPolygon``. Compiled; shared by
    ``observe`` and the batched task (``sim.batch_observation``)."""
    crouch, crouch_rate, pose_norm = 0.0, 0.0, 0.0
    for j in range(crouch_pose.shape[0]):
        crouch += q[j] * crouch_pose[j]
        crouch_rate += qd[j] * crouch_pose[j]
        pose_norm += crouch_pose[j] * crouch_pose[j]
    out[0] = min(max(crouch / pose_norm, 0.0), 1.0)
    for k in range(6):
        out[1 + k] = q[upper_index[k]]
        out[12 + k] = qd[upper_index[k]]
    out[7] = com[0] - center[0]
    out[8] = com[1] - center[1]
    out[9] = com[2] - neutral_com_z
    margin = np.inf  # SupportPolygon.signed_margin
    for e in range(normals.shape[0]):
        margin = min(margin, offsets[e] - com[0] * normals[e, 0] - com[1] * normals[e, 1])
    out[10] = margin
    out[11] = crouch_rate / pose_norm
    if not visible:
        out[18:] = 0.0
        return
    rx, ry, rz = position[0] - com[0], position[1] - com[1], position[2] - com[2]
    vx, vy, vz = velocity[0], velocity[1], velocity[2]
    v_xy = vx * vx + vy * vy  # the pass: the path's horizontally closest point
    t_pass = -(rx * vx + ry * vy) / v_xy if v_xy > 0 else 0.0
    t_pass = min(max(t_pass if np.isfinite(t_pass) else 0.0, 0.0), PASS_HORIZON_S)
    fall = 0.5 * t_pass * t_pass
    out[18] = 1.0
    out[19], out[20], out[21] = rx, ry, rz
    out[22], out[23], out[24] = vx, vy, vz
    out[25] = nearest
    out[26] = np.sqrt(vx * vx + vy * vy + vz * vz)
    out[27] = rx + vx * t_pass + gravity[0] * fall
    out[28] = ry + vy * t_pass + gravity[1] * fall
    out[29] = rz + vz * t_pass + gravity[2] * fall
    out[30] = t_pass
