"""Servo motion: the firmware's velocity profile and the ``MotionModel`` the motors follow.

The emulator splits motion the way the servo does. The firmware's profile generator
(``profile_step``) turns each Goal Position into a trajectory limited by Profile Velocity,
Profile Acceleration and Velocity Limit (it is what Position/Velocity Trajectory report);
in Velocity Control Mode (``velocity_step``) the trajectory's velocity ramps toward Goal
Velocity under Profile Acceleration instead.
A ``MotionModel`` then moves the motors toward that trajectory and says where they are:
``IdealMotion`` tracks it exactly; a model driven by the MuJoCo twin can take its place
(joint targets in, joint positions and velocities out), so that Present Position comes
from the twin's physics. All arrays are (n_servos,) in the chain's servo order.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class MotionModel(Protocol):
    """What moves the emulated motors.

    ``step(dt, targets, torque_enabled)`` advances ``dt`` s (any float up to the chain's
    ``max_substep_s``, 2 ms by default; 0: return the current state without moving; a
    model with a fixed physics step accumulates) with ``targets`` (n,) rad the profile's
    trajectory positions and ``torque_enabled`` (n,) bool; it returns present positions
    (n,) rad and velocities (n,) rad/s. A joint without torque is not driven (it may coast or fall).
    """

    def step(
        self, dt: float, targets: np.ndarray, torque_enabled: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...


class IdealMotion:
    """Motors that follow the trajectory exactly and stay put without torque."""

    def __init__(self, initial_positions: np.ndarray) -> None:
        self.positions = np.array(initial_positions, dtype=float)
        self.velocities = np.zeros_like(self.positions)

    def step(
        self, dt: float, targets: np.ndarray, torque_enabled: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Move driven joints onto ``targets``; return positions (n,) rad, velocities rad/s."""
        if dt > 0:
            new = np.where(torque_enabled, targets, self.positions)
            self.velocities = (new - self.positions) / dt
            self.positions = new
        return self.positions.copy(), self.velocities.copy()


def profile_step(
    positions: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    max_velocity: np.ndarray,
    max_acceleration: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance the trajectory ``dt`` s toward ``goals``; return (positions, velocities).

    Arrays (n,) in rad, rad/s and rad/s^2; ``inf`` in ``max_velocity`` or
    ``max_acceleration`` means unlimited. The trajectory accelerates, cruises and brakes
    so as to stop on the goal (a trapezoid, re-planned every step as goals change).
    """
    distance = goals - positions
    with np.errstate(invalid="ignore"):  # inf * 0 where a servo is on its goal
        braking = np.where(distance == 0.0, 0.0, np.sqrt(2.0 * max_acceleration * np.abs(distance)))
    desired = np.sign(distance) * np.minimum(max_velocity, braking)
    step_limit = max_acceleration * dt
    new_velocities = np.where(
        np.isinf(step_limit),
        desired,
        velocities + np.clip(desired - velocities, -step_limit, step_limit),
    )
    travel = new_velocities * dt
    arrived = (distance - travel) * distance <= 0.0
    return (
        np.where(arrived, goals, positions + travel),
        np.where(arrived, 0.0, new_velocities),
    )


def velocity_step(
    positions: np.ndarray,
    velocities: np.ndarray,
    goal_velocities: np.ndarray,
    max_acceleration: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance the trajectory ``dt`` s toward ``goal_velocities``; return (positions, velocities).

    Velocity Control Mode's profile: the velocity changes by at most ``max_acceleration``
    (``inf``: at once) and the position follows it without bound. Arrays (n,) in rad,
    rad/s and rad/s^2.
    """
    step_limit = max_acceleration * dt
    new_velocities = velocities + np.clip(goal_velocities - velocities, -step_limit, step_limit)
    return positions + new_velocities * dt, new_velocities
