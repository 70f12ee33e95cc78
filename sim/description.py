"""Rig descriptions: the one source of truth for joints, bodies and feet.

A description is a YAML file (``sim/assets/rig.yaml``, ``sim/assets/human.yaml``) loaded
into frozen, validated dataclasses. Every joint vector in the project follows
``Description.joint_names``. Positions are in the rig frame at the neutral pose (x forward,
y left, z up, origin on the ground between the feet), SI units; angles in the file are in
degrees (``*_deg``) and become radians here.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sim.resources import shipped
from sim.yamlfile import load_yaml

ASSETS_DIR = shipped("sim", "assets")
BUILTIN_DESCRIPTIONS = ("rig", "human")
GEOM_TYPES = ("box", "sphere", "capsule")


class DescriptionError(ValueError):
    """A rig description is malformed; the message names the file, the field and the fix."""


@dataclass(frozen=True)
class Geom:
    """A body's collision and visual shape.

    ``center`` (3,) m in the rig frame at the neutral pose. ``half_size`` (3,) m for boxes;
    ``radius`` m for spheres and capsules; ``half_length`` m of a capsule's cylinder along z.
    """

    type: str
    center: tuple[float, float, float]
    half_size: tuple[float, float, float] | None = None
    radius: float | None = None
    half_length: float | None = None

    def extent(self) -> np.ndarray:
        """Return the half extents (3,) m of the geom's axis-aligned box at neutral."""
        if self.type == "box":
            assert self.half_size is not None
            return np.array(self.half_size)
        assert self.radius is not None
        if self.type == "sphere":
            return np.full(3, self.radius)
        assert self.half_length is not None
        return np.array([self.radius, self.radius, self.radius + self.half_length])


@dataclass(frozen=True)
class Body:
    """A rigid part: its parent, its anchor (joint or weld point, rig frame m), shape, mass.

    ``vulnerability`` is a rank: 1 is the most vulnerable part (the head), larger is less.
    """

    name: str
    parent: str
    anchor: tuple[float, float, float]
    mass_kg: float
    vulnerability: int
    geom: Geom


@dataclass(frozen=True)
class Joint:
    """A hinge joint moving ``body`` relative to its parent.

    ``lower``/``upper`` rad; ``max_speed`` rad/s; ``max_torque`` N·m; ``kp`` N·m/rad,
    ``kv`` N·m·s/rad and ``armature`` kg·m² describe the twin's position servo;
    ``no_load_speed`` rad/s (>= ``max_speed``) is the motor's (or muscle's) speed at which
    the torque it can give falls to zero; ``max_acceleration`` rad/s² bounds how fast the
    setpoint's speed changes (the servo's Profile Acceleration; inf: unlimited).
    """

    name: str
    body: str
    axis: tuple[float, float, float]
    lower: float
    upper: float
    max_speed: float
    max_torque: float
    kp: float
    kv: float
    armature: float
    no_load_speed: float
    servo: str | None = None
    max_acceleration: float = math.inf


@dataclass(frozen=True)
class Description:
    """A whole rig: bodies in tree order, joints in canonical order, and the action map.

    ``crouch_pose`` (n_joints,) rad is the pose at full crouch (zero for joints the crouch
    does not move). ``source`` is the file it came from; ``sha256`` hashes that file's bytes
    (policies record it so that the runtime can refuse a policy trained on another rig).
    ``profile_speed_fraction`` (0, 1] is the servos' Profile Velocity as a fraction of each
    joint's ``max_speed``: a joint lags its setpoint and then catches up faster than it, so
    a profile at the limit drives joints past it (``profile_speed``).
    ``return_speed_fraction`` (0, 1] is the speed, as a fraction of ``max_speed``, at which
    the setpoints bring the waist and neck back to neutral when the body holds neutral: all
    joints returning at once swing the waist past its limit (``return_speed``).
    """

    name: str
    source: Path
    sha256: str
    control_period: float
    physics_timestep: float
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    crouch_pose: np.ndarray
    feet: tuple[str, ...]
    torso: str
    waist_parent: str
    head: str
    legs: tuple[str, ...]
    profile_speed_fraction: float = 1.0
    return_speed_fraction: float = 1.0

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Return the joint names in canonical order."""
        return tuple(j.name for j in self.joints)

    @property
    def body_names(self) -> tuple[str, ...]:
        """Return the body names in tree order."""
        return tuple(b.name for b in self.bodies)

    @property
    def n_substeps(self) -> int:
        """Return the number of physics steps per control step (a whole number, checked)."""
        return round(self.control_period / self.physics_timestep)

    @property
    def lower(self) -> np.ndarray:
        """Return the lower joint limits (n_joints,) rad."""
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        """Return the upper joint limits (n_joints,) rad."""
        return np.array([j.upper for j in self.joints])

    @property
    def max_speed(self) -> np.ndarray:
        """Return the joint speed limits (n_joints,) rad/s."""
        return np.array([j.max_speed for j in self.joints])

    @property
    def profile_speed(self) -> np.ndarray:
        """Return the speeds (n_joints,) rad/s the setpoints cruise at: the servos' Profile
        Velocity, ``profile_speed_fraction`` of ``max_speed``."""
        return self.max_speed * self.profile_speed_fraction

    @property
    def return_speed(self) -> np.ndarray:
        """Return the speeds (n_joints,) rad/s the setpoints return to neutral at: for the
        joints outside the crouch ``return_speed_fraction`` of ``max_speed`` (at most the
        profile speed), for the crouch's the profile speed (a crouch coming up lifts the
        body against gravity, and a full one must still be back within a second)."""
        fraction = min(self.return_speed_fraction, self.profile_speed_fraction)
        return np.where(self.crouch_pose != 0, self.profile_speed, self.max_speed * fraction)

    @property
    def max_acceleration(self) -> np.ndarray:
        """Return the setpoint acceleration limits (n_joints,) rad/s² (inf: unlimited)."""
        return np.array([j.max_acceleration for j in self.joints])

    def joint(self, name: str) -> Joint:
        """Return the joint called ``name``."""
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"no joint {name!r} in description {self.name!r}")

    def body(self, name: str) -> Body:
        """Return the body called ``name``."""
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(f"no body {name!r} in description {self.name!r}")

    def joints_of(self, body: str) -> tuple[int, ...]:
        """Return the canonical indices of the joints that move ``body``."""
        return tuple(i for i, j in enumerate(self.joints) if j.body == body)


def resolve_path(name_or_path: str | Path) -> Path:
    """Return the YAML file for a built-in description name or a path to one."""
    if str(name_or_path) in BUILTIN_DESCRIPTIONS:
        return ASSETS_DIR / f"{name_or_path}.yaml"
    path = Path(name_or_path)
    if not path.exists():
        raise DescriptionError(
            f"{path}: no such description file; use one of {', '.join(BUILTIN_DESCRIPTIONS)} "
            "or the path to a YAML description"
        )
    return path


def load_description(name_or_path: str | Path = "rig") -> Description:
    """Load and validate a description by built-in name (``rig``, ``human``) or path."""
    path = resolve_path(name_or_path)
    raw_bytes = path.read_bytes()
    try:
        raw = load_yaml(raw_bytes)
    except yaml.YAMLError as exc:
        raise DescriptionError(f"{path}: not valid YAML: {exc}") from exc
    return _Parser(path).description(raw, hashlib.sha256(raw_bytes).hexdigest())


class _Parser:
    """Turns the parsed YAML into a Description, naming file and field in every error."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, problem: str, fix: str) -> DescriptionError:
        return DescriptionError(f"{self.path}: {where}: {problem}; {fix}")

    def field(self, mapping: Any, key: str, where: str, kind: type | tuple[type, ...]) -> Any:
        if not isinstance(mapping, dict):
            raise self.fail(where, "expected a mapping", "write it as `key: value` pairs")
        if key not in mapping:
            raise self.fail(where, f"missing field '{key}'", f"add '{key}'")
        value = mapping[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or isinstance(value, bool):
            name = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
            raise self.fail(f"{where}.{key}", f"expected {name}, got {value!r}", "fix its type")
        return value

    def number(self, mapping: Any, key: str, where: str, positive: bool = False) -> float:
        value = float(self.field(mapping, key, where, float))
        if not math.isfinite(value):
            raise self.fail(f"{where}.{key}", f"{value} is not finite", "give a finite number")
        if positive and value <= 0:
            raise self.fail(f"{where}.{key}", f"{value} must be > 0", "give a positive value")
        return value

    def fraction(self, raw: dict[str, Any], key: str, fix: str) -> float:
        """Return the optional top-level fraction ``key`` in (0, 1], 1 when absent."""
        value = self.number(raw, key, "top level", positive=True) if key in raw else 1.0
        if value > 1.0:
            raise self.fail(key, f"{value} is above 1", fix)
        return value

    def vector(self, mapping: Any, key: str, where: str) -> tuple[float, float, float]:
        value = self.field(mapping, key, where, list)
        if len(value) != 3 or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise self.fail(f"{where}.{key}", f"expected 3 numbers, got {value!r}",
                            "write [x, y, z]")
        return (float(value[0]), float(value[1]), float(value[2]))

    def check_keys(self, mapping: dict[str, Any], allowed: set[str], where: str) -> None:
        unknown = sorted(set(mapping) - allowed)
        if unknown:
            raise self.fail(
                where, f"unknown field(s) {', '.join(unknown)}",
                f"remove them or use one of {', '.join(sorted(allowed))}",
            )

    def geom(self, raw: Any, where: str) -> Geom:
        gtype = self.field(raw, "type", where, str)
        if gtype not in GEOM_TYPES:
            raise self.fail(f"{where}.type", f"unknown geom type {gtype!r}",
                            f"use one of {', '.join(GEOM_TYPES)}")
        center = self.vector(raw, "center", where)
        if gtype == "box":
            self.check_keys(raw, {"type", "center", "half_size"}, where)
            half = self.vector(raw, "half_size", where)
            if min(half) <= 0:
                raise self.fail(f"{where}.half_size", f"negative or zero size {list(half)}",
                                "give positive half sizes in metres")
            return Geom(gtype, center, half_size=half)
        radius = self.number(raw, "radius", where)
        if radius <= 0:
            raise self.fail(f"{where}.radius", f"negative or zero size {radius}",
                            "give a positive radius in metres")
        if gtype == "sphere":
            self.check_keys(raw, {"type", "center", "radius"}, where)
            return Geom(gtype, center, radius=radius)
        self.check_keys(raw, {"type", "center", "radius", "half_length"}, where)
        half_length = self.number(raw, "half_length", where)
        if half_length <= 0:
            raise self.fail(f"{where}.half_length", f"negative or zero size {half_length}",
                            "give a positive half length in metres")
        return Geom(gtype, center, radius=radius, half_length=half_length)

    def body(self, raw: Any, index: int, known: set[str]) -> Body:
        where = f"bodies[{index}]"
        name = self.field(raw, "name", where, str)
        where = f"bodies[{index}] ({name})"
        self.check_keys(raw, {"name", "parent", "anchor", "mass_kg", "vulnerability", "geom"},
                        where)
        if name in known or name == "world":
            raise self.fail(f"{where}.name", f"duplicate name {name!r}",
                            "give each body its own name")
        parent = self.field(raw, "parent", where, str)
        if parent != "world" and parent not in known:
            raise self.fail(f"{where}.parent", f"unknown parent {parent!r}",
                            "name 'world' or a body listed above this one")
        if "vulnerability" not in raw:
            raise self.fail(where, "missing rank 'vulnerability'",
                            "add 'vulnerability: N' (1 = most vulnerable, e.g. the head)")
        rank = self.field(raw, "vulnerability", where, int)
        if rank < 1:
            raise self.fail(f"{where}.vulnerability", f"rank {rank} < 1", "ranks start at 1")
        return Body(
            name=name, parent=parent, anchor=self.vector(raw, "anchor", where),
            mass_kg=self.number(raw, "mass_kg", where, positive=True), vulnerability=rank,
            geom=self.geom(self.field(raw, "geom", where, dict), f"{where}.geom"),
        )

    def joint(self, raw: Any, index: int, bodies: set[str], known: set[str]) -> Joint:
        where = f"joints[{index}]"
        name = self.field(raw, "name", where, str)
        where = f"joints[{index}] ({name})"
        self.check_keys(raw, {"name", "body", "axis", "range_deg", "max_speed_rad_s",
                              "max_torque_nm", "kp", "kv", "armature", "no_load_speed_rad_s",
                              "max_acceleration_rad_s2", "servo"}, where)
        if name in known:
            raise self.fail(f"{where}.name", f"duplicate name {name!r}",
                            "give each joint its own name")
        body = self.field(raw, "body", where, str)
        if body not in bodies:
            raise self.fail(f"{where}.body", f"unknown body {body!r}", "name a body from 'bodies'")
        axis = self.vector(raw, "axis", where)
        if np.linalg.norm(axis) < 1e-9:
            raise self.fail(f"{where}.axis", "zero axis", "give a unit vector such as [0, 1, 0]")
        limits = self.field(raw, "range_deg", where, list)
        if len(limits) != 2 or not all(isinstance(v, int | float) for v in limits):
            raise self.fail(f"{where}.range_deg", f"expected [min, max], got {limits!r}",
                            "write [min_deg, max_deg]")
        lo, hi = float(limits[0]), float(limits[1])
        if lo >= hi:
            raise self.fail(f"{where}.range_deg", f"min {lo} >= max {hi}", "make min < max")
        if not lo <= 0 <= hi:
            raise self.fail(f"{where}.range_deg", f"[{lo}, {hi}] excludes the neutral pose 0",
                            "widen the range to include 0")
        servo = raw.get("servo")
        if servo is not None and not isinstance(servo, str):
            raise self.fail(f"{where}.servo", f"expected a model name, got {servo!r}",
                            "write e.g. XM430-W350")
        max_speed = self.number(raw, "max_speed_rad_s", where, positive=True)
        no_load_speed = self.number(raw, "no_load_speed_rad_s", where, positive=True)
        if no_load_speed < max_speed:
            raise self.fail(f"{where}.no_load_speed_rad_s",
                            f"{no_load_speed} is below max_speed_rad_s {max_speed}",
                            "give the motor's no-load speed, at least the speed limit")
        return Joint(
            name=name, body=body, axis=axis, lower=math.radians(lo), upper=math.radians(hi),
            max_speed=max_speed,
            max_torque=self.number(raw, "max_torque_nm", where, positive=True),
            kp=self.number(raw, "kp", where, positive=True),
            kv=self.number(raw, "kv", where, positive=True),
            armature=self.number(raw, "armature", where, positive=True),
            no_load_speed=no_load_speed, servo=servo,
            max_acceleration=(self.number(raw, "max_acceleration_rad_s2", where, positive=True)
                              if "max_acceleration_rad_s2" in raw else math.inf),
        )

    def body_ref(self, raw: dict[str, Any], key: str, bodies: set[str]) -> str:
        name = self.field(raw, key, key, str)
        if name not in bodies:
            raise self.fail(key, f"unknown body {name!r}", "name a body from 'bodies'")
        return name

    def description(self, raw: Any, sha256: str) -> Description:
        if not isinstance(raw, dict):
            raise self.fail("top level", "expected a mapping", "see sim/assets/rig.yaml")
        self.check_keys(raw, {"name", "control_period_s", "physics_timestep_s", "crouch_pose_deg",
                              "feet", "torso", "waist_parent", "head", "legs", "bodies", "joints",
                              "profile_speed_fraction", "return_speed_fraction"},
                        "top level")
        name = self.field(raw, "name", "top level", str)
        control = self.number(raw, "control_period_s", "top level", positive=True)
        timestep = self.number(raw, "physics_timestep_s", "top level", positive=True)
        ratio = control / timestep
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise self.fail("control_period_s", f"{control} s is not a whole number of "
                            f"physics steps of {timestep} s", "make it a multiple of the timestep")
        bodies: list[Body] = []
        for i, b in enumerate(self.field(raw, "bodies", "top level", list)):
            bodies.append(self.body(b, i, {x.name for x in bodies}))
        body_names = {b.name for b in bodies}
        if not any(b.parent == "world" for b in bodies):
            raise self.fail("bodies", "no body has parent 'world'", "root the tree at a foot")
        joints: list[Joint] = []
        for i, j in enumerate(self.field(raw, "joints", "top level", list)):
            joints.append(self.joint(j, i, body_names, {x.name for x in joints}))
        crouch_raw = self.field(raw, "crouch_pose_deg", "top level", dict)
        joint_index = {j.name: i for i, j in enumerate(joints)}
        crouch = np.zeros(len(joints))
        for jname, deg in crouch_raw.items():
            if jname not in joint_index:
                raise self.fail(f"crouch_pose_deg.{jname}", "unknown joint",
                                "name a joint from 'joints'")
            j = joints[joint_index[jname]]
            value = math.radians(float(deg))
            if not j.lower <= value <= j.upper:
                raise self.fail(f"crouch_pose_deg.{jname}", f"{deg} deg is outside the joint range",
                                "keep the crouch pose inside the limits")
            crouch[joint_index[jname]] = value
        feet = tuple(self.field(raw, "feet", "top level", list))
        for foot in feet:
            if foot not in body_names:
                raise self.fail("feet", f"unknown body {foot!r}", "name the foot bodies")
            if next(b for b in bodies if b.name == foot).geom.type != "box":
                raise self.fail("feet", f"foot {foot!r} is not a box",
                                "feet are boxes: their soles make the support polygon")
        legs = tuple(self.field(raw, "legs", "top level", list))
        for leg in legs:
            if leg not in body_names:
                raise self.fail("legs", f"unknown body {leg!r}", "name the thigh bodies")
        crouch.setflags(write=False)
        profile = self.fraction(raw, "profile_speed_fraction",
                                "give the servos' Profile Velocity as a fraction (0, 1] of "
                                "max_speed")
        back = self.fraction(raw, "return_speed_fraction",
                             "give the speed of the return to neutral as a fraction (0, 1] of "
                             "max_speed")
        return Description(
            name=name, source=self.path, sha256=sha256, control_period=control,
            physics_timestep=timestep, bodies=tuple(bodies), joints=tuple(joints),
            crouch_pose=crouch, feet=feet, torso=self.body_ref(raw, "torso", body_names),
            waist_parent=self.body_ref(raw, "waist_parent", body_names),
            head=self.body_ref(raw, "head", body_names), legs=legs,
            profile_speed_fraction=profile, return_speed_fraction=back,
        )
