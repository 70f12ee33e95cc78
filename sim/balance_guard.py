"""The balance guard: the body stops where it is when its centre of mass heads out of the feet.

The task's fall is the centre of mass leaving the support polygon (``sim.step_outcome``).
The planner checks each pose's way there and back from the still body (for a heavier body
too; for servos twice as damped no longer, since the guard: ``sim.planner``,
``BALANCE_VARIANTS``); a learned policy's motion is checked by nothing. A student of the
planner pitches the waist forward before it crouches, and under twice the damping its knees
lag the crouch's other joints: the centre of mass runs forward out of the feet within the
half second of a dodge. The human's policy falls so too, standing up from a crouch leaning
back on its way to neutral. So every tick, whoever commands the body (a policy, the neutral
hold, the way back to neutral), the guard extrapolates the margin of the centre of mass inside
the polygon from its last two measurements, ``GUARD_LOOKAHEAD_S`` ahead; where it is
shrinking and would be under ``GUARD_MARGIN_M`` by then, the targets become the last command
sent, so the servos' setpoints stop where they are instead of carrying the body on. In
training, in evaluation and on the rig alike, after the threat gate and the neutral hold
(``ActionMap.hold_neutral``).

Measured on the development throws (``--random 600 --seed 7``), guard against none: the
planner's DAgger students fell on 45 (the recipe's) and 60 (a fresh actor each round) of
them at twice the damping, on none guarded (20.3% -> 21.7% and 21.5% -> 22.7% dodged;
clean 22.7% -> 23.0% and 25.7% -> 24.7%); a joint classifier over the planner's poses
fitted on the same rounds, 20 -> 0 (27.0% -> 28.0%; clean 28.8% -> 29.0%). The human's
policy fell on 17 throws over the robustness matrix, on 5 guarded (at twice the damping 3
-> 0, kp x1.3 3 -> 0, a 30 Hz tracker with 20 mm 3 -> 1), dodging as many or more under
every change; the rig's policy fell on none either way and dodged within a throw or two of
the same. Tried first at the policy's output, which cannot guard the way
back to neutral: holding the waist and neck alone left the student's 60 falls (the crouch
going on carries the centre of mass forward too); holding every joint at its measured angle
with no lookahead, 32, at 3 cm 19; with the 0.1 s lookahead at 1-2 cm, 1-2. Targets at the
measured angles rather than the last command let the joints sag under gravity tick after
tick (the student fell on 221 of the 600 clean throws). Targets latched at the angles
measured when the guard first holds (the joints stop sooner than at the last command, which
runs ahead of them) fell as often on the human's development throws: its policy 5 at mass
x1.2 against 2, 0 at twice the damping and at 30 Hz with 20 mm against 0 and 1; its
planner 2 and 5 at 60 Hz with 10 mm and at 30 Hz with 20 mm against 1 and 9 (12 falls
against 13; not kept: the last command needs no state). What the guard
cannot stop is a sag: a heavier body whose knees and ankles give under it while every
target holds, which only a motion back over the feet would save. It costs about 30 us a
step of 256 simulations (a training step takes about 26 ms).
"""

from __future__ import annotations

import numpy as np

GUARD_MARGIN_M = 0.02
"""The margin, m, of the centre of mass inside the support polygon that the guard keeps."""
GUARD_LOOKAHEAD_S = 0.1
"""How far ahead, s, the margin's last change is extrapolated by default: about how long
the servos take to brake from a dodge's speed. A task config sets its own
(``episode.guard_lookahead_s``: a rig whose servos brake more slowly wants more); both
shipped ones keep 0.1. At 0.2 s (the development throws) the rig's planner dodged 32.5%
clean rather than 34.8% and the rig's students a point fewer; the human's planner fell on
3 over the robustness matrix rather than 10 (2 rather than 9 at 30 Hz with 20 mm) but
dodged a point fewer clean and under most changes (46.2% against 47.2%), and the human's
policy fell on 7 rather than 5, dodging 0.2-0.7 points fewer under most changes."""


def guard_targets(targets: np.ndarray, hold: np.ndarray, margin: np.ndarray,
                  previous_margin: np.ndarray, dt: float,
                  lookahead_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the guarded targets (..., n) rad and which rows (...,) bool were guarded.

    ``targets`` (..., n) rad are the joint targets of the tick; ``hold`` (..., n) rad the
    targets that stop the body where it is (a non-finite one keeps its target); ``margin`` and
    ``previous_margin`` (...,) m the centre of mass's margin inside the support polygon now
    and one tick of ``dt`` s before (non-finite: not guarded); ``lookahead_s`` s how far
    ahead the margin's change is extrapolated (the task config's ``guard_lookahead_s``).
    """
    change = np.asarray(margin) - np.asarray(previous_margin)
    ahead = margin + change * (lookahead_s / dt)
    guarded = (change < 0) & (ahead < GUARD_MARGIN_M)
    held = np.where(np.isfinite(hold), hold, targets)
    return np.where(guarded[..., None], held, targets), guarded
