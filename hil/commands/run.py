"""``hil run``: the trained policy on the twin or the Dynamixel rig, with the safety limiter.

The command only: its flags become ``hil.runtime.RunOptions``, the runtime builds and runs
the rig (``hil.runtime``: the wiring, the order that keeps the rig safe, the exit codes),
and the command prints the summary and exits with the run's code: 0 a normal end; 2
refused to start; 3 stopped by a fault; 4 the run log could not be written; 70 an
internal error; 130 Ctrl-C; 143 SIGTERM (every one with the summary printed and logged,
the rig in its safe state).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hil.backend import Backend, ExitBehaviour
from hil.cli_types import RequiresDisplay, nonneg_float, nonneg_int, positive_float
from hil.commands import CommandError
from hil.dynamixel.config import DEFAULT_BUS_FILE
from hil.run_config import DEFAULT_RUN_CONFIG
from hil.runlog import DEFAULT_KEEP, DEFAULT_MAX_BYTES
from hil.runtime import DEFAULT_POLICY, RunOptions, RunOutcome, RunRefused, run
from sim.policy import BASELINES


def register(subparsers: Any) -> None:
    """Add ``hil run`` to ``subparsers``."""
    p = subparsers.add_parser(
        "run", help="run the policy on the twin (--backend sim) or the rig (--backend dynamixel)",
        description="Run the trained policy on the MuJoCo twin or the Dynamixel rig; spheres "
        "come from the simulated thrower or a tracker. Prints one line per simulated throw "
        "and a summary; every tick goes to the run log.")
    p.add_argument("--backend", choices=("sim", "dynamixel"), default="sim")
    p.add_argument("--port", help="serial device of the bus (default: the bus file's)")
    p.add_argument("--policy", default=str(DEFAULT_POLICY),
                   help=f"ONNX policy file, or a baseline ({', '.join(BASELINES)}); "
                   f"default {DEFAULT_POLICY}")
    p.add_argument("--tracker", default="sim",
                   help="sim (the simulated thrower), udp://HOST:PORT or replay:FILE.csv")
    p.add_argument("--tracker-key", type=Path, metavar="FILE",
                   help="udp tracker: the shared key (mode 600) its datagrams are signed "
                   "with (HMAC-SHA256, docs/runtime.md); needed to listen beyond loopback")
    p.add_argument("--tracker-allow", action="append", default=[], metavar="IP",
                   help="udp tracker: accept datagrams only from this address (repeatable; "
                   "a filter, not authentication)")
    p.add_argument("--tracker-latency-ms", type=nonneg_float, default=None, metavar="MS",
                   help="tracker capture-to-arrival latency the estimator compensates "
                   "(default: the runtime config's estimator.latency_s, 20 ms)")
    p.add_argument("--throw", action="append", default=[], metavar="PART:SIDE",
                   help="throw at PART from SIDE (left/right/front), e.g. head:left; repeatable")
    p.add_argument("--throws", type=Path, metavar="FILE.csv",
                   help="throws to fly, CSV x,y,z,vx,vy,vz,radius (rig frame, SI)")
    p.add_argument("--duration", type=positive_float, metavar="S",
                   help="seconds of policy run (default: until the planned throws are done, "
                   "or Ctrl-C)")
    p.add_argument("--rate", type=positive_float, metavar="HZ",
                   help="control rate, Hz (default: the runtime config's loop.rate_hz, 50)")
    p.add_argument("--log", type=Path, metavar="FILE",
                   help="run log, JSON lines (default runs/hil/run-TIME.log.jsonl)")
    p.add_argument("--on-exit", choices=[b.value for b in ExitBehaviour],
                   help="safe state at the end: hold, rest (ramp to rest, torque off), off "
                   "(default: the runtime config's exit.behaviour, rest)")
    p.add_argument("--run-config", type=Path, default=DEFAULT_RUN_CONFIG, metavar="RUN.yaml",
                   help="runtime config: description, safety, exit, estimator, loop, tracker, "
                   "dynamixel "
                   f"(default {DEFAULT_RUN_CONFIG})")
    p.add_argument("--config", type=Path, default=DEFAULT_BUS_FILE,
                   help="firmware bus file (dynamixel backend)")
    p.add_argument("--no-realtime", action="store_true",
                   help="sim backend: run as fast as possible on a virtual clock")
    p.add_argument("--viewer", action=RequiresDisplay,
                   help="sim backend: open MuJoCo's viewer; double-click a part to throw at it")
    p.add_argument("--seed", type=nonneg_int, default=0,
                   help="seed of the random throws and tracker")
    p.add_argument("--fault-timeout-ms", type=nonneg_float, metavar="MS",
                   help="dynamixel: how long a bus error may persist before the run stops "
                   "(default: the runtime config's dynamixel.fault_timeout_s, 50 ms)")
    p.add_argument("--log-max-mb", type=positive_float, default=DEFAULT_MAX_BYTES / 2**20,
                   metavar="MB",
                   help="rotate the run log before it passes this size (default "
                   f"{DEFAULT_MAX_BYTES // 2**20}); the parts are FILE.1, FILE.2, ...")
    p.add_argument("--log-keep", type=nonneg_int, default=DEFAULT_KEEP, metavar="N",
                   help=f"rotated run log parts kept (default {DEFAULT_KEEP})")
    p.set_defaults(func=execute)


def options(args: argparse.Namespace) -> RunOptions:
    """Return the run options ``hil run``'s parsed ``args`` say (flags in ms or MB to SI)."""
    return RunOptions(
        backend=args.backend, port=args.port, policy=args.policy, tracker=args.tracker,
        tracker_key=args.tracker_key, tracker_allow=tuple(args.tracker_allow),
        throw=tuple(args.throw), throws=args.throws, log=args.log,
        log_max_bytes=round(args.log_max_mb * 2**20), log_keep=args.log_keep,
        run_config=args.run_config, bus_config=args.config, realtime=not args.no_realtime,
        viewer=args.viewer, seed=args.seed, rate_hz=args.rate, duration_s=args.duration,
        on_exit=None if args.on_exit is None else ExitBehaviour(args.on_exit),
        tracker_latency_s=_seconds(args.tracker_latency_ms),
        fault_timeout_s=_seconds(args.fault_timeout_ms))


def _seconds(ms: float | None) -> float | None:
    return None if ms is None else ms / 1000


def execute(args: argparse.Namespace, backend: Backend | None = None) -> int:
    """Run ``hil run`` with parsed ``args``; return 0 or raise CommandError with the code.

    ``backend`` replaces the one ``--backend`` would build (tests pass the dynamixel
    backend on an in-process emulator).
    """
    try:
        outcome = run(options(args), backend)
    except RunRefused as exc:
        raise CommandError(str(exc)) from exc
    print(_summary_text(outcome))
    if outcome.code:
        raise CommandError(outcome.message, outcome.code)
    return 0


def _summary_text(outcome: RunOutcome) -> str:
    """Return the printed end-of-run summary of ``outcome``."""
    summary = outcome.summary
    lines = [f"ticks {summary['ticks']}, overruns {summary['overruns']} (worst streak "
             f"{summary['worst_overrun_streak']}), tick compute p50 "
             f"{summary['compute_p50_ms']:.3f} ms p99 {summary['compute_p99_ms']:.3f} ms, "
             f"bus p50 {summary['bus_p50_ms']:.3f} ms p99 {summary['bus_p99_ms']:.3f} ms"]
    throws = summary.get("throws")
    if throws is not None:
        hits = f" ({', '.join(throws['hit_parts'])})" if throws["hit_parts"] else ""
        lines.append(f"throws: {throws['dodged']} dodged, {throws['hit']} hit{hits}"
                     + (f", {throws['undecided']} in the air at the end"
                        if throws["undecided"] else ""))
    tracker = summary.get("tracker")
    if tracker is not None:
        drops = ", ".join(f"{k} {v}" for k, v in tracker["drops"].items()) or "none"
        lines.append(f"tracker: {tracker['accepted']} samples, dropped: {drops}")
    bus = summary.get("bus")
    if bus is not None:
        lines.append(f"bus: {bus['transfers']} transfers, {bus['retries']} retries "
                     f"({bus['timeouts']} timeouts, {bus['corrupt']} corrupt, "
                     f"{bus['status_errors']} status errors), {bus['alerts']} alerts")
    if "limiter_text" in summary:
        lines.append(summary["limiter_text"])
    if summary["off_balance_ticks"]:
        lines.append(f"balance: the centre of mass was outside the support polygon in "
                     f"{summary['off_balance_ticks']} ticks, first at "
                     f"{summary['first_off_balance_s']:.2f} s (training counts that as a fall)")
    if summary["guarded_ticks"]:
        lines.append(f"balance guard: held the body where its centre of mass headed out of "
                     f"the feet in {summary['guarded_ticks']} ticks")
    if summary["non_finite_ticks"]:
        lines.append(f"policy output not finite in {summary['non_finite_ticks']} ticks (held)")
    exit_report = summary.get("exit")
    if exit_report is not None:
        ramp = (f", rest ramp {exit_report['ramp_ticks']} ticks"
                f"{'' if exit_report['ramp_completed'] else ' (not completed)'}"
                if exit_report["behaviour"] == "rest" else "")
        if exit_report["ramp_skipped"]:
            ramp = ", no rest ramp (the bus failed)"
        torque = "torque off" if exit_report["torque_off"] else "torque NOT confirmed off"
        if exit_report["behaviour"] == "hold":
            torque = "holding"
        lines.append(f"exit: {exit_report['behaviour']}{ramp}, {torque}"
                     + (f"; errors: {'; '.join(exit_report['errors'])}"
                        if exit_report["errors"] else ""))
    lines.append(f"log: {outcome.log_path}" + (
        "" if outcome.log_failed is None else
        f" (cut short, no summary line: {outcome.log_failed})"))
    return "\n".join(lines)
