"""Rig descriptions load into validated objects; bad files fail naming file, field, fix."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from sim.description import ASSETS_DIR, DescriptionError, load_description


@pytest.mark.parametrize("name", ["rig", "human"])
def test_builtin_descriptions_load(name: str) -> None:
    desc = load_description(name)
    assert len(desc.joints) == 12
    assert desc.n_substeps * desc.physics_timestep == pytest.approx(desc.control_period)
    assert all(j.lower < 0 < j.upper or j.lower == 0 for j in desc.joints)
    assert desc.body("head").vulnerability == 1
    assert desc.body("left_foot").vulnerability == max(b.vulnerability for b in desc.bodies)


def test_human_is_175_m_tall() -> None:
    desc = load_description("human")
    top = max(b.geom.center[2] + b.geom.extent()[2] for b in desc.bodies)
    assert top == pytest.approx(1.75, abs=0.01)


def test_rig_joints_name_their_servos_and_convert_degrees() -> None:
    desc = load_description("rig")
    knee = desc.joint("left_knee")
    assert knee.servo == "XM540-W270"
    assert knee.upper == pytest.approx(math.radians(120))


def _mutated(tmp_path: Path, edit) -> Path:
    raw = yaml.safe_load((ASSETS_DIR / "rig.yaml").read_text())
    edit(raw)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _set_joint(raw: dict, name: str, key: str, value: object) -> None:
    next(j for j in raw["joints"] if j["name"] == name)[key] = value


def _set_body(raw: dict, name: str, key: str, value: object) -> None:
    next(b for b in raw["bodies"] if b["name"] == name)[key] = value


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda r: _set_joint(r, "left_knee", "range_deg", [90, 10]),
         r"joints\[1\] \(left_knee\)\.range_deg: min 90.0 >= max 10.0; make min < max"),
        (lambda r: _set_body(r, "head", "parent", "torso_nowhere"),
         r"\(head\)\.parent: unknown parent 'torso_nowhere'"),
        (lambda r: _set_body(r, "chest", "geom",
                             {"type": "box", "center": [0, 0, 0.7], "half_size": [0.1, -0.1, 0.1]}),
         r"\(chest\)\.geom\.half_size: negative or zero size"),
        (lambda r: next(b for b in r["bodies"] if b["name"] == "pelvis").pop("vulnerability"),
         r"\(pelvis\): missing rank 'vulnerability'; add 'vulnerability: N'"),
        (lambda r: r["joints"].append(dict(r["joints"][0])),
         r"joints\[12\] \(left_ankle_pitch\)\.name: duplicate name 'left_ankle_pitch'"),
        (lambda r: r["bodies"].append(dict(r["bodies"][3])),
         r"bodies\[15\] \(pelvis\)\.name: duplicate name 'pelvis'"),
        (lambda r: _set_joint(r, "neck_yaw", "body", "helmet"),
         r"\(neck_yaw\)\.body: unknown body 'helmet'"),
        (lambda r: r.update(control_period_s=0.015),
         r"control_period_s: 0.015 s is not a whole number of physics steps"),
        (lambda r: _set_joint(r, "neck_yaw", "max_speed_rad_s", "fast"),
         r"\(neck_yaw\)\.max_speed_rad_s: expected float, got 'fast'"),
        (lambda r: _set_joint(r, "neck_yaw", "no_load_speed_rad_s", 5.0),
         r"\(neck_yaw\)\.no_load_speed_rad_s: 5.0 is below max_speed_rad_s 5.4; give the "
         r"motor's no-load speed"),
        (lambda r: _set_joint(r, "neck_yaw", "gear", 3),
         r"\(neck_yaw\): unknown field\(s\) gear"),
        (lambda r: r["crouch_pose_deg"].update(left_knee=170),
         r"crouch_pose_deg\.left_knee: 170 deg is outside the joint range"),
        (lambda r: r.update(profile_speed_fraction=1.2),
         r"profile_speed_fraction: 1.2 is above 1; give the servos' Profile Velocity"),
        (lambda r: r.update(profile_speed_fraction=0),
         r"top level\.profile_speed_fraction: 0.0 must be > 0"),
        (lambda r: r.update(return_speed_fraction=1.5),
         r"return_speed_fraction: 1.5 is above 1; give the speed of the return to neutral"),
    ],
)
def test_bad_description_names_file_field_and_fix(tmp_path: Path, edit, expected: str) -> None:
    path = _mutated(tmp_path, edit)
    with pytest.raises(DescriptionError, match=expected) as info:
        load_description(path)
    assert str(path) in str(info.value)


def test_the_profile_speed_is_a_fraction_of_the_limit_one_without_it(tmp_path: Path) -> None:
    rig = load_description("rig")
    np.testing.assert_allclose(rig.profile_speed, 0.85 * rig.max_speed)
    bare = load_description(_mutated(tmp_path, lambda r: r.pop("profile_speed_fraction")))
    np.testing.assert_allclose(bare.profile_speed, rig.max_speed)


def test_the_waist_and_neck_return_slower_the_crouch_at_its_profile(tmp_path: Path) -> None:
    rig = load_description("rig")
    crouch = rig.crouch_pose != 0
    np.testing.assert_allclose(rig.return_speed[~crouch], 0.6 * rig.max_speed[~crouch])
    np.testing.assert_allclose(rig.return_speed[crouch], rig.profile_speed[crouch])
    # Without the key the return is the profile; it is never faster than the profile.
    bare = load_description(_mutated(tmp_path, lambda r: r.pop("return_speed_fraction")))
    np.testing.assert_allclose(bare.return_speed, rig.profile_speed)
    fast = load_description(_mutated(tmp_path, lambda r: r.update(return_speed_fraction=1)))
    np.testing.assert_allclose(fast.return_speed, rig.profile_speed)


def test_missing_file_names_the_choices(tmp_path: Path) -> None:
    with pytest.raises(DescriptionError, match="use one of rig, human"):
        load_description(tmp_path / "nope.yaml")
