"""Held-out throw families: deterministic, within their parameters, and real threats (or
real near misses) to the still body in the physics twin."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import throw_families as tf
from sim.config import load_config
from sim.evaluate import groups, run_throws, summarize
from sim.policy import StillPolicy
from sim.throws import Throw
from sim.twin import Twin

HITTING = ("aim", "grid", "toss")


def _body(twin: Twin) -> tf.Body:
    return tf.twin_body(twin, load_config(twin.desc.name).episode.pass_clearance_m)


def _arrays(throws: list[Throw]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.array([t.position for t in throws]), np.array([t.velocity for t in throws]),
            np.array([t.radius for t in throws]))


@pytest.mark.parametrize("family", tf.FAMILIES)
def test_families_are_deterministic_and_their_first_throws_do_not_depend_on_n(
        rig: Twin, family: str) -> None:
    body = _body(rig)
    forty = tf.family_throws(family, 40, 3, body)
    assert forty == tf.family_throws(family, 40, 3, body)
    assert tf.family_throws(family, 15, 3, body) == forty[:15]
    assert tf.family_throws(family, 15, 4, body) != forty[:15]


def test_families_differ_from_each_other(rig: Twin) -> None:
    body = _body(rig)
    firsts = {tf.family_throws(f, 1, 3, body)[0] for f in tf.FAMILIES}
    assert len(firsts) == len(tf.FAMILIES)


@pytest.mark.parametrize("description", ["rig", "human"])
@pytest.mark.parametrize("family", HITTING)
def test_every_kept_throw_hits_the_still_body_in_the_twin(
        rig: Twin, human: Twin, description: str, family: str) -> None:
    twin = rig if description == "rig" else human
    throws = tf.family_throws(family, 32, 11, _body(twin))
    results = run_throws(twin, load_config(description), StillPolicy(), throws, nthread=1)
    assert [r.outcome for r in results] == ["hit"] * len(throws)
    agree = sum(r.hit_part == t.target for r, t in zip(results, throws, strict=True))
    assert agree >= len(throws) - 2  # the part hit first, as the twin integrates the path


@pytest.mark.parametrize("description", ["rig", "human"])
def test_near_misses_clear_the_still_body_by_5_to_30_cm_scaled(
        rig: Twin, human: Twin, description: str) -> None:
    twin = rig if description == "rig" else human
    body = _body(twin)
    throws = tf.family_throws("near", 32, 11, body)
    paths = tf.still_paths(*_arrays(throws), body)
    s = body.scale
    assert (paths.part == -1).all()
    assert (paths.min_gap_m >= 0.05 * s).all() and (paths.min_gap_m <= 0.30 * s).all()
    results = run_throws(twin, load_config(description), StillPolicy(), throws, nthread=1)
    assert [r.outcome for r in results] == ["dodged"] * len(throws)
    assert min(r.clearance_m for r in results) >= 0.05 * s - 0.002
    summary = summarize(results, twin)
    assert summary["near_misses"] == len(throws) and summary["needless_motion_rate"] == 0.0


@pytest.mark.parametrize("family", tf.FAMILIES)
def test_throws_stay_within_the_familys_parameters(rig: Twin, human: Twin,
                                                   family: str) -> None:
    for twin in (rig, human):
        body = _body(twin)
        s = body.scale
        throws = tf.family_throws(family, 60, 5, body)
        pos, vel, radius = _arrays(throws)
        assert ((radius >= 0.03 * s) & (radius <= 0.12 * s)).all()
        horizontal = np.hypot(pos[:, 0], pos[:, 1])
        azimuth = np.degrees(np.arctan2(pos[:, 1], pos[:, 0]))
        paths = tf.still_paths(pos, vel, radius, body)
        if family in ("aim", "near"):
            assert ((horizontal >= 1.5 * s - 1e-9) & (horizontal <= 4.0 * s + 1e-9)).all()
            assert (np.abs(azimuth) <= 90 + 1e-9).all()
            assert ((pos[:, 2] >= 0.2 * s) & (pos[:, 2] <= 2.0 * s)).all()
        if family == "grid":
            for value, grid in ((horizontal / s, tf.GRID_DISTANCES_M),
                                (azimuth, tf.GRID_AZIMUTHS_DEG), (pos[:, 2] / s,
                                                                  tf.GRID_HEIGHTS_M)):
                assert np.isclose(value[:, None], np.array(grid)[None, :]).any(axis=1).all()
        if family == "toss":  # a person's hand: underarm from hip height, overarm above
            assert (pos[:, 2] >= 0.82 * 1.55 - 0.38 * 1.55 * math.sin(math.radians(60))
                    - 1e-9).all()
            assert (pos[:, 2] <= 0.82 * 1.9 + 0.38 * 1.9 + 1e-9).all()
            speed = np.linalg.norm(vel, axis=1)
            assert (speed <= 15.0 * 1.2).all()
        if family != "near":
            assert (paths.part >= 0).all() and (paths.time_s <= 1.5).all()
            assert (paths.min_gap_m <= -0.01 * s).all()
        assert all(t.target in twin.shapes.names for t in throws)
        assert {t.side for t in throws} <= {"left", "right", "front"}


def test_families_aim_at_every_kind_of_part_and_come_from_every_side(rig: Twin) -> None:
    throws = tf.family_throws("aim", 300, 1, _body(rig))
    targets = {t.target for t in throws}
    assert {"head", "chest", "left_shoulder", "pelvis"} <= targets
    assert len(targets) >= 10
    assert {t.side for t in throws} == {"left", "right", "front"}
    times = tf.still_paths(*_arrays(throws), _body(rig)).time_s
    assert times.min() < 0.45 and times.max() > 1.0  # flat throws and lobs


def test_still_path_of_a_level_throw_at_the_head(rig: Twin) -> None:
    body = tf.Body(rig.shapes, rig.still_pose.part_centers, rig.still_pose.part_rotations,
                   np.asarray(rig.still_pose.com), 0.25)  # the ideal arc
    head = rig.shapes.index("head")
    c = body.centers[head]
    # launched 2 m in front of the head's centre, aimed to pass through it in 0.5 s
    start = c + [2.0, 0.0, 0.0]
    velocity = tf.velocity_for_time(start[None], c[None], np.array([0.5]))
    paths = tf.still_paths(start[None], velocity, np.array([0.05]), body)
    assert paths.part[0] == head
    # touches when the sphere's centre first comes within 0.07 + 0.05 m of the head's
    t = np.linspace(0.0, 0.5, 50_001)
    centre = start + velocity[0] * t[:, None] + 0.5 * np.array([0, 0, -9.81]) * t[:, None] ** 2
    touch = t[np.argmax(np.linalg.norm(centre - c, axis=1) < 0.12)]
    assert paths.time_s[0] == pytest.approx(touch, abs=0.0011)
    assert paths.min_gap_m[0] == pytest.approx(-0.12, abs=0.002)


def test_sides_are_seen_from_the_body() -> None:
    pos = np.array([[2.0, 0.0, 1.0], [1.0, 1.1, 1.0], [1.0, -1.1, 1.0], [0.0, 3.0, 1.0]])
    assert tf.side_of(pos) == ["front", "left", "right", "left"]


def test_group_counts_add_up(rig: Twin) -> None:
    body = _body(rig)
    throws = tf.family_throws("toss", 40, 2, body) + tf.family_throws("near", 10, 2, body)
    results = run_throws(rig, load_config("rig"), StillPolicy(), throws, nthread=1)
    g = groups(results)
    for kind in ("part", "side", "flight time"):
        hits = [v for k, v in g[kind].items() if not k.endswith("(near miss)")]
        near = [v for k, v in g[kind].items() if k.endswith("(near miss)")]
        assert sum(v["throws"] for v in hits) == 40
        assert sum(v["dodged"] for v in hits) == 0
        assert sum(v["throws"] for v in near) == 10
        assert sum(v["moved"] for v in near) == 0
    upper = g["upper body"]["upper body"]["throws"]
    assert upper == sum(t.target in tf.UPPER_BODY for t in throws[:40])


def test_unknown_family_and_bad_n_are_refused(rig: Twin) -> None:
    with pytest.raises(ValueError, match="unknown throw family 'lob'"):
        tf.family_throws("lob", 10, 1, _body(rig))
    with pytest.raises(ValueError, match="at least 1"):
        tf.family_throws("aim", 0, 1, _body(rig))


@pytest.mark.parametrize("description", ["rig", "human"])
def test_the_still_paths_pass_rule_uses_the_dodge_tasks_reach(rig: Twin, human: Twin,
                                                             description: str) -> None:
    from sim.dodge import DodgeTask

    twin = rig if description == "rig" else human
    task = DodgeTask(twin, load_config(description), 1)
    assert tf.twin_body(twin, 0.25).reach_xy_m == task.reach_xy
