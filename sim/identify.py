"""Identify the twin's servo model from recorded motion: excitation, rollouts, fit, report.

The twin's servo on each joint (``sim.mjcf``) is a setpoint (the actuator's activation)
tracked with ``kp * (setpoint - q) - kv * qdot`` limited to ``max_torque``, a back-EMF
damping ``max_torque / no_load_speed``, and the gearbox's ``armature``; identification
adds Coulomb ``friction`` (N·m, the joint's frictionloss) and an actuation ``delay`` (s)
between the setpoint and the motor. On a Dynamixel the setpoint is what the firmware's
profile generator reports as Position Trajectory (140): a ``Recording`` holds those
setpoints and the measured positions of one excitation, and ``fit`` finds the
parameters of the excited joints whose twin rollout, fed the same setpoints, best
matches the measured positions (nonlinear least squares, ``mujoco.minimize``, in
parameters scaled by their nominal values), with 95% intervals from the Jacobian at the
optimum (as ``mujoco.sysid.calculate_intervals``: residual variance times the inverse
Gauss-Newton Hessian).

``excitation`` builds the targets a capture plays (steps, then a chirp, inside given
limits); the capture itself talks to the bus and lives in ``hil.identify``. Arrays:
``(k,)`` per sample, ``(k, n)`` per sample and joint in canonical order, SI units.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from mujoco import minimize

from sim.description import Description, Joint
from sim.twin import Twin

PARAMETERS = ("kp", "kv", "armature", "friction", "max_torque", "no_load_speed", "delay")
"""The fitted servo parameters, in vector order (kp N·m/rad, kv N·m·s/rad, armature
kg·m², friction N·m, max_torque N·m, no_load_speed rad/s, delay s)."""
DESCRIPTION_FIELDS = {"kp": "kp", "kv": "kv", "armature": "armature",
                      "max_torque": "max_torque", "no_load_speed": "no_load_speed"}
"""Parameters that are fields of ``sim.description.Joint`` (the others are the fit's own)."""
_SCALE_DELAY_S = 0.01
_SCALE_FRICTION = 0.05  # of the joint's max torque
_BOUNDS = {"delay": (0.0, 5.0), "friction": (0.0, 4.0)}  # in scaled units; others below
_RATIO_BOUNDS = (0.2, 5.0)
TIMESTEP_S = 0.002
"""Physics step of the rollouts (the emulator's substep)."""


def nominal(joint: Joint) -> dict[str, float]:
    """Return the description's values of ``joint``'s servo parameters (no friction, no delay)."""
    values = {p: float(getattr(joint, f)) for p, f in DESCRIPTION_FIELDS.items()}
    return values | {"friction": 0.0, "delay": 0.0}


def _scale(joint: Joint, parameter: str) -> float:
    if parameter == "delay":
        return _SCALE_DELAY_S
    if parameter == "friction":
        return _SCALE_FRICTION * joint.max_torque
    return float(getattr(joint, DESCRIPTION_FIELDS[parameter]))


def with_servo(desc: Description, values: Mapping[str, Mapping[str, float]]) -> Description:
    """Return ``desc`` with the description fields of ``values[joint][parameter]`` replaced."""
    joints = []
    for joint in desc.joints:
        given = values.get(joint.name, {})
        fields: dict[str, Any] = {DESCRIPTION_FIELDS[p]: v for p, v in given.items()
                                  if p in DESCRIPTION_FIELDS}
        joints.append(dataclasses.replace(joint, **fields))
    return dataclasses.replace(desc, joints=tuple(joints))


@dataclass(frozen=True, eq=False)
class Recording:
    """One excitation as measured: ``joints`` the indices excited together; ``times`` (k,) s,
    increasing; ``setpoints`` (k, n) rad, the servos' setpoints (Position Trajectory);
    ``positions`` (k, n) rad measured. The rig is at rest at the first sample."""

    joints: tuple[int, ...]
    times: np.ndarray
    setpoints: np.ndarray
    positions: np.ndarray

    def __post_init__(self) -> None:
        k = self.times.shape[0]
        if self.setpoints.shape != self.positions.shape or self.setpoints.shape[0] != k:
            raise ValueError(f"recording: times {self.times.shape}, setpoints "
                             f"{self.setpoints.shape} and positions {self.positions.shape} "
                             "must be (k,), (k, n), (k, n)")
        if k < 2 or not np.all(np.diff(self.times) > 0):
            raise ValueError("recording: need two or more samples at increasing times")


def simulate(desc: Description, recording: Recording,
             values: Mapping[str, Mapping[str, float]] | None = None,
             timestep: float = TIMESTEP_S) -> np.ndarray:
    """Return the twin's joint positions (k, n) rad at the recording's sample times.

    The twin (``desc`` with ``values[joint][parameter]`` in place of its own) starts at the
    first measured pose, at rest, and its setpoints follow the recorded ones, each joint's
    ``delay`` s late (linear between samples, held before the first).
    """
    values = values or {}
    twin = Twin(with_servo(desc, values))
    model = twin.model
    model.opt.timestep = timestep
    for name, params in values.items():
        if "friction" in params:
            dof = twin.joint_dof[desc.joint_names.index(name)]
            model.dof_frictionloss[dof] = params["friction"]
    delays = np.array([values.get(j.name, {}).get("delay", 0.0) for j in desc.joints])
    times = recording.times - recording.times[0]
    n_steps = math.ceil(times[-1] / timestep - 1e-9)
    grid = np.arange(1, n_steps + 1) * timestep
    setpoints = np.stack([np.interp(grid - delays[j], times, recording.setpoints[:, j])
                          for j in range(len(desc.joints))], axis=1)
    setpoints = np.clip(setpoints, desc.lower, desc.upper)
    act = model.actuator_actadr[twin.actuators]
    data = mujoco.MjData(model)
    data.qpos[twin.joint_qpos] = recording.positions[0]
    data.qpos[twin.ball_qpos:twin.ball_qpos + 3] = twin.parking
    data.act[act] = np.clip(recording.setpoints[0], desc.lower, desc.upper)
    mujoco.mj_forward(model, data)
    q = np.empty((n_steps + 1, len(desc.joints)))
    q[0] = data.qpos[twin.joint_qpos]
    for i in range(n_steps):
        data.act[act] = setpoints[i]
        mujoco.mj_step(model, data)
        q[i + 1] = data.qpos[twin.joint_qpos]
    full = np.r_[0.0, grid]
    return np.stack([np.interp(times, full, q[:, j]) for j in range(q.shape[1])], axis=1)


@dataclass(frozen=True)
class JointFit:
    """One joint's result: ``values``, ``nominal`` and 95% ``intervals`` (half widths,
    inf where the data do not determine it) by parameter, SI; ``rms_rad`` of the fit."""

    joint: str
    values: dict[str, float]
    nominal: dict[str, float]
    intervals: dict[str, float]
    rms_rad: float


@dataclass(frozen=True, eq=False)
class Fit:
    """A fitted recording: per-joint results and the rollout at the fitted values (k, n) rad."""

    joints: tuple[JointFit, ...]
    recording: Recording
    simulated: np.ndarray
    iterations: int


def fit(desc: Description, recording: Recording, free: Sequence[str] = PARAMETERS,
        known: Mapping[str, Mapping[str, float]] | None = None, max_iter: int = 40,
        timestep: float = TIMESTEP_S) -> Fit:
    """Fit the ``free`` parameters of the recording's excited joints.

    Joints excited together share one set of values: they are the left and right servos
    of a leg joint, which the description gives the same values (and of which the twin's
    hanging leg alone says little: its servos carry only their own foot or shin).

    ``known[joint][parameter]``: values to use instead of the description's, for the
    joints that are not excited (held fixed: the motion of the excited joints shakes them
    and they push back) and as the starting guess of the excited ones. Without it: the
    description's values, friction 0, and a 5 ms delay to start from.
    """
    unknown = sorted(set(free) - set(PARAMETERS))
    if unknown:
        raise ValueError(f"unknown servo parameter(s) {', '.join(unknown)}; use {PARAMETERS}")
    known = known or {}
    excited = [desc.joints[j] for j in recording.joints]
    guess = {name: dict(v) for name, v in known.items()}
    for joint in excited:
        guess[joint.name] = (nominal(joint) | {"delay": 0.5 * _SCALE_DELAY_S}
                             | dict(known.get(joint.name, {})))
    lead = excited[0]
    slots = [p for p in PARAMETERS if p in free]
    scales = np.array([_scale(lead, p) for p in slots])
    x0 = np.array([guess[lead.name][p] for p in slots]) / scales
    lower = np.array([_BOUNDS.get(p, _RATIO_BOUNDS)[0] for p in slots])
    upper = np.array([_BOUNDS.get(p, _RATIO_BOUNDS)[1] for p in slots])
    measured = recording.positions[:, list(recording.joints)]

    def values_at(x: np.ndarray) -> dict[str, dict[str, float]]:
        out = {name: dict(v) for name, v in guess.items()}
        for p, value in zip(slots, x * scales, strict=True):
            for joint in excited:
                out[joint.name][p] = float(value)
        return out

    def residual(x: np.ndarray) -> np.ndarray:
        columns = []
        for column in x.reshape(len(slots), -1).T:
            sim = simulate(desc, recording, values_at(column), timestep)
            columns.append((sim[:, list(recording.joints)] - measured).ravel())
        return np.stack(columns, axis=1)

    x, trace = minimize.least_squares(np.clip(x0, lower, upper), residual, (lower, upper),
                                      max_iter=max_iter, verbose=0)
    x = x.ravel()
    values = values_at(x)
    simulated = simulate(desc, recording, values, timestep)
    r = residual(x.reshape(-1, 1))
    jac = minimize.jacobian_fd(residual=residual, x=x.reshape(-1, 1), r=r,
                               eps=np.finfo(np.float64).eps ** 0.5, n_res=0,
                               bounds=[lower.reshape(-1, 1), upper.reshape(-1, 1)])[0]
    halves = _intervals(r.ravel(), np.asarray(jac)) * scales
    results = []
    for k, joint in enumerate(excited):
        index = recording.joints[k]
        err = simulated[:, index] - recording.positions[:, index]
        intervals = {p: float(halves[i]) for i, p in enumerate(slots)}
        results.append(JointFit(joint.name, values[joint.name], nominal(joint), intervals,
                                float(np.sqrt(np.mean(err ** 2)))))
    return Fit(tuple(results), recording, simulated, len(trace))


def fit_all(desc: Description, recordings: Sequence[Recording],
            free: Sequence[str] = PARAMETERS, passes: int = 2, max_iter: int = 40,
            shared_delay: bool = True) -> list[Fit]:
    """Fit every recording, then again with the other joints at what the last pass found.

    A joint's fit holds the rest of the rig at assumed values; on a rig whose every servo
    differs from the twin, the first pass is biased by the others' (about 10% on kp and kv
    for kp x0.8, kv x1.6 everywhere) and the second pass removes most of it.

    ``shared_delay`` (with ``delay`` free, two or more passes and recordings): the passes
    after the first hold every joint's delay at the median of the first pass's, the rig's
    one actuation delay, and fit the rest; the held delay's interval is the median of the
    first pass's. A joint that carries no load (the yaws) shows only a lag behind its
    smooth setpoint, which determines two combinations of its parameters: the slow pole,
    about kp / c, and the total lag, delay + J / c (c = kv + the back-EMF damping, J its
    inertia: the fast pole, at 180-200 rad/s on the yaws, is far above what the profile's
    acceleration lets through). Fitted free, kp, kv and delay slide along that line
    (waist yaw: kp x1.47 and kv x1.5 of the truth, delay 11.8 ms for 10); given the delay
    that the loaded joints determine, the two combinations fix kp and kv. It assumes one
    delay for every servo, as on the emulator (and, presumably, behind one firmware's
    profile on every X-series servo); pass False (``hil identify --delay-per-joint``) for
    a rig whose servos differ in it.
    """
    known: dict[str, dict[str, float]] = {}
    fits: list[Fit] = []
    several = len(recordings) > 1
    share = shared_delay and "delay" in free and several and passes > 1
    held: tuple[float, float] | None = None
    for _ in range(passes if several else 1):
        fitted = [p for p in free if held is None or p != "delay"]
        fits = [fit(desc, r, fitted, known, max_iter) for r in recordings]
        known = {j.joint: j.values for f in fits for j in f.joints}
        if share and held is None:
            held = (float(np.median([f.joints[0].values["delay"] for f in fits])),
                    float(np.median([f.joints[0].intervals["delay"] for f in fits])))
            for values in known.values():
                values["delay"] = held[0]
    if held is None:
        return fits
    return [dataclasses.replace(f, joints=tuple(
        dataclasses.replace(j, intervals=j.intervals | {"delay": held[1]}) for j in f.joints))
        for f in fits]


def _intervals(residual: np.ndarray, jacobian: np.ndarray, z: float = 1.96) -> np.ndarray:
    """Return 95% half widths (p,) of the parameters from residuals (m,) and J (m, p)."""
    m, p = jacobian.shape
    variance = float(residual @ residual) / max(1, m - p)
    hessian = jacobian.T @ jacobian
    try:
        covariance = np.linalg.inv(hessian) * variance
    except np.linalg.LinAlgError:
        return np.full(p, np.inf)
    diagonal = np.diag(covariance)
    return np.where(diagonal >= 0, z * np.sqrt(np.abs(diagonal)), np.inf)


def excitation(lower: float, upper: float, period: float, steps_s: float = 4.0,
               chirp_s: float = 6.0, rest_s: float = 0.5,
               chirp_hz: tuple[float, float] = (0.3, 3.0)) -> np.ndarray:
    """Return excitation targets (k,) rad for one joint, one per ``period`` s.

    Rest at 0 for ``rest_s``; four steps inside [lower, upper] rad (to 60% and 30% of the
    way to each limit) over ``steps_s``; a chirp of amplitude 15% of the range, about the
    point nearest 0 that keeps it inside, ``chirp_hz`` from low to high over ``chirp_s``;
    rest at 0 again. The limiter and the servo's profile shape the steps into what the
    joint can follow.
    """
    n_rest = round(rest_s / period)
    levels = (0.6 * upper, 0.3 * lower, 0.3 * upper, 0.6 * lower)
    n_step = max(1, round(steps_s / period / len(levels)))
    t = np.arange(round(chirp_s / period)) * period
    f0, f1 = chirp_hz
    phase = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / max(chirp_s, period) * t ** 2)
    amplitude = 0.15 * (upper - lower)
    centre = float(np.clip(0.0, lower + amplitude, upper - amplitude))
    chirp = centre + amplitude * np.sin(phase)
    return np.concatenate([np.zeros(n_rest), *[np.full(n_step, v) for v in levels],
                           np.zeros(n_rest), chirp, np.zeros(n_rest)])

