"""Sphere-to-part distances and the support polygon, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from sim.config import load_config
from sim.geometry import (
    BOX,
    CAPSULE,
    GRAVITY,
    SPHERE,
    PartShapes,
    SupportPolygon,
    ballistic_at,
    held_clearance,
    part_distances,
    path_samples,
    swept_contact,
)
from sim.throws import ThrowSampler


def _shapes() -> PartShapes:
    return PartShapes(
        names=("box", "ball", "rod"),
        types=np.array([BOX, SPHERE, CAPSULE]),
        sizes=np.array([[0.1, 0.2, 0.3], [0.05, 0, 0], [0.02, 0.1, 0]]),
        neutral_centers=np.zeros((3, 3)),
        vulnerability=np.array([1, 2, 3]),
    )


def test_distances_to_box_sphere_capsule() -> None:
    shapes = _shapes()
    centers = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    eye = np.broadcast_to(np.eye(3), (3, 3, 3))
    points = np.array([[0.4, 0, 0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [0, 1.0, 0.3]])
    d = part_distances(points, centers, eye, shapes)
    assert d[0, 0] == pytest.approx(0.3)             # off the box's +x face
    assert d[1, 0] == pytest.approx(-0.1)            # inside: to the nearest face
    assert d[2, 1] == pytest.approx(0.45)            # above the sphere
    assert d[3, 2] == pytest.approx(0.2 - 0.02)      # past the capsule's end cap
    assert d[0, 1] == pytest.approx(0.6 - 0.05)


def test_rotated_part_is_measured_in_its_frame() -> None:
    shapes = _shapes()
    # Rod turned to lie along x: a point 0.11 m along x touches its cap region.
    rz = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=float)  # local z -> world x
    rotations = np.stack([np.eye(3), np.eye(3), rz])
    d = part_distances(np.array([[0.11, 0.0, 0.0]]), np.zeros((3, 3)), rotations, shapes)
    assert d[0, 2] == pytest.approx(0.01 - 0.02)


def _one_distance(point: np.ndarray, center: np.ndarray, rotation: np.ndarray, kind: int,
                  size: np.ndarray) -> float:
    """The distance from one point to one part, written out plainly."""
    x, y, z = rotation.T @ (point - center)
    if kind == SPHERE:
        return float(np.sqrt(x * x + y * y + z * z) - size[0])
    if kind == CAPSULE:
        on_axis = min(max(z, -size[1]), size[1])
        return float(np.sqrt(x * x + y * y + (z - on_axis) ** 2) - size[0])
    q = np.abs([x, y, z]) - size
    return float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0))


@pytest.mark.parametrize("n_points", [1, 7])
def test_batched_distances_match_one_at_a_time_for_parts_in_any_order(n_points: int) -> None:
    # Shapes interleaved (the code groups them by shape internally), rotated at random,
    # over two leading dimensions: every entry equals the plain one-point computation.
    rng = np.random.default_rng(4)
    types = np.array([CAPSULE, BOX, SPHERE, BOX, CAPSULE])
    shapes = PartShapes(names=tuple("abcde"), types=types,
                        sizes=np.array([[0.02, 0.1, 0], [0.1, 0.2, 0.3], [0.05, 0, 0],
                                        [0.04, 0.02, 0.1], [0.03, 0.05, 0]]),
                        neutral_centers=np.zeros((5, 3)), vulnerability=np.ones(5, int))
    centers = rng.normal(scale=0.2, size=(2, 3, 5, 3))
    rotations = np.linalg.qr(rng.normal(size=(2, 3, 5, 3, 3)))[0]
    points = rng.normal(scale=0.3, size=(3, n_points, 3))  # broadcast over the first axis
    d = part_distances(points, centers, rotations, shapes)
    assert d.shape == (2, 3, n_points, 5)
    for a, b, k, j in np.ndindex(d.shape):
        assert d[a, b, k, j] == pytest.approx(_one_distance(
            points[b, k], centers[a, b, j], rotations[a, b, j], types[j], shapes.sizes[j]),
            abs=1e-12)
    aligned = part_distances(points, centers[0], None, shapes)
    np.testing.assert_allclose(
        aligned, part_distances(points, centers[0], np.broadcast_to(np.eye(3), (3, 5, 3, 3)),
                                shapes), atol=1e-12)


def test_swept_contact_matches_the_path_checked_point_by_point(rig) -> None:
    # Thousands of random spheres (up to 25 m/s, some inside the body) against two random
    # poses of the rig's parts each: the first touching point, its deepest part and the
    # smallest gap equal those of every path point measured with part_distances, the
    # distances blended from the start pose to the end pose where the body moves.
    rng = np.random.default_rng(11)
    shapes, m = rig.shapes, 3000
    n = len(shapes.names)
    poses = [(shapes.neutral_centers + rng.normal(scale=0.03, size=(m, n, 3)),
              np.linalg.qr(np.eye(3) + rng.normal(scale=0.2, size=(m, n, 3, 3)))[0])
             for _ in range(2)]
    position = shapes.neutral_centers[rng.integers(n, size=m)] + rng.normal(scale=0.15,
                                                                            size=(m, 3))
    velocity = rng.normal(size=(m, 3))
    velocity *= rng.uniform(0.5, 25.0, (m, 1)) / np.linalg.norm(velocity, axis=1,
                                                                keepdims=True)
    radius, moving = rng.uniform(0.03, 0.12, m), rng.random(m) < 0.8
    dt = 0.02
    n_path = path_samples(25.0 + 9.81 * dt, dt, 0.01)
    hit, part, min_gap = swept_contact(position, velocity, dt, n_path, poses[0], poses[1],
                                       moving, radius, shapes)
    points = ballistic_at(position, velocity, dt * np.arange(1, n_path + 1) / n_path)
    d0 = part_distances(points, *poses[0], shapes)
    d1 = part_distances(points, *poses[1], shapes)
    f = (np.arange(1, n_path + 1) / n_path)[None, :, None] * moving[:, None, None]
    gaps = (1 - f) * d0 + f * d1 - radius[:, None, None]
    touching = (gaps < 0).any(axis=2)
    first = np.argmax(touching, axis=1)
    expected_part = np.where(touching.any(axis=1),
                             np.argmin(gaps[np.arange(m), first], axis=1), -1)
    assert 0.2 < hit.mean() < 0.8  # both outcomes well represented
    np.testing.assert_array_equal(hit, touching.any(axis=1))
    np.testing.assert_array_equal(part, expected_part)
    np.testing.assert_allclose(min_gap, gaps.min(axis=(1, 2)), atol=1e-12)


def test_held_clearance_matches_the_whole_flight_checked_densely(rig) -> None:
    # Envelope throws, hitting and near misses, against random poses of the rig: the
    # clearance of the path's stretch near the body, at 32 points, is within a few cm of
    # the smallest gap along the whole flight to the floor at 4,000 points (never below
    # it: its points lie on the same path), wherever that gap is small enough to matter.
    rng = np.random.default_rng(5)
    sampler = ThrowSampler(load_config("rig").throws, rig.shapes)
    throws = sampler.sample_many(rng, 400)
    position = np.array([t.position for t in throws])
    velocity = np.array([t.velocity for t in throws])
    radius = np.array([t.radius for t in throws])
    poses = [rig.pose(rng.uniform(rig.desc.lower, rig.desc.upper) * rng.random())
             for _ in throws]
    centers = np.stack([p.part_centers for p in poses])
    rotations = np.stack([p.part_rotations for p in poses])
    reach = float(np.abs(rig.shapes.neutral_centers[:, :2]).max() + 0.6)
    got = held_clearance(position, velocity, radius, rig.polygon.center, reach,
                         (centers, rotations), rig.shapes, 32)
    t_floor = (velocity[:, 2] + np.sqrt(velocity[:, 2] ** 2 + 2 * 9.81 * (
        position[:, 2] + radius))) / 9.81
    t = t_floor[:, None] * np.linspace(0, 1, 4000)[None]
    points = position[:, None] + velocity[:, None] * t[..., None] + 0.5 * GRAVITY * t[
        ..., None] ** 2
    dense = (part_distances(points, centers, rotations, rig.shapes).min(axis=(1, 2))
             - radius)
    near = dense < 0.2
    assert near.mean() > 0.8 and (dense < 0).mean() > 0.3 and (dense > 0.02).any()
    assert (got[near] >= dense[near] - 1e-3).all()
    # Within a few cm where a decision turns on it; deeper inside a part the points' spacing
    # only misjudges how deep (a lob at the head: -5.7 cm for -10.5), and both say a hit.
    shallow = near & (dense > -0.05)
    assert np.abs(got[shallow] - dense[shallow]).max() < 0.04
    assert np.median(np.abs(got[near] - dense[near])) < 0.01
    assert (np.sign(got) == np.sign(dense))[np.abs(dense) > 0.04].all()


def test_support_polygon_margin() -> None:
    square = SupportPolygon.from_vertices(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float))
    np.testing.assert_allclose(square.center, [0.5, 0.5])
    margins = square.signed_margin(np.array([[0.5, 0.5], [0.9, 0.5], [1.2, 0.5]]))
    np.testing.assert_allclose(margins, [0.5, 0.1, -0.2])


def test_rig_support_polygon_spans_both_feet(rig) -> None:
    v = rig.polygon.vertices
    assert v[:, 1].max() == pytest.approx(0.105) and v[:, 1].min() == pytest.approx(-0.105)
    assert rig.polygon.signed_margin(np.zeros(2)) > 0.05
