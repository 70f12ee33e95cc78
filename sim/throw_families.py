"""Held-out throw families: throws built apart from the training sampler, to judge a policy.

Training draws its throws from ``sim.throws.ThrowSampler``; a dodge rate means something
only on throws the policy was not tuned to, so these families have their own code and
their own parameterisation (``docs/throws.md``, "Held-out families"):

- ``aim``: a launch point (area-uniform over 1.5-4 m from the body, the front half and the
  sides, 0.2-2.0 m high) and a point of a body part, joined by the path of a flight time
  drawn in 0.3-1.5 s: flat throws and high lobs alike;
- ``grid``: fixed launch points (6 distances x 7 azimuths x 5 heights) and 3 speeds (1.05,
  1.25, 1.5 x the least speed that reaches the aimed point, the flatter arc), each cell
  aimed at a random point of a random body part;
- ``toss``: a person's overarm and underarm toss: the release point from a standing
  thrower's hand (stature 1.55-1.90 m; shoulder height plus the arm raised, or the arm
  swung down to hip height), a release angle typical of each style and the speed that
  carries it to a body part, thrown with a person's error in direction and speed;
- ``near``: near misses, aimed beside a body part so that the sphere misses the still
  body by 5-30 cm (which must cause no needless motion).

Every family aims at any body part with radii 3-12 cm, and keeps only throws that hit
the still body (before the sphere's centre falls through the floor, within 1.5 s,
running at least 1 cm deep into it), except ``near``, which keeps only those that clear
it by 5-30 cm and pass within the evaluation episode. Throws the dodge task would call
past before they arrive are dropped (``keep_mask``). A throw's ``target`` is the part
the still body is hit at first (for ``near``: the part it passes closest to), its
``side`` where it comes from as seen from the body (front within +-45 deg of straight
ahead, else left or right).

The families are drawn for the rig; for another body every length (distances, heights,
radii, the near-miss band) is scaled by its height over the rig's (``body_scale``), the
flight times are not. The toss's thrower is a person whatever the body: only the
distance to the body is scaled.

``family_throws(name, n, seed, ...)`` is deterministic, and its first k throws are the
same for any n >= k (candidates are drawn in rounds of a fixed size).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim.geometry import BOX, GRAVITY, SPHERE, PartShapes, part_distances
from sim.throws import Throw
from sim.twin import Twin

FAMILIES = ("aim", "grid", "toss", "near")
UPPER_BODY = ("head", "neck", "chest", "left_shoulder", "right_shoulder")
"""The parts reported together as the upper body."""
RIG_HEIGHT_M = 0.96
"""The top of the rig's head at neutral: lengths scale by a body's height over this."""

DISTANCE_M = (1.5, 4.0)
"""Horizontal distance of the launch point from the body's origin (rig scale)."""
AZIMUTH_DEG = (-90.0, 90.0)
"""Launch directions seen from the body, about z from straight ahead (+x): the front
half and the sides."""
HEIGHT_M = (0.2, 2.0)
RADIUS_M = (0.03, 0.12)
FLIGHT_TIME_S = (0.3, 1.5)
HIT_DEPTH_M = 0.01
"""A kept throw's path runs at least this deep into the still body (rig scale), so that a
grazing throw cannot turn into a miss in the physics."""
NEAR_MISS_M = (0.05, 0.30)
"""The band by which a near miss clears the still body (rig scale)."""
FRONT_HALF_WIDTH_DEG = 45.0
"""A throw from within this of straight ahead comes from the front."""

GRID_DISTANCES_M = (1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
GRID_AZIMUTHS_DEG = (-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0)
GRID_HEIGHTS_M = (0.2, 0.65, 1.1, 1.55, 2.0)
GRID_SPEED_FACTORS = (1.05, 1.25, 1.5)
"""Launch speeds as multiples of the least speed that reaches the aimed point."""

TOSS_STATURE_M = (1.55, 1.90)
"""The thrower's height (adults, roughly the 5th female to 95th male percentile)."""
SHOULDER_HEIGHT = 0.82
ARM_LENGTH = 0.38
SHOULDER_HALF_WIDTH = 0.13
"""The thrower's shoulder height, shoulder-to-hand length and half shoulder width, as
fractions of stature (anthropometric tables)."""
LEFT_HANDED = 0.1
OVERARM_ARM_DEG = (30.0, 80.0)
"""Overarm: the throwing arm's elevation above horizontal at release."""
OVERARM_RELEASE_DEG = (-5.0, 20.0)
OVERARM_SPEED_M_S = (4.0, 15.0)
UNDERARM_ARM_DEG = (20.0, 60.0)
"""Underarm: the throwing arm's angle below horizontal at release (hip height)."""
UNDERARM_RELEASE_DEG = (10.0, 45.0)
UNDERARM_SPEED_M_S = (2.5, 10.0)
TOSS_DIRECTION_ERROR_DEG = 2.0
TOSS_SPEED_ERROR = 0.04
"""A person's release error: standard deviations of direction (each axis) and speed."""

ROUND = 512
"""Candidates drawn per round (fixed, so a family's first throws do not depend on n)."""
MAX_ROUNDS = 200
PATH_DT_S = 0.001
"""Time step of the still-body check along the path (1.6 cm at the fastest throws)."""
HORIZON_S = 2.2


@dataclass(frozen=True)
class StillPaths:
    """How throws meet a body that holds still, arrays (m,).

    ``part``: the first part touched (-1: none); ``time_s``: when (for a miss, the time of
    the closest approach); ``min_gap_m``: the least gap between the sphere and any part
    along the path (negative: the path runs that deep into the body); ``nearest``: the
    part of that least gap; ``passed_s``: when the dodge task first calls the sphere past
    (below the floor, or moving away horizontally beyond the body's reach and
    ``pass_clearance`` away from every part; inf: not within the horizon).
    """

    part: np.ndarray
    time_s: np.ndarray
    min_gap_m: np.ndarray
    nearest: np.ndarray
    passed_s: np.ndarray


@dataclass(frozen=True)
class Body:
    """The still body throws are checked against: shapes, pose, centre of mass, scale."""

    shapes: PartShapes
    centers: np.ndarray
    """(n_parts, 3) m, the parts' centres at the still pose."""
    rotations: np.ndarray
    """(n_parts, 3, 3) the parts' orientations at the still pose."""
    com: np.ndarray
    """(3,) m."""
    pass_clearance_m: float
    reach_xy_m: float = math.inf
    """How far the body reaches horizontally from its centre of mass in any pose (the dodge
    task's ``reach_xy``): a receding sphere counts as past only beyond it."""

    @property
    def scale(self) -> float:
        """Return the body's height over the rig's."""
        return body_scale(self.shapes, self.centers)


def body_scale(shapes: PartShapes, centers: np.ndarray) -> float:
    """Return the height of the body's top over the rig's (``RIG_HEIGHT_M``)."""
    return float((centers[:, 2] + _half_extents(shapes)[:, 2]).max() / RIG_HEIGHT_M)


def _half_extents(shapes: PartShapes) -> np.ndarray:
    """Return (n, 3) m: half extents of each part's box in its own frame."""
    s, t = shapes.sizes, shapes.types
    return np.where((t == BOX)[:, None], s,
                    np.where((t == SPHERE)[:, None], s[:, :1].repeat(3, axis=1),
                             np.stack([s[:, 0], s[:, 0], s[:, 0] + s[:, 1]], axis=1)))


def still_paths(position: np.ndarray, velocity: np.ndarray, radius: np.ndarray,
                body: Body, horizon_s: float = HORIZON_S,
                dt: float = PATH_DT_S) -> StillPaths:
    """Follow each throw's free flight past the still ``body``; see ``StillPaths``.

    ``position``, ``velocity`` (m, 3) m, m/s; ``radius`` (m,) m. The path is sampled every
    ``dt`` s; gaps are computed only inside the body's bounding box grown by the sphere's
    radius and the larger of the pass clearance and the near-miss band (outside it every
    gap exceeds both).
    """
    position, velocity = np.asarray(position, float), np.asarray(velocity, float)
    radius = np.asarray(radius, float)
    m = len(position)
    out = {k: np.empty(m) for k in ("part", "time_s", "min_gap_m", "nearest", "passed_s")}
    t = np.arange(0.0, horizon_s + dt / 2, dt)
    corners = np.abs(body.rotations) @ _half_extents(body.shapes)[..., None]
    lo = (body.centers - corners[..., 0]).min(axis=0)
    hi = (body.centers + corners[..., 0]).max(axis=0)
    for start in range(0, m, 64):
        sl = slice(start, min(start + 64, m))
        p0, v0, r = position[sl], velocity[sl], radius[sl]
        points = p0[:, None] + v0[:, None] * t[:, None] + 0.5 * GRAVITY * (t**2)[:, None]
        vel = v0[:, None] + GRAVITY * t[:, None]
        pad = (max(body.pass_clearance_m, NEAR_MISS_M[1] * body.scale) + r + 0.02)[:, None, None]
        inside = ((points > lo - pad) & (points < hi + pad)).all(axis=2)
        gaps = np.full(points.shape[:2], np.inf)
        nearest = np.full(points.shape[:2], -1)
        if inside.any():
            d = part_distances(points[inside], body.centers, body.rotations, body.shapes)
            gaps[inside] = d.min(axis=1) - np.broadcast_to(r[:, None], inside.shape)[inside]
            nearest[inside] = d.argmin(axis=1)
        below = points[..., 2] < -r[:, None]
        gaps[below] = np.inf  # gone through the floor: the episode has ended
        touching = gaps < 0
        touched = touching.any(axis=1)
        first = np.argmax(touching, axis=1)
        closest = np.argmin(gaps, axis=1)
        rows = np.arange(len(p0))
        # The dodge task's rule: moving away horizontally, beyond the body's reach and the
        # pass clearance from every part (or below the floor).
        rel = points[..., :2] - body.com[:2]
        receding = ((np.einsum("mki,mki->mk", rel, vel[..., :2]) > 0)
                    & (np.linalg.norm(rel, axis=2) > body.reach_xy_m + r[:, None]))
        passed = below | (receding & (gaps > body.pass_clearance_m))
        out["part"][sl] = np.where(touched, nearest[rows, first], -1)
        out["time_s"][sl] = t[np.where(touched, first, closest)]
        out["min_gap_m"][sl] = gaps[rows, closest]
        out["nearest"][sl] = nearest[rows, closest]
        out["passed_s"][sl] = np.where(passed.any(axis=1), t[np.argmax(passed, axis=1)], np.inf)
    return StillPaths(out["part"].astype(int), out["time_s"], out["min_gap_m"],
                      out["nearest"].astype(int), out["passed_s"])


def side_of(position: np.ndarray) -> list[str]:
    """Return, per launch position (m, 3), the side it comes from: front, left or right."""
    azimuth = np.degrees(np.arctan2(position[:, 1], position[:, 0]))
    return ["front" if abs(a) <= FRONT_HALF_WIDTH_DEG else "left" if a > 0 else "right"
            for a in azimuth]


def aim_points(rng: np.random.Generator, parts: np.ndarray, body: Body) -> np.ndarray:
    """Return (m, 3) m: a uniform point inside each of ``parts`` (m,) at the still pose.

    Rejection from each part's own bounding box (a sphere or capsule fills at least half
    of it); after 16 tries a part's centre stands in.
    """
    half = _half_extents(body.shapes)[parts]
    local = (2 * rng.random((len(parts), 16, 3)) - 1) * half[:, None]
    rot, center = body.rotations[parts], body.centers[parts]
    world = center[:, None] + np.einsum("mij,mkj->mki", rot, local)
    d = part_distances(world, body.centers, body.rotations, body.shapes)  # (m, 16, n)
    inside = np.asarray(np.take_along_axis(d, parts[:, None, None], axis=2)[..., 0] < 0)
    first = np.argmax(inside, axis=1)
    points = world[np.arange(len(parts)), first]
    found = np.asarray(inside.any(axis=1))
    return np.where(found[:, None], points, center)


def velocity_for_time(start: np.ndarray, target: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """Return (m, 3) m/s: the launch velocity that carries ``start`` to ``target`` in
    ``time_s`` (m,) s of free flight."""
    return (target - start - 0.5 * GRAVITY * time_s[:, None] ** 2) / time_s[:, None]


def velocity_for_angle(start: np.ndarray, target: np.ndarray,
                       elevation_rad: np.ndarray) -> np.ndarray:
    """Return (m, 3) m/s: the launch at ``elevation_rad`` (m,) above horizontal, aimed at
    ``target``'s azimuth, with the speed that reaches it (NaN where none does)."""
    delta = target - start
    d = np.linalg.norm(delta[:, :2], axis=1)
    cos, tan = np.cos(elevation_rad), np.tan(elevation_rad)
    rise = d * tan - delta[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.where(rise > 0, np.sqrt(9.81 * d**2 / (2 * cos**2 * rise)), np.nan)
    heading = delta[:, :2] / np.maximum(d, 1e-9)[:, None]
    return speed[:, None] * np.concatenate([heading * cos[:, None],
                                            np.sin(elevation_rad)[:, None]], axis=1)


def _parts(rng: np.random.Generator, m: int, body: Body) -> np.ndarray:
    return rng.integers(len(body.shapes.names), size=m)


def _radius(rng: np.random.Generator, m: int, body: Body) -> np.ndarray:
    return rng.uniform(*RADIUS_M, m) * body.scale


def _aim(rng: np.random.Generator, m: int, body: Body,
         offset_m: tuple[float, float] | None = None) -> tuple[np.ndarray, ...]:
    """Draw ``m`` aim-and-flight-time throws; ``offset_m`` moves the aim point that far
    (beyond the sphere's radius) out of the part in a random direction (near misses)."""
    s = body.scale
    parts = _parts(rng, m, body)
    target = aim_points(rng, parts, body)
    radius = _radius(rng, m, body)
    if offset_m is not None:
        direction = rng.normal(size=(m, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        target = target + direction * (radius + rng.uniform(*offset_m, m) * s)[:, None]
    lo, hi = DISTANCE_M[0] * s, DISTANCE_M[1] * s
    distance = np.sqrt(rng.uniform(lo**2, hi**2, m))  # uniform over the sector's area
    azimuth = np.radians(rng.uniform(*AZIMUTH_DEG, m))
    start = np.stack([distance * np.cos(azimuth), distance * np.sin(azimuth),
                      rng.uniform(*HEIGHT_M, m) * s], axis=1)
    velocity = velocity_for_time(start, target, rng.uniform(*FLIGHT_TIME_S, m))
    return start, velocity, radius


def _near(rng: np.random.Generator, m: int, body: Body) -> tuple[np.ndarray, ...]:
    return _aim(rng, m, body, offset_m=(0.0, NEAR_MISS_M[1] + 0.05))


GRID_CELLS = len(GRID_DISTANCES_M) * len(GRID_AZIMUTHS_DEG) * len(GRID_HEIGHTS_M) * len(
    GRID_SPEED_FACTORS)


def _grid_cells(rng: np.random.Generator, m: int) -> np.ndarray:
    """Return (m, 4) indices into the grid's axes: shuffled passes over every cell."""
    axes = [np.arange(len(a)) for a in (GRID_DISTANCES_M, GRID_AZIMUTHS_DEG, GRID_HEIGHTS_M,
                                        GRID_SPEED_FACTORS)]
    cells = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)
    order = np.concatenate([rng.permutation(len(cells)) for _ in range(-(-m // len(cells)))])
    return cells[order[:m]]


def _grid(rng: np.random.Generator, m: int, body: Body) -> tuple[np.ndarray, ...]:
    s = body.scale
    cell = _grid_cells(rng, m)
    distance = np.array(GRID_DISTANCES_M)[cell[:, 0]] * s
    azimuth = np.radians(np.array(GRID_AZIMUTHS_DEG)[cell[:, 1]])
    start = np.stack([distance * np.cos(azimuth), distance * np.sin(azimuth),
                      np.array(GRID_HEIGHTS_M)[cell[:, 2]] * s], axis=1)
    parts = _parts(rng, m, body)
    target = aim_points(rng, parts, body)
    radius = _radius(rng, m, body)
    delta = target - start
    d, rise = np.linalg.norm(delta[:, :2], axis=1), delta[:, 2]
    least = np.sqrt(9.81 * (rise + np.hypot(rise, d)))  # the least speed that reaches it
    speed = least * np.array(GRID_SPEED_FACTORS)[cell[:, 3]]
    return start, _flatter_arc(delta, speed), radius


def _flatter_arc(delta: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Return (m, 3) m/s: the flatter of the two launches at ``speed`` over ``delta``."""
    d, rise = np.linalg.norm(delta[:, :2], axis=1), delta[:, 2]
    g = 9.81
    disc = speed**4 - g * (g * d**2 + 2 * rise * speed**2)
    elevation = np.arctan2(speed**2 - np.sqrt(np.maximum(disc, 0.0)), g * d)
    heading = delta[:, :2] / np.maximum(d, 1e-9)[:, None]
    return speed[:, None] * np.concatenate([heading * np.cos(elevation)[:, None],
                                            np.sin(elevation)[:, None]], axis=1)


def _toss(rng: np.random.Generator, m: int, body: Body) -> tuple[np.ndarray, ...]:
    """A person stands facing the body and tosses overarm (half) or underarm."""
    s = body.scale
    overarm = np.arange(m) % 2 == 0
    stature = rng.uniform(*TOSS_STATURE_M, m)
    lo, hi = DISTANCE_M[0] * s, DISTANCE_M[1] * s
    distance = np.sqrt(rng.uniform(lo**2, hi**2, m))
    azimuth = np.radians(rng.uniform(*AZIMUTH_DEG, m))
    facing = np.stack([-np.cos(azimuth), -np.sin(azimuth)], axis=1)  # toward the body
    across = np.stack([-facing[:, 1], facing[:, 0]], axis=1)  # the thrower's left
    hand = np.where(rng.random(m) < LEFT_HANDED, 1.0, -1.0)  # +1: left hand
    arm = np.radians(np.where(overarm, rng.uniform(*OVERARM_ARM_DEG, m),
                              -rng.uniform(*UNDERARM_ARM_DEG, m)))
    reach = ARM_LENGTH * stature
    feet = np.stack([distance * np.cos(azimuth), distance * np.sin(azimuth)], axis=1)
    release_xy = (feet + across * (hand * SHOULDER_HALF_WIDTH * stature)[:, None]
                  + facing * (reach * np.cos(arm))[:, None])
    release_z = SHOULDER_HEIGHT * stature + reach * np.sin(arm)
    start = np.concatenate([release_xy, release_z[:, None]], axis=1)
    parts = _parts(rng, m, body)
    target = aim_points(rng, parts, body)
    radius = _radius(rng, m, body)
    elevation = np.radians(np.where(overarm, rng.uniform(*OVERARM_RELEASE_DEG, m),
                                    rng.uniform(*UNDERARM_RELEASE_DEG, m)))
    velocity = velocity_for_angle(start, target, elevation)
    speed = np.linalg.norm(velocity, axis=1)
    low = np.where(overarm, OVERARM_SPEED_M_S[0], UNDERARM_SPEED_M_S[0])
    high = np.where(overarm, OVERARM_SPEED_M_S[1], UNDERARM_SPEED_M_S[1])
    velocity[~((speed >= low) & (speed <= high))] = np.nan
    # The person's error: the release direction turned about two axes, the speed scaled.
    err = np.radians(rng.normal(0.0, TOSS_DIRECTION_ERROR_DEG, (m, 2)))
    velocity = _turn(velocity, err[:, 0], err[:, 1]) * (
        1 + rng.normal(0.0, TOSS_SPEED_ERROR, m))[:, None]
    return start, velocity, radius


def _turn(velocity: np.ndarray, yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Return velocities (m, 3) turned by ``yaw`` about z, then ``pitch`` up."""
    speed = np.linalg.norm(velocity, axis=1)
    heading = np.arctan2(velocity[:, 1], velocity[:, 0]) + yaw
    elevation = np.arcsin(np.clip(velocity[:, 2] / np.maximum(speed, 1e-9), -1, 1)) + pitch
    return speed[:, None] * np.stack([np.cos(elevation) * np.cos(heading),
                                      np.cos(elevation) * np.sin(heading),
                                      np.sin(elevation)], axis=1)


Generator = Callable[[np.random.Generator, int, Body], tuple[np.ndarray, ...]]
_GENERATORS: dict[str, Generator] = {"aim": _aim, "grid": _grid, "toss": _toss, "near": _near}


def keep_mask(family: str, paths: StillPaths, body: Body, pass_by_s: float) -> np.ndarray:
    """Return (m,) bool: which candidates of ``family`` are kept (see the module doc).

    A throw the dodge task would call past before it arrives is dropped from every family
    (none should be since its pass rule looks at horizontal motion only; before that, a
    lob still climbing above the body counted as past at its launch).
    """
    s = body.scale
    arrives = paths.passed_s >= paths.time_s
    if family == "near":
        lo, hi = NEAR_MISS_M[0] * s, NEAR_MISS_M[1] * s
        return ((paths.part < 0) & (paths.min_gap_m >= lo) & (paths.min_gap_m <= hi)
                & (paths.time_s >= FLIGHT_TIME_S[0]) & (paths.passed_s <= pass_by_s)
                & arrives)
    return ((paths.part >= 0) & (paths.min_gap_m <= -HIT_DEPTH_M * s)
            & (paths.time_s <= FLIGHT_TIME_S[1]) & arrives)


def family_throws(family: str, n: int, seed: int, body: Body,
                  pass_by_s: float = FLIGHT_TIME_S[1] + 0.3) -> list[Throw]:
    """Return ``n`` throws of ``family`` drawn with ``seed`` (see the module docstring).

    ``pass_by_s``: a near miss must be past the body by then (s after launch), so that
    the evaluation episode sees it pass.
    """
    if family not in _GENERATORS:
        raise ValueError(f"unknown throw family {family!r}; use one of {', '.join(FAMILIES)}")
    if n < 1:
        raise ValueError(f"a family needs at least 1 throw, got {n}")
    rng = np.random.default_rng([seed, FAMILIES.index(family)])
    out: list[Throw] = []
    names = body.shapes.names
    for _ in range(MAX_ROUNDS):
        start, velocity, radius = _GENERATORS[family](rng, ROUND, body)
        finite = np.isfinite(velocity).all(axis=1)
        start, velocity, radius = start[finite], velocity[finite], radius[finite]
        paths = still_paths(start, velocity, radius, body)
        keep = np.nonzero(keep_mask(family, paths, body, pass_by_s))[0]
        part = paths.nearest if family == "near" else paths.part
        sides = side_of(start)
        for k in keep[:n - len(out)]:
            x, y, z = map(float, start[k])
            vx, vy, vz = map(float, velocity[k])
            out.append(Throw((x, y, z), (vx, vy, vz), float(radius[k]),
                             target=names[part[k]], side=sides[k]))
        if len(out) == n:
            return out
    raise RuntimeError(f"family {family!r}: only {len(out)} of {n} throws in {MAX_ROUNDS} "
                       f"rounds of {ROUND} candidates")


def twin_body(twin: Twin, pass_clearance_m: float) -> Body:
    """Return the still ``Body`` of ``twin``, with the dodge task's horizontal reach."""
    still = twin.still_pose
    return Body(twin.shapes, still.part_centers, still.part_rotations, np.asarray(still.com),
                pass_clearance_m, twin.reach_xy)


def flight_time_bin(time_s: float) -> str:
    """Return the label of the flight-time bin ``time_s`` falls in."""
    for lo, hi in FLIGHT_TIME_BINS_S:
        if lo <= time_s < hi:
            return _bin_label(lo, hi)
    return _bin_label(*FLIGHT_TIME_BINS_S[-1])


FLIGHT_TIME_BINS_S = ((0.0, 0.3), (0.3, 0.5), (0.5, 0.7), (0.7, 1.0), (1.0, math.inf))


def _bin_label(lo: float, hi: float) -> str:
    if lo == 0.0:
        return f"flight < {hi:.1f} s"
    if math.isinf(hi):
        return f"flight >= {lo:.1f} s"
    return f"flight {lo:.1f}-{hi:.1f} s"


FLIGHT_TIME_LABELS = tuple(_bin_label(lo, hi) for lo, hi in FLIGHT_TIME_BINS_S)
