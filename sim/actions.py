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
within 20 deg in 6M steps).

``step_setpoints`` moves servo setpoints toward targets as the servos' own profile
generator does (Profile Velocity and Profile Acceleration): each setpoint accelerates at
most at its joint's acceleration limit, cruises at most at its speed limit and brakes so as
to stop on the target, re-planned every step as targets change. It keeps the crouch
coordinated: the leg joints share the slowest one's pace, so the legs stay in the
straight-down crouch even when one joint limits the speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.description import Description

UPPER_JOINTS = ("waist_yaw", "waist_pitch", "waist_roll", "neck_yaw", "neck_pitch", "neck_roll")
ACTION_NAMES = ("crouch", *UPPER_JOINTS)


@dataclass(frozen=True)
class ActionMap:
    """Maps actions (..., 7) to joint targets (..., n_joints) rad for one description.

    ``crouch_pose`` (n,) rad; ``upper_index`` (6,) canonical indices of the waist and neck
    joints; ``lower``/``upper`` (n,) rad joint limits; ``max_speed`` (n,) rad/s;
    ``max_acceleration`` (n,) rad/s² (inf: unlimited).
    """

    crouch_pose: np.ndarray
    crouch_index: np.ndarray
    upper_index: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    max_speed: np.ndarray
    max_acceleration: np.ndarray

    @classmethod
    def from_description(cls, desc: Description) -> ActionMap:
        return cls(
            crouch_pose=np.array(desc.crouch_pose),
            crouch_index=np.nonzero(desc.crouch_pose)[0],
            upper_index=np.array([desc.joint_names.index(n) for n in UPPER_JOINTS]),
            lower=desc.lower, upper=desc.upper, max_speed=desc.max_speed,
            max_acceleration=desc.max_acceleration,
        )

    @property
    def n_joints(self) -> int:
        return len(self.lower)

    def targets(self, action: np.ndarray) -> np.ndarray:
        """Return joint targets (..., n_joints) rad for actions (..., 7), clipped to [-1, 1]."""
        a = np.clip(np.nan_to_num(np.asarray(action, dtype=float), nan=0.0), -1.0, 1.0)
        crouch = np.clip(a[..., :1], 0.0, 1.0)
        out = crouch * self.crouch_pose
        upper = a[..., 1:]
        idx = self.upper_index
        out[..., idx] = np.where(upper > 0, upper * self.upper[idx], -upper * self.lower[idx])
        return out

    def crouch_amount(self, q: np.ndarray) -> np.ndarray:
        """Return the crouch (...,) in [0, 1] of joint positions q (..., n): a projection."""
        pose = self.crouch_pose
        return np.clip((q @ pose) / (pose @ pose), 0.0, 1.0)

    def hold_neutral(self, targets: np.ndarray, sphere_seen: np.ndarray) -> np.ndarray:
        """Return ``targets`` (..., n) rad, the neutral pose (0) where ``sphere_seen`` (...,)
        is False."""
        return np.where(np.asarray(sphere_seen, dtype=bool)[..., None], targets, 0.0)

    def step_setpoints(self, setpoint: np.ndarray, velocity: np.ndarray, target: np.ndarray,
                       dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Return (setpoints, velocities) (..., n) rad, rad/s after ``dt`` s toward ``target``.

        ``setpoint`` (..., n) rad and ``velocity`` (..., n) rad/s are the previous step's.
        Each joint wants its top speed, or the speed from which it can still brake onto the
        target, ``sqrt(2 a |target - setpoint|)``; the crouch joints are slowed to the pace
        of the one that needs longest, so they arrive together; the change of velocity is
        then bounded by ``a dt`` (one common factor for the crouch joints). A step that
        would pass the target ends on it, at rest; none leaves the joint limits.
        """
        delta = target - setpoint
        accel = self.max_acceleration
        with np.errstate(invalid="ignore"):  # inf * 0 where a joint is on its target
            braking = np.where(delta == 0.0, 0.0, np.sqrt(2.0 * accel * np.abs(delta)))
        speed = np.minimum(self.max_speed, braking)
        crouch = self.crouch_index
        with np.errstate(divide="ignore", invalid="ignore"):
            # Time each crouch joint needs at its wanted speed; all take the longest.
            time_to_go = np.where(delta[..., crouch] == 0.0, 0.0,
                                  np.abs(delta[..., crouch]) / speed[..., crouch])
            slowest = time_to_go.max(axis=-1, keepdims=True)
            crouch_speed = np.where(slowest > 0, np.abs(delta[..., crouch]) / slowest, 0.0)
            speed[..., crouch] = crouch_speed
            wanted = np.sign(delta) * speed
            change = wanted - velocity
            bound = accel * dt
            scale = np.where(np.abs(change) > bound, bound / np.abs(change), 1.0)
        scale[..., crouch] = scale[..., crouch].min(axis=-1, keepdims=True)
        new_velocity = velocity + change * scale
        travel = new_velocity * dt
        arrived = (delta - travel) * delta <= 0.0
        moved = np.clip(np.where(arrived, target, setpoint + travel), self.lower, self.upper)
        return moved, np.where(arrived, 0.0, new_velocity)
