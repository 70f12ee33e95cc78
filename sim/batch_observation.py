"""What the dodge task sees of a whole batch: one compiled pass over MuJoCo's arrays.

After every step (and every reset) ``sim.dodge.DodgeTask`` needs, for each simulation, the
body parts' poses, the sphere's gaps to them (to the true sphere, for the hit and pass
checks, and to the sphere as the policy sees it) and the observation. As numpy that was a
dozen calls on small arrays per step, a quarter of a training step; here one loop per
simulation reads ``geom_xpos``, ``geom_xmat``, ``xmat``, ``subtree_com``, ``qpos`` and
``qvel`` directly, with the same compiled row functions as the runtime's observation
(``sim.observation.observe_row``) and distances (``sim.geometry.point_distances``), so
its results are those of ``observe`` and ``sphere_clearance`` bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from sim.geometry import GRAVITY, point_distances
from sim.observation import N_OBS, observe_row
from sim.twin import BodyPose, Twin


@dataclass(frozen=True)
class BatchLayout:
    """Where a twin's quantities live in its MjData arrays, and the constants of its
    observation (see ``Twin``, ``PartShapes``, ``ActionMap`` and ``SupportPolygon``)."""

    joint_qpos: np.ndarray
    joint_dof: np.ndarray
    part_geoms: np.ndarray
    part_bodies: np.ndarray
    root_body: int
    ball_qpos: int
    ball_dof: int
    types: np.ndarray
    sizes: np.ndarray
    crouch_pose: np.ndarray
    upper_index: np.ndarray
    center: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    neutral_com_z: float
    velocity_lag: np.ndarray
    """(3,) m/s added to MuJoCo's sphere velocity to get its parabola's (g h / 2)."""

    @classmethod
    def of(cls, twin: Twin, neutral_com_z: float) -> BatchLayout:
        a, p = twin.actions, twin.polygon
        return cls(twin.joint_qpos, twin.joint_dof, twin.part_geoms, twin.part_bodies,
                   twin.root_body, twin.ball_qpos, twin.ball_dof, twin.shapes.types,
                   twin.shapes.sizes, a.crouch_pose, a.upper_index, p.center, p.normals,
                   p.offsets, neutral_com_z, 0.5 * GRAVITY * twin.model.opt.timestep)


def observe_batch(layout: BatchLayout, ids: np.ndarray, arrays: tuple[np.ndarray, ...],
                  radius: np.ndarray, flying: np.ndarray,
                  seen: tuple[np.ndarray, np.ndarray, np.ndarray] | None
                  ) -> tuple[np.ndarray, BodyPose, np.ndarray]:
    """Return observations (k, N_OBS) float32, the body's poses and the true sphere's
    nearest gaps (k,) m of simulations ``ids`` (k,).

    ``arrays``: the batch's bound ``qpos``, ``qvel``, ``geom_xpos``, ``geom_xmat``,
    ``xmat`` and ``subtree_com`` (n, ...); ``radius`` (n,) m and ``flying`` (n,) bool the
    spheres'; ``seen``: the sphere as the policies see it, position, velocity (n, 3) and
    visible (n,) (None: as it is, visible while flying).
    """
    k, n_parts = len(ids), len(layout.part_geoms)
    obs = np.empty((k, N_OBS), dtype=np.float32)
    centers, rotations = np.empty((k, n_parts, 3)), np.empty((k, n_parts, 3, 3))
    body_rotations, com, nearest = np.empty((k, n_parts, 3, 3)), np.empty((k, 3)), np.empty(k)
    n = len(radius)
    position, velocity, visible = seen if seen is not None else (
        np.empty((n, 3)), np.empty((n, 3)), flying)
    qpos, qvel, geom_xpos, geom_xmat, xmat, subtree_com = arrays
    _observe_batch(ids, qpos, qvel, geom_xpos, geom_xmat, xmat, subtree_com, radius,
                   seen is not None, position, velocity, visible, layout.joint_qpos,
                   layout.joint_dof, layout.part_geoms, layout.part_bodies, layout.root_body,
                   layout.ball_qpos, layout.ball_dof, layout.types, layout.sizes,
                   layout.crouch_pose, layout.upper_index, layout.center, layout.normals,
                   layout.offsets, layout.neutral_com_z, layout.velocity_lag, GRAVITY,
                   obs, centers, rotations, body_rotations, com, nearest)
    return obs, BodyPose(centers, rotations, body_rotations, com), nearest


@numba.njit(cache=True, nogil=True)
def _observe_batch(ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray,
                   geom_xpos: np.ndarray, geom_xmat: np.ndarray, xmat: np.ndarray,
                   subtree_com: np.ndarray, radius: np.ndarray, use_seen: bool,
                   seen_position: np.ndarray, seen_velocity: np.ndarray,
                   visible: np.ndarray, joint_qpos: np.ndarray, joint_dof: np.ndarray,
                   part_geoms: np.ndarray, part_bodies: np.ndarray, root_body: int,
                   ball_qpos: int, ball_dof: int, types: np.ndarray, sizes: np.ndarray,
                   crouch_pose: np.ndarray, upper_index: np.ndarray, center: np.ndarray,
                   normals: np.ndarray, offsets: np.ndarray, neutral_com_z: float,
                   velocity_lag: np.ndarray, gravity: np.ndarray, obs: np.ndarray,
                   centers: np.ndarray, rotations: np.ndarray, body_rotations: np.ndarray,
                   com: np.ndarray, nearest: np.ndarray) -> None:
    """Fill the outputs (k, ...) of ``observe_batch`` (its arguments unpacked)."""
    n_parts, n_joints = part_geoms.shape[0], joint_qpos.shape[0]
    gaps = np.empty(n_parts)
    q, qd = np.empty(n_joints), np.empty(n_joints)
    position, velocity = np.empty(3), np.empty(3)
    for i in range(ids.shape[0]):
        s = ids[i]
        for p in range(n_parts):
            g, body = part_geoms[p], part_bodies[p]
            for a in range(3):
                centers[i, p, a] = geom_xpos[s, g, a]
                for c in range(3):
                    rotations[i, p, a, c] = geom_xmat[s, g, 3 * a + c]
                    body_rotations[i, p, a, c] = xmat[s, body, 3 * a + c]
        for a in range(3):
            com[i, a] = subtree_com[s, root_body, a]
            position[a] = qpos[s, ball_qpos + a]
            velocity[a] = qvel[s, ball_dof + a] + velocity_lag[a]
        nearest[i] = _nearest_gap(position, radius[s], centers[i], rotations[i], types,
                                  sizes, gaps)
        seen_nearest = nearest[i]
        if use_seen:
            position[:] = seen_position[s]
            velocity[:] = seen_velocity[s]
            seen_nearest = _nearest_gap(position, radius[s], centers[i], rotations[i],
                                        types, sizes, gaps)
        for j in range(n_joints):
            q[j], qd[j] = qpos[s, joint_qpos[j]], qvel[s, joint_dof[j]]
        observe_row(q, qd, com[i], position, velocity, visible[s], seen_nearest,
                    crouch_pose, upper_index, center, normals, offsets, neutral_com_z,
                    gravity, obs[i])


@numba.njit(cache=True, nogil=True)
def _nearest_gap(position: np.ndarray, radius: float, centers: np.ndarray,
                 rotations: np.ndarray, types: np.ndarray, sizes: np.ndarray,
                 gaps: np.ndarray) -> float:
    """Return the smallest gap m between a sphere at ``position`` (3,) and the parts
    (``gaps`` (n,): scratch space)."""
    point_distances(position[0], position[1], position[2], centers, rotations, types, sizes,
                    gaps)
    nearest = np.inf
    for p in range(gaps.shape[0]):
        nearest = min(nearest, gaps[p] - radius)
    return nearest
