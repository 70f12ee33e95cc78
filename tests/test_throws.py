"""Throws: ballistic launch, sampling that makes real threats, named throws, CSV files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.config import load_config
from sim.dodge import DODGED, HIT, DodgeTask
from sim.geometry import GRAVITY, ballistic_at, part_distances
from sim.throws import (
    Throw,
    ThrowFileError,
    ThrowSampler,
    _near_window,
    first_hits,
    load_scenarios,
    parse_named_throw,
    read_throws,
    solve_launch,
    write_throws,
)
from sim.twin import Twin


def test_solved_launch_passes_through_the_target() -> None:
    start, target = np.array([2.0, 0.5, 1.0]), np.array([0.0, 0.0, 0.8])
    v = solve_launch(start, target, 6.0)
    assert np.linalg.norm(v) == pytest.approx(6.0)
    t = (target[0] - start[0]) / v[0]
    np.testing.assert_allclose(start + v * t + 0.5 * GRAVITY * t * t, target, atol=1e-9)
    assert np.isnan(solve_launch(start, target, 1.0)).all()  # too slow to get there


def test_sampled_throws_hit_their_part_or_miss_as_drawn_with_the_body_held_still(
        rig: Twin) -> None:
    """At least 99% of sampled throws hit the part they are labelled with, in the physics
    twin, and the near misses (no target) pass the still body untouched."""
    config = load_config("rig")
    n = 200
    task = DodgeTask(rig, config, n)
    task.seed(list(range(n)))
    task.reset(np.arange(n))
    outcome = np.zeros(n, dtype=int)
    part = np.full(n, -1)
    for _ in range(task.max_steps):
        r = task.step(np.zeros((n, 7)))
        new = (outcome == 0) & (r.terminated | r.truncated)
        outcome[new], part[new] = r.outcome[new], r.hit_part[new]
        if (outcome > 0).all():
            break
    targets = [t.target for t in task.throws]  # type: ignore[union-attr]
    miss = np.array([not t for t in targets])
    aimed = np.array([rig.part_index(t) if t else -1 for t in targets])
    assert 0 < miss.sum() < n // 3
    assert np.mean(((outcome == HIT) & (part == aimed))[~miss]) >= 0.99
    assert (outcome[miss] == DODGED).all()


def test_sampler_is_deterministic_and_covers_the_sides(rig: Twin) -> None:
    sampler = ThrowSampler(load_config("rig").throws, rig.shapes)
    a = sampler.sample_many(np.random.default_rng(7), 60)
    b = sampler.sample_many(np.random.default_rng(7), 60)
    assert a == b
    assert {t.side for t in a} == {"left", "right", "front"}
    assert {t.target for t in a} <= {"", *load_config("rig").throws.target_parts}


def test_a_fast_sphere_does_not_tunnel_through_a_thin_part(rig: Twin) -> None:
    """A 25 m/s sphere at the forearm (5.6 cm thick) moves 50 cm per control step."""
    config = load_config("rig")
    task = DodgeTask(rig, config, 1)
    aim = np.array(rig.desc.body("left_forearm").geom.center)
    start = aim + [3.0, 0.0, 0.0]
    throw = Throw(tuple(start), tuple(solve_launch(start, aim, 25.0)), 0.04)
    task.reset(np.array([0]), [throw])
    task.launch_step[:] = 0
    for _ in range(20):
        r = task.step(np.zeros((1, 7)))
        if r.terminated[0]:
            break
    assert r.outcome[0] == HIT
    assert rig.shapes.names[r.hit_part[0]] == "left_forearm"


@pytest.mark.parametrize("name", ["rig", "human"])
def test_every_paper_scenario_has_a_named_throw_that_reaches_its_part(name: str) -> None:
    twin = Twin(name)
    sampler = ThrowSampler(load_config(name).throws, twin.shapes)
    scenarios = load_scenarios()
    assert len(scenarios) == 17 and scenarios[-1].side == "left"
    for s in scenarios:
        throw = sampler.named(s.part, s.side)
        assert throw.target == s.part


def test_parse_named_throw() -> None:
    assert parse_named_throw("head:left") == ("head", "left")
    with pytest.raises(ValueError, match="PART:SIDE"):
        parse_named_throw("head:up")


def test_throw_csv_round_trip(tmp_path: Path, rig: Twin) -> None:
    throws = ThrowSampler(load_config("rig").throws, rig.shapes).sample_many(
        np.random.default_rng(1), 5)
    path = tmp_path / "throws.csv"
    write_throws(path, throws)
    assert path.read_text().splitlines()[0] == "x,y,z,vx,vy,vz,radius"
    back = read_throws(path)
    for a, b in zip(throws, back, strict=True):
        np.testing.assert_allclose(a.as_row(), b.as_row(), rtol=1e-8)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("x,y,z\n1,2,3\n", r":1: header must be x,y,z,vx,vy,vz,radius"),
        ("x,y,z,vx,vy,vz,radius\n1,2,3,4,5,6,0.1\n1,2,3\n", r":3: expected 7 values, got 3"),
        ("x,y,z,vx,vy,vz,radius\n1,2,oops,4,5,6,0.1\n", r":2: not a number"),
        ("x,y,z,vx,vy,vz,radius\n1,2,3,4,5,nan,0.1\n", r":2: values must be finite"),
        ("x,y,z,vx,vy,vz,radius\n1,2,3,4,5,6,-1\n", r":2: radius -1.0 must be > 0"),
        ("x,y,z,vx,vy,vz,radius\n", r"no throws after the header"),
    ],
)
def test_malformed_throw_file_names_the_line(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ThrowFileError, match=message):
        read_throws(path)


def test_compiled_still_body_checks_match_the_path_checked_point_by_point(rig: Twin) -> None:
    # first_hits and still_clearance walk each path in compiled code; here the same 64
    # points of every path are measured at once with part_distances and reduced plainly.
    rng = np.random.default_rng(5)
    shapes, m = rig.shapes, 2000
    aim = shapes.neutral_centers[rng.integers(len(shapes.names), size=m)]
    aim[: m // 4, 1] += rng.choice([-0.6, 0.6], m // 4)  # a quarter aimed beside the body
    position = aim + rng.normal(scale=1.0, size=(m, 3)) * [1.0, 1.0, 0.3] + [2.0, 0.0, 0.0]
    duration = rng.uniform(0.3, 1.2, m)
    velocity = (aim - position - 0.5 * GRAVITY * duration[:, None] ** 2) / duration[:, None]
    radius = rng.uniform(0.03, 0.12, m)
    still = rig.still_pose
    pose = (still.part_centers, still.part_rotations)
    end = ballistic_at(position, velocity, duration[:, None])[:, 0]
    start, _ = _near_window(position, velocity, end, shapes.reach_from(end) + radius,
                            duration, after=False)
    t = start[:, None] + (duration - start)[:, None] * np.linspace(0.0, 1.0, 64)
    gaps = part_distances(ballistic_at(position, velocity, t), *pose, shapes) - radius[:, None,
                                                                                       None]
    touching = (gaps < 0).any(axis=2)
    first = np.argmax(touching, axis=1)
    part = np.argmin(gaps[np.arange(m), first], axis=1)
    closest = np.where(np.arange(64)[None, :, None] <= first[:, None, None], gaps,
                       np.inf).min(axis=1)
    closest[np.arange(m), part] = np.inf
    expected = np.where(touching.any(axis=1), np.where(closest.min(axis=1) >= 0.01, part, -2),
                        -1)
    hits = first_hits(position, velocity, radius, duration, shapes, pose, margin=0.01)
    assert (expected >= 0).sum() > 100 and (expected == -2).sum() > 10 and (expected == -1).any()
    np.testing.assert_array_equal(hits, expected)
