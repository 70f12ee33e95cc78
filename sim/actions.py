"""The policy's actions and how they become joint targets.

Actions are 7 numbers in [-1, 1]:

=====  ============  =====================================================================
index  name          joint targets
=====  ============  =====================================================================
0      crouch        ``max(a, 0) * crouch_pose``: hips, knees and ankles of both legs move
                     together so the pelvis goes straight down; ``a <= 0`` stands
1-3    waist yaw,    the waist joint: ``a * upper`` for ``a > 0``, ``-a * lower`` below, so
       pitch, roll   0 is the neutral pose and +-1 the joint limits
4-6    neck yaw,     the neck joints, mapped likewise
       pitch, roll
=====  ============  =====================================================================

The paper's spherical waist and neck take an axis and an angle; the rig realises each with
three servos (yaw, pitch, roll), so three angles replace the axis-angle pair here.

While no sphere is seen the body holds the neutral pose whatever the policy says
(``hold_neutral``): in training, in evaluation and on the rig. A policy is a dodge
controller; trained policies otherwise waited in a turned "ready" pose before the throw and
stayed leaned after it (a return-to-neutral reward of 0.1/rad did not bring them back
within 20 deg in 6M steps). Nor does it move for a sphere that will miss: the task and the
runtime pass ``hold_neutral`` the threat gate's verdict too (``sim.threat``).

``step_setpoints`` moves servo setpoints toward targets as the servos' own profile
generator does (Profile Velocity and Profile Acceleration): each setpoint accelerates at
most at its joint's acceleration limit, cruises at most at its profile speed (below the
joint's speed limit, ``Description.profile_speed``) and brakes so as to stop on the
target, re-planned every step as targets change. While the body holds neutral
(``returning``) they cruise at the slower ``return_speed``: the whole body coming back at
once from a dodge swings the waist past its speed limit (``sim/assets/README.md``). It
keeps the crouch coordinated: the leg joints share the slowest one's pace, so the legs stay
in the straight-down crouch even when one joint limits the speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np

from sim.description import Description
from sim.geometry import rows

UPPER_JOINTS = ("waist_yaw", "waist_pitch", "waist_roll", "neck_yaw", "neck_pitch", "neck_roll")
ACTION_NAMES = ("crouch", *UPPER_JOINTS)


@dataclass(frozen=True)
class ActionMap:
    """Maps actions (..., 7) to joint targets (..., n_joints) rad for one description.

    ``crouch_pose`` (n,) rad; ``upper_index`` (6,) canonical indices of the waist and neck
    joints; ``lower``/``upper`` (n,) rad joint limits; ``profile_speed`` (n,) rad/s the
    setpoints cruise at (``Description.profile_speed``); ``return_speed`` (n,) rad/s the
    speed they return to neutral at (``Description.return_speed``);
    ``max_acceleration`` (n,) rad/s² (inf: unlimited).
    """

    crouch_pose: np.ndarray
    crouch_index: np.ndarray
    upper_index: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    profile_speed: np.ndarray
    return_speed: np.ndarray
    max_acceleration: np.ndarray

    @classmethod
    def from_description(cls, desc: Description) -> ActionMap:
        return cls(
            crouch_pose=np.array(desc.crouch_pose),
            crouch_index=np.nonzero(desc.crouch_pose)[0],
            upper_index=np.array([desc.joint_names.index(n) for n in UPPER_JOINTS]),
            lower=desc.lower, upper=desc.upper, profile_speed=desc.profile_speed,
            return_speed=desc.return_speed, max_acceleration=desc.max_acceleration,
        )

    @property
    def n_joints(self) -> int:
        return len(self.lower)

    @cached_property
    def is_crouch(self) -> np.ndarray:
        """Return (n,) bool: the joints the crouch moves."""
        mask = np.zeros(self.n_joints, dtype=np.bool_)
        mask[self.crouch_index] = True
        return mask

    def targets(self, action: np.ndarray) -> np.ndarray:
        """Return joint targets (..., n_joints) rad for actions (..., 7), clipped to [-1, 1]
        (NaN: 0)."""
        action = np.asarray(action)
        lead = action.shape[:-1]
        out = np.empty((math.prod(lead), self.n_joints))
        _targets(rows(action, lead, 1), self.crouch_pose, self.upper_index, self.lower,
                 self.upper, out)
        return out.reshape(*lead, self.n_joints)

    def crouch_amount(self, q: np.ndarray) -> np.ndarray:
        """Return the crouch (...,) in [0, 1] of joint positions q (..., n): a projection."""
        pose = self.crouch_pose
        return np.clip((q @ pose) / (pose @ pose), 0.0, 1.0)

    def hold_neutral(self, targets: np.ndarray, sphere_seen: np.ndarray) -> np.ndarray:
        """Return ``targets`` (..., n) rad, the neutral pose (0) where ``sphere_seen`` (...,)
        is False."""
        return np.where(np.asarray(sphere_seen, dtype=bool)[..., None], targets, 0.0)

    def step_setpoints(self, setpoint: np.ndarray, velocity: np.ndarray, target: np.ndarray,
                       dt: float, returning: np.ndarray | bool = False
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Return (setpoints, velocities) (..., n) rad, rad/s after ``dt`` s toward ``target``.

        ``setpoint`` (..., n) rad and ``velocity`` (..., n) rad/s are the previous step's;
        ``returning`` (...,) bool marks the rows whose target is the neutral hold
        (``hold_neutral``). Each joint wants its profile speed (its return speed where
        returning), or the speed from which it can still brake onto the
        target, ``sqrt(2 a |target - setpoint|)``; the crouch joints are slowed to the pace
        of the one that needs longest, so they arrive together; the change of velocity is
        then bounded by ``a dt`` (one common factor for the crouch joints). A step that
        would pass the target ends on it, at rest; none leaves the joint limits.
        """
        lead = np.broadcast_shapes(setpoint.shape, velocity.shape, target.shape)[:-1]
        n = self.n_joints
        moved, new_velocity = np.empty((math.prod(lead), n)), np.empty((math.prod(lead), n))
        cruise = np.where(np.broadcast_to(returning, lead)[..., None], self.return_speed,
                          self.profile_speed)
        _step_setpoints(rows(setpoint, lead, 1), rows(velocity, lead, 1),
                        rows(target, lead, 1), dt, rows(cruise, lead, 1), self.max_acceleration,
                        self.is_crouch, self.lower, self.upper, moved, new_velocity)
        return moved.reshape(*lead, n), new_velocity.reshape(*lead, n)


@numba.njit(cache=True, nogil=True)
def _targets(action: np.ndarray, crouch_pose: np.ndarray, upper_index: np.ndarray,
             lower: np.ndarray, upper: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` (b, n) with the targets of actions (b, 7) (see ``ActionMap.targets``)."""
    for b in range(out.shape[0]):
        crouch = 0.0 if np.isnan(action[b, 0]) else min(max(action[b, 0], 0.0), 1.0)
        for j in range(out.shape[1]):
            out[b, j] = crouch * crouch_pose[j]
        for k in range(upper_index.shape[0]):
            a = 0.0 if np.isnan(action[b, 1 + k]) else min(max(action[b, 1 + k], -1.0), 1.0)
            j = upper_index[k]
            out[b, j] = a * upper[j] if a > 0 else -a * lower[j]


@numba.njit(cache=True, nogil=True)
def _step_setpoints(setpoint: np.ndarray, velocity: np.ndarray, target: np.ndarray,
                    dt: float, cruise: np.ndarray, accel: np.ndarray, crouch: np.ndarray,
                    lower: np.ndarray, upper: np.ndarray, moved: np.ndarray,
                    new_velocity: np.ndarray) -> None:
    """Fill ``moved`` and ``new_velocity`` (b, n) for ``ActionMap.step_setpoints`` (its
    arguments one row per simulation, ``cruise`` (b, n) each row's cruise speeds;
    ``crouch`` (n,) bool marks the crouch joints)."""
    n = setpoint.shape[1]
    speed, scale = np.empty(n), np.empty(n)
    for b in range(setpoint.shape[0]):
        slowest = 0.0  # the time the slowest crouch joint needs at its wanted speed
        for j in range(n):
            delta = target[b, j] - setpoint[b, j]
            braking = 0.0 if delta == 0.0 else np.sqrt(2.0 * accel[j] * abs(delta))
            speed[j] = min(cruise[b, j], braking)
            if crouch[j] and delta != 0.0:
                slowest = max(slowest, abs(delta) / speed[j])
        crouch_scale = 1.0
        for j in range(n):
            delta = target[b, j] - setpoint[b, j]
            if crouch[j]:
                speed[j] = abs(delta) / slowest if slowest > 0 else 0.0
            change = np.sign(delta) * speed[j] - velocity[b, j]
            bound = accel[j] * dt
            scale[j] = bound / abs(change) if abs(change) > bound else 1.0
            if crouch[j]:
                crouch_scale = min(crouch_scale, scale[j])
        for j in range(n):
            delta = target[b, j] - setpoint[b, j]
            change = np.sign(delta) * speed[j] - velocity[b, j]
            v = velocity[b, j] + change * (crouch_scale if crouch[j] else scale[j])
            arrived = (delta - v * dt) * delta <= 0.0
            moved[b, j] = min(max(target[b, j] if arrived else setpoint[b, j] + v * dt,
                                  lower[j]), upper[j])
            new_velocity[b, j] = 0.0 if arrived else v
