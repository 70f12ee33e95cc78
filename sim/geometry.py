"""Distances between the sphere and the body's parts, and the feet's support polygon.

Batched over any leading dimensions, so the batched env, the single env, the throw sampler,
the planner and the runtime all measure hits and clearance with the same code. The
distances are compiled loops (numba): one pass over points and parts with no temporaries,
where numpy's version spent a quarter of a training step in small array operations.

Hit detection samples the sphere's ballistic path between two control steps at points no
further apart than ``spacing`` (smaller than the thinnest part plus the sphere's diameter),
so a fast sphere cannot pass through a part between two samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from sim.description import Description

BOX, SPHERE, CAPSULE = 0, 1, 2
_TYPE_CODES = {"box": BOX, "sphere": SPHERE, "capsule": CAPSULE}
GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravity in the rig frame, m/s²."""


@dataclass(frozen=True)
class PartShapes:
    """The body parts' shapes in canonical body order.

    ``types`` (n,) BOX/SPHERE/CAPSULE; ``sizes`` (n, 3) m: box half sizes, (radius, 0, 0)
    for spheres, (radius, half_length, 0) for capsules; ``neutral_centers`` (n, 3) m in the
    rig frame at the neutral pose (geoms are axis-aligned there); ``vulnerability`` (n,).
    """

    names: tuple[str, ...]
    types: np.ndarray
    sizes: np.ndarray
    neutral_centers: np.ndarray
    vulnerability: np.ndarray

    @classmethod
    def from_description(cls, desc: Description) -> PartShapes:
        sizes = []
        for b in desc.bodies:
            g = b.geom
            if g.type == "box":
                assert g.half_size is not None
                sizes.append(list(g.half_size))
            else:
                assert g.radius is not None
                sizes.append([g.radius, g.half_length or 0.0, 0.0])
        return cls(
            names=desc.body_names,
            types=np.array([_TYPE_CODES[b.geom.type] for b in desc.bodies]),
            sizes=np.array(sizes, dtype=float),
            neutral_centers=np.array([b.geom.center for b in desc.bodies], dtype=float),
            vulnerability=np.array([b.vulnerability for b in desc.bodies]),
        )

    @property
    def hit_weights(self) -> np.ndarray:
        """Return (n,) each part's weight in the hit score (``sim.evaluate``): 1 for rank 1
        (the most vulnerable), ``1 / top`` for the highest rank ``top``, linear between."""
        top = int(self.vulnerability.max())
        return (top + 1 - self.vulnerability) / top

    def reach_from(self, points: np.ndarray) -> np.ndarray:
        """Return (...,) m: an upper bound of the distance from points (..., 3) to any part.

        Measured to the far corner of each part's axis-aligned bounding box at neutral.
        """
        half = np.where(self.types[:, None] == BOX, self.sizes,
                        self.sizes[:, :1] + np.where(self.types[:, None] == CAPSULE,
                                                     self.sizes[:, 1:2] * np.eye(3)[2], 0.0))
        offset = np.abs(self.neutral_centers - np.asarray(points)[..., None, :]) + half
        return np.sqrt((offset**2).sum(axis=-1)).max(axis=-1)

    def index(self, name: str) -> int:
        """Return the index of the part called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"unknown body part {name!r}; parts: {', '.join(self.names)}") from None


def part_distances(points: np.ndarray, centers: np.ndarray, rotations: np.ndarray | None,
                   shapes: PartShapes) -> np.ndarray:
    """Return signed distances (..., k, n) m from points to the parts' surfaces.

    ``points`` (..., k, 3) m; ``centers`` (..., n, 3) m and ``rotations`` (..., n, 3, 3)
    the parts' world poses (``geom_xpos``, ``geom_xmat``; None: axis-aligned, as at the
    neutral pose). The leading dimensions broadcast. Negative inside a part.
    """
    if rotations is None:
        rotations = np.broadcast_to(np.eye(3), (*centers.shape[:-1], 3, 3))
    lead = np.broadcast_shapes(points.shape[:-2], centers.shape[:-2], rotations.shape[:-3])
    out = np.empty((math.prod(lead), points.shape[-2], centers.shape[-2]))
    _signed_distances(rows(points, lead, 2), rows(centers, lead, 2), rows(rotations, lead, 3),
                      shapes.types, shapes.sizes, out)
    return out.reshape(*lead, *out.shape[1:])


def rows(array: np.ndarray, lead: tuple[int, ...], trailing: int,
         dtype: type = np.float64) -> np.ndarray:
    """Return ``array`` (..., *trailing dims) as (b, *trailing dims) contiguous ``dtype``
    for a compiled kernel, its leading dimensions broadcast to ``lead`` (b their product)."""
    array = np.asarray(array)
    tail = array.shape[array.ndim - trailing:]
    if array.shape[:array.ndim - trailing] != lead:
        array = np.broadcast_to(array, (*lead, *tail))
    return np.ascontiguousarray(array, dtype=dtype).reshape(math.prod(lead), *tail)


@numba.njit(cache=True, nogil=True)
def _part_distance(kind: int, size: np.ndarray, x: float, y: float, z: float) -> float:
    """Return the signed distance m from a point (x, y, z) in a part's frame to its surface
    (``kind`` BOX, SPHERE or CAPSULE; ``size`` (3,) m as in ``PartShapes.sizes``)."""
    if kind == BOX:
        qx, qy, qz = abs(x) - size[0], abs(y) - size[1], abs(z) - size[2]
        outside = np.sqrt(max(qx, 0.0) ** 2 + max(qy, 0.0) ** 2 + max(qz, 0.0) ** 2)
        return outside + min(max(qx, qy, qz), 0.0)
    if kind == SPHERE:
        return np.sqrt(x * x + y * y + z * z) - size[0]
    along = min(max(z, -size[1]), size[1])  # capsule: to the segment along its z axis
    return np.sqrt(x * x + y * y + (z - along) ** 2) - size[0]


@numba.njit(cache=True, nogil=True)
def point_distances(x: float, y: float, z: float, centers: np.ndarray, rotations: np.ndarray,
                     types: np.ndarray, sizes: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` (n,) with the distances m of the point (x, y, z) to parts posed at
    ``centers`` (n, 3), ``rotations`` (n, 3, 3) (``posed_part_distance`` each)."""
    for n in range(out.shape[0]):
        out[n] = posed_part_distance(x, y, z, centers[n], rotations[n], types[n], sizes[n])


@numba.njit(cache=True, nogil=True, inline="always")  # in the planner's loop: a call costs 2x
def posed_part_distance(x: float, y: float, z: float, center: np.ndarray, rotation: np.ndarray,
                        kind: int, size: np.ndarray) -> float:
    """Return the signed distance m of the point (x, y, z) to one part posed at ``center``
    (3,), ``rotation`` (3, 3) (``kind`` and ``size`` as in ``PartShapes``); the point goes
    into the part's frame as local = R^T (p - c)."""
    r, c = rotation, center
    dx, dy, dz = x - c[0], y - c[1], z - c[2]
    return _part_distance(kind, size,
                          dx * r[0, 0] + dy * r[1, 0] + dz * r[2, 0],
                          dx * r[0, 1] + dy * r[1, 1] + dz * r[2, 1],
                          dx * r[0, 2] + dy * r[1, 2] + dz * r[2, 2])


@numba.njit(cache=True, nogil=True)
def _signed_distances(points: np.ndarray, centers: np.ndarray, rotations: np.ndarray,
                      types: np.ndarray, sizes: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` (b, k, n) with the distances of points (b, k, 3) to parts posed at
    centers (b, n, 3), rotations (b, n, 3, 3): one pass, no temporaries."""
    for b in range(out.shape[0]):
        for k in range(out.shape[1]):
            point_distances(points[b, k, 0], points[b, k, 1], points[b, k, 2], centers[b],
                             rotations[b], types, sizes, out[b, k])


def swept_contact(position: np.ndarray, velocity: np.ndarray, duration: float, n_points: int,
                  start: tuple[np.ndarray, np.ndarray], end: tuple[np.ndarray, np.ndarray],
                  moving: np.ndarray, radius: np.ndarray, shapes: PartShapes
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return where spheres first touch a moving body along their paths through one step.

    Each sphere flies freely from ``position`` at ``velocity`` (m, 3) m, m/s for
    ``duration`` s, sampled at ``n_points`` points at times ``duration * (j + 1) /
    n_points`` (the start is the previous step's end); the body's parts
    are posed at ``start`` and ``end`` (centers (m, n, 3) m, rotations (m, n, 3, 3)) and a
    point at time fraction f is measured against the distances blended (1 - f) at the start
    and f at the end where ``moving`` (m,) bool, the start's alone elsewhere. ``radius``
    (m,) m. Returns ``hit`` (m,) bool, ``part`` (m,) the part touched at the first touching
    point (the deepest there; -1 none) and ``min_gap`` (m,) m, the smallest gap on the path.
    """
    m = len(position)
    hit, part, min_gap = np.zeros(m, dtype=bool), np.full(m, -1), np.empty(m)
    lead = (m,)
    _swept_contact(rows(position, lead, 1), rows(velocity, lead, 1), duration, n_points,
                   rows(start[0], lead, 2), rows(start[1], lead, 3), rows(end[0], lead, 2),
                   rows(end[1], lead, 3), rows(moving, lead, 0, np.bool_),
                   rows(radius, lead, 0), shapes.types, shapes.sizes, GRAVITY, hit, part,
                   min_gap)
    return hit, part, min_gap


@numba.njit(cache=True, nogil=True)
def _swept_contact(position: np.ndarray, velocity: np.ndarray, duration: float,
                   n_points: int, centers0: np.ndarray, rotations0: np.ndarray,
                   centers1: np.ndarray, rotations1: np.ndarray, moving: np.ndarray,
                   radius: np.ndarray, types: np.ndarray, sizes: np.ndarray,
                   gravity: np.ndarray, hit: np.ndarray, part: np.ndarray,
                   min_gap: np.ndarray) -> None:
    """Fill ``hit``, ``part`` and ``min_gap`` (m,) for ``swept_contact``."""
    n_parts = centers0.shape[1]
    gaps0, gaps1 = np.empty(n_parts), np.empty(n_parts)
    for i in range(position.shape[0]):
        lowest = np.inf
        for j in range(n_points):
            t = duration * (j + 1) / n_points
            fall = 0.5 * t * t
            x = position[i, 0] + velocity[i, 0] * t + gravity[0] * fall
            y = position[i, 1] + velocity[i, 1] * t + gravity[1] * fall
            z = position[i, 2] + velocity[i, 2] * t + gravity[2] * fall
            f = (j + 1) / n_points if moving[i] else 0.0
            point_distances(x, y, z, centers0[i], rotations0[i], types, sizes, gaps0)
            point_distances(x, y, z, centers1[i], rotations1[i], types, sizes, gaps1)
            deepest, deepest_part = np.inf, -1
            for n in range(n_parts):
                gap = (1 - f) * gaps0[n] + f * gaps1[n] - radius[i]
                if gap < deepest:
                    deepest, deepest_part = gap, n
            lowest = min(lowest, deepest)
            if deepest < 0 and not hit[i]:
                hit[i], part[i] = True, deepest_part
        min_gap[i] = lowest


def held_clearance(position: np.ndarray, velocity: np.ndarray, radius: np.ndarray,
                   center: np.ndarray, reach: float, pose: tuple[np.ndarray, np.ndarray],
                   shapes: PartShapes, n_points: int) -> np.ndarray:
    """Return (m,) m: how far each sphere's free flight from now would stay from the body
    held as it is (< 0: the sphere would hit it), +inf where it never comes near.

    ``position``, ``velocity`` (m, 3) m, m/s the spheres now, ``radius`` (m,) m; ``pose``
    the parts' centers (m, n, 3) m and rotations (m, n, 3, 3), or (n, 3) and (n, 3, 3)
    for one pose of all (broadcast). Only the stretch of the
    flight within ``reach`` m (plus the radius) horizontally of ``center`` (2,) m, the
    body's middle, and above the floor can touch the body: ``n_points`` points spread
    over it sample it (a coarse measure: it prices poses, it does not decide hits).
    """
    m = len(position)
    out = np.empty(m)
    lead = (m,)
    _held_clearance(rows(position, lead, 1), rows(velocity, lead, 1), rows(radius, lead, 0),
                    np.ascontiguousarray(center, dtype=np.float64), reach, n_points,
                    rows(pose[0], lead, 2), rows(pose[1], lead, 3), shapes.types,
                    shapes.sizes, -GRAVITY[2], out)
    return out


@numba.njit(cache=True, nogil=True)
def _held_clearance(position: np.ndarray, velocity: np.ndarray, radius: np.ndarray,
                    center: np.ndarray, reach: float, n_points: int, centers: np.ndarray,
                    rotations: np.ndarray, types: np.ndarray, sizes: np.ndarray, g: float,
                    out: np.ndarray) -> None:
    """Fill ``out`` (m,) for ``held_clearance``."""
    gaps = np.empty(centers.shape[1])
    for i in range(position.shape[0]):
        out[i] = np.inf
        r = reach + radius[i]
        rx, ry = position[i, 0] - center[0], position[i, 1] - center[1]
        vx, vy, vz = velocity[i, 0], velocity[i, 1], velocity[i, 2]
        vv = vx * vx + vy * vy
        t_floor = (vz + np.sqrt(vz * vz + 2 * g * max(position[i, 2] + radius[i], 0.0))) / g
        if vv < 1e-12:  # straight down: near the body only if above it already
            if rx * rx + ry * ry > r * r:
                continue
            t0, t1 = 0.0, t_floor
        else:
            closest = -(rx * vx + ry * vy) / vv
            miss2 = rx * rx + ry * ry - closest * closest * vv
            if miss2 > r * r:
                continue
            half = np.sqrt((r * r - miss2) / vv)
            t0, t1 = max(closest - half, 0.0), min(closest + half, t_floor)
        if t1 <= t0:
            continue
        for j in range(n_points):
            t = t0 + (t1 - t0) * j / max(n_points - 1, 1)
            point_distances(position[i, 0] + vx * t, position[i, 1] + vy * t,
                            position[i, 2] + vz * t - 0.5 * g * t * t, centers[i],
                            rotations[i], types, sizes, gaps)
            out[i] = min(out[i], gaps.min() - radius[i])


def ballistic_at(position: np.ndarray, velocity: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Return (..., k, 3) m: the free-flight positions from ``position``, ``velocity``
    (..., 3) m, m/s at times ``t`` (k,) or (..., k) s."""
    t = np.asarray(t)[..., None]
    return position[..., None, :] + velocity[..., None, :] * t + 0.5 * GRAVITY * t**2


def path_samples(max_speed: float, duration: float, spacing: float) -> int:
    """Return how many points along a path of ``max_speed`` × ``duration`` keep ``spacing``."""
    return max(1, int(np.ceil(max_speed * duration / spacing)))


@dataclass(frozen=True)
class SupportPolygon:
    """The convex hull of the feet's soles on the ground.

    ``vertices`` (m, 2) m counter-clockwise; ``center`` (2,) m its centroid; ``normals``
    (m, 2) the edges' outward unit normals and ``offsets`` (m,) m their lines' offsets.
    """

    vertices: np.ndarray
    center: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    @classmethod
    def from_vertices(cls, vertices: np.ndarray) -> SupportPolygon:
        """Return the polygon of counter-clockwise ``vertices`` (m, 2) m."""
        v, w = vertices, np.roll(vertices, -1, axis=0)
        cross = v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]
        center = ((v + w) * cross[:, None]).sum(axis=0) / (3 * cross.sum())
        edge = w - v
        normals = np.stack([edge[:, 1], -edge[:, 0]], axis=-1)
        normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
        return cls(vertices, center, normals, np.einsum("ej,ej->e", v, normals))

    @classmethod
    def from_description(cls, desc: Description) -> SupportPolygon:
        """Return the hull of the description's foot boxes on the ground."""
        corners = []
        for name in desc.feet:
            g = desc.body(name).geom
            assert g.half_size is not None
            for sx in (-1, 1):
                for sy in (-1, 1):
                    corners.append((g.center[0] + sx * g.half_size[0],
                                    g.center[1] + sy * g.half_size[1]))
        return cls.from_vertices(_convex_hull(np.array(corners)))

    def signed_margin(self, points: np.ndarray) -> np.ndarray:
        """Return (...,) m: distance from points (..., 2) to the boundary, positive inside.

        For a convex polygon the largest signed distance to an edge's line is the distance
        to the boundary inside, and a lower bound of it outside (exact off the corners).
        """
        return -np.max(points @ self.normals.T - self.offsets, axis=-1)


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Return the convex hull (m, 2) of points (n, 2), counter-clockwise (monotone chain)."""
    pts = sorted(map(tuple, np.round(points, 12)))

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])
