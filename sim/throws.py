"""Throws: the sphere's initial state, how training throws are drawn, named throws, files.

A throw is the sphere's initial position (m), velocity (m/s) and radius (m) in the rig
frame. The sampler draws from the envelope of throws a person could make (docs/throws.md):
as in the paper, a random body part and a random point on it; then a launch point anywhere
in the front half and at the sides, from the floor to above the head, and a flight time
from flat throws to high lobs, from which the ballistic launch is solved so that the
sphere would pass through that point if the body stayed still. A throw is kept only if,
with the body still at its neutral pose, the first part the sphere touches is the part it
was aimed at (an arm can shield the chest from the side), so every such throw is a real
threat to its target. A share of near misses, aimed beside the body, clear the still body
by a few centimetres: they must cause no needless motion.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numba
import numpy as np

from sim.csvfile import read_numeric_csv
from sim.description import ASSETS_DIR
from sim.geometry import (
    BOX,
    GRAVITY,
    SPHERE,
    PartShapes,
    ballistic_at,
    part_distances,
    point_distances,
)
from sim.yamlfile import load_yaml

SIDES = ("left", "right", "front")
SIDE_AZIMUTH_RAD = {"front": 0.0, "left": math.pi / 2, "right": -math.pi / 2}
"""Direction, from the target, in which a throw from each side starts (rig frame, about z)."""
CSV_HEADER = ("x", "y", "z", "vx", "vy", "vz", "radius")
SAMPLED_MARGIN_M = 0.015
"""How far other parts must stay from a sampled throw's path until it touches its target."""
NAMED_MARGIN_M = 0.005
"""The same for named throws, which aim into narrow windows (the abdomen from the front)."""
CANDIDATES_PER_THROW = 2
"""Candidates drawn per throw still wanted, per round of checks."""
CHECK_CHUNK = 2048
"""Candidates checked in one batch (its arrays are (m, 64 path points, n_parts))."""
REDRAW_KIND_ROUNDS = 10
"""Rounds after which a throw still wanted draws its kind anew."""
_PATH_POINTS = 64
"""Samples along the stretch of a path near the body (about 2 cm apart for the rig)."""
_PATH_FRACTIONS = np.linspace(0.0, 1.0, _PATH_POINTS)
"""Where those samples lie between the stretch's start and end."""
_SCAN_POINTS = 32
"""Coarse samples that find that stretch."""


class ThrowFileError(ValueError):
    """A throw file is malformed; the message names the file and the line."""


@dataclass(frozen=True)
class Throw:
    """The sphere's initial state in the rig frame: ``position`` (3,) m, ``velocity`` (3,) m/s."""

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    radius: float
    target: str = ""
    side: str = ""

    def as_row(self) -> list[float]:
        """Return the throw as a CSV row ``x,y,z,vx,vy,vz,radius``."""
        return [*self.position, *self.velocity, self.radius]


@dataclass(frozen=True)
class NamedThrowConfig:
    """The named throws' (``PART:SIDE``, the paper's 17 scenarios) fixed launch: the launch
    distances tried (m), the speed (m/s) and the radius (m)."""

    distance_m: tuple[float, float]
    speed_m_s: float
    radius_m: float


@dataclass(frozen=True)
class ThrowConfig:
    """The envelope training throws are drawn from (m, s, m/s; angles rad). docs/throws.md.

    ``distance_m``: horizontal distance from the aimed point to the launch point;
    ``azimuth_rad``: direction of the launch point seen from the aimed point (0: in front,
    +pi/2: the rig's left); ``height_m``: launch height above the ground;
    ``flight_time_s``: time from the launch to the aimed point, from flat throws to lobs
    (the launch velocity is solved from it); ``speed_m_s``: launch speeds a person's throw
    stays within (others are redrawn); ``target_parts`` and ``part_weights``: the parts
    throws are aimed at and their relative frequency; ``near_miss_fraction``: the share of
    throws aimed beside the body, whose path misses the still body by ``near_miss_m``.
    """

    distance_m: tuple[float, float]
    azimuth_rad: tuple[float, float]
    height_m: tuple[float, float]
    flight_time_s: tuple[float, float]
    speed_m_s: tuple[float, float]
    radius_m: tuple[float, float]
    target_parts: tuple[str, ...]
    named: NamedThrowConfig
    part_weights: tuple[float, ...] = ()
    near_miss_fraction: float = 0.0
    near_miss_m: tuple[float, float] = (0.05, 0.3)


def side_of(azimuth: np.ndarray) -> np.ndarray:
    """Return the side index (into ``SIDES``) of launch azimuths (...,) rad: within 45 deg
    of the front is the front, else the left (azimuth > 0) or the right."""
    azimuth = np.asarray(azimuth)
    return np.where(np.abs(azimuth) <= math.pi / 4, 2, np.where(azimuth > 0, 0, 1))


def launch_velocity(start: np.ndarray, target: np.ndarray, flight_time: np.ndarray) -> np.ndarray:
    """Return the launch velocities (..., 3) m/s that reach ``target`` after ``flight_time``.

    ``start``, ``target`` (..., 3) m, ``flight_time`` (...,) s: v = (d - g t²/2) / t.
    """
    t = np.asarray(flight_time, dtype=float)[..., None]
    return (np.asarray(target) - np.asarray(start) - 0.5 * GRAVITY * t**2) / t


def solve_launch(start: np.ndarray, target: np.ndarray, speed: np.ndarray | float) -> np.ndarray:
    """Return launch velocities (..., 3) m/s of the flatter arcs from start to target.

    ``start``, ``target`` (..., 3) m, ``speed`` (...,) m/s. Solves
    |target - start - g t²/2| = speed · t for the flight time t (a quadratic in t²); rows
    whose speed cannot reach the target are NaN.
    """
    delta = np.asarray(target, dtype=float) - np.asarray(start, dtype=float)
    speed = np.asarray(speed, dtype=float)
    a = 0.25 * GRAVITY @ GRAVITY
    b = -(delta @ GRAVITY + speed**2)
    c = np.einsum("...i,...i->...", delta, delta)
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore"):
        t2 = (-b - np.sqrt(disc)) / (2 * a)
        t2 = np.where((disc >= 0) & (t2 > 0), t2, np.nan)
        return (delta - 0.5 * GRAVITY * t2[..., None]) / np.sqrt(t2)[..., None]


def flight_time(position: np.ndarray, velocity: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Return the time (...,) s a throw takes to reach the horizontal position of ``target``."""
    horizontal = np.asarray(target)[..., :2] - np.asarray(position)[..., :2]
    v = np.asarray(velocity)[..., :2]
    return np.einsum("...i,...i->...", horizontal, v) / np.einsum("...i,...i->...", v, v)


def _near_window(position: np.ndarray, velocity: np.ndarray, aim: np.ndarray,
                 reach: np.ndarray, t_aim: np.ndarray,
                 after: bool) -> tuple[np.ndarray, np.ndarray]:
    """Return (start, end) (m,) s of the stretch of each path within ``reach`` (m,) m of
    ``aim`` (m, 3) m, up to ``t_aim`` (m,) s (``after``: also past it).

    The horizontal speed is constant, so the path is within ``reach`` only within the time
    it takes to cross ``reach`` horizontally around ``t_aim``; that span is scanned
    coarsely and narrowed to the scan steps around the points within ``reach`` (a steep
    lob spends most of that span far above or below the body).
    """
    cross = reach / np.maximum(np.linalg.norm(velocity[:, :2], axis=1), 1e-9)
    lo = np.clip(t_aim - cross, 0.0, None)
    hi = t_aim + cross if after else t_aim
    t = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, _SCAN_POINTS)
    inside = np.linalg.norm(ballistic_at(position, velocity, t) - aim[:, None, :],
                            axis=2) <= reach[:, None]
    first = np.argmax(inside, axis=1)
    last = _SCAN_POINTS - 1 - np.argmax(inside[:, ::-1], axis=1)
    rows = np.arange(len(t))
    start = t[rows, np.maximum(first - 1, 0)]
    end = t[rows, np.minimum(last + 1, _SCAN_POINTS - 1)] if after else hi
    return start, end


class _StillPath(NamedTuple):
    """What the compiled path checks read: each path's sphere (position, velocity (m, 3),
    radius (m,)) between times ``start`` and ``end`` (m,) s, and the still body's parts
    (centers (n, 3), rotations (n, 3, 3))."""

    position: np.ndarray
    velocity: np.ndarray
    radius: np.ndarray
    start: np.ndarray
    end: np.ndarray
    centers: np.ndarray
    rotations: np.ndarray


def _still_path(position: np.ndarray, velocity: np.ndarray, radius: np.ndarray,
                start: np.ndarray, end: np.ndarray,
                pose: tuple[np.ndarray, np.ndarray | None] | None,
                shapes: PartShapes) -> _StillPath:
    """Return the paths from ``start`` to ``end`` (m,) s against the body held still in
    ``pose`` (by default the neutral pose, axis-aligned), as float64 arrays."""
    centers, rotations = pose or (shapes.neutral_centers, None)
    if rotations is None:
        rotations = np.broadcast_to(np.eye(3), (*np.shape(centers)[:-1], 3, 3))
    return _StillPath(*(np.ascontiguousarray(x, dtype=np.float64) for x in (
        position, velocity, radius, start, end, centers, rotations)))


def first_hits(position: np.ndarray, velocity: np.ndarray, radius: np.ndarray,
               duration: np.ndarray, shapes: PartShapes,
               pose: tuple[np.ndarray, np.ndarray | None] | None = None,
               margin: float = 0.0) -> np.ndarray:
    """Return, per throw, the first part it touches (-1: none, -2: too close to call).

    The body holds still in ``pose`` (part centers (n, 3) m and rotations (n, 3, 3), or
    None for axis-aligned), by default the neutral pose. A touch counts only if, up to it,
    every other part stayed ``margin`` m away, so that small differences between the
    reference pose and the physics cannot change which part is hit.

    ``position``, ``velocity`` (m, 3), ``radius``, ``duration`` (m,): each throw's path is
    checked up to its ``duration`` s, on the stretch that can come near the body: a touch
    puts the sphere's centre within ``reach`` of the path's end.
    """
    duration = np.asarray(duration, dtype=float)
    end = ballistic_at(position, velocity, duration[:, None])[:, 0]
    start, _ = _near_window(position, velocity, end, shapes.reach_from(end) + radius,
                            duration, after=False)
    p = _still_path(position, velocity, radius, start, duration, pose, shapes)
    out = np.empty(len(duration), dtype=np.int64)
    _first_hits(p.position, p.velocity, p.radius, p.start, p.end, p.centers, p.rotations,
                _PATH_FRACTIONS, shapes.types, shapes.sizes, 0.5 * GRAVITY, margin, out)
    return out


def still_clearance(position: np.ndarray, velocity: np.ndarray, radius: np.ndarray,
                    aim: np.ndarray, shapes: PartShapes,
                    pose: tuple[np.ndarray, np.ndarray | None] | None = None) -> np.ndarray:
    """Return (m,) m: how far each throw's sphere stays from the still body (< 0: it hits).

    ``aim`` (m, 3) m is a point the path passes near the body; the stretch of the path
    within the body's reach of it, before and after, is checked.
    """
    start, end = _near_window(position, velocity, aim, shapes.reach_from(aim) + radius,
                              flight_time(position, velocity, aim), after=True)
    p = _still_path(position, velocity, radius, start, end, pose, shapes)
    out = np.empty(len(start))
    _still_clearance(p.position, p.velocity, p.radius, p.start, p.end, p.centers,
                     p.rotations, _PATH_FRACTIONS, shapes.types, shapes.sizes,
                     0.5 * GRAVITY, out)
    return out


@numba.njit(cache=True, nogil=True)
def _path_gaps(i: int, j: int, position: np.ndarray, velocity: np.ndarray,
               radius: np.ndarray, start: np.ndarray, end: np.ndarray, centers: np.ndarray,
               rotations: np.ndarray, fractions: np.ndarray, types: np.ndarray,
               sizes: np.ndarray, half_gravity: np.ndarray, gaps: np.ndarray) -> None:
    """Fill ``gaps`` (n,) with the gaps m between path i's sphere at its j-th time and the
    parts (``ballistic_at`` and ``part_distances``, one point)."""
    t = start[i] + (end[i] - start[i]) * fractions[j]
    x = position[i, 0] + velocity[i, 0] * t + half_gravity[0] * t**2
    y = position[i, 1] + velocity[i, 1] * t + half_gravity[1] * t**2
    z = position[i, 2] + velocity[i, 2] * t + half_gravity[2] * t**2
    point_distances(x, y, z, centers, rotations, types, sizes, gaps)
    for n in range(gaps.shape[0]):
        gaps[n] -= radius[i]


@numba.njit(cache=True, nogil=True)
def _first_hits(position: np.ndarray, velocity: np.ndarray, radius: np.ndarray,
                start: np.ndarray, end: np.ndarray, centers: np.ndarray,
                rotations: np.ndarray, fractions: np.ndarray, types: np.ndarray,
                sizes: np.ndarray, half_gravity: np.ndarray, margin: float,
                out: np.ndarray) -> None:
    """Fill ``out`` (m,) for ``first_hits``: along each path, the first point touching a
    part names the deepest part there, -2 if another part came within ``margin`` up to
    it; -1 where none touches."""
    n_parts = centers.shape[0]
    gaps, closest = np.empty(n_parts), np.empty(n_parts)
    for i in range(out.shape[0]):
        out[i] = -1
        closest[:] = np.inf
        for j in range(fractions.shape[0]):
            _path_gaps(i, j, position, velocity, radius, start, end, centers, rotations,
                       fractions, types, sizes, half_gravity, gaps)
            part, deepest = -1, np.inf
            for n in range(n_parts):
                closest[n] = min(closest[n], gaps[n])
                if gaps[n] < deepest:
                    part, deepest = n, gaps[n]
            if deepest < 0:
                closest[part] = np.inf
                out[i] = part if closest.min() >= margin else -2
                break


@numba.njit(cache=True, nogil=True)
def _still_clearance(position: np.ndarray, velocity: np.ndarray, radius: np.ndarray,
                     start: np.ndarray, end: np.ndarray, centers: np.ndarray,
                     rotations: np.ndarray, fractions: np.ndarray, types: np.ndarray,
                     sizes: np.ndarray, half_gravity: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` (m,) for ``still_clearance``: each path's smallest gap to any part."""
    gaps = np.empty(centers.shape[0])
    for i in range(out.shape[0]):
        out[i] = np.inf
        for j in range(fractions.shape[0]):
            _path_gaps(i, j, position, velocity, radius, start, end, centers, rotations,
                       fractions, types, sizes, half_gravity, gaps)
            out[i] = min(out[i], gaps.min())


def points_in_parts(unit: np.ndarray, parts: np.ndarray, shapes: PartShapes) -> np.ndarray:
    """Map uniform numbers ``unit`` (m, 3) in [0, 1) to points (m, 3) m inside ``parts``.

    Boxes and spheres are filled uniformly; a capsule's points lie in its cylinder.
    """
    size, center, kind = shapes.sizes[parts], shapes.neutral_centers[parts], shapes.types[parts]
    box = (2 * unit - 1) * size
    phi = 2 * np.pi * unit[:, 2]
    cos = 2 * unit[:, 1] - 1
    sin = np.sqrt(1 - cos**2)
    rho = size[:, 0] * np.cbrt(unit[:, 0])
    sphere = rho[:, None] * np.stack([sin * np.cos(phi), sin * np.sin(phi), cos], axis=1)
    ring = size[:, 0] * np.sqrt(unit[:, 1])
    capsule = np.stack([ring * np.cos(phi), ring * np.sin(phi), (2 * unit[:, 0] - 1) * size[:, 1]],
                       axis=1)
    local = np.where((kind == BOX)[:, None], box,
                     np.where((kind == SPHERE)[:, None], sphere, capsule))
    return center + local


class ThrowSampler:
    """Draws training throws from a ``ThrowConfig`` for a body's ``PartShapes``.

    ``still_pose`` (part centers, rotations) is the pose the body holds when it does not
    move (the twin's servos sag a little under gravity); throws are checked against it.
    """

    def __init__(self, config: ThrowConfig, shapes: PartShapes,
                 still_pose: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.config = config
        self.shapes = shapes
        self.still_pose = still_pose
        self.targets = np.array([shapes.index(p) for p in config.target_parts])
        weights = np.asarray(config.part_weights or [1.0] * len(self.targets), dtype=float)
        self.part_p = weights / weights.sum()

    def sample(self, rng: np.random.Generator) -> Throw:
        """Return a throw that hits its aimed part if the body stays still."""
        return self.sample_many(rng, 1)[0]

    def sample_many(self, rng: np.random.Generator, count: int,
                    max_rounds: int = 50) -> list[Throw]:
        """Return ``count`` throws drawn from ``rng`` (see ``sample_each``)."""
        return self.sample_each([rng], count, max_rounds)[0]

    def sample_each(self, rngs: list[np.random.Generator], count: int,
                    max_rounds: int = 50) -> list[list[Throw]]:
        """Return ``count`` throws drawn from each of ``rngs``, all checked in one batch per
        round; each generator's throws depend on it alone.

        Each throw's kind (its aimed part, or a near miss) is drawn first, by the config's
        weights, and candidates of that kind are drawn until one passes its check, so the
        checks do not skew the mix towards the easy parts. Aimed: with the body still, the
        sphere hits a part first, every other staying ``SAMPLED_MARGIN_M`` away (the
        throw's ``target`` is that part: a sphere aimed at the neck may meet the chin
        first); near miss (``target`` ""): it clears the still body by ``near_miss_m``.
        """
        cfg = self.config
        kinds = [(rng.random(count) < cfg.near_miss_fraction,
                  self.targets[rng.choice(len(self.targets), size=count, p=self.part_p)])
                 for rng in rngs]
        miss = np.concatenate([k[0] for k in kinds])
        parts = np.concatenate([k[1] for k in kinds])
        found: list[Throw | None] = [None] * len(parts)
        todo = np.arange(len(parts))
        for round_ in range(max_rounds):
            if round_ and round_ % REDRAW_KIND_ROUNDS == 0:
                # A kind this rare to pass (a neck behind a big sphere) is drawn anew.
                for g, rows in zip(*_by_owner(todo, count), strict=True):
                    miss[rows] = rngs[g].random(len(rows)) < cfg.near_miss_fraction
                    parts[rows] = self.targets[rngs[g].choice(len(self.targets),
                                                              size=len(rows), p=self.part_p)]
            # Each generator draws the candidates of its own open slots, in slot order.
            slot = np.repeat(todo, CANDIDATES_PER_THROW)
            drawn = [self._candidates(rngs[g], parts[rows], miss[rows])
                     for g, rows in zip(*_by_owner(slot, count), strict=True)]
            pos, vel, radius, aim = (np.concatenate(x) for x in zip(*drawn, strict=True))
            hits = self._check(pos, vel, radius, aim, miss[slot])
            # The first good candidate of each open slot.
            good = np.nonzero(hits != -2)[0]
            keep = good[np.unique(slot[good], return_index=True)[1]]
            sides = side_of(np.arctan2(pos[keep, 1] - aim[keep, 1], pos[keep, 0] - aim[keep, 0]))
            for k, p, v, r, hit, side in zip(slot[keep], pos[keep].tolist(), vel[keep].tolist(),
                                             radius[keep].tolist(), hits[keep].tolist(),
                                             sides.tolist(), strict=True):
                found[k] = Throw((p[0], p[1], p[2]), (v[0], v[1], v[2]), r,
                                 target=self.shapes.names[hit] if hit >= 0 else "",
                                 side=SIDES[side])
            todo = np.setdiff1d(todo, slot[keep])
            if not len(todo):
                done = [t for t in found if t is not None]
                return [done[g * count:(g + 1) * count] for g in range(len(rngs))]
        raise RuntimeError(
            f"too few valid throws in {max_rounds} rounds: the throw ranges cannot reach "
            f"parts {', '.join(sorted({self.shapes.names[p] for p in parts[todo]}))}; widen "
            "speed_m_s, flight_time_s or height_m in the env config, or drop the parts")

    def _candidates(self, rng: np.random.Generator, parts: np.ndarray,
                    miss: np.ndarray) -> tuple[np.ndarray, ...]:
        """Draw unchecked throws at ``parts`` (m,), beside them where ``miss`` (m,): start
        (m, 3) m, velocity (m, 3) m/s, radius (m,) m, aimed point (m, 3) m."""
        cfg = self.config
        m = len(parts)
        aim = points_in_parts(rng.random((m, 3)), parts, self.shapes)
        # A near miss aims beside its part: pushed out along a random direction by the
        # part's size and the wanted gap; the still-body check keeps those that miss.
        direction = rng.normal(size=(m, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        push = self.shapes.sizes[parts].max(axis=1) + rng.uniform(*cfg.near_miss_m, m)
        aim = np.where(miss[:, None], aim + direction * push[:, None], aim)
        azimuth = rng.uniform(*cfg.azimuth_rad, m)
        distance = rng.uniform(*cfg.distance_m, m)
        start = np.stack([aim[:, 0] + distance * np.cos(azimuth),
                          aim[:, 1] + distance * np.sin(azimuth),
                          rng.uniform(*cfg.height_m, m)], axis=1)
        velocity = launch_velocity(start, aim, rng.uniform(*cfg.flight_time_s, m))
        return start, velocity, rng.uniform(*cfg.radius_m, m), aim

    def _check(self, pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, aim: np.ndarray,
               miss: np.ndarray) -> np.ndarray:
        """Return (m,) per candidate: the part an aimed throw hits first, -1 for a good near
        miss, -2 for a candidate to redraw (see ``sample_many``).

        Checked ``CHECK_CHUNK`` candidates at a time (each on its own), so that refilling
        many simulations' queues at once needs bounded memory: 256 simulations' throws in
        one batch peaked at 260 MB more.
        """
        return np.concatenate([self._check_chunk(*(x[k:k + CHECK_CHUNK] for x in (
            pos, vel, radius, aim, miss))) for k in range(0, max(len(pos), 1), CHECK_CHUNK)])

    def _check_chunk(self, pos: np.ndarray, vel: np.ndarray, radius: np.ndarray,
                     aim: np.ndarray, miss: np.ndarray) -> np.ndarray:
        """Return ``_check`` of candidates few enough to check in one batch."""
        cfg = self.config
        speed = np.linalg.norm(vel, axis=1)
        ok = (speed >= cfg.speed_m_s[0]) & (speed <= cfg.speed_m_s[1])
        hit, near = ok & ~miss, ok & miss
        out = np.full(len(pos), -2)
        first = first_hits(pos[hit], vel[hit], radius[hit],
                           flight_time(pos[hit], vel[hit], aim[hit]), self.shapes,
                           self.still_pose, SAMPLED_MARGIN_M)
        out[hit] = np.where(first >= 0, first, -2)
        clearance = still_clearance(pos[near], vel[near], radius[near], aim[near],
                                    self.shapes, self.still_pose)
        out[near] = np.where((clearance >= cfg.near_miss_m[0])
                             & (clearance <= cfg.near_miss_m[1]), -1, -2)
        return out

    def named(self, part: str, side: str) -> Throw:
        """Return the deterministic throw at ``part`` from ``side`` (the online phase's).

        The config's ``named`` speed and radius, launched at the aimed point's height from
        the nearest launch distance whose arc reaches the part (a farther launch arcs
        higher, over a shielding arm); aimed at the point of the part nearest its centre
        that the sphere reaches first.
        """
        if side not in SIDES:
            raise ValueError(f"unknown side {side!r}; use one of {', '.join(SIDES)}")
        index = self.shapes.index(part)
        cfg = self.config.named
        speed, radius = cfg.speed_m_s, cfg.radius_m
        azimuth = SIDE_AZIMUTH_RAD[side]
        aims = _candidate_points(self.shapes, index)
        for distance in np.linspace(*cfg.distance_m, 5):
            starts = aims + [distance * math.cos(azimuth), distance * math.sin(azimuth), 0.0]
            velocities = solve_launch(starts, aims, speed)
            ok = np.nonzero(np.isfinite(velocities).all(axis=1))[0]
            hits = first_hits(starts[ok], velocities[ok], np.full(len(ok), radius),
                              flight_time(starts[ok], velocities[ok], aims[ok]), self.shapes,
                              self.still_pose, NAMED_MARGIN_M)
            good = ok[hits == index]
            if len(good):
                k = good[0]
                return Throw(tuple(starts[k]), tuple(velocities[k]), radius, target=part,
                             side=side)
        raise ValueError(f"no throw from the {side} reaches {part!r} before another part")


def _by_owner(slots: np.ndarray, count: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Split sorted ``slots`` by their generator (``count`` slots each): (generators,
    their slots)."""
    owners, starts = np.unique(slots // count, return_index=True)
    return owners, np.split(slots, starts[1:])


def _candidate_points(shapes: PartShapes, part: int) -> np.ndarray:
    """Return points inside a part on a 7×7×7 grid, nearest the centre first."""
    half = np.array([[s[0], s[1], s[2]] if k == BOX else
                     [s[0], s[0], s[0]] if k == SPHERE else [s[0], s[0], s[0] + s[1]]
                     for k, s in zip(shapes.types, shapes.sizes, strict=True)])[part]
    grid = np.stack(np.meshgrid(*[np.linspace(-0.9, 0.9, 7)] * 3, indexing="ij"), -1)
    offsets = grid.reshape(-1, 3) * half
    offsets = offsets[np.argsort(np.linalg.norm(offsets / half, axis=1), kind="stable")]
    points = shapes.neutral_centers[part] + offsets
    inside = part_distances(points, shapes.neutral_centers, None, shapes)[:, part] < 0
    return points[inside]


@dataclass(frozen=True)
class Scenario:
    """One of the paper's 17 test throws: a body part and a launch side."""

    id: int
    part: str
    side: str
    note: str = ""


def load_scenarios(path: Path | None = None) -> tuple[Scenario, ...]:
    """Return the paper's 17 test scenarios (``sim/assets/paper17.yaml`` by default)."""
    path = path or ASSETS_DIR / "paper17.yaml"
    raw = load_yaml(path.read_text())
    return tuple(Scenario(int(s["id"]), str(s["part"]), str(s["side"]), str(s.get("note", "")))
                 for s in raw["scenarios"])


def parse_named_throw(spec: str) -> tuple[str, str]:
    """Return (part, side) from ``PART:SIDE`` such as ``head:left``."""
    part, sep, side = spec.partition(":")
    if not sep or not part or side not in SIDES:
        raise ValueError(f"bad throw {spec!r}: write PART:SIDE with SIDE one of {', '.join(SIDES)}")
    return part, side


def write_throws(path: Path, throws: list[Throw]) -> None:
    """Write throws as CSV with header ``x,y,z,vx,vy,vz,radius``."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CSV_HEADER)
        for t in throws:
            writer.writerow([f"{v:.9g}" for v in t.as_row()])


def read_throws(path: Path) -> list[Throw]:
    """Read a throw CSV; a malformed file raises ThrowFileError naming the line."""
    throws = []
    rows = read_numeric_csv(path, [CSV_HEADER], ThrowFileError)
    for line, values in rows:
        if values[6] <= 0:
            raise ThrowFileError(f"{path}:{line}: radius {values[6]} must be > 0")
        position = (values[0], values[1], values[2])
        throws.append(Throw(position, (values[3], values[4], values[5]), values[6]))
    if not throws:
        raise ThrowFileError(f"{path}: no throws after the header")
    return throws
