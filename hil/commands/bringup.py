"""Rig bring-up subcommands: ``calibrate``, ``jog``, ``identify`` (docs/rig.md walks through them).

The logic lives in ``hil.calibration``, ``hil.jog`` and ``hil.identify``; this module only
prompts, prints and maps errors to one line.
"""

from __future__ import annotations

import argparse
import itertools
import math
import select
import sys
import termios
import time
import tty
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from dynamixel_sdk import PortHandler

from hil.backend import ExitBehaviour, ExitConfig, guarded
from hil.backends.dynamixel import DynamixelBackend
from hil.calibration import ENDS, Calibration, CalibrationError, CalibrationPlan, save_servo_file
from hil.cli_types import finite_float, positive_float, unit_fraction
from hil.commands import CommandError
from hil.commands.bus import _load
from hil.dynamixel.bus import DynamixelBus
from hil.dynamixel.config import DEFAULT_BUS_FILE, FirmwareConfig
from hil.dynamixel.errors import DynamixelError
from hil.identify import (
    Perturbation,
    capture,
    excitation_groups,
    group_named,
    sim_rig,
    write_report,
)
from hil.jog import JOG_VELOCITY_SCALE, Jog, jog_limits, telemetry
from hil.safety import SafetyConfig, SafetyLimits, StartPoseError
from sim.identify import PARAMETERS, fit_all

# no_load_speed is held at the data sheet's: until the torque saturates it enters the
# motion only with kv (both damp the joint), so the two cannot be told apart there.
DEFAULT_FREE = ("kp", "kv", "armature", "friction", "max_torque", "delay")

# What each end of a joint means on the rig (the sign conventions of sim/assets/rig.yaml).
_END_WORDS = {
    "yaw": ("turned to the rig's right", "turned to the rig's left"),
    "roll": ("leaning to the rig's left", "leaning to the rig's right"),
    "pitch": ("bent back (extended)", "bent forward (flexed)"),
    "knee": ("straight (extended)", "bent (flexed)"),
}


def register(subparsers: Any) -> None:
    """Add this group's subcommands to ``subparsers``."""
    p = subparsers.add_parser(
        "calibrate",
        help="find each servo's direction and zero from the rig moved by hand; write them",
    )
    _add_bus_arguments(p)
    p.set_defaults(func=_calibrate)

    p = subparsers.add_parser(
        "jog", help="move one joint at a time, slowly, inside its soft limits (keys or --to)"
    )
    _add_bus_arguments(p)
    p.add_argument("--joint", help="the joint to move (with --to); neither: keyboard mode")
    p.add_argument("--to", type=finite_float, dest="to_deg", metavar="DEG",
                   help="target angle, deg")
    p.add_argument("--speed-scale", type=unit_fraction, default=JOG_VELOCITY_SCALE,
                   help=f"fraction of each joint's speed limit (default {JOG_VELOCITY_SCALE})")
    p.add_argument("--timeout", type=positive_float, default=30.0,
                   help="s to reach --to (default 30)")
    p.add_argument("--on-exit", choices=[b.value for b in ExitBehaviour], default="off",
                   help="when done: torque off (default; the gearboxes hold a still rig), "
                   "rest (ramp to neutral, then off) or hold")
    p.set_defaults(func=_jog)

    p = subparsers.add_parser(
        "identify", help="excite each joint, fit the twin's servo model to the rig's motion"
    )
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--port", help="serial device of the rig, e.g. /dev/ttyUSB0")
    target.add_argument("--backend", choices=["sim"],
                        help="sim: emulated servos moved by the twin (see --perturb)")
    p.add_argument("--config", type=Path, default=DEFAULT_BUS_FILE, help="bus file")
    p.add_argument("--perturb", type=Perturbation.parse, default=Perturbation(),
                   metavar="kp=X,kv=X,delay_ms=X",
                   help="with --backend sim: make every emulated servo differ from the twin")
    p.add_argument("--joint", action="append", dest="joints", metavar="NAME",
                   help="excite this joint (legs: with its pair); repeat; default all")
    p.add_argument("--free", default=",".join(DEFAULT_FREE),
                   help=f"parameters to fit, of {','.join(PARAMETERS)} "
                   f"(default {','.join(DEFAULT_FREE)})")
    p.add_argument("--delay-per-joint", action="store_true",
                   help="fit each joint's delay (default: one delay for the rig, the median "
                   "of the first pass's; docs/rig.md)")
    p.add_argument("--steps-s", type=positive_float, default=4.0,
                   help="s of steps per joint (4)")
    p.add_argument("--chirp-s", type=positive_float, default=6.0,
                   help="s of chirp per joint (6)")
    p.add_argument("--period", type=positive_float, default=0.01,
                   help="sample period, s (0.01)")
    p.add_argument("--out", type=Path, default=Path("runs/identify"), help="report folder")
    p.set_defaults(func=_identify)


def _add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyUSB0")
    parser.add_argument("--config", type=Path, default=DEFAULT_BUS_FILE, help="bus file")


@contextmanager
def _connected(config: FirmwareConfig, port: str) -> Iterator[DynamixelBus]:
    """Open and check the bus on ``port``; bus and calibration errors become one line."""
    try:
        with DynamixelBus(config, PortHandler(port)) as bus:
            bus.connect(scan_for_unexpected=False)
            yield bus
    except (DynamixelError, CalibrationError) as exc:
        raise CommandError(str(exc)) from exc


def _step(prompt: str) -> None:
    """Wait for Enter; ``q`` stops the calibration (nothing has been written)."""
    if input(f"{prompt} [Enter; q stops] ").strip().lower() in ("q", "quit"):
        raise CommandError("calibration stopped; nothing was written", exit_code=1)


def _end_words(joint: str, end: str) -> str:
    for key, words in _END_WORDS.items():
        if key in joint:
            return words[ENDS.index(end)]
    return end


def _print_plan(plan: CalibrationPlan) -> None:
    print(f"{'joint':<18} {'id':>3}  {'travel (deg)':>15}  {'limits (deg)':>15}  reverse bit")
    for j in plan.joints:
        change = f"{'on' if j.was_reverse else 'off'} -> {'on' if j.reverse else 'off'}"
        print(f"{j.joint:<18} {j.servo_id:>3}  [{j.reach_deg[0]:6.1f}, {j.reach_deg[1]:5.1f}]  "
              f"[{j.limits_deg[0]:6.1f}, {j.limits_deg[1]:5.1f}]  {change}")


def _calibrate(args: argparse.Namespace) -> int:
    config = _load(args.config)
    with _connected(config, args.port) as bus:
        calibration = Calibration(bus)
        print(f"{args.port}: {len(config.servos)} servos, torque off. Nothing is written "
              "until you confirm at the end; q at any prompt (or Ctrl-C) stops.")
        _step("1/3 Put the rig in its neutral jig (every joint at 0 deg; docs/rig.md), then")
        calibration.record_neutral()
        print("2/3 Take the rig out of the jig. Move each joint by hand to the end asked, "
              "as far as it goes, and hold it there.")
        for servo in config.servos:
            joint = config.description.joint(servo.joint)
            for end, limit in zip(ENDS, (joint.lower, joint.upper), strict=True):
                _step(f"    {servo.joint} (id {servo.id}): hold it at its {end} end "
                      f"({math.degrees(limit):+.0f} deg, {_end_words(servo.joint, end)}), then")
                print(f"      reads {calibration.record_end(servo.joint, end)} ticks")
        _step("3/3 Put the rig back in its neutral jig, then")
        plan = calibration.plan()
        _print_plan(plan)
        if plan.problems:
            raise CommandError("calibration: " + "; ".join(plan.problems)
                               + "; nothing was written, run `hil calibrate` again")
        answer = input(f"Write Drive Mode and Homing Offset to the {len(config.servos)} servos' "
                       f"EEPROM and save them in {config.servo_file}? [y/N] ")
        if answer.strip().lower() not in ("y", "yes"):
            raise CommandError("calibration not confirmed; nothing was written", exit_code=1)
        values = calibration.write(plan)
    diff = save_servo_file(config, values)
    print(diff or f"{config.servo_file}: already calibrated, nothing changed")
    print(f"calibrated {len(values)} servos and saved {config.servo_file}; next: "
          f"`hil jog --port {args.port}` to check each joint moves the way the twin does")
    return 0


# Keyboard mode: key -> (joint step, angle step deg, absolute angle deg or None).
_KEYS: dict[str, tuple[int, float, float | None]] = {
    "n": (1, 0.0, None), "\t": (1, 0.0, None), "p": (-1, 0.0, None),
    "+": (0, 1.0, None), "=": (0, 1.0, None), "-": (0, -1.0, None),
    "]": (0, 5.0, None), "[": (0, -5.0, None), "0": (0, 0.0, 0.0),
}
KEY_HELP = "n/p next/previous joint, +/- 1 deg, ]/[ 5 deg, 0 zero, q quit"


def _status(jog: Jog, backend: DynamixelBackend) -> str:
    """Return the jogged joint's status line; a telemetry read that fails says so (the
    state read and the goal write, which carry the safety, raise as usual)."""
    assert jog.last is not None
    j = jog.joint
    servo = backend.config.servos[j]
    deg = math.degrees
    try:
        extra = str(telemetry(backend.bus, servo))
    except DynamixelError:
        extra = "current/temperature: no reply"
    return (f"{servo.joint:<18} id {servo.id:>2}  target {deg(jog.target[j]):7.2f}  command "
            f"{deg(jog.last.command[j]):7.2f}  present {deg(jog.last.state.positions[j]):7.2f} deg"
            f"  {extra}")


def _paced(period: float) -> Callable[[], None]:
    """Return a function that sleeps until the next tick of ``period`` s."""
    deadline = time.monotonic()

    def wait() -> None:
        nonlocal deadline
        deadline += period
        time.sleep(max(0.0, deadline - time.monotonic()))

    return wait


def _jog(args: argparse.Namespace) -> int:
    config = _load(args.config)
    desc = config.description
    if (args.joint is None) != (args.to_deg is None):
        raise CommandError("give both --joint NAME and --to DEG, or neither for keyboard mode")
    if args.joint is not None and args.joint not in desc.joint_names:
        raise CommandError(f"no joint {args.joint!r}; use one of {', '.join(desc.joint_names)}")
    if args.joint is None and not sys.stdin.isatty():
        raise CommandError("keyboard mode needs a terminal; use --joint NAME --to DEG")
    try:
        limits = jog_limits(desc, args.speed_scale)
    except ValueError as exc:
        raise CommandError(str(exc)) from exc
    backend = DynamixelBackend(config, PortHandler(args.port), scan_for_unexpected=False)
    on_exit = ExitConfig(ExitBehaviour(args.on_exit))
    try:
        with guarded(backend, limits, desc.control_period, on_exit) as rig:
            jog = Jog(rig)
            if args.joint is not None:
                _jog_to(jog, backend, desc.joint_names.index(args.joint), args.to_deg,
                        args.timeout, desc.control_period)
            else:
                _jog_keys(jog, backend, desc.control_period)
    except (DynamixelError, StartPoseError) as exc:
        raise CommandError(f"{exc}; if the rig is not calibrated, run `hil calibrate`") from exc
    return 0


def _jog_to(jog: Jog, backend: DynamixelBackend, joint: int, to_deg: float, timeout_s: float,
            period: float) -> None:
    target = jog.set_target(joint, math.radians(to_deg))
    if not math.isclose(target, math.radians(to_deg), abs_tol=1e-12):
        print(f"{backend.config.servos[joint].joint}: {to_deg:g} deg is outside the soft limits; "
              f"going to {math.degrees(target):.2f} deg")
    wait = _paced(period)
    for tick in range(max(1, math.ceil(timeout_s / period))):
        last = jog.tick()
        if jog.arrived or tick % 10 == 0:
            print(_status(jog, backend), flush=True)
        if jog.arrived:
            return
        wait()
    raise CommandError(f"{backend.config.servos[joint].joint} did not reach "
                       f"{math.degrees(target):.2f} deg within {timeout_s:g} s "
                       f"(present {math.degrees(last.state.positions[joint]):.2f} deg); "
                       "check what blocks it, its current and its Profile Velocity")


def _jog_keys(jog: Jog, backend: DynamixelBackend, period: float) -> None:
    print(KEY_HELP)
    n = len(backend.config.servos)
    wait = _paced(period)
    old = termios.tcgetattr(sys.stdin)
    tty.setcbreak(sys.stdin)
    try:
        for tick in itertools.count():
            if select.select([sys.stdin], [], [], 0)[0]:
                key = sys.stdin.read(1)
                if key == "q":
                    break
                if key in _KEYS:
                    step, delta_deg, absolute = _KEYS[key]
                    joint = (jog.joint + step) % n
                    base = jog.target[joint] if step == 0 else jog.command[joint]
                    angle = math.radians(absolute) if absolute is not None else base
                    jog.set_target(joint, angle + math.radians(delta_deg))
            jog.tick()
            if tick % 10 == 0:  # the status (two more reads) five times a second
                print("\r" + _status(jog, backend), end="", flush=True)
            wait()
    finally:
        termios.tcsetattr(sys.stdin, termios.TCSADRAIN, old)
        print()


def _identify(args: argparse.Namespace) -> int:
    config = _load(args.config)
    desc = config.description
    free = tuple(p for p in args.free.split(",") if p)
    if unknown := sorted(set(free) - set(PARAMETERS)):
        raise CommandError(f"--free: unknown parameter(s) {', '.join(unknown)}; "
                           f"use {','.join(PARAMETERS)}")
    try:
        groups = ([group_named(desc, j) for j in dict.fromkeys(args.joints)] if args.joints
                  else excitation_groups(desc))
    except KeyError as exc:
        raise CommandError(str(exc.args[0])) from exc
    period = args.period
    if args.backend == "sim":
        backend, clock = sim_rig(config, args.perturb)
        sleep: Callable[[float], None] = clock.advance
        wait: Callable[[], None] = lambda: clock.advance(period)  # noqa: E731
        now: Callable[[], float] = clock
        source = f"--backend sim, perturbation {args.perturb}"
    else:
        backend = DynamixelBackend(config, PortHandler(args.port), scan_for_unexpected=False)
        sleep, wait, now = time.sleep, _paced(period), time.monotonic
        source = f"rig on {args.port}"
    limits = SafetyLimits.from_description(desc, SafetyConfig())
    recordings = []
    try:
        with guarded(backend, limits, period, sleep=sleep) as rig:
            for group in groups:
                names = "+".join(desc.joint_names[j] for j in group)
                print(f"exciting {names} ({args.steps_s + args.chirp_s:g} s)", flush=True)
                recordings.append(capture(rig, backend, group, period, wait, now,
                                          args.steps_s, args.chirp_s))
    except (DynamixelError, StartPoseError) as exc:
        raise CommandError(f"{exc}; if the rig is not calibrated, run `hil calibrate`") from exc
    print(f"fitting {', '.join(free)} ({len(recordings)} recordings, two passes)", flush=True)
    fits = fit_all(desc, recordings, free, shared_delay=not args.delay_per_joint)
    for joint in (j for f in fits for j in f.joints):
        values = ", ".join(f"{p} {joint.values[p]:.4g} ± {joint.intervals[p]:.2g}" for p in free)
        print(f"{joint.joint}: {values}; rms {math.degrees(joint.rms_rad):.3f} deg")
    try:
        overlay = write_report(args.out, desc, fits, source)
    except ModuleNotFoundError as exc:
        raise CommandError(str(exc)) from exc
    print(f"wrote {overlay}, {args.out / 'report.md'} and the plots")
    return 0
