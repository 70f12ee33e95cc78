"""Closed loop whatever the flight time: lobs at the head, and a lob that clears it.

The planner is the reference: it dodges a 1.2 s lob from every side (from the sides with a
crouch and a full waist pitch, refused while it checked its balance for a damped servo)
and does not move for one that clears the head. The shipped rig policy dodges a 0.8 s lob
from every side and a 1.2 s one from the front, held until the sphere comes, but crouches
under a 1.2 s one from the sides into its path and takes it on the pelvis
(hil/policies/MODEL_CARD.md): that is marked as a known failure, which fails the run once
it passes, so that the mark goes when it is met.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.config import load_config
from sim.evaluate import ThrowResult, run_throws
from sim.policy import load_policy
from sim.resources import shipped
from sim.throws import Throw, launch_velocity
from sim.twin import Twin

SIDES_DEG = {"front": 0.0, "left": 60.0, "right": -60.0}


@pytest.fixture(scope="module")
def rig() -> Twin:
    return Twin("rig")


def _lob(twin: Twin, azimuth_deg: float, flight_s: float, above_m: float = 0.0) -> Throw:
    """Return a throw launched 2.5 m from the head's centre, at its height, on an arc that
    reaches it (or ``above_m`` above it) after ``flight_s`` s."""
    aim = np.array(twin.desc.body("head").geom.center) + [0.0, 0.0, above_m]
    azimuth = np.radians(azimuth_deg)
    start = aim + [2.5 * np.cos(azimuth), 2.5 * np.sin(azimuth), 0.0]
    return Throw(tuple(start), tuple(launch_velocity(start, aim, np.array(flight_s))), 0.05,
                 target="head")


def _run(twin: Twin, policy: str, throws: list[Throw]) -> list[ThrowResult]:
    if policy.endswith(".onnx"):
        policy = str(shipped("hil", "policies", policy))
    return run_throws(twin, load_config(twin.desc.name), load_policy(policy, twin.desc),
                      throws, nthread=1)


def test_every_lob_would_hit_the_still_head(rig: Twin) -> None:
    lobs = [_lob(rig, azimuth, 1.2) for azimuth in SIDES_DEG.values()]
    assert [r.outcome for r in _run(rig, "still", lobs)] == ["hit"] * 3


@pytest.mark.parametrize("side", list(SIDES_DEG))
def test_the_planner_dodges_a_lob_at_the_head_and_holds_it(rig: Twin, side: str) -> None:
    (result,) = _run(rig, "planner", [_lob(rig, SIDES_DEG[side], 1.2)])
    assert result.outcome == "dodged"
    assert result.time_to_closest_s > 1.0  # held until the sphere came


def test_the_shipped_policy_dodges_a_shorter_lob_from_every_side(rig: Twin) -> None:
    lobs = [_lob(rig, azimuth, 0.8) for azimuth in SIDES_DEG.values()]
    results = _run(rig, "rig.onnx", lobs)
    assert [r.outcome for r in results] == ["dodged"] * 3
    assert min(r.time_to_closest_s for r in results) > 0.7  # held until the sphere came


def test_the_shipped_policy_holds_its_dodge_of_a_lob_from_the_front(rig: Twin) -> None:
    (result,) = _run(rig, "rig.onnx", [_lob(rig, SIDES_DEG["front"], 1.2)])
    assert result.outcome == "dodged"
    # Dodged at the head when the sphere got there, not by an early duck and a return.
    assert result.time_to_closest_s > 1.0


@pytest.mark.xfail(strict=True, reason="the shipped rig policy takes a 1.2 s lob from the "
                   "side on the pelvis (MODEL_CARD.md)")
def test_the_shipped_policy_dodges_a_lob_from_either_side(rig: Twin) -> None:
    lobs = [_lob(rig, SIDES_DEG[side], 1.2) for side in ("left", "right")]
    assert [r.outcome for r in _run(rig, "rig.onnx", lobs)] == ["dodged"] * 2


@pytest.mark.parametrize("policy", ["planner", "rig.onnx"])
def test_a_lob_that_clears_the_head_moves_nothing(rig: Twin, policy: str) -> None:
    over = _lob(rig, SIDES_DEG["front"], 1.0, above_m=0.45)
    assert [r.outcome for r in _run(rig, "still", [over])] == ["dodged"]
    (result,) = _run(rig, policy, [over])
    assert result.outcome == "dodged"
    assert result.peak_excursion_rad < np.radians(3.0)
